"""Discretisation of a controller for the 1 kHz loop, and the check of the discrete loop with a ZOH plant."""

from __future__ import annotations

import math
import numbers

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete, is_stable, sample_time

_METHODS = {"tustin": "bilinear", "bilinear": "bilinear", "zoh": "zoh", "foh": "foh", "matched": "matched"}


def discretize(K, dt: float = 1e-3, method: str = "tustin", prewarp: float | None = None, *,
               plant=None) -> ct.StateSpace:
    """Discrete-time ``K`` with sample time ``dt`` (s): ``method`` "tustin" (optionally pre-warped at
    ``prewarp`` rad/s, which must lie below Nyquist), "zoh", "foh" or "matched" (SISO: poles and zeros mapped by
    z = exp(s dt), zeros at infinity to z = -1, low-frequency gain kept, integrators included).

    With ``plant`` (the continuous model the controller is for), the discrete loop with the ZOH-discretised
    plant is checked and a ``ValueError`` raised if it is unstable.
    """
    Ks = as_ss("K", K, siso=False)
    if is_discrete(Ks):
        raise ValueError(f"K is already discrete (dt={Ks.dt}); discretize expects a continuous controller")
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive sample time in s, got {dt!r}")
    if not isinstance(method, str) or method.lower() not in _METHODS:
        raise ValueError(f"method must be one of {sorted(set(_METHODS))}, got {method!r}")
    m = _METHODS[method.lower()]
    kw = {}
    if prewarp is not None:
        if m != "bilinear":
            raise ValueError("prewarp only applies to method='tustin'")
        if isinstance(prewarp, bool) or not isinstance(prewarp, numbers.Real) or not 0 < prewarp < math.pi / dt:
            raise ValueError(f"prewarp must be in (0, pi/dt) = (0, {math.pi / dt:.4g}) rad/s, got {prewarp!r}")
        kw["prewarp_frequency"] = float(prewarp)
    Kd = _matched(Ks, float(dt)) if m == "matched" else ct.sample_system(Ks, float(dt), method=m, **kw)
    if plant is not None:
        T = discrete_loop(plant, Kd)
        if not is_stable(T):
            rho = float(np.max(np.abs(np.linalg.eigvals(np.asarray(T.A, float)))))
            raise ValueError(
                f"the discrete loop at dt={dt} s with the ZOH plant is unstable (spectral radius {rho:.4f}); "
                "use a smaller dt or reduce/prewarp the controller"
            )
    return Kd


def _matched(Ks: ct.StateSpace, dt: float) -> ct.StateSpace:
    """Matched pole-zero discretisation of a SISO ``Ks``: poles and finite zeros mapped by z = exp(s dt), zeros
    at infinity to z = -1 (a proper discrete controller), the gain matched at low frequency: that of
    s^m K(s) at s = 0 against ((z - 1) / dt)^m Kd(z) at z = 1, m the net number of poles at the origin (so an
    integrator keeps its integral gain; python-control's 'matched' divides by an infinite DC gain there)."""
    if Ks.ninputs != 1 or Ks.noutputs != 1:
        raise ValueError(f"method='matched' needs a SISO K, got {Ks.noutputs}x{Ks.ninputs}")
    if Ks.nstates == 0:
        return ct.ss([], [], [], np.asarray(Ks.D, float).reshape(1, 1), dt)
    tf = ct.tf(Ks)
    num = np.trim_zeros(np.atleast_1d(np.squeeze(tf.num_array[0, 0])).astype(float), "f")
    den = np.trim_zeros(np.atleast_1d(np.squeeze(tf.den_array[0, 0])).astype(float), "f")
    if num.size == 0:
        return ct.ss([], [], [], [[0.0]], dt)
    zs, ps = np.roots(num), np.roots(den)
    scale = max(1.0, float(np.max(np.abs(ps)))) if ps.size else 1.0
    origin = 1e-9 * scale  # roots this close to s = 0 are integrators / differentiators
    zo, po = zs[np.abs(zs) <= origin], ps[np.abs(ps) <= origin]
    zs, ps = zs[np.abs(zs) > origin], ps[np.abs(ps) > origin]
    m = po.size - zo.size
    n_inf = ps.size + po.size - zs.size - zo.size
    # s^m K(s) at s = 0 (k prod(-z) / prod(-p) over the roots off the origin) equals
    # ((z - 1) / dt)^m Kd(z) at z = 1, i.e. g dt^-m prod(1 - zd) 2^n_inf / prod(1 - pd)
    k_c = num[0] / den[0] * np.prod(-zs) / np.prod(-ps)
    zd_f, pd_f = np.exp(zs * dt), np.exp(ps * dt)
    gain = float(np.real(k_c * dt**m * np.prod(1 - pd_f) / (np.prod(1 - zd_f) * 2.0**n_inf)))
    zd = np.concatenate([zd_f, np.ones(zo.size), -np.ones(n_inf)])
    pd = np.concatenate([pd_f, np.ones(po.size)])
    numd = gain * np.real(np.poly(zd))
    dend = np.real(np.poly(pd))
    out = ct.ss(ct.tf(numd, dend, dt))
    if not (np.all(np.isfinite(out.A)) and np.all(np.isfinite(out.C))):
        raise ValueError(f"K cannot be matched-discretised at dt={dt} s (non-finite result); use method='tustin'")
    return out


def discrete_loop(G, Kd) -> ct.StateSpace:
    """Discrete closed loop reference -> output of ``Kd`` (discrete, error feedback) and ``G`` (continuous:
    ZOH-discretised at Kd's sample time; or discrete with the same sample time)."""
    Ks = as_ss("Kd", Kd)
    if not is_discrete(Ks):
        raise ValueError("Kd must be discrete (give it a sample time, e.g. with discretize)")
    h = sample_time("Kd", Ks)
    Gs = as_ss("G", G)
    if is_discrete(Gs):
        hg = sample_time("G", Gs)
        if abs(hg - h) > 1e-12 * h:
            raise ValueError(f"sample times differ: G has dt={hg} s, Kd has dt={h} s")
        Gd = Gs
    else:
        Gd = ct.sample_system(Gs, h, method="zoh")
    return ct.feedback(ct.series(Ks, Gd), 1)


def discrete_step(G, Kd, horizon: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit-step response (t, y) of :func:`discrete_loop`."""
    T = discrete_loop(G, Kd)
    n = int(round(horizon / T.dt)) + 1
    t = np.arange(n) * T.dt
    y = ct.forced_response(T, t, np.ones(n)).outputs
    return t, np.asarray(y).ravel()
