"""Betaflight's roll/pitch rate controller as it runs, from the blackbox header (4.x).

``pidController`` (src/main/flight/pid.c, 4.2.0):

- gains, ``pidInitConfig``: ``Kp = PTERM_SCALE * P``, ``Ki = ITERM_SCALE * I``, ``Kd = DTERM_SCALE * D``,
  ``Kf = FEEDFORWARD_SCALE * F / 100`` with ``PTERM_SCALE 0.032029``, ``ITERM_SCALE 0.244381``,
  ``DTERM_SCALE 0.000529``, ``FEEDFORWARD_SCALE 0.013754`` (pid.h);
- ``errorRate = setpoint - gyroADCf`` in deg/s; ``P = Kp errorRate``; ``I = I_prev + Ki dT errorRate``
  (``dynCi = dT`` below the windup point); ``D = Kd * -(gyroRateDterm - previous) * pidFrequency`` (D on the
  measurement, ``gyroRateDterm`` the gyro through the D-term low-passes ``dterm_lowpass_hz`` and
  ``dterm_lowpass2_hz``, PT1 (type 0) or biquad (type 1)); ``F = Kf * (setpoint - previous) * pidFrequency``;
- the mixer takes ``pidSum / PID_MIXER_SCALING`` (1000, mixer.c), the normalised command used here.

``dT = looptime * pid_process_denom`` (us) is the PID period. Linearised: TPA, iterm relax, anti-gravity,
feed-forward transition and limits are not modelled; the dynamic D-term low-pass sits at its minimum
(``dterm_lowpass_dyn_hz[0]``) and D at ``d_min`` when D-min is on (the gain D reaches only during fast moves)
unless ``d_gain="max"``. Betaflight flies rate mode here: there is no angle loop (``angle`` is ``None``).

Parameters are by their blackbox header names (``rollPID = "P,I,D"``, ``feedforward_weight = "roll,pitch,yaw"``
or ``ff_weight``, ``d_min = "roll,pitch,yaw"``, ``looptime``, ``pid_process_denom``, ``dterm_*``); the CLI names
(``p_roll``, ``i_roll``, ``d_roll``, ``f_roll``, ``d_min_roll``) are used for writing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from quadhinf._validate import as_axis
from quadhinf.autopilot.filters import IDENTITY, biquad_betaflight, difference, integrator, pt1
from quadhinf.autopilot.model import DEG, FirmwareController, Term, TwoDof, check_params

NAME = "betaflight"
PTERM_SCALE = 0.032029
ITERM_SCALE = 0.244381
DTERM_SCALE = 0.000529
FEEDFORWARD_SCALE = 0.013754
PID_MIXER_SCALING = 1000.0
# the blackbox logs the PID sum (axisP+I+D+F) in the firmware's units; the model outputs pidSum / 1000
LOGGED_ACTUATOR_SCALE = 1.0 / PID_MIXER_SCALING
# pid.h PID_GAIN_MAX 250 for P/I/D, F_GAIN_MAX 2000 (4.2); integers
RANGES = {"P": (0.0, 250.0), "I": (0.0, 250.0), "D": (0.0, 250.0), "F": (0.0, 2000.0)}
_AXIS_INDEX = {"roll": 0, "pitch": 1}
_HEADER_PID = {"roll": "rollPID", "pitch": "pitchPID"}


def values(params: Mapping[str, object], name: str) -> list[float]:
    """A header value ``"77,119,83"`` (or a number, or a sequence) as floats; ValueError naming ``name``."""
    if name not in params:
        raise ValueError(f"params lacks {name}, which the Betaflight controller model needs")
    v = params[name]
    if isinstance(v, str):
        parts = [p for p in v.replace(" ", "").split(",") if p]
    elif isinstance(v, (list, tuple)):
        parts = list(v)
    else:
        parts = [v]
    try:
        out = [float(p) for p in parts]
    except (TypeError, ValueError):
        raise ValueError(f"params[{name!r}] must be numbers separated by commas, got {v!r}") from None
    if not out or not all(math.isfinite(x) for x in out):
        raise ValueError(f"params[{name!r}] must hold finite numbers, got {v!r}")
    return out


def _one(params, name: str, default: float, index: int = 0) -> float:
    if name not in params:
        return default
    vals = values(params, name)
    return vals[index] if index < len(vals) else vals[0]


def cli_names(axis: str) -> dict[str, str]:
    """Role -> Betaflight CLI variable (4.x)."""
    a = as_axis(axis)
    return {"P": f"p_{a}", "I": f"i_{a}", "D": f"d_{a}", "F": f"f_{a}", "D_MIN": f"d_min_{a}"}


def pid_period(params: Mapping[str, object]) -> float:
    """The PID loop period (s): ``looptime`` (us, the gyro period) times ``pid_process_denom``."""
    looptime = _one(params, "looptime", float("nan"))
    if not (math.isfinite(looptime) and looptime > 0):
        raise ValueError(f"params['looptime'] must be the gyro loop time in microseconds > 0, got {looptime}")
    return looptime * _one(params, "pid_process_denom", 1.0) * 1e-6


def gains_of(params: Mapping[str, object], axis: str) -> dict[str, float]:
    """Role -> raw gain (``P``, ``I``, ``D``, ``F``, ``D_MIN``) from the header or from CLI names."""
    axis = as_axis(axis)
    cli = cli_names(axis)
    if all(cli[r] in params for r in ("P", "I", "D")):
        raw = {r: _one(params, cli[r], 0.0) for r in cli}
        return raw
    pid = values(params, _HEADER_PID[axis])
    if len(pid) < 3:
        raise ValueError(f"params[{_HEADER_PID[axis]!r}] must hold P,I,D, got {params[_HEADER_PID[axis]]!r}")
    i = _AXIS_INDEX[axis]
    ff_name = next((n for n in ("feedforward_weight", "ff_weight") if n in params), None)
    f = _one(params, ff_name, 0.0, i) if ff_name else (pid[3] if len(pid) > 3 else 0.0)
    return {"P": pid[0], "I": pid[1], "D": pid[2], "F": f, "D_MIN": _one(params, "d_min", 0.0, i)}


def _dterm_filter(dt: float, hz: float, kind: float):
    if hz <= 0:
        return IDENTITY
    return biquad_betaflight(dt, hz) if int(kind) == 1 else pt1(dt, hz)


def controller(params: Mapping[str, object], axis: str, *, loop_rate_hz: float | None = None,
               d_gain: str = "min") -> FirmwareController:
    """The Betaflight roll or pitch rate controller the blackbox header describes.

    Parameters
    ----------
    params : mapping
        Header fields (``meta["params"]`` of a blackbox Experiment) or CLI variables (``p_roll``, ...).
    axis : {"roll", "pitch"}
    loop_rate_hz : float, optional
        Override of the PID rate (Hz, default ``1e6 / (looptime * pid_process_denom)``).
    d_gain : {"min", "max"}
        With D-min on (``d_min`` > 0): linearise at ``d_min`` (steady flight) or at ``D`` (fast moves).

    Returns
    -------
    FirmwareController
        ``rate``: rate setpoint and gyro (rad/s) -> ``pidSum / 1000``; ``angle`` is None.
    """
    params = check_params(params)
    axis = as_axis(axis)
    if d_gain not in ("min", "max"):
        raise ValueError(f"d_gain must be 'min' or 'max', got {d_gain!r}")
    dt = 1.0 / float(loop_rate_hz) if loop_rate_hz is not None else pid_period(params)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"loop_rate_hz must be a positive number of Hz, got {loop_rate_hz}")
    raw = gains_of(params, axis)
    d_raw = raw["D_MIN"] if (d_gain == "min" and 0 < raw["D_MIN"] < raw["D"]) else raw["D"]
    # SI, per rad/s of error and per full-scale mixer input
    to_si = (1.0 / DEG) / PID_MIXER_SCALING
    kp = PTERM_SCALE * raw["P"] * to_si
    ki = ITERM_SCALE * raw["I"] * to_si
    kd = DTERM_SCALE * d_raw * to_si
    kf = FEEDFORWARD_SCALE * raw["F"] / 100.0 * to_si

    dyn = values(params, "dterm_lowpass_dyn_hz") if "dterm_lowpass_dyn_hz" in params else [0.0]
    lp1_hz = dyn[0] if dyn[0] > 0 else _one(params, "dterm_lowpass_hz", 0.0)
    lp1 = _dterm_filter(dt, lp1_hz, _one(params, "dterm_filter_type", 0.0))
    lp2 = _dterm_filter(dt, _one(params, "dterm_lowpass2_hz", 0.0), _one(params, "dterm_filter2_type", 0.0))
    one: tuple = ()
    rate = TwoDof(dt, {
        "P": Term(kp, one, one),
        "I": Term(ki, (integrator(dt),), (integrator(dt),)),
        "D": Term(kd, None, (lp1, lp2, difference(dt))),
        "FF": Term(kf, (difference(dt),), None),
    })
    cli = cli_names(axis)
    d_role = "D_MIN" if d_raw == raw["D_MIN"] and raw["D_MIN"] > 0 and d_raw != raw["D"] else "D"
    tunable = {cli["P"]: RANGES["P"], cli["I"]: RANGES["I"], cli[d_role]: RANGES["D"]}
    merged = dict(params)
    merged.update({cli[r]: raw[r] for r in cli})
    gains = {"kp": kp, "ki": ki, "kd": kd, "kff": kf}

    def rebuild(p: Mapping[str, float]) -> FirmwareController:
        m = dict(merged)
        m.update(p)
        return controller(m, axis, loop_rate_hz=loop_rate_hz, d_gain=d_gain)

    return FirmwareController(NAME, str(params.get("Firmware revision", "Betaflight")), axis, dt, merged, rate,
                              None, gains, tunable, rebuild)


def params_from_gains(ctrl: FirmwareController, gains: Mapping[str, float]) -> dict[str, float]:
    """Betaflight CLI values (integers, clamped to 0..250 / 0..2000) realising SI ``gains`` (``kp``, ``ki``,
    ``kd``, ``kff``; any subset); ``kd`` goes to ``d_min_<axis>`` when the model was linearised at D-min."""
    cli = cli_names(ctrl.axis)
    to_si = (1.0 / DEG) / PID_MIXER_SCALING
    out: dict[str, float] = {}
    scale = {"kp": ("P", PTERM_SCALE), "ki": ("I", ITERM_SCALE), "kd": ("D", DTERM_SCALE),
             "kff": ("F", FEEDFORWARD_SCALE / 100.0)}
    for key, (role, s) in scale.items():
        if key not in gains:
            continue
        if key == "kd":
            role = "D_MIN" if cli["D_MIN"] in ctrl.tunable else "D"
        lo, hi = RANGES["F" if role == "F" else "P"]
        out[cli[role]] = float(min(hi, max(lo, round(float(gains[key]) / (s * to_si)))))
        if role == "D_MIN":
            # D-min and D move together: D (the boosted gain) keeps its ratio to D-min
            old = float(ctrl.params[cli["D_MIN"]])
            out[cli["D"]] = float(min(hi, max(out[cli[role]], round(float(ctrl.params[cli["D"]]) * out[cli[role]]
                                                                       / old))))
    return out
