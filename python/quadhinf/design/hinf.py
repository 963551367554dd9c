"""H-inf mixed-sensitivity design [Ws S; Wu K S; W T] (paper section 3): ``mixsyn`` and ``tune_a``.

The problem is the :class:`~quadhinf.design.plant.GeneralizedPlant` ``GeneralizedPlant.mixsyn`` (``augw``),
solved by the one synthesis call :func:`~quadhinf.design.synthesis.hinfsyn` (the weights are normalised so that
gamma ~ 1 means "specs met"). The final controller is built a small relative margin above the optimum: exactly at
gamma_opt the X/Y Riccati solutions blow up and one controller pole runs off to about -5e8 rad/s (pitch); at
gamma_opt (1 + 2e-4) it sits near -1.8e4 rad/s, the paper's -1.673e4.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete, matrices
from quadhinf.analysis.norms import hinfnorm
from quadhinf.design._blas import single_thread
from quadhinf.design.plant import GeneralizedPlant
from quadhinf.design.synthesis import GAMMA_MARGIN, check_margin, hinfsyn
from quadhinf.design.weights import check_weight, control_weight, sensitivity_weight
from quadhinf.errors import SynthesisError

__all__ = ["Design", "GAMMA_MARGIN", "SynthesisError", "closed_loop_peaks", "loop_stack", "mixsyn", "tune_a"]

#: Shift of the plant's poles (rad/s) when it has imaginary-axis poles; see ``mixsyn``.
PLANT_SHIFT = 1e-3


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

    def generalized_plant(self) -> GeneralizedPlant:
        """The mixed-sensitivity generalized plant of this design (nominal plant and weights)."""
        return GeneralizedPlant.mixsyn(self.plant, Ws=self.Ws, Wu=self.Wu, W=self.W)

    def weighted(self) -> dict:
        """The three weighted closed-loop maps {"WsS", "WuU", "WT"} as state-space models."""
        stack = loop_stack(self.plant, self.controller, self.Ws, self.Wu, self.W)
        return {name: stack[k, 0] for k, name in enumerate(("WsS", "WuU", "WT"))}

    def step(self, horizon: float = 2.0, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit-step response of the nominal loop over ``horizon`` s: (t, y, u), t in s."""
        t = np.arange(0.0, horizon + dt / 2, dt)
        y = ct.forced_response(self.complementary_sensitivity(), t, np.ones_like(t)).outputs
        u = ct.forced_response(self.control_sensitivity(), t, np.ones_like(t)).outputs
        return t, np.asarray(y).ravel(), np.asarray(u).ravel()

    def step_metrics(self, horizon: float = 2.0):
        """``analysis.step_metrics`` of the nominal unit-step response over ``horizon`` s."""
        from quadhinf.analysis.step import step_metrics

        t, y, _ = self.step(horizon)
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


def _weights(Ws, Wu, W):
    Wss = as_ss("Ws", Ws)
    check_weight("Ws", Wss)
    Wus = control_weight(Wu)
    Wts = as_ss("W", W)
    check_weight("W", Wts)
    return Wss, Wus, Wts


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
    gamma_margin = check_margin(gamma_margin)
    if not (isinstance(tol, float | int) and 0 < tol < 0.01):
        raise ValueError(f"tol must be in (0, 0.01), got {tol!r}")
    notes = []
    Gd, note = _design_plant(Gs, shift)
    if note:
        notes.append(note)
    sol = hinfsyn(GeneralizedPlant.mixsyn(Gd, Ws=Wss, Wu=Wus, W=Wts), gamma, tol=tol, gamma_margin=gamma_margin)
    K = sol.controller
    design = Design(
        controller=K,
        gamma=sol.gamma,
        gamma_opt=sol.gamma_opt,
        peaks={},
        plant=Gs,
        Ws=Wss,
        Wu=Wus,
        W=Wts,
        gamma_margin=gamma_margin if gamma is None else 0.0,
        rcond=sol.rcond,
        notes=tuple(notes),
    )
    _verify_stable(design)
    design.peaks.update(closed_loop_peaks(Gs, K, Wss, Wus, Wts))
    return design


def loop_stack(G, K, Ws, Wu, W) -> ct.StateSpace:
    """r -> [Ws e; Wu u; W y] of the error-feedback loop u = K e, e = r - G u: the mixed-sensitivity
    generalized plant closed by K (states of G, the weights and K once each)."""
    return GeneralizedPlant.mixsyn(G, Ws=Ws, Wu=Wu, W=W).lft(K)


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

    margin = check_margin(weight_kwargs.pop("gamma_margin", GAMMA_MARGIN))
    Gs = _check_plant(G)
    Gd, _ = _design_plant(Gs, None)

    def gamma_at(a: float) -> float:
        Wss, Wus, Wts = _weights(sensitivity_weight(ts=ts, overshoot=overshoot, a=a, **weight_kwargs), Wu, W)
        P = GeneralizedPlant.mixsyn(Gd, Ws=Wss, Wu=Wus, W=Wts)
        return hinfsyn(P, tol=1e-6, gamma_margin=margin).gamma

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
