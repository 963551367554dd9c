"""PID baseline (filtered derivative) and the cascade of an outer controller around the on-board inner loop.

Paper Fig. 3.6: the identified models already contain the on-board PD attitude loop (reference angle -> angle),
so the H-inf (or PID) controller runs as an outer loop: it turns the angle error into the inner loop's angle
set-point, at 1 kHz.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete, sample_time
from quadhinf._validate import as_finite, as_real


def pid(kp: float, ki: float, kd: float, *, n: float = 100.0) -> ct.TransferFunction:
    """C(s) = kp + ki / s + kd n s / (s + n): PID with the derivative filtered at ``n`` rad/s (MATLAB
    ``pid(kp, ki, kd, 1/n)``). ``ki = 0`` gives a PD without the integrator, ``kd = 0`` a PI."""
    kp, ki, kd = as_finite("kp", kp), as_finite("ki", ki), as_finite("kd", kd)
    n = as_finite("n", n)
    if n <= 0:
        raise ValueError(f"n (derivative filter, rad/s) must be positive, got {n}")
    if kp == 0 and ki == 0 and kd == 0:
        raise ValueError("kp, ki and kd are all zero: that is no controller")
    if kd == 0:
        return ct.tf([kp, ki], [1.0, 0.0]) if ki != 0 else ct.tf([kp], [1.0])
    if ki == 0:
        return ct.tf([kp + kd * n, kp * n], [1.0, n])
    return ct.tf([kp + kd * n, kp * n + ki, ki * n], [1.0, n, 0.0])


def inner_loop(gain: float, kp: float, kd: float, *, ki: float = 0.0, n: float = 100.0,
               rotor_pole: float | None = None) -> ct.TransferFunction:
    """Closed on-board attitude loop (paper eqs. 2.5-2.6): PD/PID around ``gain / s^2`` (optionally with a
    first-order rotor lag ``rotor_pole / (s + rotor_pole)``, rad/s), angle set-point -> angle."""
    gain = as_finite("gain", gain)
    if gain <= 0:
        raise ValueError(f"gain (A in A / s^2) must be positive, got {gain}")
    plant = ct.tf([gain], [1.0, 0.0, 0.0])
    if rotor_pole is not None:
        rp = as_finite("rotor_pole", rotor_pole)
        if rp <= 0:
            raise ValueError(f"rotor_pole must be positive (rad/s), got {rp}")
        plant = plant * ct.tf([rp], [1.0, rp])
    return ct.feedback(pid(kp, ki, kd, n=n) * plant, 1)


class Cascade:
    """An outer controller K (e -> inner-loop set-point) running at ``dt`` around an inner attitude loop.

    ``step(reference, measurement)`` gives the set-point to send to the inner loop for the next period;
    ``run(plant_step, reference)`` closes the loop around any simulator given as a callable
    ``plant_step(setpoint, dt) -> measured angle`` (e.g. one advancing the nonlinear simulator by ``dt``).
    ``u_min``/``u_max`` clamp the set-point (rad), as the inner loop's angle limit does.
    """

    def __init__(self, K, *, dt: float = 1e-3, method: str = "tustin", u_min: float = -math.inf,
                 u_max: float = math.inf):
        from quadhinf.design.discretize import discretize

        Ks = as_ss("K", K)
        if is_discrete(Ks):
            if abs(sample_time("K", Ks) - dt) > 1e-12 * dt:
                raise ValueError(f"K has sample time {Ks.dt} s but dt={dt} s was asked; they must match")
            self.K = Ks
        else:
            self.K = discretize(Ks, dt, method=method)
        self.dt = float(self.K.dt)
        lo, hi = as_real("u_min", u_min), as_real("u_max", u_max)
        if not lo < hi:
            raise ValueError(f"u_min ({lo}) must be less than u_max ({hi})")
        self.u_min, self.u_max = lo, hi
        # the compiled 1 kHz runtime steps the controller (the same code the C export and the FMU run)
        from quadhinf.runtime import Controller

        self._ctrl = Controller(self.K, u_min=lo, u_max=hi)

    def reset(self) -> None:
        """Zero the controller state."""
        self._ctrl.reset()

    def step(self, reference: float, measurement: float) -> float:
        """One controller period: the inner-loop angle set-point (rad) for the error reference - measurement,
        clamped to ``u_min``/``u_max`` (anti-windup by conditional integration, as the runtime does)."""
        return self._ctrl.step(reference, measurement)

    def run(self, plant_step: Callable[[float, float], float], reference, *, y0: float = 0.0) -> dict:
        """Closed-loop run: returns dict of arrays ``t``, ``r``, ``y`` (measured angle), ``u`` (set-point)."""
        r = np.asarray(reference, dtype=float).ravel()
        if r.size < 1 or not np.all(np.isfinite(r)):
            raise ValueError("reference must be a non-empty finite array (one value per controller period)")
        y = np.empty_like(r)
        u = np.empty_like(r)
        meas = float(y0)
        for k in range(r.size):
            y[k] = meas
            u[k] = self.step(r[k], meas)
            meas = float(plant_step(u[k], self.dt))
        return {"t": np.arange(r.size) * self.dt, "r": r, "y": y, "u": u}

    def closed_loop(self, G) -> ct.StateSpace:
        """Linear discrete closed loop reference -> angle with the inner-loop model ``G`` ZOH-discretised."""
        from quadhinf.design.discretize import discrete_loop

        return discrete_loop(G, self.K)


def cascade(K, **kwargs) -> Cascade:
    """The outer loop of paper Fig. 3.6 (see :class:`Cascade`): ``K`` continuous (discretised at ``dt``, Tustin
    by default) or already discrete."""
    return Cascade(K, **kwargs)
