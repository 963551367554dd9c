"""The retune's check on the nonlinear simulator: the firmware's rate controller flown at its loop rate on an
airframe matched to the identified one, with the motor limits, by ``sim.fly_rate_controller``.

The matched airframe is the simulator's quadrotor (``sim.Airframe``: eq. (2) with gyroscopic terms, rotor lag,
thrust ~ W^2, motor limits) with its roll/pitch inertia and rotor pole chosen so that its hover linearisation,
axis command -> body rate ``A / (s (s + T2))``, has the identified airframe's integrating gain and its lags'
time constants summed.
The firmware's command (full scale +-1) is the simulator's axis command, so a full-scale command drives the
motors to their limits.
"""

from __future__ import annotations

import math

import numpy as np

from quadhinf.autopilot.model import FirmwareController

#: Rate-setpoint step (rad/s) and input-disturbance step (fraction of full-scale command) of the check.
STEP_RATE = 0.5
STEP_DISTURBANCE = 0.05


def matched_airframe(G, loop_rate_hz: float):
    """A ``sim.Airframe`` (noise and wind off) whose hover rate response to the axis command matches ``G``
    (normalised command -> rate, rad/s): the integrating gain (``replay.integrating_gain``) and its lags
    (``replay.lags``) as one, the sum of their time constants; the RK4 rate a whole multiple of ``loop_rate_hz``
    (at least 2 kHz)."""
    from quadhinf.autopilot.replay import integrating_gain, lags
    from quadhinf.sim import Airframe

    poles = lags(G)
    # the lags as one (the simulator's rotor lag): the sum of their time constants, as a first-order equivalent
    t2 = float(1.0 / np.sum(1.0 / poles)) if poles.size else 100.0
    b = integrating_gain(G)
    internal = loop_rate_hz * max(1, math.ceil(2000.0 / loop_rate_hz - 1e-9))
    t2 = min(t2, 0.45 * internal)
    base = Airframe()
    # A = 4 l b_T W_h omega_max T2 / I (sim.Airframe.linear_model) and rate/command = A / (s (s + T2)) = b / s at
    # low frequency: I = 4 l b_T W_h omega_max / b
    w_h = base.hover_command * base.omega_max
    inertia = 4.0 * base.arm_length * base.thrust_factor * w_h * base.omega_max / b
    return base.replace(inertia=(inertia, inertia, base.inertia[2]), rotor_pole=(t2,) * 4,
                        control_rate=float(loop_rate_hz), internal_rate=float(internal), angle_noise=0.0,
                        gyro_noise=0.0, wind_std=0.0, wind_mean=(0.0, 0.0), thrust_drift=0.0)


def fly(ctrl: FirmwareController, airframe, *, horizon: float = 1.0, disturbance: bool = False) -> dict:
    """The firmware's rate loop on the nonlinear ``airframe`` for ``horizon`` s: a rate-setpoint step of
    :data:`STEP_RATE` rad/s, or (``disturbance``) an input-disturbance step of :data:`STEP_DISTURBANCE` of full
    scale at zero setpoint. Returns ``sim.fly_rate_controller``'s record."""
    from quadhinf.sim import fly_rate_controller

    n = int(round(horizon / ctrl.dt)) + 1
    r = np.zeros(n) if disturbance else np.full(n, STEP_RATE)
    d = np.full(n, STEP_DISTURBANCE) if disturbance else None
    return fly_rate_controller(ctrl.rate.controller(), r, axis=ctrl.axis, disturbance=d, params=airframe,
                               noise=False)


def check(ctrl: FirmwareController, G, *, horizon: float = 1.0) -> dict:
    """Step and disturbance responses of ``ctrl`` on :func:`matched_airframe` (``G``): ``step`` metrics
    (``analysis.step_metrics`` of the true rate against the setpoint), ``disturbance_peak`` (rad/s per unit of
    command), ``saturated`` (fraction of periods with a motor at its limit), ``ok`` (finite, bounded, settled
    within 5 % of the setpoint at the end, a torque step brought back below half its peak within twice the
    horizon) and ``reason`` when not."""
    from quadhinf.analysis import step_metrics

    af = matched_airframe(G, ctrl.loop_rate_hz)
    out: dict = {"ok": False, "reason": ""}
    try:
        s = fly(ctrl, af, horizon=horizon)
        # the integral action brings a torque step back on its own, slower time scale
        d = fly(ctrl, af, horizon=2.0 * horizon, disturbance=True)
    except (ValueError, ArithmeticError, RuntimeError) as exc:
        out["reason"] = f"the nonlinear simulation failed: {exc}"
        return out
    y = np.asarray(s["true_rate"])
    m = {k: float(v) for k, v in dict(step_metrics(s["t"], y, reference=STEP_RATE)).items()}
    limits = (af.u_min, af.u_max)
    motors = np.vstack([s["motors"], d["motors"]])
    out.update(step=m, disturbance_peak=float(np.max(np.abs(d["true_rate"]))) / STEP_DISTURBANCE,
               saturated=float(np.mean(np.any((motors <= limits[0] + 1e-9) | (motors >= limits[1] - 1e-9), axis=1))),
               final_error=float(abs(y[-1] - STEP_RATE) / STEP_RATE))
    if not (np.all(np.isfinite(y)) and np.max(np.abs(y)) < 10 * STEP_RATE):
        out["reason"] = "the rate step diverges on the nonlinear simulator"
    elif out["final_error"] > 0.05:
        out["reason"] = (f"the rate step has not settled on the nonlinear simulator after {horizon:g} s "
                         f"({100 * out['final_error']:.0f} % off the setpoint)")
    elif abs(float(d["true_rate"][-1])) > 0.5 * out["disturbance_peak"] * STEP_DISTURBANCE:
        out["reason"] = ("the nonlinear simulator does not reject a step torque disturbance within "
                         f"{2.0 * horizon:g} s")
    else:
        out["ok"] = True
    return out
