"""mu-synthesis by D-K iteration for the SISO loop with multiplicative uncertainty (paper section 4.2).

Robust performance of ``u = K (r - y)`` around ``G (1 + W Delta)`` with the performance channels
``[Ws S; Wu K S]`` is mu < 1 for the structure ``diag(Delta (1x1), Delta_perf (1x2))``. D-K iteration
alternates

* K-step: the H-inf controller minimising ``||D M D^-1||inf`` for the current ``d(s)`` (posed as an equivalent
  one-input mixed-sensitivity :class:`~quadhinf.design.plant.GeneralizedPlant`, see :func:`dk_plant`), by the
  one synthesis call :func:`~quadhinf.design.synthesis.hinfsyn`, built a small margin above the optimum;
* D-step: the per-frequency optimal scalings ``d(w)`` of the mu upper bound of the new loop (compiled core);
* D-fit: a stable, minimum-phase, biproper ``d(s)`` of the chosen order matching ``|d(jw)|`` in log magnitude,
  weighted toward the frequencies where mu is near its peak (where the fit matters), by the better of a
  real-factor least squares and the identification core's fitter (:func:`fit_dscale`);

until the robust-performance peak stops improving. With ``d = 1`` the K-step is the mixed-sensitivity problem
``[Ws S; Wu K S; W T]`` scaled by sqrt 2, so iteration 0 is the H-inf design.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf._lti import siso_ss
from quadhinf._validate import as_1d_finite
from quadhinf.analysis.mu import mu
from quadhinf.analysis.norms import hinfnorm

__all__ = ["MuDesign", "fit_dscale", "largest_rp_gain", "musyn"]

from quadhinf.design.hinf import Design, closed_loop_peaks
from quadhinf.design.plant import GeneralizedPlant
from quadhinf.design.synthesis import hinfsyn


@dataclass(frozen=True, repr=False)
class MuDesign(Design):
    """A mu-synthesis design: a :class:`Design` plus the D-K history and the final mu analysis.

    ``history`` holds one dict per iteration: ``iteration``, ``gamma`` (scaled H-inf level the controller was
    built at), ``gamma_opt``, ``scaled_norm`` (the D-scaled closed-loop H-inf norm it achieved), ``mu_peak``
    (RP mu upper bound peak), ``mu_peak_omega`` (rad/s), ``rs_peak``,
    ``d_order`` (order of the D scaling used in that K-step), ``d_fit`` (which fitter produced the D scaling used
    in that K-step: ``none``, ``constant``, ``lsq``, ``core``, or either with ``+sos`` when polished),
    ``controller_order``. ``controller`` is the
    controller of the iteration with the lowest RP peak; ``mu`` its :func:`quadhinf.analysis.mu` result.
    ``d_scale`` is the fitted D scaling that controller was designed with.
    """

    history: tuple = ()
    mu: dict = field(default_factory=dict)
    d_scale: ct.TransferFunction | None = None
    #: With ``reduce_to``: the full-order D-K controller and its RP mu peak (``controller`` is then the reduced one).
    full_controller: ct.StateSpace | None = None
    full_rp_mu: float | None = None

    def table(self) -> str:
        """The D-K history as a table (as MATLAB's musyn display): iteration, gamma, RP mu peak, D order, K order."""
        lines = [" iter    gamma   mu peak  D order  D fit      K order  kept"]
        best = min(h["mu_peak"] for h in self.history) if self.history else None
        for h in self.history:
            lines.append(f"{h['iteration']:5d} {h['gamma']:8.4f} {h['mu_peak']:9.4f} {h['d_order']:8d}  "
                         f"{h['d_fit']:<9s} {h['controller_order']:8d}  {'*' if h['mu_peak'] == best else ''}")
        if self.full_controller is not None:
            lines.append(f"reduced: order {self.full_controller.nstates} -> {self.order}, RP mu "
                         f"{self.full_rp_mu:.4f} -> {self.mu['rp_peak']:.4f}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        best = min(self.history, key=lambda h: h["mu_peak"]) if self.history else {}
        head = (f"MuDesign(order={self.order}, iterations={len(self.history)}, "
                f"rp_mu_peak={self.mu.get('rp_peak', best.get('mu_peak', float('nan'))):.4g}, "
                f"gamma={self.gamma:.4g})")
        return head + ("\n" + self.table() if self.history else "")


# ----------------------------------------------------------------------------------------------------------
# state-space assembly


class _Assembly:
    """Builds one state-space model from SISO blocks: each block's input is a linear signal of the stacked
    states and the external inputs, so no block order matters and nothing is inverted."""

    def __init__(self, blocks: dict[str, tuple], n_in: int):
        self.blocks = blocks
        self.off, n = {}, 0
        for name, (a, *_rest) in blocks.items():
            self.off[name] = n
            n += a.shape[0]
        self.n, self.n_in = n, n_in
        self.A = np.zeros((n, n))
        self.B = np.zeros((n, n_in))

    def input(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        dv = np.zeros(self.n_in)
        dv[j] = 1.0
        return np.zeros(self.n), dv

    def feed(self, name: str, sig: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Drive block ``name`` by ``sig``; return its output signal."""
        a, b, c, d = self.blocks[name]
        o, k = self.off[name], a.shape[0]
        self.A[o:o + k, o:o + k] += a
        self.A[o:o + k, :] += np.outer(b, sig[0])
        self.B[o:o + k, :] += np.outer(b, sig[1])
        cx = d * sig[0]
        cx[o:o + k] += c
        return cx, d * sig[1]


def _add(*terms):
    return sum(k * t[0] for k, t in terms), sum(k * t[1] for k, t in terms)


def _mirror(p: np.ndarray) -> np.ndarray:
    """Coefficients of p(-s) (highest power first)."""
    n = len(p) - 1
    return p * (-1.0) ** (n - np.arange(n + 1))


def _spectral_factor(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Stable f with f(s) f(-s) = num(s) num(-s) + den(s) den(-s) (positive on the jw axis, so f exists)."""
    p = np.polyadd(np.polymul(num, _mirror(num)), np.polymul(den, _mirror(den)))
    p = np.trim_zeros(p, "f")
    deg = len(p) - 1
    if deg == 0:
        return np.array([np.sqrt(abs(p[0]))])
    # p is even in s: solve in x = s^2 and keep the left-half-plane root of each +-sqrt(x) pair.
    q = p[::2] if deg % 2 == 0 else p[1::2]
    roots = -np.sqrt(np.roots(q).astype(complex))
    f = np.poly(roots).real * np.sqrt(abs(p[0]))
    return f


def dk_plant(G, W, Ws, Wu, d=None) -> GeneralizedPlant:
    """Generalised plant of the D-scaled robust-performance K-step, inputs ``[r, u]``, outputs
    ``[z_Delta', z_s', z_u', e]`` with ``e = r - G u``.

    For this SISO loop the matrix M = m [-1, 1] has rank one (``m = [W T; Ws S; Wu K S]``), so
    ``sigma_max(diag(d,1,1) M diag(1/d,1)) = |[d W T; Ws S; Wu K S]| sqrt(1 + 1/|d|^2)``. With ``d = N/D`` and
    the spectral factor ``f f~ = N N~ + D D~``, ``sqrt(1 + 1/|d|^2) = |f/N|``, hence
    ``||D M D^-1||inf = ||[(f/D) W T; (f/N) Ws S; (f/N) Wu K S]||inf``: a one-input mixed-sensitivity problem
    with exactly the D-scaled objective. (Posing the two collinear inputs ``[w_Delta, r]`` to slycot ``sb10ad``
    directly fails: its gamma search stalls at a spurious level, about 67 on the pitch problem.)
    ``d`` must be stable, minimum phase and biproper (default 1).
    """
    dtf = ct.tf([1.0], [1.0]) if d is None else ct.tf(d)
    num = np.atleast_1d(np.asarray(dtf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(dtf.den[0][0], dtype=float))
    f = _spectral_factor(num, den)
    blocks = {}
    for name, sys in (("G", G), ("W", W), ("Ws", Ws), ("Wu", Wu)):
        blocks[name] = siso_ss(name, sys)[0]
    blocks["Fw"] = siso_ss("f/D", ct.tf(f, den))[0]
    blocks["Fs"] = siso_ss("f/N", ct.tf(f, num))[0]
    blocks["Fu"] = blocks["Fs"]
    asm = _Assembly(blocks, 2)
    r, u = asm.input(0), asm.input(1)
    yg = asm.feed("G", u)
    e = _add((1.0, r), (-1.0, yg))
    zd = asm.feed("Fw", asm.feed("W", yg))
    zs = asm.feed("Fs", asm.feed("Ws", e))
    zu = asm.feed("Fu", asm.feed("Wu", u))
    outs = [zd, zs, zu, e]
    C = np.array([o[0] for o in outs]).reshape(4, asm.n)
    D = np.array([o[1] for o in outs]).reshape(4, 2)
    return GeneralizedPlant(asm.A, asm.B, C, D, 1, 1, 3, 1, ("dWT", "WsS", "WuU"))


# ----------------------------------------------------------------------------------------------------------
# K-step


def kstep(P: GeneralizedPlant, *, gamma_hi: float = 1.0, tol: float = 1e-3, margin: float = 1e-3):
    """Sub-optimal H-inf controller of the scaled plant ``P`` by :func:`hinfsyn` (search started at ``gamma_hi``,
    relative accuracy ``tol``, built at ``gamma_opt (1 + margin)``). Returns ``(K, gamma, gamma_opt)``."""
    sol = hinfsyn(P, tol=tol, gamma_margin=margin, gamma_hi=gamma_hi)
    # The plant's e = r - y is the controller input: u = K e.
    return sol.controller, sol.gamma, sol.gamma_opt


# ----------------------------------------------------------------------------------------------------------
# D-fit


def _logmag(params: np.ndarray, w2: np.ndarray, order: int) -> np.ndarray:
    lk, lz, lp = params[0], params[1:1 + order], params[1 + order:]
    z2, p2 = np.exp(2 * lz), np.exp(2 * lp)
    return lk + 0.5 * (np.log(w2[:, None] + z2[None, :]).sum(1) - np.log(w2[:, None] + p2[None, :]).sum(1))


def _minimum_phase(omega: np.ndarray, logmag: np.ndarray) -> np.ndarray:
    """Phase (rad) of the minimum-phase function with log magnitude ``logmag`` on the increasing grid ``omega``,
    by Bode's gain-phase integral phi(u0) = 1/pi int dL/du ln coth(|u - u0| / 2) du, u = ln omega (the slope
    is taken as zero beyond the grid)."""
    u = np.log(omega)
    slope = np.diff(logmag) / np.diff(u)
    # Integral of ln coth(|x|/2) over each segment, by 8-point Gauss-Legendre (the log singularity at x = 0 is
    # integrable, and no node sits on a grid point).
    x, wq = np.polynomial.legendre.leggauss(8)
    lo, hi = u[:-1], u[1:]
    nodes = 0.5 * (hi - lo)[None, :, None] * x[None, None, :] + 0.5 * (hi + lo)[None, :, None]
    dist = np.abs(nodes - u[:, None, None])
    kern = np.log(1.0 / np.tanh(np.maximum(dist, 1e-12) / 2.0))
    seg = 0.5 * (hi - lo)[None, :] * np.sum(kern * wq[None, None, :], axis=2)
    return seg @ slope / np.pi


def _rust_fit(om: np.ndarray, y: np.ndarray, wt: np.ndarray, order: int):
    """The identification core's frequency-domain fitter on the minimum-phase response of ``exp(y)``, with any
    right-half-plane zero reflected (same magnitude); None if it fails."""
    from quadhinf.ident import fit_frequency_response

    resp = np.exp(y + 1j * _minimum_phase(om, y))
    try:
        tf, _ = fit_frequency_response(om, resp, n_poles=order, n_zeros=order, weights=np.sqrt(wt) / np.abs(resp))
    except (ValueError, RuntimeError):
        return None
    num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
    if len(num) != order + 1 or not np.all(np.isfinite(num)) or num[0] == 0:
        return None
    z = np.roots(num)
    z = np.where(z.real > 0, -z.conj(), z)
    num = np.real(np.poly(z)) * abs(num[0])  # |jw - z| = |jw + conj(z)|: reflection keeps the magnitude
    poles = np.roots(den)
    if np.any(poles.real >= 0):
        return None
    # Corners far beyond the grid only stiffen the scaled plant (and sb10ad with it): same bounds as the lsq fit.
    corners = np.abs(np.r_[poles, z])
    if np.any(corners < om.min() / 100.0) or np.any(corners > om.max() * 100.0):
        return None
    return ct.tf(num, den)


def fit_dscale(omega, d, *, order: int = 2, weight=None) -> ct.TransferFunction:
    """Stable, minimum-phase, biproper ``d(s)`` of ``order`` fitting ``|d(j omega)|`` in weighted log magnitude.

    ``omega`` in rad/s, ``d`` positive magnitudes, ``weight`` non-negative per-frequency weights (default 1).
    Candidates: real-factor least squares ``k prod(s + z_i) / prod(s + p_i)``, the identification core's
    frequency-domain fitter on the minimum-phase response of ``|d|`` (Bode gain-phase relation; complex pairs
    allowed), and both polished by least squares over quadratic sections with positive coefficients. Only stable,
    minimum-phase fits with corners within two decades beyond the grid count; the one with the lowest weighted
    log-magnitude error is returned (:func:`musyn` instead keeps the one promising the lowest next gamma).
    ``order`` 0 gives a constant.
    """
    om, y, wt = _check_fit_args(omega, d, weight, order)
    cands = _fit_candidates(om, y, wt, order)
    return min(cands, key=lambda c: _logmag_cost(c[0], om, y, wt))[0]


def _sections(roots: np.ndarray) -> tuple[list[tuple[float, float]], list[float]]:
    """Monic factors of a left-half-plane root set: quadratics s^2 + a s + b (complex pairs, then real roots
    paired in order) and at most one linear s + z."""
    cplx = roots[roots.imag > 1e-12 * (1 + np.abs(roots))]
    real = np.sort(roots[np.abs(roots.imag) <= 1e-12 * (1 + np.abs(roots))].real)
    quads = [(-2.0 * r.real, abs(r) ** 2) for r in cplx]
    quads += [(-(real[i] + real[i + 1]), real[i] * real[i + 1]) for i in range(0, len(real) - 1, 2)]
    lins = [-real[-1]] if len(real) % 2 else []
    return quads, lins


def _polish(tf: ct.TransferFunction, om: np.ndarray, y: np.ndarray, sw: np.ndarray, order: int):
    """Weighted log-magnitude least squares over quadratic/linear sections with positive coefficients (so the
    result stays stable and minimum phase), started from ``tf``; None when ``tf`` has no such structure."""
    from scipy.optimize import least_squares

    num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
    zq, zl = _sections(np.roots(num))
    pq, pl = _sections(np.roots(den))
    if len(zq) != len(pq) or len(zl) != len(pl) or 2 * len(zq) + len(zl) != order:
        return None
    nq, nl = len(zq), len(zl)
    w2 = om**2
    wlo, whi = om.min() / 100.0, om.max() * 100.0

    def unpack(p):
        k = 1
        out = []
        for _ in range(2):
            q = np.exp(p[k:k + 2 * nq]).reshape(nq, 2)
            k += 2 * nq
            lin = np.exp(p[k:k + nl])
            k += nl
            out.append((q, lin))
        return p[0], out

    def parts(p):
        lk, ((qn, ln_), (qd, ld)) = unpack(p)
        cols, val = [np.ones(om.size)], np.full(om.size, lk)
        for sign, q, lin in ((1.0, qn, ln_), (-1.0, qd, ld)):
            for a, b in q:
                Q = (b - w2) ** 2 + a * a * w2
                val = val + sign * 0.5 * np.log(Q)
                cols += [sign * a * a * w2 / Q, sign * b * (b - w2) / Q]
            for z in lin:
                val = val + sign * 0.5 * np.log(w2 + z * z)
                cols.append(sign * z * z / (w2 + z * z))
        return val, np.stack(cols, axis=1)

    def pack(q, lin):
        return [v for a, b in q for v in (np.log(a), np.log(b))] + [np.log(z) for z in lin]

    p0 = np.r_[np.log(abs(num[0] / den[0])), pack(zq, zl), pack(pq, pl)]
    lo_q, hi_q = [np.log(0.02 * wlo), 2 * np.log(wlo)], [np.log(1e3 * whi), 2 * np.log(whi)]
    lo_side = lo_q * nq + [np.log(wlo)] * nl
    hi_side = hi_q * nq + [np.log(whi)] * nl
    lo, hi = np.r_[-np.inf, lo_side, lo_side], np.r_[np.inf, hi_side, hi_side]
    p0 = np.clip(p0, lo + 1e-9, hi - 1e-9)
    sol = least_squares(lambda p: sw * (parts(p)[0] - y), p0, jac=lambda p: sw[:, None] * parts(p)[1],
                        bounds=(lo, hi), max_nfev=400)
    lk, ((qn, ln_), (qd, ld)) = unpack(sol.x)
    poly_n, poly_d = np.array([np.exp(lk)]), np.array([1.0])
    for a, b in qn:
        poly_n = np.polymul(poly_n, [1.0, a, b])
    for z in ln_:
        poly_n = np.polymul(poly_n, [1.0, z])
    for a, b in qd:
        poly_d = np.polymul(poly_d, [1.0, a, b])
    for z in ld:
        poly_d = np.polymul(poly_d, [1.0, z])
    return ct.tf(poly_n, poly_d)


def _check_fit_args(omega, d, weight, order):
    om = np.asarray(omega, dtype=float)
    dm = np.asarray(d, dtype=float)
    wt = np.ones_like(om) if weight is None else np.asarray(weight, dtype=float)
    if om.shape != dm.shape or wt.shape != om.shape or om.ndim != 1:
        raise ValueError("omega, d and weight must be 1-D arrays of one length")
    if not (np.all(np.isfinite(dm)) and np.all(dm > 0)):
        raise ValueError("d must be positive and finite (D-scaling magnitudes)")
    if not (np.all(np.isfinite(om)) and np.all(om > 0)):
        raise ValueError("omega must be positive and finite (rad/s)")
    if not (np.all(np.isfinite(wt)) and np.all(wt >= 0) and wt.sum() > 0):
        raise ValueError("weight must be non-negative, finite and not all zero")
    if not isinstance(order, numbers.Integral) or isinstance(order, bool) or order < 0:
        raise ValueError(f"order must be a non-negative integer, got {order!r}")
    return om, np.log(dm), wt


def _mag(tf, om: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(tf(1j * om), complex).reshape(-1))


def _logmag_cost(tf, om, y, wt) -> float:
    return float(np.sum(wt * (np.log(_mag(tf, om)) - y) ** 2))


def _valid(tf, om: np.ndarray) -> bool:
    """Stable, minimum phase, corners within two decades beyond the grid (far corners only stiffen the plant)."""
    roots = np.r_[np.roots(np.asarray(tf.num[0][0], float)), np.roots(np.asarray(tf.den[0][0], float))]
    mags = np.abs(roots)
    return bool(np.all(roots.real < 0) and np.all(mags >= om.min() / 100.0) and np.all(mags <= om.max() * 100.0))


def _fit_candidates(om: np.ndarray, y: np.ndarray, wt: np.ndarray, order: int) -> list:
    """Valid D-scaling fits ``(tf, source)``: real-factor least squares (``lsq``), the identification core's
    fitter (``core``), and each polished over quadratic sections (``lsq+sos``, ``core+sos``)."""
    from scipy.optimize import least_squares

    sw = np.sqrt(wt / wt.sum())
    lk0 = float(np.sum(wt * y) / wt.sum())
    if order == 0:
        return [(ct.tf([np.exp(lk0)], [1.0]), "constant")]
    w2 = om**2
    bounds_lo = np.log(om.min() / 100.0)
    bounds_hi = np.log(om.max() * 100.0)
    lo = np.r_[-np.inf, np.full(2 * order, bounds_lo)]
    hi = np.r_[np.inf, np.full(2 * order, bounds_hi)]

    def resid(p):
        return sw * (_logmag(p, w2, order) - y)

    def jac(p):
        z2, p2 = np.exp(2 * p[1:1 + order]), np.exp(2 * p[1 + order:])
        jz = z2[None, :] / (w2[:, None] + z2[None, :])
        jp = -p2[None, :] / (w2[:, None] + p2[None, :])
        return sw[:, None] * np.hstack([np.ones((om.size, 1)), jz, jp])

    # Start from corner frequencies spread over the weighted band, zeros above / at / below the poles; the
    # fit is non-convex, a few starts cost little.
    band = om[wt > 0.05 * wt.max()]
    centres = np.log(np.geomspace(band.min(), band.max(), order + 2)[1:-1])
    best = None
    for shift in (-1.0, 0.0, 1.0):
        p0 = np.r_[lk0, np.clip(centres + shift, bounds_lo, bounds_hi), np.clip(centres, bounds_lo, bounds_hi)]
        sol = least_squares(resid, p0, jac=jac, bounds=(lo, hi), x_scale=1.0, max_nfev=400)
        if best is None or sol.cost < best.cost:
            best = sol
    lk, lz, lp = best.x[0], best.x[1:1 + order], best.x[1 + order:]
    lsq = ct.tf(np.poly(-np.exp(lz)).real * np.exp(lk), np.poly(-np.exp(lp)).real)
    out = [(lsq, "lsq")]
    # The identification core's fitter allows complex poles and zeros, which the real-factor model cannot
    # represent; both are then polished over quadratic sections on the log-magnitude objective.
    core = _rust_fit(om, y, wt, order)
    if core is not None:
        out.append((core, "core"))
    for tf, src in list(out):
        pol = _polish(tf, om, y, sw, order)
        if pol is not None:
            out.append((pol, src + "+sos"))
    return [c for c in out if _valid(c[0], om)] or [(ct.tf([np.exp(lk0)], [1.0]), "constant")]


# ----------------------------------------------------------------------------------------------------------
# D-K iteration


def _scaled_peak(res: dict, dmag: np.ndarray) -> float:
    """Grid peak of sigma_max(D M D^-1) for the rank-one loop matrix with |d| = dmag (a gamma estimate)."""
    rs, npf = res["robust_stability"], res["nominal_performance"]
    return float(np.max(np.hypot(dmag * rs, npf) * np.hypot(1.0 / dmag, 1.0)))


def musyn(
    G,
    *,
    Ws,
    Wu,
    W,
    d_order: int = 2,
    max_iter: int = 6,
    omega=None,
    tol: float = 1e-3,
    gamma_margin: float = 1e-3,
    fit_power: float = 4.0,
    d_order_max: int = 4,
    fit_tol: float = 0.05,
    reduce_to: int | None = None,
    reduce_tol: float = 0.02,
) -> MuDesign:
    """mu-synthesis by D-K iteration: a controller minimising the robust-performance mu of the loop
    ``u = K (r - y)`` around ``G (1 + W Delta)`` with performance ``[Ws S; Wu K S]``.

    Parameters
    ----------
    G, W, Ws, Wu:
        Continuous SISO nominal plant, multiplicative uncertainty weight, sensitivity and control weights
        (TransferFunction / StateSpace / number for Wu); weights stable and proper.
    d_order:
        Order of the fitted D scaling (0: constant), or ``"auto"``: per D-step the lowest order in
        ``0..d_order_max`` whose weighted RMS log-magnitude fit error is within ``fit_tol`` (natural log, about a
        relative error; the best-fitting order when none is). The controller order is that of the plant and
        weights plus ``2 d_order`` (``d`` and ``1/d`` both enter the scaled plant).
    max_iter:
        Maximum number of K-steps (iteration 0, with ``d = 1``, is the H-inf mixed-sensitivity design).
    omega:
        Frequency grid (rad/s) of the D-step and of the mu analysis (default 300 points on 1e-3..1e4).
    tol:
        Stop when the RP peak improves by less than this relative amount; also the gamma bisection accuracy.
    gamma_margin:
        Relative margin above the bisection optimum at which each controller is built.
    fit_power:
        D-fit weights are (mu / mu_peak) ** fit_power: the fit matters where mu is near its peak.
    d_order_max, fit_tol:
        Order range and tolerance of ``d_order="auto"``.
    reduce_to:
        Reduce the final controller by balanced truncation (:func:`~quadhinf.design.reduction`) to the lowest
        order <= ``reduce_to`` whose RP mu peak is within ``reduce_tol`` (relative) of the full-order one (the
        lowest-mu order when none is); the full controller and its mu stay in ``full_controller``,
        ``full_rp_mu``.

    Returns
    -------
    MuDesign with ``controller`` (StateSpace, u = K e), ``order``, ``gamma``, ``gamma_opt``, ``peaks`` (H-inf
    norms of WsS, WuU, WT and their stack ``total``, plus the RS / RP mu peaks ``rs_mu``, ``rp_mu``),
    ``history`` (one dict per iteration) and ``mu``.
    """
    for name, sys in (("G", G), ("W", W), ("Ws", Ws), ("Wu", Wu)):
        _, dt = siso_ss(name, sys)
        if dt:
            raise ValueError(f"musyn designs in continuous time; {name} is discrete (dt={dt}). "
                             "Design in continuous time, then discretise the controller")
    auto = isinstance(d_order, str) and d_order == "auto"
    if not auto and (not isinstance(d_order, numbers.Integral) or isinstance(d_order, bool)
                     or not 0 <= d_order <= 8):
        raise ValueError(f"d_order must be an integer in 0..8 or 'auto', got {d_order!r}")
    if not isinstance(d_order_max, numbers.Integral) or isinstance(d_order_max, bool) or not 0 <= d_order_max <= 8:
        raise ValueError(f"d_order_max must be an integer in 0..8, got {d_order_max!r}")
    if isinstance(fit_tol, bool) or not isinstance(fit_tol, numbers.Real) or not fit_tol > 0:
        raise ValueError(f"fit_tol must be a positive number, got {fit_tol!r}")
    if reduce_to is not None and (isinstance(reduce_to, bool) or not isinstance(reduce_to, numbers.Integral)
                                  or reduce_to < 1):
        raise ValueError(f"reduce_to must be a positive integer or None, got {reduce_to!r}")
    if isinstance(reduce_tol, bool) or not isinstance(reduce_tol, numbers.Real) or not 0 < reduce_tol < 1:
        raise ValueError(f"reduce_tol must be in (0, 1), got {reduce_tol!r}")
    if not isinstance(max_iter, numbers.Integral) or isinstance(max_iter, bool) or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    for name, v in (("tol", tol), ("gamma_margin", gamma_margin)):
        if not isinstance(v, numbers.Real) or not 0 < v < 0.1:
            raise ValueError(f"{name} must be in (0, 0.1), got {v!r}")
    for name, sys in (("W", W), ("Ws", Ws), ("Wu", Wu)):
        a = siso_ss(name, sys)[0][0]
        if a.size and np.max(np.linalg.eigvals(a).real) >= 0:
            p = np.linalg.eigvals(a)
            raise ValueError(f"{name} must be stable: it has a pole at {p[np.argmax(p.real)]:.6g}")
    om = np.logspace(-3, 4, 300) if omega is None else as_1d_finite("omega", omega, min_len=2)
    if np.any(om <= 0):
        raise ValueError(f"omega must be positive (rad/s), got {om[np.argmax(om <= 0)]}")

    history, best = [], None
    d_tf, d_used_order, d_source, gamma_hi = None, 0, "none", 1.0
    for it in range(max_iter):
        P = dk_plant(G, W, Ws, Wu, d_tf)
        K, gamma, gamma_opt = kstep(P, gamma_hi=gamma_hi, tol=tol, margin=gamma_margin)
        res = mu(G, W, K, Ws=Ws, Wu=Wu, omega=om)
        # the achieved D-scaled norm: sb10ad's central controller meets gamma only to its own accuracy (~1e-5),
        # and it is this norm, not gamma, that bounds the controller's mu
        scaled_norm = float(hinfnorm(P.lft(K)))
        history.append({
            "iteration": it, "gamma": gamma, "gamma_opt": gamma_opt, "scaled_norm": scaled_norm,
            "mu_peak": res["rp_peak"],
            "mu_peak_omega": res["rp_peak_omega"], "rs_peak": res["rs_peak"], "d_order": d_used_order,
            "d_fit": d_source, "controller_order": int(K.nstates),
        })
        improved = best is None or res["rp_peak"] < best[1]["rp_peak"] * (1.0 - tol)
        if best is None or res["rp_peak"] < best[1]["rp_peak"]:
            best = (K, res, gamma, gamma_opt, d_tf)
        if not improved:
            break  # this D-step did not lower the peak: keep the previous controller and stop
        if it == max_iter - 1:
            break  # no K-step follows: a D-fit now would go unused
        # D-step and D-fit from this controller's optimal scalings.
        weight = (res["robust_performance"] / res["rp_peak"]) ** fit_power
        d_tf, d_source, d_used_order, gamma_hi = _d_fit(om, res, weight, d_order if not auto else None,
                                                         d_order_max, fit_tol)

    K, res, gamma, gamma_opt, d_best = best
    full, full_mu = None, None
    if reduce_to is not None and reduce_to < K.nstates:
        full, full_mu = K, res["rp_peak"]
        K, res = _reduced(G, W, Ws, Wu, K, om, reduce_to, reduce_tol)
    peaks = closed_loop_peaks(G, K, Ws, Wu, W)  # H-inf norms of WsS, WuU, WT and the stack, as Design has
    peaks.update(rs_mu=res["rs_peak"], rp_mu=res["rp_peak"])
    as_ss = {name: ct.ss(x) if not isinstance(x, numbers.Real) else ct.ss([], [], [], [[float(x)]])
             for name, x in (("G", G), ("Ws", Ws), ("Wu", Wu), ("W", W))}
    return MuDesign(
        controller=K, gamma=gamma, gamma_opt=gamma_opt, peaks=peaks, plant=as_ss["G"], Ws=as_ss["Ws"],
        Wu=as_ss["Wu"], W=as_ss["W"], gamma_margin=gamma_margin, history=tuple(history), mu=res,
        d_scale=d_best, full_controller=full, full_rp_mu=full_mu,
    )


def _d_fit(om, res, weight, order, order_max, fit_tol):
    """D-fit of the optimal scalings: ``(d_tf, source, order, gamma_hi)``. A fixed ``order``, or (None) the lowest
    order in 0..order_max whose weighted RMS log-magnitude error is within ``fit_tol`` (else the best-fitting).
    Of an order's candidate fits the one promising the lowest next gamma is kept: the grid peak of the scaled
    bound with this controller, which is what the K-step will minimise."""
    orders = [order] if order is not None else list(range(order_max + 1))
    fallback = None
    for n in orders:
        om_, y, wt = _check_fit_args(om, res["d_scale"], weight, n)
        cands = _fit_candidates(om_, y, wt, n)
        if not cands:
            continue
        peaks = [_scaled_peak(res, _mag(tf, om)) for tf, _ in cands]
        i = int(np.argmin(peaks))
        err = float(np.sqrt(_logmag_cost(cands[i][0], om_, y, wt) / wt.sum()))
        pick = (cands[i][0], cands[i][1], n, 1.05 * peaks[i])
        if order is not None or err <= fit_tol:
            return pick
        if fallback is None or err < fallback[0]:
            fallback = (err, pick)
    if fallback is None:
        raise ValueError("no valid D-scaling fit (stable, minimum phase) was found")
    return fallback[1]


def _reduced(G, W, Ws, Wu, K, om, max_order, rel_tol):
    """Balanced truncation of ``K`` to the lowest order <= ``max_order`` whose RP mu peak is within ``rel_tol`` of
    K's (else the order with the lowest peak). Returns ``(K_reduced, its mu result)``."""
    from quadhinf.design.reduce import reduction

    full = mu(G, W, K, Ws=Ws, Wu=Wu, omega=om)["rp_peak"]
    best = None
    for n in range(1, max_order + 1):
        try:
            Kr = reduction(K, n).controller
            r = mu(G, W, Kr, Ws=Ws, Wu=Wu, omega=om)
        except ValueError:  # below the slow poles, non-minimal, or not stabilising: try the next order
            continue
        if r["rp_peak"] <= full * (1.0 + rel_tol):
            return Kr, r
        if best is None or r["rp_peak"] < best[1]["rp_peak"]:
            best = (Kr, r)
    if best is None:
        raise ValueError(f"no balanced truncation of order <= {max_order} stabilises the loop; raise reduce_to")
    return best


def largest_rp_gain(G, *, W, Wu, ts: float = 0.3, overshoot: float = 1e-6, a_lo: float = 0.3, a_hi: float = 1.0,
                    tol: float = 0.01, **musyn_kwargs) -> tuple[float, MuDesign]:
    """Largest performance gain ``a`` of ``sensitivity_weight(ts, overshoot, a)`` for which D-K iteration reaches
    robust performance (RP mu < 1), by bisection between ``a_lo`` (must reach it) and ``a_hi``, to ``tol``.

    The mu counterpart of :func:`~quadhinf.design.tune_a`: with the paper's weights no controller reaches RP < 1,
    so this is the performance a robust-performance design can promise. ``musyn_kwargs`` go to :func:`musyn`.
    Returns ``(a, design)``; if the design at ``a_hi`` already reaches RP < 1, returns it.
    """
    from quadhinf.design.weights import sensitivity_weight

    lo, hi = float(a_lo), float(a_hi)
    if not 0 < lo < hi:
        raise ValueError(f"need 0 < a_lo < a_hi, got a_lo={a_lo!r}, a_hi={a_hi!r}")
    if not (isinstance(tol, numbers.Real) and 0 < tol < hi - lo):
        raise ValueError(f"tol must be in (0, a_hi - a_lo), got {tol!r}")

    def design(a: float) -> MuDesign:
        return musyn(G, Ws=sensitivity_weight(ts=ts, overshoot=overshoot, a=a), Wu=Wu, W=W, **musyn_kwargs)

    top = design(hi)
    if top.mu["rp_peak"] < 1.0:
        return hi, top
    best = design(lo)
    if best.mu["rp_peak"] >= 1.0:
        raise ValueError(f"a_lo = {a_lo} does not reach RP mu < 1 either (peak {best.mu['rp_peak']:.4g}); lower it")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        d = design(mid)
        if d.mu["rp_peak"] < 1.0:
            lo, best = mid, d
        else:
            hi = mid
    return lo, best
