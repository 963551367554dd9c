"""PX4 ULog reader (PX4 1.x): attitude, rate and actuator loops of one axis, parameters and firmware version.

Topics read: ``vehicle_attitude_setpoint`` (``roll_body``/``pitch_body``, or the quaternion ``q_d`` of newer
releases), ``vehicle_attitude`` (quaternion ``q``; ``rollspeed``/``pitchspeed`` in releases before
``vehicle_angular_velocity``), ``vehicle_rates_setpoint``, ``vehicle_angular_velocity``, ``actuator_controls_0``
(``control[0..1]``, until 1.13) or ``vehicle_torque_setpoint`` (``xyz[0..1]``, 1.14 and later). Multi-instance
topics use instance 0 (the lowest logged). Commands and setpoints are placed at their publication ``timestamp``,
measurements at ``timestamp_sample`` (the gyro sample time) where logged.
"""

from __future__ import annotations

import contextlib
import io
import warnings

import numpy as np

from quadhinf.experiment import Experiment
from quadhinf.io._common import LogWarning, Stream

_TOPICS = ["vehicle_attitude_setpoint", "vehicle_attitude", "vehicle_rates_setpoint", "vehicle_angular_velocity",
           "actuator_controls_0", "vehicle_torque_setpoint"]
# No ULog message is longer than 3 + 65535 bytes and none has an all-zero header, so a zero run longer than this
# is not log data (an erased or preallocated block): cut it out before pyulog, whose byte-wise resync is slow.
_ZERO_RUN = 70_000


def quaternion_to_euler(q0, q1, q2, q3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw (rad, ZYX convention) from PX4's Hamilton quaternion ``q = [w, x, y, z]``."""
    q0, q1, q2, q3 = (np.asarray(v, dtype=float) for v in (q0, q1, q2, q3))
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def _strip_zero_runs(data: bytes) -> tuple[bytes, int, int | None]:
    """``data`` without zero runs longer than _ZERO_RUN; the bytes removed and where the first run began."""
    probe = b"\x00" * _ZERO_RUN
    pos = data.find(probe)
    if pos < 0:
        return data, 0, None
    arr = np.frombuffer(data, dtype=np.uint8)
    parts, removed, first, start = [], 0, pos, 0
    while pos >= 0:
        end = pos + _ZERO_RUN
        while end < len(data):  # extend the run, 1 MiB at a time
            nz = np.flatnonzero(arr[end:end + (1 << 20)])
            if nz.size:
                end += int(nz[0])
                break
            end += 1 << 20
        end = min(end, len(data))
        parts.append(data[start:pos])
        removed += end - pos
        start = end
        pos = data.find(probe, end)
    parts.append(data[start:])
    return b"".join(parts), removed, first


def _topic(log, name: str):
    """Instance 0 (else the lowest) of topic ``name``, or None."""
    found = sorted((d for d in log.data_list if d.name == name), key=lambda d: d.multi_id)
    return found[0].data if found else None


def _times(d: dict, start: float, *, sample: bool = False) -> np.ndarray:
    key = "timestamp_sample" if sample and "timestamp_sample" in d else "timestamp"
    return (np.asarray(d[key], dtype=float) - start) * 1e-6


def _loops(log, start: float) -> dict:
    from quadhinf.io.log import Loop

    att_sp, att = _topic(log, "vehicle_attitude_setpoint"), _topic(log, "vehicle_attitude")
    rate_sp, avel = _topic(log, "vehicle_rates_setpoint"), _topic(log, "vehicle_angular_velocity")
    act, torque = _topic(log, "actuator_controls_0"), _topic(log, "vehicle_torque_setpoint")
    loops = {}
    for i, axis in enumerate(("roll", "pitch")):
        rate_ref = rate_out = ctrl = None
        if rate_sp is not None and axis in rate_sp:
            rate_ref = Stream.clean(_times(rate_sp, start), rate_sp[axis], f"vehicle_rates_setpoint.{axis}",
                                    "rad/s")
        if avel is not None and f"xyz[{i}]" in avel:
            rate_out = Stream.clean(_times(avel, start, sample=True), avel[f"xyz[{i}]"],
                                    f"vehicle_angular_velocity.xyz[{i}]", "rad/s")
        elif att is not None and f"{axis}speed" in att:
            rate_out = Stream.clean(_times(att, start), att[f"{axis}speed"], f"vehicle_attitude.{axis}speed",
                                    "rad/s")
        if torque is not None and f"xyz[{i}]" in torque:
            ctrl = Stream.clean(_times(torque, start), torque[f"xyz[{i}]"], f"vehicle_torque_setpoint.xyz[{i}]",
                                "1 (normalised)")
        elif act is not None and f"control[{i}]" in act:
            ctrl = Stream.clean(_times(act, start), act[f"control[{i}]"], f"actuator_controls_0.control[{i}]",
                                "1 (normalised)")
        if rate_ref is not None and rate_out is not None:
            loops[("rate", axis)] = Loop(rate_ref, rate_out, ctrl)
        if ctrl is not None and rate_out is not None:
            loops[("actuator", axis)] = Loop(ctrl, rate_out, rate_ref)
        if att_sp is not None and att is not None and all(f"q[{k}]" in att for k in range(4)):
            angle = quaternion_to_euler(*(att[f"q[{k}]"] for k in range(4)))[i]
            out = Stream.clean(_times(att, start, sample=True), angle, "vehicle_attitude.q", "rad")
            if f"{axis}_body" in att_sp:
                ref = Stream.clean(_times(att_sp, start), att_sp[f"{axis}_body"],
                                   f"vehicle_attitude_setpoint.{axis}_body", "rad")
            elif all(f"q_d[{k}]" in att_sp for k in range(4)):
                ref = Stream.clean(_times(att_sp, start),
                                   quaternion_to_euler(*(att_sp[f"q_d[{k}]"] for k in range(4)))[i],
                                   "vehicle_attitude_setpoint.q_d", "rad")
            else:
                continue
            loops[("angle", axis)] = Loop(ref, out, rate_ref)
    return loops


def _firmware(log) -> dict:
    info = log.msg_info_dict
    fw: dict = {"name": str(info.get("sys_name", "PX4")), "version": ""}
    try:
        v = log.get_version_info_str()
    except Exception:  # pyulog raises on a malformed version word; the version is then unknown
        v = None
    if v:
        fw["version"] = str(v).lstrip("v")
    for key, out in (("ver_sw", "git_hash"), ("ver_hw", "hardware"), ("ver_sw_branch", "branch")):
        if key in info:
            fw[out] = str(info[key])
    p = log.initial_parameters
    if float(p.get("IMU_GYRO_RATEMAX", 0) or 0) > 0:  # 0: the driver's own rate, not logged
        fw["loop_rate_hz"] = float(p["IMU_GYRO_RATEMAX"])
    for key in ("IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF", "IMU_GYRO_NF_FREQ", "IMU_GYRO_NF0_FRQ"):
        if key in p:
            fw.setdefault("filters", {})[key] = float(p[key])
    return fw


def parse_log(p, data: bytes):
    """A :class:`quadhinf.io.log.Log` from the bytes of a ULog file ``p``."""
    from pyulog import ULog

    from quadhinf.io.log import Log

    clean, removed, first = _strip_zero_runs(data)
    if removed:
        warnings.warn(f"{p}: skipped {removed} bytes of zeros (an erased or unwritten block) from byte {first}",
                      LogWarning, stacklevel=3)
    from quadhinf import _core

    reached, why = _core.ulog_walk(clean)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its corruption warnings
            log = ULog(io.BytesIO(clean), _TOPICS)
    except Exception as exc:  # pyulog raises assorted errors on garbage; report them as bad input
        raise ValueError(f"{p} is not a readable ULog file ({type(exc).__name__}: {exc})") from None
    if why == "cut":
        warnings.warn(f"{p}: the log is cut short: its last message is incomplete; read {reached} of "
                      f"{len(clean)} bytes ({100 * reached / max(len(clean), 1):.1f} %)", LogWarning, stacklevel=3)
    elif why == "corrupt" or log.file_corruption:
        where = f"byte {reached}" + (" (counted without the skipped zeros)" if removed else "")
        warnings.warn(f"{p}: corrupt data from {where} on; the reader resynchronised and the messages in "
                      "between are lost", LogWarning, stacklevel=3)
    if log.dropouts:
        lost = sum(d.duration for d in log.dropouts)
        warnings.warn(f"{p}: the logger dropped data {len(log.dropouts)} time(s), {lost} ms in all",
                      LogWarning, stacklevel=3)
    start = float(log.start_timestamp)
    loops = _loops(log, start)
    if not loops:
        have = sorted({d.name for d in log.data_list})
        raise ValueError(f"{p}: no attitude, rate or actuator topics with setpoint and measurement in the ULog "
                         f"(truncated or not logged; topic 'vehicle_attitude_setpoint' is missing or empty); "
                         f"logged: {', '.join(have) or 'none'}")
    params = {str(k): v for k, v in log.initial_parameters.items()}
    out = Log(path=str(p), format="ulog", firmware=_firmware(log), params=params, loops=loops)
    out.info["param_changes"] = [(float((t - start) * 1e-6), str(k), v) for t, k, v in log.changed_parameters]
    return out


def read_ulog(path, axis: str, *, t0: float | None = None, t1: float | None = None,
              fs: float | None = None, signal: str = "angle") -> Experiment:
    """Read one axis of a PX4 ULog into an :class:`Experiment`.

    Parameters
    ----------
    path : str or path-like
        The ``.ulg`` log.
    axis : {"roll", "pitch"}
    t0, t1 : float, optional
        Window (s since the log start).
    fs : float, optional
        Sample rate of the uniform grid (Hz); default the slower stream's median rate.
    signal : {"angle", "rate", "actuator"}
        ``angle``: ``vehicle_attitude_setpoint.roll_body`` -> ``vehicle_attitude.q`` as Euler angles (rad);
        ``rate``: ``vehicle_rates_setpoint`` -> ``vehicle_angular_velocity`` (rad/s); ``actuator``:
        ``actuator_controls_0.control`` or ``vehicle_torque_setpoint.xyz`` (normalised) -> body rate (rad/s).

    Returns
    -------
    Experiment
        Resampled by linear interpolation onto one uniform grid; ``meta["params"]`` holds the logged
        parameters (``MC_ROLLRATE_P``, ...), ``meta["firmware"]`` the PX4 version and gyro loop rate.
    """
    from quadhinf.io.log import open_log

    return open_log(path, format="ulog").experiment(axis, signal, t0=t0, t1=t1, fs=fs)
