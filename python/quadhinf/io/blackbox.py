"""Betaflight / INAV / Cleanflight blackbox logs (.bbl, .bfl, .txt), decoded in Rust (``quadcore::blackbox``).

A blackbox file may hold several logs (one per arming); ``log_index`` picks one, 1-based as Betaflight's own
tools count. Per frame the reader takes ``time`` (us), ``setpoint[0..1]`` (the rate setpoint, deg/s),
``gyroADC[0..1]`` (deg/s times the ``gyro_scale`` header; Baseflight's scale gives rad/us) and the PID terms
``axisP/I/D/F[0..1]``. Two loops per axis: ``rate`` (setpoint -> gyro, rad/s) and ``actuator`` (the PID sum, in
the firmware's own units, -> gyro). There is no angle setpoint in a rate-mode log, so no ``angle`` loop.
The headers (``rollPID``, ``looptime``, ``dterm_lowpass_hz``, ...) are ``meta["params"]`` with their raw values.
"""

from __future__ import annotations

import re
import struct
import warnings

import numpy as np

from quadhinf.experiment import Experiment
from quadhinf.io._common import LogWarning, Stream, warn_time_jumps

_DEG = np.pi / 180.0
# header keys that describe the file layout, not the flight controller's settings
_LAYOUT = ("Product", "Data version", "I interval", "P interval", "P ratio", "Log start datetime")


def _float_bits(v) -> float:
    """A header float logged as the hex of its IEEE bits (read as that integer)."""
    try:
        return struct.unpack("<f", struct.pack("<I", int(v) & 0xFFFFFFFF))[0]
    except (TypeError, ValueError, struct.error):
        return float("nan")


def _firmware(headers: dict, t: np.ndarray) -> dict:
    rev = str(headers.get("Firmware revision", "")).strip()
    kind = str(headers.get("Firmware type", "")).strip()
    m = re.match(r"([A-Za-z]+)\s+v?(\d+\.\d+(?:\.\d+)?\S*)", rev)
    fw: dict = {"name": m.group(1) if m else (kind or "blackbox"), "version": m.group(2) if m else ""}
    name = fw["name"].lower()
    fw["name"] = {"betaflight": "Betaflight", "inav": "INAV", "cleanflight": "Cleanflight",
                  "emuflight": "EmuFlight", "baseflight": "Baseflight"}.get(name, fw["name"])
    if rev:
        fw["revision"] = rev
    for key, out in (("Board information", "board"), ("Craft name", "craft"), ("Firmware date", "date")):
        if headers.get(key):
            fw[out] = str(headers[key])
    looptime = headers.get("looptime")
    if isinstance(looptime, (int, float)) and looptime > 0:
        fw["gyro_rate_hz"] = 1e6 / float(looptime)
        denom = headers.get("pid_process_denom", 1)
        denom = denom if isinstance(denom, (int, float)) and denom > 0 else 1
        fw["loop_rate_hz"] = 1e6 / float(looptime) / float(denom)
    if t.size > 2:
        fw["log_rate_hz"] = float(1.0 / np.median(np.diff(t)))
    filters = {k: v for k, v in headers.items() if "lowpass" in k or "notch" in k or "_lpf" in k}
    if filters:
        fw["filters"] = filters
    return fw


def _header_value(text: str):
    """A header value as the firmware wrote it: int, float, hex int, a list of numbers, or the text."""
    t = text.strip()
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    if t.lower().startswith("0x"):
        try:
            return int(t, 16)
        except ValueError:
            return t
    if "," in t:
        items = [_header_value(x) for x in t.split(",")]
        if all(isinstance(x, (int, float)) for x in items):
            return items
    return t


def _headers(data: bytes, start: int, end: int) -> dict:
    """The ``H name:value`` lines at the start of one log (the field definitions left out)."""
    out: dict = {}
    pos = start
    while pos < end and data[pos:pos + 2] == b"H ":
        nl = data.find(b"\n", pos, end)
        nl = end if nl < 0 else nl
        line = data[pos + 2:nl].decode("latin-1").rstrip("\r")
        pos = nl + 1
        key, sep, value = line.partition(":")
        if sep and not key.startswith("Field "):
            out[key] = _header_value(value)
    return out


def _pick_log(starts: list[int], size: int, path) -> int:
    n = len(starts)
    if n == 1:
        return 1
    lengths = [b - a for a, b in zip(starts, starts[1:] + [size], strict=True)]
    best = int(np.argmax(lengths)) + 1
    warnings.warn(f"{path}: the file holds {n} logs ({', '.join(f'#{i + 1}: {s} bytes' for i, s in enumerate(lengths))}"
                  f"); using #{best}, the longest; pass log_index= (--log-index) to choose", LogWarning, stacklevel=4)
    return best


def parse_log(p, data: bytes, *, log_index: int | None = None):
    """A :class:`quadhinf.io.log.Log` of one log of the blackbox file ``p`` (decoded by ``quadcore::blackbox``,
    a port of Betaflight's reference decoder)."""
    from quadhinf import _core
    from quadhinf.io.log import Log, Loop

    starts = list(_core.blackbox_log_starts(data))
    if not starts:
        raise ValueError(f"{p}: no blackbox log in the file (no 'H Product:Blackbox' header)")
    if log_index is None:
        log_index = _pick_log(starts, len(data), p)
    if not 1 <= log_index <= len(starts):
        raise ValueError(f"log_index must be in 1..{len(starts)} for {p} (it holds {len(starts)} log(s)), "
                         f"got {log_index}")
    try:
        dec = _core.blackbox_decode(data, log_index - 1)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    end = starts[log_index] if log_index < len(starts) else len(data)
    headers = _headers(data, starts[log_index - 1], end)
    names = list(dec["names"])
    values = np.asarray(dec["values"], dtype=float)
    if values.shape[0] < 2:
        raise ValueError(f"{p}: log #{log_index} holds {values.shape[0]} decodable frame(s) (truncated or corrupt)")
    c = {n: values[:, i] for i, n in enumerate(names)}
    t_origin = float(c["time"][0]) * 1e-6
    t = c["time"] * 1e-6 - t_origin
    warn_time_jumps(t, str(p), "frame")
    if not dec["ended"]:
        warnings.warn(f"{p}: log #{log_index} is cut short (no end-of-log event): read {values.shape[0]} frames, "
                      f"{t.max():.3f} s, {dec['bytes_read']} of {dec['bytes_total']} bytes", LogWarning, stacklevel=3)
    if dec["corrupt_frames"]:
        warnings.warn(f"{p}: log #{log_index}: {dec['corrupt_frames']} corrupt or out-of-sequence frame(s) skipped",
                      LogWarning, stacklevel=3)
    scale = _float_bits(headers.get("gyro_scale", headers.get("gyro.scale", 0x3F800000)))
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    kind = str(headers.get("Firmware type", ""))
    gyro_to_rad = scale * 1e6 if kind.lower() == "baseflight" else scale * _DEG
    loops = {}
    for i, axis in enumerate(("roll", "pitch")):
        sp, gy = f"setpoint[{i}]", f"gyroADC[{i}]"
        if gy not in c:
            continue
        out = Stream.clean(t, c[gy] * gyro_to_rad, gy, "rad/s")
        ref = Stream.clean(t, c[sp] * _DEG, sp, "rad/s") if sp in c else None
        terms = [f"axis{k}[{i}]" for k in "PIDF" if f"axis{k}[{i}]" in c]
        ctrl = None
        if terms:
            ctrl = Stream.clean(t, sum(c[k] for k in terms), "+".join(terms), "PID sum (firmware units)")
        if ref is not None:
            loops[("rate", axis)] = Loop(ref, out, ctrl)
        if ctrl is not None:
            loops[("actuator", axis)] = Loop(ctrl, out, ref)
    if not loops:
        raise ValueError(f"{p}: log #{log_index} has no gyroADC/setpoint fields (fields: {', '.join(names[:20])})")
    params = {k: v for k, v in headers.items() if k not in _LAYOUT}
    log = Log(path=str(p), format="blackbox", firmware=_firmware(headers, t), params=params, loops=loops)
    log.info.update({"log_index": int(log_index), "log_count": len(starts), "time_origin_s": t_origin,
                     "frames": int(values.shape[0])})
    return log


def read_blackbox(path, axis: str, *, t0: float | None = None, t1: float | None = None, signal: str = "rate",
                  log_index: int | None = None, fs: float | None = None) -> Experiment:
    """Read one axis of a Betaflight / INAV / Cleanflight blackbox log.

    Parameters
    ----------
    path : str or path-like
        The ``.bbl`` / ``.bfl`` / ``.txt`` file.
    axis : {"roll", "pitch"}
    t0, t1 : float, optional
        Window (s since the log's first frame).
    signal : {"rate", "actuator"}
        ``rate``: ``setpoint`` -> ``gyroADC`` (rad/s); ``actuator``: PID sum ``axisP+axisI+axisD+axisF``
        (firmware units) -> ``gyroADC`` (rad/s).
    log_index : int, optional
        Which log of the file (1-based); default the only one, or the longest with a warning.
    fs : float, optional
        Sample rate of the uniform grid (Hz); default the logging rate.

    Returns
    -------
    Experiment
        ``meta["params"]`` holds the headers (``rollPID``, ``looptime``, filter settings), ``meta["firmware"]``
        name, version, loop, gyro and logging rates.
    """
    from quadhinf.io.log import open_log

    return open_log(path, format="blackbox", log_index=log_index).experiment(axis, signal, t0=t0, t1=t1, fs=fs)
