"""PX4 ULog reader: attitude setpoint -> attitude for one axis."""

from __future__ import annotations

import contextlib
import io

import numpy as np

from quadhinf._validate import as_axis
from quadhinf.experiment import Experiment
from quadhinf.io._common import existing_file, to_experiment

_SETPOINT = "vehicle_attitude_setpoint"
_ATTITUDE = "vehicle_attitude"


def quaternion_to_euler(q0, q1, q2, q3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw (rad, ZYX convention) from PX4's Hamilton quaternion ``q = [w, x, y, z]``."""
    q0, q1, q2, q3 = (np.asarray(v, dtype=float) for v in (q0, q1, q2, q3))
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def read_ulog(path, axis: str, *, t0: float | None = None, t1: float | None = None,
              fs: float | None = None) -> Experiment:
    """Read one axis of a PX4 ULog into an :class:`Experiment`.

    Reference: ``vehicle_attitude_setpoint.roll_body`` / ``pitch_body`` (rad); output: the ``vehicle_attitude``
    quaternion converted to Euler angles (rad). Both are resampled by linear interpolation onto one uniform
    grid over their overlap, at ``fs`` (Hz; default the slower topic's median rate). Times are seconds since
    the log start; ``t0``/``t1`` (s) select a segment.
    """
    axis = as_axis(axis)
    p = existing_file(path)
    try:
        from pyulog import ULog

        with contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its corruption warnings
            log = ULog(str(p), [_SETPOINT, _ATTITUDE])
    except Exception as exc:  # pyulog raises assorted errors on garbage; report them as bad input
        raise ValueError(f"{p} is not a readable ULog file ({type(exc).__name__}: {exc})") from None
    topics = {d.name: d for d in log.data_list if d.multi_id == 0}
    for topic in (_SETPOINT, _ATTITUDE):
        if topic not in topics:
            raise ValueError(f"{p}: topic {topic!r} is missing from the ULog (truncated or not logged)")
    sp, att = topics[_SETPOINT].data, topics[_ATTITUDE].data
    field = f"{axis}_body"
    if field not in sp:
        raise ValueError(f"{p}: {_SETPOINT} has no field {field!r}")
    if not all(f"q[{i}]" in att for i in range(4)):
        raise ValueError(f"{p}: {_ATTITUDE} has no quaternion q[0..3]")
    start = float(log.start_timestamp)
    t_sp = (np.asarray(sp["timestamp"], dtype=float) - start) * 1e-6
    t_att = (np.asarray(att["timestamp"], dtype=float) - start) * 1e-6
    roll, pitch, _ = quaternion_to_euler(*(att[f"q[{i}]"] for i in range(4)))
    angle = roll if axis == "roll" else pitch
    return to_experiment(
        t_sp, np.asarray(sp[field], dtype=float), t_att, angle, axis=axis, t0=t0, t1=t1, fs=fs,
        source=f"ULog {p.name}", name=f"{p.stem}-{axis}",
        meta={"path": str(p), "reference_field": f"{_SETPOINT}.{field}", "output_field": f"{_ATTITUDE}.q"},
    )
