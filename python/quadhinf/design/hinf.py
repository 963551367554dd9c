"""H-inf mixed-sensitivity synthesis [Ws S; Wu K S; W T] (paper section 3) with slycot ``sb10ad``.

The generalized plant is built directly in state space; the optimal gamma is found by our own bisection on the
existence of an admissible (stabilising) central controller, from an upper bound found by doubling from 1 (the
weights are normalised so that gamma ~ 1 means "specs met"). The final controller is built a small relative
margin above the optimum: exactly at gamma_opt the X/Y Riccati solutions blow up and one controller pole runs
off to about -5e8 rad/s (pitch); at gamma_opt (1 + 2e-4) it sits near -1.8e4 rad/s, the paper's -1.673e4.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf.analysis._lti import as_ss, is_discrete, matrices
from quadhinf.analysis.norms import hinfnorm
from quadhinf.design._blas import single_thread
from quadhinf.design.weights import check_weight, control_weight, sensitivity_weight

#: Default relative margin of the final gamma above the optimum (gamma = gamma_opt (1 + margin)).
GAMMA_MARGIN = 2e-4
#: Shift of the plant's poles (rad/s) when it has imaginary-axis poles; see ``mixsyn``.
PLANT_SHIFT = 1e-3

_SB10AD_REASONS = {
    1: "the control channel [A - jwI, B2; C1, D12] loses column rank on the imaginary axis: the weighted "
    "control channel has a zero (or an unobservable mode) on the jw axis",
    2: "the measurement channel [A - jwI, B1; C2, D21] loses row rank on the imaginary axis: a plant or weight "
    "mode on the jw axis is not excited by the reference",
    3: "D12 is not of full column rank",
    4: "D21 is not of full row rank",
    5: "an SVD did not converge",
    9: "Im2 + Tu D11hat Ty D22 is singular",
    10: "numerical trouble with the D11 singular values",
    11: "Inp2 - D22 DK or Im2 - DK D22 is singular",
}


class SynthesisError(ValueError):
    """The H-inf problem has no stabilising solution as posed; the message says which assumption fails."""


# --------------------------------------------------------------------------------------------------------------
# generalized plant


@dataclass(frozen=True)
class _Plant:
    A: np.ndarray
    B: np.ndarray  # [w, u]
    C: np.ndarray  # [z1, z2, z3, y]
    D: np.ndarray


def _augment(G: ct.StateSpace, Ws: ct.StateSpace, Wu: ct.StateSpace, W: ct.StateSpace) -> _Plant:
    """P with z1 = Ws e, z2 = Wu u, z3 = W G u, y = e = w - G u (states: G, Ws, Wu, W)."""
    Ag, Bg, Cg, Dg = matrices(G)
    As, Bs, Cs, Ds = matrices(Ws)
    Au, Bu, Cu, Du = matrices(Wu)
    Aw, Bw, Cw, Dw = matrices(W)
    ng, ns, nu = Ag.shape[0], As.shape[0], Au.shape[0]
    n = ng + ns + nu + Aw.shape[0]
    ig, is_, iu, iw = 0, ng, ng + ns, ng + ns + nu
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    C = np.zeros((4, n))
    D = np.zeros((4, 2))
    dg = Dg[0, 0]
    A[ig:is_, ig:is_] = Ag
    B[ig:is_, 1] = Bg[:, 0]
    # Ws is driven by e = w - (Cg xg + dg u)
    A[is_:iu, is_:iu] = As
    A[is_:iu, ig:is_] = -Bs @ Cg
    B[is_:iu, 0] = Bs[:, 0]
    B[is_:iu, 1] = -Bs[:, 0] * dg
    A[iu:iw, iu:iw] = Au
    B[iu:iw, 1] = Bu[:, 0]
    # W is driven by the plant output
    A[iw:, iw:] = Aw
    A[iw:, ig:is_] = Bw @ Cg
    B[iw:, 1] = Bw[:, 0] * dg
    C[0, is_:iu] = Cs[0]
    C[0, ig:is_] = -Ds[0, 0] * Cg[0]
    D[0] = [Ds[0, 0], -Ds[0, 0] * dg]
    C[1, iu:iw] = Cu[0]
    D[1, 1] = Du[0, 0]
    C[2, iw:] = Cw[0]
    C[2, ig:is_] = Dw[0, 0] * Cg[0]
    D[2, 1] = Dw[0, 0] * dg
    C[3, ig:is_] = -Cg[0]
    D[3] = [1.0, -dg]
    return _Plant(A, B, C, D)


def _central(P: _Plant, gamma: float):
    """sb10ad's central controller at ``gamma``: (Ak, Bk, Ck, Dk, Ac, Bc, Cc, Dc, rcond) or the failure code."""
    from slycot import sb10ad
    from slycot.exceptions import SlycotArithmeticError

    n, m = P.B.shape
    try:
        out = sb10ad(n, m, 4, 1, 1, gamma, P.A, P.B, P.C, P.D, job=4)
    except SlycotArithmeticError as exc:
        return int(getattr(exc, "info", -1))
    except ValueError:
        return -1
    Ac = out[5]
    if not np.all(np.isfinite(Ac)) or not np.all(np.isfinite(out[1])):
        return 12
    if Ac.size and np.max(np.linalg.eigvals(Ac).real) >= 0:
        return 12
    return out[1:]


def _feasible(P: _Plant, gamma: float) -> bool:
    return not isinstance(_central(P, gamma), int)


def _explain(code: int, P: _Plant, G: ct.StateSpace, Wu: ct.StateSpace, W: ct.StateSpace) -> str:
    """What fails and what to change, from sb10ad's failure code and the problem data."""
    d12 = P.D[:3, -1]
    if not np.any(np.abs(d12) > 1e-12 * (1 + np.max(np.abs(P.D)))):
        return (
            "D12 = 0: the control input reaches no error output at infinite frequency (Wu(inf) = 0 and "
            "W(inf) G(inf) = 0), so the problem is singular. Make Wu biproper: a positive constant or a "
            "transfer function of equal numerator and denominator degrees."
        )
    if code in (1, 2):
        return (
            f"sb10ad: {_SB10AD_REASONS[code]}. Check that no weight has a pole or zero on the imaginary axis "
            "(move it slightly into the left half plane, e.g. s + 0.001) and that the plant has no jw-axis zero "
            "that Wu also has."
        )
    if code in _SB10AD_REASONS:
        return f"sb10ad: {_SB10AD_REASONS[code]}."
    return "no stabilising controller was found for any gamma up to 1e8"


# --------------------------------------------------------------------------------------------------------------
# the design


@dataclass(frozen=True, repr=False)
class Design:
    """An H-inf mixed-sensitivity design.

    ``controller`` maps the tracking error e = r - y to the plant input u (u = K e, the paper's error
    feedback). ``gamma`` is the level it was built at, ``gamma_opt`` the optimum found by bisection (None when
    a gamma was given), ``peaks`` the H-inf norms of WsS, WuU (U = K S), WT and of the stack (``"total"``).
    """

    controller: ct.StateSpace
    gamma: float
    gamma_opt: float | None
    peaks: dict
    plant: ct.StateSpace
    Ws: ct.StateSpace
    Wu: ct.StateSpace
    W: ct.StateSpace
    gamma_margin: float
    rcond: np.ndarray = field(default_factory=lambda: np.zeros(4))
    notes: tuple = ()

    # closed-loop helpers (continuous, nominal plant)
    def loop_gain(self) -> ct.StateSpace:
        """L = G K."""
        return ct.series(self.controller, self.plant)

    def sensitivity(self) -> ct.StateSpace:
        """S = 1 / (1 + G K): reference -> error."""
        return ct.feedback(ct.ss([], [], [], [[1.0]]), self.loop_gain())

    def complementary_sensitivity(self) -> ct.StateSpace:
        """T = G K / (1 + G K): reference -> output."""
        return ct.feedback(self.loop_gain(), 1)

    def control_sensitivity(self) -> ct.StateSpace:
        """U = K S: reference -> plant input."""
        return ct.feedback(self.controller, self.plant)

    def weighted(self) -> dict:
        """The three weighted closed-loop maps {"WsS", "WuU", "WT"} as state-space models."""
        return {
            "WsS": ct.series(self.sensitivity(), self.Ws),
            "WuU": ct.series(self.control_sensitivity(), self.Wu),
            "WT": ct.series(self.complementary_sensitivity(), self.W),
        }

    def step(self, t_final: float = 2.0, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit-step response of the nominal loop: (t, y, u), t in s."""
        t = np.arange(0.0, t_final + dt / 2, dt)
        y = ct.forced_response(self.complementary_sensitivity(), t, np.ones_like(t)).outputs
        u = ct.forced_response(self.control_sensitivity(), t, np.ones_like(t)).outputs
        return t, np.asarray(y).ravel(), np.asarray(u).ravel()

    def step_metrics(self, t_final: float = 2.0) -> dict:
        """``analysis.step_metrics`` of the nominal unit-step response."""
        from quadhinf.analysis.step import step_metrics

        t, y, _ = self.step(t_final)
        return step_metrics(t, y)

    @property
    def order(self) -> int:
        return self.controller.nstates

    def __repr__(self) -> str:
        opt = "" if self.gamma_opt is None else f", gamma_opt={self.gamma_opt:.5g}, margin={self.gamma_margin:.1e}"
        pk = ", ".join(f"{k}={v:.4g}" for k, v in self.peaks.items())
        notes = f", notes={list(self.notes)}" if self.notes else ""
        return f"Design(order={self.order}, gamma={self.gamma:.5g}{opt}, peaks: {pk}{notes})"


def _check_plant(G) -> ct.StateSpace:
    Gs = as_ss("G", G)
    if is_discrete(Gs):
        raise ValueError(f"G is discrete (dt={Gs.dt}); mixsyn designs in continuous time: give the continuous model")
    return Gs


def _design_plant(Gs: ct.StateSpace, shift) -> tuple[ct.StateSpace, str]:
    """The plant the synthesis uses: G itself, or G(s + shift) when G has imaginary-axis poles (see mixsyn)."""
    gp = np.linalg.eigvals(matrices(Gs)[0]) if Gs.nstates else np.zeros(0)
    on_axis = gp[np.abs(gp.real) <= 1e-8 * (1.0 + np.abs(gp))]
    if shift is None:
        delta = PLANT_SHIFT if on_axis.size else 0.0
    else:
        if isinstance(shift, bool) or not isinstance(shift, numbers.Real) or not 0 <= shift < 1:
            raise ValueError(f"shift must be in [0, 1) rad/s, got {shift!r}")
        delta = float(shift)
    if delta == 0:
        return Gs, ""
    Ag, Bg, Cg, Dg = matrices(Gs)
    where = f"plant poles on the imaginary axis ({', '.join(f'{p:.3g}' for p in on_axis)})" if on_axis.size else ""
    return ct.ss(Ag - delta * np.eye(Ag.shape[0]), Bg, Cg, Dg), (
        f"{where or 'shift asked'}: synthesised for G(s + {delta:g}) and verified on G (stability and peaks are "
        "those of the true loop)"
    )


def _check_margin(gamma_margin) -> float:
    if isinstance(gamma_margin, bool) or not isinstance(gamma_margin, numbers.Real):
        raise TypeError(f"gamma_margin must be a real number, got {type(gamma_margin).__name__}")
    if not 0 <= gamma_margin < 1:
        raise ValueError(f"gamma_margin is a relative margin in [0, 1), got {gamma_margin}")
    return float(gamma_margin)


def _weights(Ws, Wu, W):
    Wss = as_ss("Ws", Ws)
    check_weight("Ws", Wss)
    Wus = control_weight(Wu)
    Wts = as_ss("W", W)
    check_weight("W", Wts)
    return Wss, Wus, Wts


def _gamma_opt(P: _Plant, tol: float, explain) -> float:
    """Smallest gamma with a stabilising central controller, relative accuracy ``tol`` (geometric bisection)."""
    hi = 1.0
    if _feasible(P, hi):
        lo = hi
        for _ in range(60):  # down to ~1e-18: the optimum is not 0 unless the weights are
            lo /= 2.0
            if not _feasible(P, lo):
                break
        else:
            return lo
        hi = 2.0 * lo
    else:
        lo = hi
        for _ in range(27):  # up to ~1.3e8
            hi *= 2.0
            if _feasible(P, hi):
                break
        else:
            raise SynthesisError(explain(_central(P, hi)))
        lo = hi / 2.0
    while hi / lo > 1.0 + tol:
        mid = math.sqrt(lo * hi)
        if _feasible(P, mid):
            hi = mid
        else:
            lo = mid
    return hi


def _mixsyn(
    G,
    *,
    Ws,
    Wu,
    W,
    gamma: float | None = None,
    gamma_margin: float = GAMMA_MARGIN,
    tol: float = 1e-6,
    shift: float | None = None,
) -> Design:
    """H-inf mixed-sensitivity design minimising ||[Ws S; Wu K S; W T]||inf.

    ``G`` the continuous SISO plant (TF or SS; unstable plants, e.g. a double integrator, are fine), ``Ws``
    the sensitivity weight, ``Wu`` the control weight (a positive constant or a TF), ``W`` the multiplicative
    uncertainty weight; all weights stable and proper. ``gamma=None`` searches the optimum by bisection (relative
    accuracy ``tol``) and builds the central controller at ``gamma_opt (1 + gamma_margin)`` (default 2e-4: well
    conditioned, fast pole near the published one); a number builds the central controller at that gamma.
    When ``G`` has imaginary-axis poles (a double integrator) sb10ad's assumption A4 fails (those modes are not
    excited by the reference), so the controller is synthesised for G(s + ``shift``), the plant with every pole
    moved left by ``shift`` (default 1e-3 rad/s, the paper's own shift of the Ws integrator), and then checked on
    the true plant: closed-loop stability and ``peaks`` are those of the true loop (see ``Design.notes``).
    Raises :class:`SynthesisError` (a ``ValueError``) saying which assumption fails when no stabilising
    controller exists.
    """
    Gs = _check_plant(G)
    Wss, Wus, Wts = _weights(Ws, Wu, W)
    gamma_margin = _check_margin(gamma_margin)
    if not (isinstance(tol, float | int) and 0 < tol < 0.01):
        raise ValueError(f"tol must be in (0, 0.01), got {tol!r}")
    notes = []
    Gd, note = _design_plant(Gs, shift)
    if note:
        notes.append(note)
    P0 = _augment(Gs, Wss, Wus, Wts)
    P = _augment(Gd, Wss, Wus, Wts) if Gd is not Gs else P0

    def explain(code):
        return _explain(code, P0, Gs, Wus, Wts)

    # sb10ad needs D12 of full column rank (and spends minutes failing without it): check first
    if not np.any(np.abs(P0.D[:3, 1]) > 1e-12 * (1.0 + np.max(np.abs(P0.D)))):
        raise SynthesisError(explain(3))

    if gamma is None:
        gamma_opt = _gamma_opt(P, tol, explain)
        gamma_used = gamma_opt * (1.0 + gamma_margin)
    else:
        if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real) or not (gamma > 0 and math.isfinite(gamma)):
            raise ValueError(f"gamma must be a positive finite number or None, got {gamma!r}")
        gamma_opt, gamma_used = None, float(gamma)
    res = _central(P, gamma_used)
    if isinstance(res, int):
        if gamma is not None:
            try:
                g_opt = _gamma_opt(P, tol, explain)
            except SynthesisError as exc:
                raise SynthesisError(str(exc)) from None
            if gamma_used < g_opt:
                raise SynthesisError(f"gamma={gamma_used:.6g} is below the optimum gamma_opt={g_opt:.6g}")
        raise SynthesisError(explain(res))
    Ak, Bk, Ck, Dk, Ac, Bc, Cc, Dc, rcond = res
    K = ct.ss(Ak, Bk, Ck, Dk)
    design = Design(
        controller=K,
        gamma=gamma_used,
        gamma_opt=gamma_opt,
        peaks={},
        plant=Gs,
        Ws=Wss,
        Wu=Wus,
        W=Wts,
        gamma_margin=gamma_margin if gamma is None else 0.0,
        rcond=np.asarray(rcond),
        notes=tuple(notes),
    )
    _verify_stable(design)
    design.peaks.update(closed_loop_peaks(Gs, K, Wss, Wus, Wts))
    return design


def loop_stack(G, K, Ws, Wu, W) -> ct.StateSpace:
    """r -> [Ws e; Wu u; W y] of the error-feedback loop u = K e, e = r - G u, as one state-space model whose
    states are those of G, K and the weights once each (no copies, unlike stacking S, KS and T)."""
    Ag, Bg, Cg, Dg = matrices(as_ss("G", G))
    Ak, Bk, Ck, Dk = matrices(as_ss("K", K))
    dg, dk = float(Dg[0, 0]), float(Dk[0, 0])
    if abs(1.0 + dk * dg) < 1e-12:
        raise ValueError("the loop is not well posed: 1 + K(inf) G(inf) = 0")
    inv = 1.0 / (1.0 + dk * dg)
    ng, nk = Ag.shape[0], Ak.shape[0]
    Cu = inv * np.hstack([-dk * Cg, Ck])  # u = Cu x + Du r
    Du = inv * dk
    Ce = np.hstack([-Cg, np.zeros((1, nk))]) - dg * Cu  # e = Ce x + De r
    De = 1.0 - dg * Du
    A = np.zeros((ng + nk, ng + nk))
    A[:ng, :ng], A[ng:, ng:] = Ag, Ak
    A[:ng] += Bg @ Cu
    A[ng:] += Bk @ Ce
    B = np.vstack([Bg * Du, Bk * De])
    signals = [(Ce, De), (Cu, Du), (-Ce, 1.0 - De)]  # e, u, y = r - e
    n0 = A.shape[0]
    rows = []
    for (Cx, Dx), Wt in zip(signals, (Ws, Wu, W), strict=True):
        Aw, Bw, Cw, Dw = matrices(Wt)
        rows.append((Aw, Bw, Cw, Dw, Cx, Dx))
    n = n0 + sum(r[0].shape[0] for r in rows)
    Afull = np.zeros((n, n))
    Afull[:n0, :n0] = A
    Bfull = np.zeros((n, 1))
    Bfull[:n0] = B
    Cfull = np.zeros((3, n))
    Dfull = np.zeros((3, 1))
    i = n0
    for k, (Aw, Bw, Cw, Dw, Cx, Dx) in enumerate(rows):
        j = i + Aw.shape[0]
        Afull[i:j, i:j] = Aw
        Afull[i:j, :n0] = Bw @ Cx
        Bfull[i:j] = Bw * Dx
        Cfull[k, i:j] = Cw[0]
        Cfull[k, :n0] = Dw[0, 0] * Cx[0]
        Dfull[k, 0] = Dw[0, 0] * Dx
        i = j
    return ct.ss(Afull, Bfull, Cfull, Dfull)


def closed_loop_peaks(G, K, Ws, Wu, W) -> dict:
    """H-inf norms of WsS, WuU (U = K S), WT and of the stack ("total") for any stabilising controller K."""
    Wss, Wus, Wts = _weights(Ws, Wu, W)
    stack = loop_stack(G, K, Wss, Wus, Wts)
    out = {name: hinfnorm(stack[k, 0]) for k, name in enumerate(("WsS", "WuU", "WT"))}
    out["total"] = hinfnorm(stack)
    return out


def _verify_stable(design: Design) -> None:
    """Closed-loop stability of the nominal loop (G, K) from the interconnection's A matrix."""
    A = matrices(design.complementary_sensitivity())[0]
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        raise SynthesisError("the synthesised controller does not stabilise the nominal loop (numerical failure)")


def _tune_a(
    G,
    *,
    W,
    Wu=0.05,
    ts: float = 0.3,
    overshoot: float = 1e-6,
    gamma_max: float = 1.0,
    a_range: tuple[float, float] = (1e-3, 10.0),
    tol: float = 1e-4,
    **weight_kwargs,
) -> tuple[float, Design]:
    """The largest performance gain ``a`` of ``sensitivity_weight(ts, overshoot, a)`` whose design keeps
    gamma <= ``gamma_max`` (the paper's tuning of a), to relative accuracy ``tol``; returns ``(a, design)``.

    gamma_opt grows monotonically with ``a`` (Ws scales with it), so ``a`` is bisected in ``a_range``. The
    design is built at gamma_opt (1 + margin), and it is that built gamma that is kept <= gamma_max.
    """
    if isinstance(gamma_max, bool) or not isinstance(gamma_max, numbers.Real) or not gamma_max > 0:
        raise ValueError(f"gamma_max must be a positive number, got {gamma_max!r}")
    lo, hi = (float(x) for x in a_range)
    if not 0 < lo < hi:
        raise ValueError(f"a_range must be (lo, hi) with 0 < lo < hi, got {a_range!r}")

    margin = _check_margin(weight_kwargs.pop("gamma_margin", GAMMA_MARGIN))
    Gs = _check_plant(G)
    Gd, _ = _design_plant(Gs, None)

    def gamma_at(a: float) -> float:
        Wss, Wus, Wts = _weights(sensitivity_weight(ts=ts, overshoot=overshoot, a=a, **weight_kwargs), Wu, W)
        P = _augment(Gd, Wss, Wus, Wts)
        if not np.any(np.abs(P.D[:3, 1]) > 0):
            raise SynthesisError(_explain(3, P, Gs, Wus, Wts))
        return _gamma_opt(P, 1e-6, lambda code: _explain(code, P, Gs, Wus, Wts)) * (1.0 + margin)

    def design_at(a: float) -> Design:
        Ws = sensitivity_weight(ts=ts, overshoot=overshoot, a=a, **weight_kwargs)
        return _mixsyn(G, Ws=Ws, Wu=Wu, W=W, gamma_margin=margin)

    g_lo = gamma_at(lo)
    if g_lo > gamma_max:
        raise SynthesisError(
            f"even a={lo:g} gives gamma={g_lo:.4g} > gamma_max={gamma_max:g}: the robustness weight W (or Wu) "
            "cannot be met; reduce W or allow a larger gamma_max"
        )
    if gamma_at(hi) <= gamma_max:
        return hi, design_at(hi)
    while hi / lo > 1.0 + tol:
        mid = math.sqrt(lo * hi)
        if gamma_at(mid) <= gamma_max:
            lo = mid
        else:
            hi = mid
    return lo, design_at(lo)


def mixsyn(G, *, Ws, Wu, W, gamma: float | None = None, gamma_margin: float = GAMMA_MARGIN, tol: float = 1e-6,
           shift: float | None = None) -> Design:
    with single_thread():
        return _mixsyn(G, Ws=Ws, Wu=Wu, W=W, gamma=gamma, gamma_margin=gamma_margin, tol=tol, shift=shift)


def tune_a(G, *, W, Wu=0.05, ts: float = 0.3, overshoot: float = 1e-6, gamma_max: float = 1.0,
           a_range: tuple[float, float] = (1e-3, 10.0), tol: float = 1e-4, **weight_kwargs) -> tuple[float, Design]:
    with single_thread():
        return _tune_a(G, W=W, Wu=Wu, ts=ts, overshoot=overshoot, gamma_max=gamma_max, a_range=a_range, tol=tol,
                       **weight_kwargs)


mixsyn.__doc__ = _mixsyn.__doc__
tune_a.__doc__ = _tune_a.__doc__
