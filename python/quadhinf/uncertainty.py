"""Multiplicative uncertainty: the profiles |G_i / G0 - 1| and a stable minimum-phase cover W (paper section 2.5).

``cover`` works like MATLAB's ``ucover``: a log-Chebyshev fit of the magnitude. |W(jw)|^2 is sought as a ratio
N(w^2) / D(w^2) of polynomials of degree ``order`` in w^2, subject to the cover constraint
N(w_k^2) >= m_k^2 D(w_k^2) at every grid frequency (m_k the largest profile there) and to
N <= lambda m_k^2 D; the smallest feasible lambda is found by bisection, each step one linear program
(scipy ``linprog``/HiGHS). N(-s^2) and D(-s^2) are then split into their left-half-plane roots (spectral
factorisation), which gives the stable, minimum-phase W of that order. The guarantee |W| >= every profile at
every grid frequency is checked after factorisation (the gain is raised by the rounding shortfall, if any).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf._lti import as_ss, freqresp, io_delay, is_discrete
from quadhinf._validate import as_1d_finite

#: Default grid (rad/s) when none is given: it spans the models' poles and zeros by a decade each side.
_GRID_POINTS = 400


@dataclass(frozen=True)
class CoverResult:
    """The cover ``W`` and how tight it is on the grid ``omega`` (rad/s).

    ``envelope`` is the largest profile per frequency; ``tightness_db`` = max over the grid of
    20 log10(|W| / envelope) (0 dB = touching everywhere it matters); ``mean_excess_db`` the average excess;
    ``margin`` = min(|W| - envelope) >= 0 (the cover guarantee).
    """

    W: ct.TransferFunction
    omega: np.ndarray
    envelope: np.ndarray
    magnitude: np.ndarray
    tightness_db: float
    mean_excess_db: float
    margin: float
    order: int


def _tf(name: str, G) -> ct.TransferFunction:
    # the profiles take each model's delay into its response (freqresp); as_ss checks it
    ss = as_ss(name, G, delay="separate")
    if is_discrete(ss):
        raise ValueError(f"{name} is discrete (dt={ss.dt}); give continuous-time models")
    if isinstance(G, ct.TransferFunction):
        return G
    out = ct.tf(ss)
    out.io_delay = io_delay(name, G)
    return out


def _models(models, nominal) -> tuple[list, ct.TransferFunction]:
    if isinstance(models, (ct.TransferFunction, ct.StateSpace)) or not isinstance(models, Sequence):
        raise TypeError("models must be a list of transfer functions")
    if len(models) == 0:
        raise ValueError("models is empty: give the identified models (the nominal may be among them)")
    models, nominal = [_tf(f"models[{i}]", g) for i, g in enumerate(models)], _tf("nominal", nominal)
    p0 = np.atleast_1d(nominal.poles())
    for i, g in enumerate(models):
        for p in np.atleast_1d(g.poles()):
            # G_i = G0 (1 + W Delta) with a stable Delta cannot add an unstable pole the nominal does not have
            if p.real >= 0 and not np.any(np.abs(p0 - p) <= 1e-6 * max(1.0, abs(p))):
                raise ValueError(f"models[{i}] has the unstable pole {complex(p):.6g} that the nominal lacks: no "
                                 "stable multiplicative uncertainty covers it; drop the model or refit it")
    return models, nominal


def default_grid(models, nominal) -> np.ndarray:
    """Log grid (rad/s) a decade beyond the slowest and fastest pole or zero of the models, at least 0.1..1000."""
    mags = []
    for g in [*models, nominal]:
        for r in (*np.atleast_1d(g.poles()), *np.atleast_1d(g.zeros())):
            if abs(r) > 0:
                mags.append(abs(r))
    lo = min([0.1, *(m / 10 for m in mags)])
    hi = max([1000.0, *(m * 10 for m in mags)])
    return np.logspace(math.log10(lo), math.log10(hi), _GRID_POINTS)


def _grid(omega, models, nominal) -> np.ndarray:
    if omega is None:
        return default_grid(models, nominal)
    w = as_1d_finite("omega", omega, min_len=4)
    if np.any(w <= 0):
        raise ValueError("omega must be positive frequencies (rad/s)")
    if np.any(np.diff(w) <= 0):
        raise ValueError("omega must be strictly increasing")
    return w


def profiles(models, nominal, omega) -> np.ndarray:
    """|G_i(jw) / G0(jw) - 1| for each model, shape (n_models, n_omega); ``omega`` in rad/s.

    Each response includes the model's input delay ``io_delay`` (s) when it has one (the identified models of
    :meth:`FitTable.best` carry it, as MATLAB's ``IODelay``): a flight whose fit put lag into its delay rather
    than its poles is compared by what it predicts, not by its rational part alone. The nominal's ``io_delay``
    counts too: give the nominal the design uses (its rational part, without ``io_delay``, when the design
    plant has no delay: the cover then includes the delays)."""
    models, nominal = _models(models, nominal)
    w = _grid(omega, models, nominal)
    g0 = freqresp(nominal, w)
    if np.any(g0 == 0):
        raise ValueError("nominal has a zero on the grid: the relative error is undefined there")
    return np.vstack([np.abs(freqresp(g, w) / g0 - 1.0) for g in models])


def _lp_feasible(Vx: np.ndarray, m2: np.ndarray, lam: float, Vpos: np.ndarray, pos_sc: np.ndarray):
    """Coefficients (n, d) of N, D (monomials in the scaled x) with m2 D <= N <= lam m2 D and D >= 1 on the grid,
    D >= 1 and N > 0 at DC and beyond the grid (rows of ``Vpos`` scaled by ``pos_sc``); None if infeasible."""
    from scipy.optimize import linprog

    k, p = Vx.shape
    # rows scaled by their largest basis value keep the LP well conditioned across decades of x
    sc = 1.0 / np.max(np.abs(Vx), axis=1)
    A_ub = np.vstack([
        np.hstack([-Vx * sc[:, None], (m2 * sc)[:, None] * Vx]),  # m2 D - N <= 0
        np.hstack([Vx * sc[:, None], -(lam * m2 * sc)[:, None] * Vx]),  # N - lam m2 D <= 0
        np.hstack([np.zeros_like(Vx), -Vx * sc[:, None]]),  # D >= 1
        # N >= 1e-2 m2[0] D at DC: W may drop below the lowest-frequency profile outside the grid, but no zero
        # may reach s = 0 (a zero at the origin is not minimum phase)
        np.hstack([-Vpos[:1], 1e-2 * m2[0] * Vpos[:1]]),
        np.hstack([-Vpos[1:], np.zeros_like(Vpos[1:])]),  # N >= 0 beyond the grid
        # D >= 1 at DC and beyond the grid as on it: a root of D at x = w^2 >= 0 would put a pole on the jw axis
        np.hstack([np.zeros_like(Vpos), -Vpos]),
    ])
    b_ub = np.concatenate([np.zeros(k), np.zeros(k), -sc, np.zeros(Vpos.shape[0]), -pos_sc])
    # objective: hug the lower (cover) bound
    c = np.concatenate([np.sum(Vx * sc[:, None], axis=0), -np.sum((m2 * sc)[:, None] * Vx, axis=0)])
    # leading coefficients: N's may vanish (strictly proper W), D's must not go negative (a far pole pair
    # on the jw axis) nor vanish (an improper W); 1e-6 in the scaled x puts its root far beyond the grid
    bounds = [(None, None)] * (2 * p)
    bounds[p - 1] = (0.0, None)
    bounds[2 * p - 1] = (1e-6, None)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    return res.x[:p], res.x[p:]


def _lhp_factor(coef_x: np.ndarray, xs: float) -> tuple[np.ndarray, float]:
    """Roots in the left half plane of P(-s^2), where P(x) = sum coef_x[j] (x / xs)^j, and its leading term."""
    c = np.trim_zeros(np.asarray(coef_x, dtype=float), "b")
    deg = c.size - 1
    if deg < 0:
        raise ValueError("a fitted polynomial vanished")
    # P(-s^2) as a polynomial in s, highest power first
    poly_s = np.zeros(2 * deg + 1)
    for j, cj in enumerate(c):
        poly_s[2 * deg - 2 * j] = cj * (-1.0) ** j / xs**j
    r = np.roots(poly_s)
    # the roots come in pairs (r, -r); the `deg` most negative ones are the stable, minimum-phase half
    return r[np.argsort(r.real)][:deg], float(c[-1])


def _factor(nc: np.ndarray, dc: np.ndarray, xs: float, w_ref: float, target: float) -> ct.TransferFunction:
    zeros, _ = _lhp_factor(nc, xs)
    poles, _ = _lhp_factor(dc, xs)
    num = np.real(np.poly(zeros)) if zeros.size else np.array([1.0])
    den = np.real(np.poly(poles)) if poles.size else np.array([1.0])
    W = ct.tf(num, den)
    gain = target / abs(np.asarray(W(1j * w_ref)).ravel()[0])
    return ct.tf(num * gain, den)


def cover_result(models, nominal, *, order: int = 2, omega=None) -> CoverResult:
    """The stable minimum-phase W of ``order`` covering every profile on ``omega`` as tightly as the LP allows,
    with its tightness. See the module docstring for the method."""
    models, nominal = _models(models, nominal)
    if isinstance(order, bool) or not isinstance(order, numbers.Integral):
        raise TypeError(f"order must be an integer, got {type(order).__name__}")
    if not 0 <= order <= 8:
        raise ValueError(f"order must be in 0..8, got {order}")
    w = _grid(omega, models, nominal)
    prof = profiles(models, nominal, w)
    env = prof.max(axis=0)
    if not np.any(env > 1e-9):  # round-off of G0/G0 - 1 is ~1e-16
        raise ValueError("every model equals the nominal on the grid: there is no uncertainty to cover")
    env = np.maximum(env, 1e-12 * env.max())  # a profile touching 0 (the nominal itself) is covered by anything
    if order == 0:
        W = ct.tf([float(env.max())], [1.0])
    else:
        x = w**2
        xs = float(np.sqrt(x[0] * x[-1]))  # scale x so monomials stay near 1 in the middle of the band
        xt = x / xs
        powers = np.arange(order + 1)
        Vx = xt[:, None] ** powers[None, :]
        xpos = np.concatenate([[0.0], np.logspace(math.log10(xt[-1]), math.log10(xt[-1]) + 6, 13)[1:]])
        Vpos = xpos[:, None] ** powers[None, :]
        pos_sc = 1.0 / np.max(np.abs(Vpos), axis=1)
        Vpos = Vpos * pos_sc[:, None]
        m2 = env**2
        hi = float(np.max(m2) / np.min(m2)) * 1.01 + 1.0  # a constant cover always fits
        sol_hi = _lp_feasible(Vx, m2, hi, Vpos, pos_sc)
        if sol_hi is None:
            raise RuntimeError("the cover LP is infeasible even for a constant bound (numerical trouble)")
        lo, best = 1.0, sol_hi
        for _ in range(40):  # log-bisection on lambda = max |W|^2 / envelope^2
            mid = math.sqrt(lo * hi)
            sol = _lp_feasible(Vx, m2, mid, Vpos, pos_sc)
            if sol is None:
                lo = mid
            else:
                hi, best = mid, sol
            if hi / lo < 1.001:
                break
        nc, dc = best
        k = int(np.argmax(env))
        target = math.sqrt(max(float(Vx[k] @ nc) / float(Vx[k] @ dc), 0.0))
        W = _factor(nc, dc, xs, float(w[k]), target)
    for what, roots in (("pole", W.poles()), ("zero", W.zeros())):
        # the LP keeps roots off the jw axis; this guards the guarantee against round-off in the factorisation
        if np.any(np.real(roots) >= -1e-9 * float(w[0])):
            raise RuntimeError(f"the order-{order} cover has a {what} on or right of the jw axis "
                               f"({np.round(roots, 6)}); try another order or grid")
    mag = np.abs(np.asarray(W(1j * w)).ravel())
    short = float(np.max(env / mag))
    if short > 1.0:  # rounding in the factorisation: raise the gain so the guarantee holds exactly
        W = ct.tf(np.asarray(W.num[0][0]).ravel() * short * (1 + 1e-12), np.asarray(W.den[0][0]).ravel())
        mag = np.abs(np.asarray(W(1j * w)).ravel())
    excess = 20 * np.log10(mag / env)
    result = CoverResult(W=W, omega=w, envelope=env, magnitude=mag, tightness_db=float(excess.max()),
                         mean_excess_db=float(excess.mean()), margin=float(np.min(mag - env)), order=order)
    return result


class CoverWeight(ct.TransferFunction):
    """The cover W (a python-control TransferFunction) with what the cover computation knows about it:
    ``cover`` (the :class:`CoverResult`) and ``tightness`` (dB, the largest overbound on the grid). Arithmetic
    on it gives plain transfer functions."""

    def __init__(self, result: CoverResult):
        super().__init__(result.W.num, result.W.den)
        self.cover = result

    @property
    def tightness(self) -> float:
        return self.cover.tightness_db


def cover(models, nominal, *, order: int = 2, omega=None) -> CoverWeight:
    """A stable, minimum-phase W of ``order`` with |W(jw)| >= |G_i(jw)/G0(jw) - 1| for every model at every grid
    frequency (rad/s; default a log grid spanning the models' dynamics), as tight as the order allows (MATLAB
    ``ucover``). Returns a :class:`CoverWeight`: a TransferFunction with ``tightness`` and ``cover``.
    """
    return CoverWeight(cover_result(models, nominal, order=order, omega=omega))
