"""ArduCopter's roll/pitch controller as it runs, from its parameters, for every parameter era.

Three eras, told apart by the parameter names the log carries:

- ``"4.x"`` (``ATC_RAT_RLL_FLTE`` present; ArduCopter 4.0+): ``AC_PID::update_all`` (libraries/AC_PID/AC_PID.cpp):
  the target is low-passed at ``FLTT``, the error ``target_f - y`` at ``FLTE``, the derivative is the backward
  difference of the filtered error low-passed at ``FLTD``; P, I and D act on the filtered error, the integrator is
  updated before the output (``update_i`` precedes ``P_out + _integrator + D_out``), and ``FF`` multiplies the
  filtered target (``get_ff``, added by ``AC_AttitudeControl::rate_controller_run`` through ``set_roll_ff``).
- ``"3.4"`` (``ATC_RAT_RLL_FILT``; 3.4-3.6): ``AC_PID::set_input_filter_d`` on the rate error: P and I on the raw
  error, D on its difference low-passed at ``FILT``; ``FF`` where the log has it (3.6).
- ``"3.3"`` (``RATE_RLL_P``/``STB_RLL_P``; 3.3 and older): the same PID on the error in centidegrees/s
  (``AC_ATTITUDE_CONTROL_DEGX100 = 5729.57795``) with an output on the motors' +-4500 scale, which the X/V/H mixer
  multiplied by its roll/pitch factor cos(45 deg). ArduCopter 3.4's ``convert_pid_parameters`` (ArduCopter/
  Parameters.cpp) turned these into the +-1 era by 1.27 (4/pi, plus frame) or 0.9 (4/pi cos 45 deg, X frames) and
  IMAX by 1/4500; the model here uses the exact factors.

Every low-pass is ``alpha = dt/(dt + 1/(2 pi f))`` (``calc_lowpass_alpha_dt``, libraries/AP_Math/AP_Math.cpp);
0 Hz means no filter. The loop runs at ``SCHED_LOOP_RATE`` (default 400 Hz). The angle loop is the square-root
controller linearised about zero error (``sqrt_controller`` is linear with slope ``ATC_ANG_RLL_P`` for errors
below ``accel_max / P^2``), plus the target's rate fed forward when ``ATC_RATE_FF_ENAB`` is 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from quadhinf._validate import as_axis
from quadhinf.autopilot.filters import difference, integrator, pt1
from quadhinf.autopilot.model import FirmwareController, Term, TwoDof, check_params, param

NAME = "ardupilot"
_AX = {"roll": "RLL", "pitch": "PIT"}
# AC_ATTITUDE_CONTROL_DEGX100 (libraries/AC_AttitudeControl/AC_AttitudeControl.h, 3.3): rad/s -> centideg/s
DEGX100 = 5729.57795
# the pre-3.4 motor input range, roll/pitch +-4500 (AP_Motors set_roll, 3.3)
OLD_OUTPUT_RANGE = 4500.0
# ArduCopter 3.4 convert_pid_parameters' rounded factors (Parameters.cpp): plus frame 1.27, X/V/H frames 0.9
CONVERSION_PLUS = 1.27
CONVERSION_X = 0.9
# FRAME (3.3) / FRAME_TYPE (3.4+): 0 plus, 1 X, 2 V, 3 H, ...; the X-like mixers scale roll/pitch by cos 45 deg
_X_LIKE = {1, 2, 3}
DEFAULT_LOOP_RATE_HZ = 400.0
# RATE.ROut (and PIDR/PIDP sums) are the normalised command the model outputs
LOGGED_ACTUATOR_SCALE = 1.0

# Parameter ranges from the firmware's @Range docs (AC_AttitudeControl_Multi.cpp; 3.3 AC_PID/ArduCopter docs)
RANGES_NEW = {"P": (0.01, 0.5), "I": (0.01, 2.0), "D": (0.0, 0.05), "FF": (0.0, 0.5), "ANG_P": (3.0, 12.0)}
RANGES_OLD = {"P": (0.08, 0.30), "I": (0.01, 0.5), "D": (0.001, 0.02), "ANG_P": (3.0, 12.0)}


def era(params: Mapping[str, float], axis: str) -> str:
    """``"4.x"``, ``"3.4"`` or ``"3.3"`` from which of the era's parameter names ``params`` holds."""
    a = _AX[as_axis(axis)]
    if f"ATC_RAT_{a}_FLTE" in params or f"ATC_RAT_{a}_FLTD" in params:
        return "4.x"
    if f"ATC_RAT_{a}_P" in params:
        return "3.4"
    if f"RATE_{a}_P" in params:
        return "3.3"
    raise ValueError(f"params holds no ArduCopter {axis} rate gains (ATC_RAT_{a}_P or RATE_{a}_P)")


def frame_factor(params: Mapping[str, float]) -> float:
    """The pre-3.4 mixer's roll/pitch factor: cos(45 deg) for X, V and H frames, 1 for plus (default X)."""
    frame = params.get("FRAME_TYPE", params.get("FRAME", 1))
    return math.cos(math.pi / 4) if int(round(float(frame))) in _X_LIKE else 1.0


def old_scale(params: Mapping[str, float]) -> float:
    """Normalised output per (old output unit per centideg/s): ``DEGX100 / 4500 * frame_factor``; a 3.3 rate gain
    times this is the equivalent 3.4+ gain (4/pi cos 45 deg = 0.9003 on X frames, 4/pi = 1.2732 on plus)."""
    return DEGX100 / OLD_OUTPUT_RANGE * frame_factor(params)


def names(params: Mapping[str, float], axis: str) -> dict[str, str]:
    """Role -> parameter name for this era: ``P``, ``I``, ``D``, ``FF`` (when the era has it), ``ANG_P``."""
    a = _AX[as_axis(axis)]
    e = era(params, axis)
    if e == "3.3":
        return {"P": f"RATE_{a}_P", "I": f"RATE_{a}_I", "D": f"RATE_{a}_D", "ANG_P": f"STB_{a}_P"}
    out = {"P": f"ATC_RAT_{a}_P", "I": f"ATC_RAT_{a}_I", "D": f"ATC_RAT_{a}_D", "ANG_P": f"ATC_ANG_{a}_P"}
    if e == "4.x" or f"ATC_RAT_{a}_FF" in params:
        out["FF"] = f"ATC_RAT_{a}_FF"
    return out


def controller(params: Mapping[str, float], axis: str, *, loop_rate_hz: float | None = None) -> FirmwareController:
    """The ArduCopter roll or pitch controller the parameters describe.

    Parameters
    ----------
    params : mapping
        Logged parameters by their ArduPilot names and raw values (``meta["params"]`` of a DataFlash Experiment).
    axis : {"roll", "pitch"}
    loop_rate_hz : float, optional
        Override of ``SCHED_LOOP_RATE`` (Hz).

    Returns
    -------
    FirmwareController
        ``rate`` maps rate setpoint and rate (rad/s) to the normalised roll/pitch command (+-1, ``ROut``);
        ``angle`` maps the angle target and angle (rad) to the rate target (rad/s).
    """
    params = check_params(params)
    axis = as_axis(axis)
    a = _AX[axis]
    e = era(params, axis)
    nm = names(params, axis)
    rate_hz = float(loop_rate_hz) if loop_rate_hz is not None else param(params, "SCHED_LOOP_RATE",
                                                                          DEFAULT_LOOP_RATE_HZ)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"loop_rate_hz must be a positive number of Hz, got {rate_hz}")
    dt = 1.0 / rate_hz
    kp, ki, kd = (param(params, nm[k]) for k in ("P", "I", "D"))
    kff = param(params, nm["FF"], 0.0) if "FF" in nm else 0.0
    scale = old_scale(params) if e == "3.3" else 1.0
    kp, ki, kd, kff = kp * scale, ki * scale, kd * scale, kff * scale

    one: tuple = ()
    integ, diff = integrator(dt), difference(dt)
    if e == "4.x":
        ft = pt1(dt, param(params, f"ATC_RAT_{a}_FLTT", 0.0))
        fe = pt1(dt, param(params, f"ATC_RAT_{a}_FLTE", 0.0))
        fd = pt1(dt, param(params, f"ATC_RAT_{a}_FLTD", 0.0))
        terms = {
            "P": Term(kp, (ft, fe), (fe,)),
            "I": Term(ki, (ft, fe, integ), (fe, integ)),
            "D": Term(kd, (ft, fe, diff, fd), (fe, diff, fd)),
            "FF": Term(kff, (ft,), None),
        }
    else:
        filt_name = f"ATC_RAT_{a}_FILT" if e == "3.4" else f"RATE_{a}_FILT"
        fd = pt1(dt, param(params, filt_name, 0.0))
        terms = {
            "P": Term(kp, one, one),
            "I": Term(ki, (integ,), (integ,)),
            "D": Term(kd, (diff, fd), (diff, fd)),
            "FF": Term(kff, one, None),
        }
    rate = TwoDof(dt, terms)

    ang_p = param(params, nm["ANG_P"])
    ff_on = param(params, "ATC_RATE_FF_ENAB", 1.0) >= 0.5
    angle = TwoDof(dt, {"P": Term(ang_p, one, one), "FF": Term(1.0 if ff_on else 0.0, (diff,), None)})

    ranges = RANGES_OLD if e == "3.3" else RANGES_NEW
    tunable = {nm[k]: _widen(ranges[k], param(params, nm[k])) for k in ("P", "I", "D")}
    gains = {"kp": kp, "ki": ki, "kd": kd, "kff": kff, "angle_p": ang_p}
    version = f"ArduCopter {e} parameters"

    def rebuild(p: Mapping[str, float]) -> FirmwareController:
        merged = dict(params)
        merged.update(p)
        return controller(merged, axis, loop_rate_hz=loop_rate_hz)

    angle_tunable = {nm["ANG_P"]: _widen(ranges["ANG_P"], ang_p)}
    return FirmwareController(NAME, version, axis, dt, params, rate, angle, gains, tunable, rebuild, angle_tunable)


def _widen(rng: tuple[float, float], value: float) -> tuple[float, float]:
    """The documented range, widened to hold the value in use (the firmware accepts values outside @Range)."""
    return min(rng[0], value), max(rng[1], value)


def params_from_gains(ctrl: FirmwareController, gains: Mapping[str, float]) -> dict[str, float]:
    """The firmware parameters that realise SI ``gains`` (``kp``, ``ki``, ``kd``, ``kff``, ``angle_p``; any subset)
    in the era ``ctrl`` was built for: the inverse of the scaling :func:`controller` applies."""
    nm = names(ctrl.params, ctrl.axis)
    e = era(ctrl.params, ctrl.axis)
    scale = old_scale(ctrl.params) if e == "3.3" else 1.0
    out: dict[str, float] = {}
    for key, role in (("kp", "P"), ("ki", "I"), ("kd", "D"), ("kff", "FF")):
        if key in gains:
            if role not in nm:
                if float(gains[key]) == 0.0:
                    continue
                raise ValueError(f"gains has {key}, but ArduCopter {e} has no rate {role} parameter")
            out[nm[role]] = float(gains[key]) / scale
    if "angle_p" in gains:
        out[nm["ANG_P"]] = float(gains["angle_p"])
    return out
