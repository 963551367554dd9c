"""The firmwares' own discrete filters and difference operators, coefficient for coefficient.

Every function returns ``(num, den)`` in descending powers of ``z`` (python-control's convention), which for
these biquads equals the firmware's coefficients on ``z^-1`` (``b0 + b1 z^-1 + ...`` over ``1 + a1 z^-1 + ...``).
A cutoff of 0 (or one the firmware refuses) gives the identity, as each firmware does.
"""

from __future__ import annotations

import math

import numpy as np

Poly = tuple[np.ndarray, np.ndarray]

IDENTITY: Poly = (np.array([1.0]), np.array([1.0]))


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    return dt


def _check_hz(name: str, hz: float) -> float:
    hz = float(hz)
    if not math.isfinite(hz) or hz < 0:
        raise ValueError(f"{name} must be a finite frequency >= 0 Hz, got {hz}")
    return hz


def lowpass_alpha(dt: float, cutoff_hz: float) -> float:
    """First-order low-pass coefficient ``dt / (dt + 1/(2 pi fc))``, 1 (no filter) for ``cutoff_hz == 0``.

    ArduPilot ``calc_lowpass_alpha_dt`` (libraries/AP_Math/AP_Math.cpp) and the pre-4.0 ``AC_PID::get_filt_alpha``;
    Betaflight ``pt1FilterGain`` (src/main/common/filter.c, 4.2.0: ``RC = 1/(2 pi f_cut); k = dT/(RC + dT)``).
    """
    dt = _check_dt(dt)
    hz = _check_hz("cutoff_hz", cutoff_hz)
    if hz == 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * hz)
    return dt / (dt + rc)


def pt1(dt: float, cutoff_hz: float) -> Poly:
    """``y[k] = y[k-1] + alpha (x[k] - y[k-1])``: ``alpha z / (z - (1 - alpha))``."""
    a = lowpass_alpha(dt, cutoff_hz)
    if a == 1.0:
        return IDENTITY
    return np.array([a, 0.0]), np.array([1.0, -(1.0 - a)])


def biquad_px4(dt: float, cutoff_hz: float) -> Poly:
    """PX4 ``math::LowPassFilter2p`` (src/lib/mathlib/math/filter/LowPassFilter2p.hpp ``set_cutoff_frequency``):
    ``ohm = tan(pi fc / fs)``, ``c = 1 + 2 cos(pi/4) ohm + ohm^2``, ``b0 = ohm^2/c``, ``b1 = 2 b0``, ``b2 = b0``,
    ``a1 = 2 (ohm^2 - 1)/c``, ``a2 = (1 - 2 cos(pi/4) ohm + ohm^2)/c``; disabled for ``fc <= 0`` or ``fc >= fs/2``."""
    dt = _check_dt(dt)
    hz = _check_hz("cutoff_hz", cutoff_hz)
    fs = 1.0 / dt
    if hz <= 0.0 or hz >= fs / 2:
        return IDENTITY
    ohm = math.tan(math.pi / (fs / hz))
    k = 2.0 * math.cos(math.pi / 4.0) * ohm
    c = 1.0 + k + ohm * ohm
    b0 = ohm * ohm / c
    return np.array([b0, 2.0 * b0, b0]), np.array([1.0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - k + ohm * ohm) / c])


def biquad_betaflight(dt: float, cutoff_hz: float) -> Poly:
    """Betaflight ``biquadFilterInitLPF`` (src/main/common/filter.c, 4.2.0), Q = 1/sqrt(2):
    ``omega = 2 pi f dt``, ``alpha = sin(omega)/(2Q)``, ``b0 = b2 = (1-cos)/2``, ``b1 = 1-cos``, ``a0 = 1+alpha``,
    ``a1 = -2 cos``, ``a2 = 1-alpha``, all over ``a0`` (the firmware's sin/cos approximations are not modelled)."""
    dt = _check_dt(dt)
    hz = _check_hz("cutoff_hz", cutoff_hz)
    if hz == 0.0 or hz >= 0.5 / dt:
        return IDENTITY
    w = 2.0 * math.pi * hz * dt
    sn, cs = math.sin(w), math.cos(w)
    alpha = sn / (2.0 / math.sqrt(2.0))
    a0 = 1.0 + alpha
    b = np.array([(1.0 - cs) / 2.0, 1.0 - cs, (1.0 - cs) / 2.0]) / a0
    return b, np.array([1.0, -2.0 * cs / a0, (1.0 - alpha) / a0])


def difference(dt: float) -> Poly:
    """Backward difference ``(x[k] - x[k-1]) / dt``: ``(z - 1) / (dt z)``."""
    dt = _check_dt(dt)
    return np.array([1.0, -1.0]) / dt, np.array([1.0, 0.0])


def integrator(dt: float, *, delayed: bool = False) -> Poly:
    """Forward-Euler sum ``I[k] = I[k-1] + dt x[k]`` (``dt z/(z-1)``); ``delayed``: the output uses the sum
    before this sample's update (``dt/(z-1)``), as PX4's ``RateControl::update`` does."""
    dt = _check_dt(dt)
    if delayed:
        return np.array([dt]), np.array([1.0, -1.0])
    return np.array([dt, 0.0]), np.array([1.0, -1.0])


def cascade(*polys: Poly) -> Poly:
    """The product of several filters."""
    num, den = np.array([1.0]), np.array([1.0])
    for n, d in polys:
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den
