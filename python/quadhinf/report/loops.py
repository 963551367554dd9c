"""Closed-loop evaluation used by the pipeline and the figures: step responses, weighted-loop peaks.

The loop is the paper's error feedback u = K (r - y) around G (the inner PD loop is inside G). Simulation is
python-control's exact (matrix-exponential) response on a uniform grid; a discrete K is closed around the ZOH
discretisation of G at K's sample time.
"""

from __future__ import annotations

import control as ct
import numpy as np

from quadhinf.report.stages import need


def simulate(G, t, u) -> np.ndarray:
    """Response of continuous SISO ``G`` to ``u`` held between the uniform samples ``t`` (s): ZOH-exact,
    C-speed (scipy ``lfilter`` on the ZOH discretisation) for whole flight records."""
    from scipy import signal

    t = np.asarray(t, dtype=float)
    dt = float((t[-1] - t[0]) / (t.size - 1))
    Gd = ct.c2d(ct.tf(G), dt, method="zoh")
    num, den = np.ravel(Gd.num[0][0]), np.ravel(Gd.den[0][0])
    return signal.lfilter(num / den[0], den / den[0], np.asarray(u, dtype=float))


def is_discrete(sys) -> bool:
    return sys.dt not in (None, 0, False)


def closed_loop(G, K):
    """(T, U): reference -> output and reference -> command of the unity-feedback loop, in K's time domain."""
    if is_discrete(K):
        G = ct.c2d(ct.ss(G), K.dt, method="zoh")
    L = ct.series(K, G)
    T = ct.feedback(L, 1)
    U = ct.feedback(K, G)
    return T, U


def step(G, K, *, horizon: float = 2.0, dt: float = 1e-3) -> dict:
    """Unit-step response of the loop: arrays ``t`` (s), ``y`` (rad), ``u`` (rad, the inner-loop reference)."""
    T, U = closed_loop(G, K)
    if is_discrete(K):
        dt = float(K.dt)
    t = np.arange(0.0, horizon + 0.5 * dt, dt)
    y = ct.forced_response(T, T=t, U=np.ones_like(t)).outputs
    u = ct.forced_response(U, T=t, U=np.ones_like(t)).outputs
    return {"t": t, "y": np.asarray(y, dtype=float).ravel(), "u": np.asarray(u, dtype=float).ravel()}


def metrics(resp: dict) -> dict:
    """quadhinf.analysis.step_metrics of a :func:`step` response, plus the peak command ``u_peak``."""
    analysis = need("analysis", "step_metrics")
    m = dict(analysis.step_metrics(resp["t"], resp["y"], reference=1.0))
    m["u_peak"] = float(np.max(np.abs(resp["u"])))
    return {k: float(v) for k, v in m.items() if np.isscalar(v)}


def stable(G, K) -> bool:
    """True when the closed loop's poles are all in the open left half plane (inside the unit circle)."""
    T, _ = closed_loop(G, K)
    p = ct.poles(T)
    return bool(np.all(np.abs(p) < 1.0)) if is_discrete(K) else bool(np.all(p.real < 0))


def hinf(sys) -> float:
    """H-inf norm through quadhinf.analysis.hinfnorm (which may return the norm or (norm, frequency))."""
    analysis = need("analysis", "hinfnorm")
    value = analysis.hinfnorm(sys)
    if isinstance(value, (tuple, list)):
        value = value[0]
    return float(value)


def weighted(G, K, *, Ws, Wu, W) -> dict:
    """The three weighted closed loops WsS, WuU (U = K S) and WT of a continuous loop (python-control objects)."""
    Wu = Wu if isinstance(Wu, (ct.TransferFunction, ct.StateSpace)) else ct.tf([float(Wu)], [1.0])
    S = ct.feedback(ct.tf([1.0], [1.0]), ct.series(K, G))
    L = ct.series(K, G)
    T = ct.feedback(L, 1)
    return {"WsS": ct.series(S, Ws), "WuU": ct.series(ct.series(S, K), Wu), "WT": ct.series(T, W)}


def weighted_peaks(G, K, *, Ws, Wu, W, omega) -> dict:
    """H-inf norms of WsS, WuU, WT and of the stacked [WsS; WuU; WT] (via hinfnorm), and where |WT| peaks (rad/s)."""
    loops = weighted(G, K, Ws=Ws, Wu=Wu, W=W)
    out = {name: hinf(ct.ss(sys)) for name, sys in loops.items()}
    stacked = vstack(*(ct.ss(loops[k]) for k in ("WsS", "WuU", "WT")))
    out["stacked"] = hinf(stacked)
    mag = np.abs(ct.frequency_response(loops["WT"], omega).complex).ravel()
    out["WT_peak_omega"] = float(omega[int(np.argmax(mag))])
    return out


def vstack(*systems) -> ct.StateSpace:
    """Stack SISO continuous systems that share one input into a one-input, many-output state-space model."""
    from scipy.linalg import block_diag

    A = block_diag(*(s.A for s in systems))
    B = np.vstack([s.B for s in systems])
    C = block_diag(*(s.C for s in systems))
    D = np.vstack([s.D for s in systems])
    return ct.ss(A, B, C, D)


def magnitude(sys, omega) -> np.ndarray:
    """|sys(j omega)| of a SISO system on ``omega`` (rad/s)."""
    return np.abs(np.asarray(ct.frequency_response(sys, omega).complex).ravel())
