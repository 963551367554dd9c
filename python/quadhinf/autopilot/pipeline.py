"""``tune_log``: a log in, a verified parameter file out (or one clear reason why not)."""

from __future__ import annotations

import pathlib
import warnings

from quadhinf.autopilot import controller as firmware_controller
from quadhinf.autopilot import firmware_module
from quadhinf.autopilot.replay import DEFAULT_THRESHOLD, replay
from quadhinf.autopilot.tune import Specs, retune

MAX_UNCERTAINTY_WINDOWS = 3


class CannotTune(ValueError):
    """The log cannot support a retune; ``results`` holds what was found (``None`` before the replay)."""

    def __init__(self, message: str, results: dict | None = None):
        super().__init__(message)
        self.results = results


def _thirds(e) -> list:
    """``e`` cut into three equal windows (none when a third would be shorter than 3 s or 64 samples)."""
    third = (e.t[-1] - e.t[0]) / 3.0
    if third < 3.0 or len(e) < 3 * 64:
        return []
    return [e.segment(e.t[0] + i * third, e.t[0] + (i + 1) * third) for i in range(3)]


def tune_log(path, axis: str, *, autopilot: str = "auto", out=None, specs: Specs | None = None,
             threshold: float = DEFAULT_THRESHOLD, t0: float | None = None, t1: float | None = None,
             n_starts: int = 3, progress=None) -> dict:
    """Find the excitation, identify, replay, retune, verify and write.

    Parameters
    ----------
    path : str or path
        An ArduPilot DataFlash (.bin), PX4 ULog (.ulg) or Betaflight blackbox (.bbl/.bfl) log.
    axis : {"roll", "pitch"}
    autopilot : {"auto", "ardupilot", "px4", "betaflight"}
        The firmware (``auto``: what the log says).
    out : path, optional
        Directory for the parameter file (only when the new gains pass robust stability), ``results.json``,
        ``report.html`` and the figures.
    specs : Specs, optional
        Settling time, overshoot, least margins, ``max_change``.
    threshold : float
        Least replay fit (percent) for the log to be trusted.
    t0, t1 : float, optional
        A window (s, log time) instead of the excitation found.
    n_starts : int
        Starts of the retune's ``design.hinfstruct`` (the logged gains and seeded perturbations of them).

    Returns
    -------
    dict
        The ``results.json`` content.

    Raises
    ------
    CannotTune
        No rate loop logged, no excitation, replay fit too low, or no robustly stable retune; the message is one line.
    """
    from quadhinf import io
    from quadhinf.autopilot.report import write_outputs

    say = progress or (lambda msg: None)
    log = io.open_log(path)
    name = pathlib.Path(path).name
    fw_name = (log.firmware or {}).get("name", "") if isinstance(log.firmware, dict) else str(log.firmware)
    if autopilot != "auto":
        mod = firmware_module(autopilot)
        if fw_name and firmware_module(fw_name) is not mod:
            raise CannotTune(f"{name} is a {fw_name} log, not {autopilot}")
    else:
        mod = firmware_module(fw_name) if fw_name else None
    if "rate" not in log.signals:
        raise CannotTune(f"{name} logs no rate loop (rate setpoint and body rate): nothing to replay or retune")
    if t0 is not None or t1 is not None:
        windows = [(t0, t1)]
    else:
        windows = sorted(io.find_excitation(log, axis, signal="rate"), key=lambda w: w[0] - w[1])
        if not windows:
            raise CannotTune(f"{name}: no excitation on the {axis} rate setpoint (a bench log?): nothing to identify "
                             "from")
    say(f"{name}: {fw_name or 'firmware?'}, {len(windows)} excitation window(s); replaying "
        f"{windows[0][0] if windows[0][0] is not None else 0:.1f}..{windows[0][1] or 0:.1f} s")
    ctrl = firmware_controller(log.params, axis, firmware=mod.NAME if mod else "auto")
    mod = firmware_module(ctrl.firmware)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w0 = windows[0]
        rate = log.experiment(axis, signal="rate", t0=w0[0], t1=w0[1])
        act = log.experiment(axis, signal="actuator", t0=w0[0], t1=w0[1]) if "actuator" in log.signals else None
        ang = None
        if "angle" in log.signals and ctrl.angle is not None:
            try:
                ang = log.experiment(axis, signal="angle", t0=w0[0], t1=w0[1])
            except ValueError:
                ang = None
        others = []
        for a, b in windows[1:1 + MAX_UNCERTAINTY_WINDOWS]:
            try:
                others.append(log.experiment(axis, signal="rate", t0=a, t1=b))
            except ValueError:
                continue
        if len(others) < 2:
            # one excitation window: its thirds give the spread of the airframe across the flight
            others += _thirds(rate)
    rep = replay(ctrl, act, rate, angle=ang, actuator_scale=mod.LOGGED_ACTUATOR_SCALE)
    say(rep.verdict(threshold))
    if not rep.trusted(threshold):
        res = write_outputs(out, rep, None, log=name, axis=axis) if out is not None else None
        raise CannotTune(rep.verdict(threshold), res)
    tuned = retune(rep, others, specs=specs, n_starts=n_starts, progress=say)
    if out is not None:
        res = write_outputs(out, rep, tuned, log=name, axis=axis)
    else:
        from quadhinf.autopilot.report import results

        res = results(rep, tuned, log=name, axis=axis, written=None)
    if not tuned.accepted:
        raise CannotTune(f"{name}: no gains written: {tuned.reason}", res)
    return res
