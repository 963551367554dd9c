"""PX4's multicopter roll/pitch controller as it runs, from its parameters.

Rate loop, ``RateControl::update`` (src/lib/rate_control/rate_control.cpp):
``torque = P e + rate_int - D angular_accel + FF rate_sp`` with ``e = rate_sp - rate``; the integral is updated
after the output (``updateIntegral`` follows), so the I path is ``dt/(z-1)``. The gains are
``MC_ROLLRATE_K * (MC_ROLLRATE_P, _I, _D)`` (``MulticopterRateControl::parameters_updated``, "the ideal form
K [1 + 1/sTi + sTd]"), the feed-forward ``MC_ROLLRATE_FF`` is not scaled by K. The D term acts on the measurement:
``angular_accel`` is the backward difference of the (notched, unfiltered) gyro low-passed at ``IMU_DGYRO_CUTOFF``,
while the rate the controller and the log see is the gyro low-passed at ``IMU_GYRO_CUTOFF``
(``VehicleAngularVelocity``); both are ``math::LowPassFilter2p`` biquads. On the logged (filtered) rate the D path is
therefore ``LPF_dgyro / LPF_gyro`` times the difference: both biquads have their double zero at z = -1, which cancels,
so the ratio is a stable biquad. Older PX4 (``MC_DTERM_CUTOFF``, before 1.10) filtered the rate difference itself.

Angle loop, ``AttitudeControl::update`` (src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp):
``rate_sp = MC_ROLL_P * 2 * imag(q_err)``, linear in the angle error about zero. The loop rate is
``IMU_GYRO_RATEMAX`` (0 = the gyro's full rate, taken as ``DEFAULT_LOOP_RATE_HZ`` unless given). Torque is the
normalised roll/pitch command (``actuator_controls_0``, +-1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from quadhinf._validate import as_axis
from quadhinf.autopilot.filters import IDENTITY, biquad_px4, difference, integrator, pt1
from quadhinf.autopilot.model import FirmwareController, Term, TwoDof, check_params, param

NAME = "px4"
_AX = {"roll": "ROLL", "pitch": "PITCH"}
DEFAULT_LOOP_RATE_HZ = 1000.0
# actuator_controls_0 / the torque setpoint are the normalised command the model outputs
LOGGED_ACTUATOR_SCALE = 1.0
# parameter metadata (@min/@max in mc_rate_control_params.c / mc_att_control_params.c); I and FF have no
# documented maximum: bounded here at values far above any multicopter's
RANGES = {"P": (0.01, 0.5), "I": (0.0, 2.0), "D": (0.0, 0.01), "FF": (0.0, 1.0), "ANG_P": (0.0, 12.0)}


def names(axis: str) -> dict[str, str]:
    """Role -> PX4 parameter name."""
    a = _AX[as_axis(axis)]
    return {"P": f"MC_{a}RATE_P", "I": f"MC_{a}RATE_I", "D": f"MC_{a}RATE_D", "FF": f"MC_{a}RATE_FF",
            "K": f"MC_{a}RATE_K", "ANG_P": f"MC_{a}_P"}


def controller(params: Mapping[str, float], axis: str, *, loop_rate_hz: float | None = None) -> FirmwareController:
    """The PX4 roll or pitch controller the parameters describe.

    Parameters
    ----------
    params : mapping
        Parameters by their PX4 names (``meta["params"]`` of a ULog Experiment).
    axis : {"roll", "pitch"}
    loop_rate_hz : float, optional
        The rate controller's rate (Hz); default ``IMU_GYRO_RATEMAX`` when set (> 0), else 1000 Hz.

    Returns
    -------
    FirmwareController
        ``rate``: rate setpoint and logged rate (rad/s) -> normalised torque command; ``angle``: angle setpoint and
        angle (rad) -> rate setpoint (rad/s).
    """
    params = check_params(params)
    axis = as_axis(axis)
    nm = names(axis)
    if nm["P"] not in params:
        raise ValueError(f"params holds no PX4 {axis} rate gains ({nm['P']})")
    if loop_rate_hz is None:
        ratemax = param(params, "IMU_GYRO_RATEMAX", 0.0)
        loop_rate_hz = ratemax if ratemax > 0 else DEFAULT_LOOP_RATE_HZ
    rate_hz = float(loop_rate_hz)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"loop_rate_hz must be a positive number of Hz, got {rate_hz}")
    dt = 1.0 / rate_hz
    k = param(params, nm["K"], 1.0)
    kp, ki, kd = (k * param(params, nm[r], 0.0 if r != "P" else None) for r in ("P", "I", "D"))
    kff = param(params, nm["FF"], 0.0)

    if "IMU_DGYRO_CUTOFF" in params:
        lp_gyro = biquad_px4(dt, param(params, "IMU_GYRO_CUTOFF", 0.0))
        lp_dgyro = biquad_px4(dt, param(params, "IMU_DGYRO_CUTOFF", 0.0))
        d_filter = _ratio(lp_dgyro, lp_gyro)
    else:
        # before 1.10: RateControl low-passed the rate difference at MC_DTERM_CUTOFF (first order)
        d_filter = pt1(dt, param(params, "MC_DTERM_CUTOFF", 0.0))
    one: tuple = ()
    rate = TwoDof(dt, {
        "P": Term(kp, one, one),
        "I": Term(ki, (integrator(dt, delayed=True),), (integrator(dt, delayed=True),)),
        "D": Term(kd, None, (difference(dt), d_filter)),
        "FF": Term(kff, one, None),
    })
    ang_p = param(params, nm["ANG_P"])
    angle = TwoDof(dt, {"P": Term(ang_p, one, one)})
    tunable = {nm[r]: (min(RANGES[r][0], param(params, nm[r], 0.0)), max(RANGES[r][1], param(params, nm[r], 0.0)))
               for r in ("P", "I", "D")}
    gains = {"kp": kp, "ki": ki, "kd": kd, "kff": kff, "angle_p": ang_p}

    def rebuild(p: Mapping[str, float]) -> FirmwareController:
        merged = dict(params)
        merged.update(p)
        return controller(merged, axis, loop_rate_hz=loop_rate_hz)

    angle_tunable = {nm["ANG_P"]: (min(RANGES["ANG_P"][0], ang_p), max(RANGES["ANG_P"][1], ang_p))}
    return FirmwareController(NAME, "PX4 parameters", axis, dt, params, rate, angle, gains, tunable, rebuild,
                              angle_tunable)


def _ratio(num_filter, den_filter):
    """``num_filter / den_filter`` for two PX4 biquads, cancelling their common ``(1 + z^-1)^2`` numerator."""
    (bn, an), (bd, ad) = num_filter, den_filter
    if len(bn) == 1 and len(bd) == 1:
        return IDENTITY
    if len(bd) == 1:
        return num_filter
    if len(bn) == 1:
        # D on the raw gyro difference is 1/LPF_gyro on the logged rate (poles at z = -1): taken as 1
        return IDENTITY
    return ad * (bn[0] / bd[0]), an


def params_from_gains(ctrl: FirmwareController, gains: Mapping[str, float]) -> dict[str, float]:
    """PX4 parameters realising SI ``gains`` (``kp``, ``ki``, ``kd``, ``kff``, ``angle_p``; any subset), keeping
    ``MC_*RATE_K`` as it is (P, I and D are divided by it)."""
    nm = names(ctrl.axis)
    k = param(ctrl.params, nm["K"], 1.0)
    if k == 0:
        raise ValueError(f"{nm['K']} is 0: no rate gains can realise the tune")
    out: dict[str, float] = {}
    for key, role in (("kp", "P"), ("ki", "I"), ("kd", "D")):
        if key in gains:
            out[nm[role]] = float(gains[key]) / k
    if "kff" in gains:
        out[nm["FF"]] = float(gains["kff"])
    if "angle_p" in gains:
        out[nm["ANG_P"]] = float(gains["angle_p"])
    return out
