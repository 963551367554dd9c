"""Betaflight / INAV / Cleanflight blackbox logs (.bbl, .bfl, .txt), decoded with ``orangebox``.

A blackbox file may hold several logs (one per arming); ``log_index`` picks one, 1-based as Betaflight's own
tools count. Per frame the reader takes ``time`` (us), ``setpoint[0..1]`` (the rate setpoint, deg/s),
``gyroADC[0..1]`` (deg/s times the ``gyro_scale`` header; Baseflight's scale gives rad/us) and the PID terms
``axisP/I/D/F[0..1]``. Two loops per axis: ``rate`` (setpoint -> gyro, rad/s) and ``actuator`` (the PID sum, in
the firmware's own units, -> gyro). There is no angle setpoint in a rate-mode log, so no ``angle`` loop.
The headers (``rollPID``, ``looptime``, ``dterm_lowpass_hz``, ...) are ``meta["params"]`` with their raw values.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import struct
import warnings

import numpy as np

from quadhinf.experiment import Experiment
from quadhinf.io._common import LogWarning, Stream, warn_time_jumps

_DEG = np.pi / 180.0
# header keys that describe the file layout, not the flight controller's settings
_LAYOUT = ("Product", "Data version", "I interval", "P interval", "P ratio", "Log start datetime")


def _decoder():
    try:
        import orangebox
    except ImportError:
        raise ImportError("reading blackbox logs needs the 'orangebox' package (pip install 'orangebox>=0.4,<0.5')")\
            from None
    return orangebox


def _float_bits(v) -> float:
    """A header float logged as the hex of its IEEE bits (orangebox gives the integer)."""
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


def _pick_log(reader, path) -> int:
    n = reader.log_count
    if n == 1:
        return 1
    ptrs = list(getattr(reader, "_log_pointers", []))
    if len(ptrs) != n:
        return 1
    size = path.stat().st_size
    lengths = [b - a for a, b in zip(ptrs, ptrs[1:] + [size], strict=True)]
    best = int(np.argmax(lengths)) + 1
    warnings.warn(f"{path}: the file holds {n} logs ({', '.join(f'#{i + 1}: {s} bytes' for i, s in enumerate(lengths))}"
                  f"); using #{best}, the longest; pass log_index= to choose", LogWarning, stacklevel=4)
    return best


def parse_log(p, data: bytes, *, log_index: int | None = None):
    """A :class:`quadhinf.io.log.Log` of one log of the blackbox file ``p``."""
    from quadhinf.io.log import Log, Loop

    ob = _decoder()
    # orangebox logs its findings (unknown event types, bad frames); collect them instead of printing them
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append
    quiet = logging.getLogger("orangebox")
    level, propagate = quiet.level, quiet.propagate
    quiet.setLevel(logging.WARNING)
    quiet.propagate = False
    quiet.addHandler(handler)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            try:
                reader = ob.reader.Reader(str(p))
            except Exception as exc:
                raise ValueError(f"{p} is not a readable blackbox log ({type(exc).__name__}: {exc})") from None
            if reader.log_count < 1:
                raise ValueError(f"{p}: no blackbox log in the file (no 'H Product:Blackbox' header)")
            if log_index is None:
                log_index = _pick_log(reader, p)
            if not 1 <= log_index <= reader.log_count:
                raise ValueError(f"log_index must be in 1..{reader.log_count} for {p} "
                                 f"(it holds {reader.log_count} log(s)), got {log_index}")
            try:
                reader.set_log_index(log_index)
                parser = ob.Parser(reader)
                names = list(parser.field_names)
                frames = [f.data for f in parser.frames()]
            except ValueError:
                raise
            except Exception as exc:
                raise ValueError(f"{p}: log #{log_index} cannot be decoded ({type(exc).__name__}: {exc})") from None
    finally:
        quiet.removeHandler(handler)
        quiet.setLevel(level)
        quiet.propagate = propagate
    headers = dict(parser.headers)
    col = {n: i for i, n in enumerate(names)}
    if "time" not in col or not frames:
        raise ValueError(f"{p}: log #{log_index} holds no decodable frames (truncated or corrupt)")
    ended = getattr(parser, "_end_of_log", True)
    ctx = getattr(parser, "_ctx", None)
    # orangebox counts event frames of types it does not know (Betaflight's newer events) as invalid: not data lost
    unknown_events = sum("Unknown event type" in r.getMessage() for r in records)
    invalid = max(int(getattr(ctx, "invalid_frame_count", 0) or 0) - unknown_events, 0)
    want = [n for n in names if n == "time" or n.startswith(("setpoint[", "gyroADC[", "axisP[", "axisI[", "axisD[",
                                                                 "axisF["))]
    arr = np.array([[fr[col[n]] for n in want] for fr in frames], dtype=float)
    c = {n: arr[:, i] for i, n in enumerate(want)}
    t_raw = c["time"] * 1e-6
    t_origin = float(np.nanmin(t_raw))
    t = t_raw - t_origin
    warn_time_jumps(t, str(p), "frame")
    if not ended:
        warnings.warn(f"{p}: log #{log_index} is cut short (no end-of-log event): read {len(frames)} frames, "
                      f"{t.max():.3f} s", LogWarning, stacklevel=3)
    if invalid:
        warnings.warn(f"{p}: log #{log_index}: {invalid} corrupt or inconsistent frame(s) skipped", LogWarning,
                      stacklevel=3)
    scale = _float_bits(headers.get("gyro_scale", 0x3F800000))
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
    log.info.update({"log_index": int(log_index), "log_count": int(reader.log_count), "time_origin_s": t_origin,
                     "frames": len(frames)})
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
