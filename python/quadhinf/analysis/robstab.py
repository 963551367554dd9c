"""Robust stability margin and the smallest destabilising perturbation of the SISO loop (as MATLAB ``robstab``).

The uncertain plant is ``g G (1 + W Delta)``: ``Delta`` stable with ``||Delta||_inf <= 1`` and, with
``real_gain=(lo, hi)``, a real gain ``g = g0 (1 + r delta_r)``, ``delta_r`` in [-1, 1] (without it ``g = 1``).
The stability margin is ``1 / max_w mu_RS(w)``: the loop is stable for every uncertainty scaled by less than the
margin, and a perturbation of size ``1 / mu_lower`` at the critical frequency destabilises it. That perturbation
is returned as the real gain and a stable first-order all-pass ``Delta(s)`` that takes the destabilising complex
value at the critical frequency, so ``g G (1 + W Delta(s))`` has a closed-loop pole on the imaginary axis there.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._lti import common_dt, siso_ss
from quadhinf._validate import as_1d_finite
from quadhinf.analysis.mu import RS_BLOCKS, mixed_loop_matrices, real_gain_split
from quadhinf.analysis.ssv import ssv

__all__ = ["RobustStability", "robstab", "allpass_with_value"]


@dataclass(frozen=True)
class RobustStability:
    """Result of :func:`robstab`.

    Attributes
    ----------
    margin_lower, margin_upper:
        Bounds of the stability margin (1 / RS mu upper and lower peaks); the loop tolerates uncertainty
        scaled by any factor below ``margin_lower``.
    critical_frequency:
        Frequency (rad/s) of the destabilising perturbation (the peak of the RS mu lower bound).
    gain:
        Destabilising real gain (dimensionless, multiplies G; 1 without ``real_gain``).
    delta:
        Destabilising complex value of ``Delta`` at ``critical_frequency``; ``|delta| = margin_upper`` when the
        complex block carries the perturbation.
    delta_tf:
        Stable ``Delta(s)`` (static or first-order all-pass) with ``Delta(j critical_frequency) = delta``.
    perturbed_plant:
        ``gain * G * (1 + W * delta_tf)``: the loop with K has a pole near ``+- j critical_frequency``.
    omega, mu_upper, mu_lower:
        The grid (rad/s) and the RS mu bounds on it.
    """

    margin_lower: float
    margin_upper: float
    critical_frequency: float
    gain: float
    delta: complex
    delta_tf: ct.TransferFunction
    perturbed_plant: ct.TransferFunction
    omega: np.ndarray
    mu_upper: np.ndarray
    mu_lower: np.ndarray

    def __repr__(self) -> str:
        return (f"RobustStability(margin in [{self.margin_lower:.4g}, {self.margin_upper:.4g}] at "
                f"{self.critical_frequency:.4g} rad/s; destabilising gain {self.gain:.4g}, "
                f"Delta(jw) = {self.delta:.4g})")


def allpass_with_value(value: complex, omega: float, dt: float | None = None) -> ct.TransferFunction:
    """A stable ``|value| (a - s) / (a + s)`` (times -1 when needed) equal to ``value`` at ``s = j omega``.

    Parameters
    ----------
    value:
        The complex value to take at ``omega``.
    omega:
        Frequency in rad/s, positive.
    dt:
        Sample time (s) for a discrete-time result (bilinear map of the continuous all-pass, prewarped to
        ``omega``); None for continuous time.
    """
    mag, phi = abs(value), float(np.angle(value))
    if mag == 0.0:
        return ct.tf([0.0], [1.0], dt) if dt else ct.tf([0.0], [1.0])
    tol = 1e-12
    if abs(phi) < tol:
        sys = ct.tf([mag], [1.0])
    elif abs(abs(phi) - np.pi) < tol:
        sys = ct.tf([-mag], [1.0])
    elif phi < 0:
        # (a - jw)/(a + jw) has phase -2 atan(w / a), in (-pi, 0).
        a = omega / np.tan(-phi / 2.0)
        sys = ct.tf([-mag, mag * a], [1.0, a])
    else:
        a = omega / np.tan((np.pi - phi) / 2.0)
        sys = ct.tf([mag, -mag * a], [1.0, a])
    if dt:
        return ct.sample_system(sys, dt, method="bilinear", prewarp_frequency=omega)
    return sys


def robstab(G, W, K, *, real_gain=None, omega=None) -> RobustStability:
    """Robust stability margin of ``u = K (r - y)`` around ``g G (1 + W Delta)`` and the destabilising
    perturbation.

    Parameters
    ----------
    G, W, K:
        Nominal plant, stable multiplicative uncertainty weight and a controller stabilising ``g0 G`` (SISO,
        one time base).
    real_gain:
        Optional range ``(lo, hi)`` of the real gain (``0 < lo <= hi``); without it only the complex cover.
    omega:
        Frequency grid, rad/s (default: 2000 points log-spaced on 1e-2..1e4 rad/s).
    """
    om = np.logspace(-2, 4, 2000) if omega is None else as_1d_finite("omega", omega)
    g0, r = (1.0, 0.0) if real_gain is None else real_gain_split(real_gain)
    mats, dts = {}, {}
    for name, sys in {"G": G, "K": K, "W": W, "Ws": 0.0, "Wu": 0.0}.items():
        mats[name], dts[name] = siso_ss(name, sys)
    dt = common_dt(dts)
    a, b, c, d = mats["G"]
    mats["G"] = (a, b * g0, c, d * g0)
    # The core checks omega, the weight's and the nominal loop's stability (ValueError naming the culprit).
    _core.mu_loop(mats, om, dt)
    if real_gain is None:
        rows, blocks = slice(1, 2), [("complex", 1)]
    else:
        rows, blocks = slice(0, 2), RS_BLOCKS

    def bounds(grid):
        return ssv(mixed_loop_matrices(mats, grid, dt, r)[:, rows, rows], blocks, full_output=True)

    full = bounds(om)
    # Refine around the peak of the lower bound: that is where the destabilising perturbation lives.
    i = int(np.argmax(full.lower))
    wc, lower, pert = float(om[i]), float(full.lower[i]), full.perturbation[i]
    if 0 < i < om.size - 1:
        fine = np.geomspace(om[i - 1], om[i + 1], 41)
        ff = bounds(fine)
        j = int(np.argmax(ff.lower))
        if ff.lower[j] > lower:
            wc, lower, pert = float(fine[j]), float(ff.lower[j]), ff.perturbation[j]
    if real_gain is None:
        pert = np.array([[0.0, 0.0], [0.0, pert[0, 0]]])
    upper = max(float(np.max(full.upper)), lower)
    if lower <= 0.0:
        gain, delta = g0, 0.0j
    else:
        gain, delta = g0 * (1.0 + r * float(pert[0, 0].real)), complex(pert[1, 1])
    dtf = allpass_with_value(delta, wc, dt)
    Gt = G if isinstance(G, (ct.TransferFunction, ct.StateSpace)) else ct.tf([float(G)], [1.0])
    plant = ct.tf(gain * Gt * (1 + W * dtf))
    return RobustStability(
        margin_lower=1.0 / upper if upper > 0 else np.inf,
        margin_upper=1.0 / lower if lower > 0 else np.inf,
        critical_frequency=wc,
        gain=gain,
        delta=delta,
        delta_tf=dtf,
        perturbed_plant=plant,
        omega=om,
        mu_upper=full.upper,
        mu_lower=full.lower,
    )
