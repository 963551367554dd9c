"""Closed-loop evaluation used by the pipeline and the figures: step responses, weighted-loop peaks.

The loop is the paper's error feedback u = K (r - y) around G (the inner PD loop is inside G). Simulation is
python-control's exact (matrix-exponential) response on a uniform grid; a discrete K is closed around the ZOH
discretisation of G at K's sample time.
"""

from __future__ import annotations

import control as ct
import numpy as np

from quadhinf._lti import is_discrete
from quadhinf.analysis import hinfnorm, step_metrics
from quadhinf.design.hinf import closed_loop_peaks, loop_stack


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
    m = dict(step_metrics(resp["t"], resp["y"], reference=1.0))
    m["u_peak"] = float(np.max(np.abs(resp["u"])))
    return {k: float(v) for k, v in m.items() if np.isscalar(v)}


def stable(G, K) -> bool:
    """True when the closed loop's poles are all in the open left half plane (inside the unit circle)."""
    T, _ = closed_loop(G, K)
    p = ct.poles(T)
    return bool(np.all(np.abs(p) < 1.0)) if is_discrete(K) else bool(np.all(p.real < 0))


def hinf(sys) -> float:
    """H-inf norm (quadhinf.analysis.hinfnorm)."""
    return float(hinfnorm(sys))


def weighted(G, K, *, Ws, Wu, W) -> dict:
    """The three weighted closed loops WsS, WuU (U = K S) and WT of a continuous loop: the rows of the
    mixed-sensitivity generalized plant closed by K (``design.hinf.loop_stack``)."""
    stack = loop_stack(G, K, Ws, Wu, W)
    return {name: stack[k, 0] for k, name in enumerate(("WsS", "WuU", "WT"))}


def weighted_peaks(G, K, *, Ws, Wu, W, omega) -> dict:
    """H-inf norms of WsS, WuU, WT and of the stack ("total", ``design.hinf.closed_loop_peaks``), and where |WT|
    peaks on ``omega`` (rad/s)."""
    out = dict(closed_loop_peaks(G, K, Ws, Wu, W))
    mag = magnitude(weighted(G, K, Ws=Ws, Wu=Wu, W=W)["WT"], omega)
    out["WT_peak_omega"] = float(omega[int(np.argmax(mag))])
    return out


def magnitude(sys, omega) -> np.ndarray:
    """|sys(j omega)| of a SISO system on ``omega`` (rad/s)."""
    return np.abs(np.asarray(ct.frequency_response(sys, omega).complex).ravel())
