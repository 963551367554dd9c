"""Open a flight log once, cut many experiments: :func:`open_log` and :class:`Log`.

Every reader turns its log into the same three loops per axis, each a setpoint stream and a measured stream:

- ``angle``: angle setpoint -> attitude angle (rad), the paper's plant with the inner rate loop closed;
  ``input`` is the rate setpoint (rad/s) where logged;
- ``rate``: rate setpoint -> body rate (rad/s), the rate loop closed; ``input`` is the rate controller's output;
- ``actuator``: rate controller output (PID sum, ``RATE.ROut``, ``actuator_controls_0`` or the torque setpoint;
  the firmware's own normalised unit) -> body rate (rad/s): the bare airframe, measured inside the closed loop.
  ``input`` is the rate setpoint (rad/s).

**Closed-loop bias of the actuator signal.** The controller output is computed from the measured rate, so it
is correlated with everything that disturbs the rate (gusts, vibration, sensor noise). A direct fit of
rate / output is biased towards the inverse of the controller, -1/K, at frequencies where those disturbances
dominate the excitation. The setpoint is the one signal independent of them: use it as an instrument, i.e.
estimate the two closed-loop responses setpoint -> output (``Experiment.input`` -> ``reference``) and setpoint ->
rate (``input`` -> ``output``) and take their ratio, G = T_yr / T_ur, or keep the direct fit to the band where the
coherence between setpoint and rate is high (strong stick or sweep excitation), where the bias is small.

Resampling: each cut is put on one uniform clock by linear interpolation between neighbouring samples (no
extrapolation: the grid spans the overlap of the streams); see :func:`quadhinf.io._common.to_experiment`.
"""

from __future__ import annotations

import hashlib
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

from quadhinf._validate import as_axis
from quadhinf.experiment import Experiment
from quadhinf.io._common import LogWarning, Stream, _bound, as_signal, read_bytes, to_experiment

FORMATS = ("dataflash", "ulog", "blackbox")
_LABEL = {"dataflash": "DataFlash log", "ulog": "ULog file", "blackbox": "blackbox log"}


@dataclass
class Loop:
    """One loop of one axis: setpoint ``ref`` -> measured ``out``, with the companion ``inp`` stream if logged."""

    ref: Stream
    out: Stream
    inp: Stream | None = None


@dataclass
class Log:
    """A parsed flight log. ``loops[(signal, axis)]`` holds the streams; ``params`` the logged parameters by
    their firmware names and raw values; ``firmware`` ``{"name", "version", ...}``; ``markers`` the logged
    system-identification windows as ``(t0, t1, axis or None)`` in s."""

    path: str
    format: str
    firmware: dict
    params: dict
    loops: dict = field(default_factory=dict)
    markers: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        import pathlib

        return pathlib.Path(self.path).stem

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals ('angle', 'rate', 'actuator') this log carries for at least one axis."""
        have = {s for s, _ in self.loops}
        return tuple(s for s in ("angle", "rate", "actuator") if s in have)

    def loop(self, axis: str, signal: str = "angle") -> Loop:
        """The raw streams of one loop (no resampling)."""
        axis, signal = as_axis(axis), as_signal(signal)
        try:
            return self.loops[(signal, axis)]
        except KeyError:
            have = ", ".join(self.signals) or "none"
            raise ValueError(f"signal={signal!r}: {self.format} log {self.path} holds no {signal} loop for "
                             f"{axis} (it carries: {have})") from None

    def experiment(self, axis: str, signal: str = "angle", *, t0: float | None = None, t1: float | None = None,
                   fs: float | None = None) -> Experiment:
        """One :class:`Experiment` of ``signal`` on ``axis`` over ``t0..t1`` (s, log clock), resampled at ``fs``
        (Hz; default the slower stream's median rate). ``meta`` carries ``firmware``, ``params``, the fields
        used and their units, the window and the gaps bridged."""
        lp = self.loop(axis, signal)
        axis, signal = as_axis(axis), as_signal(signal)
        t0, t1 = _bound("t0", t0), _bound("t1", t1)
        import pathlib

        p = pathlib.Path(self.path)
        window = "" if t0 is None and t1 is None else "@{}-{}s".format(
            *("" if v is None else f"{v:g}" for v in (t0, t1)))
        return to_experiment(
            lp.ref, lp.out, inp=lp.inp, axis=axis, t0=t0, t1=t1, fs=fs,
            source=f"{self.format} log {p.name} ({signal}, {axis})", name=f"{p.stem}-{signal}-{axis}{window}",
            meta={"path": self.path, "signal": signal, "format": self.format, "firmware": dict(self.firmware),
                  "params": dict(self.params), **self.info},
        )

    def __repr__(self) -> str:
        fw = f"{self.firmware.get('name', '?')} {self.firmware.get('version', '')}".strip()
        return (f"<Log {self.format} {self.name!r} {fw}: signals {', '.join(self.signals) or 'none'}, "
                f"{len(self.params)} params, {len(self.markers)} sysid marker(s)>")


# Parsed logs keyed by (sha256 of the file's bytes, log_index): a file rewritten in place (same size and
# mtime) is parsed anew, an identical copy elsewhere is not.
_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 8
_LOCK = threading.Lock()


def sniff(data: bytes) -> str | None:
    """The log format of ``data`` from its first bytes, or None."""
    if data[:7] == b"ULog\x01\x12\x35":
        return "ulog"
    if data[:2] == b"\xa3\x95":
        return "dataflash"
    if data[:2] == b"H " and b"Product:Blackbox" in data[:200]:
        return "blackbox"
    return None


def open_log(path, *, format: str | None = None, log_index: int | None = None) -> Log:
    """Parse a flight log once: PX4 ULog, ArduPilot DataFlash (.BIN) or Betaflight/INAV/Cleanflight blackbox.

    Parameters
    ----------
    path : str or path-like
        The log file. Its format is told from its first bytes, not its name.
    format : {"ulog", "dataflash", "blackbox"}, optional
        Insist on a format (a file of another format is a ValueError).
    log_index : int, optional
        Blackbox files only: which of the logs in the file (1-based, as Betaflight's tools count). Default: the
        only one, or the longest with a warning naming the others.

    Returns
    -------
    Log
        Cut experiments with ``Log.experiment(axis, signal=..., t0=..., t1=...)``.
    """
    if format is not None and format not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS} or None, got {format!r}")
    if log_index is not None and (isinstance(log_index, bool) or not isinstance(log_index, int)):
        raise TypeError(f"log_index must be an int or None, got {type(log_index).__name__}")
    p, data = read_bytes(path)
    kind = sniff(data)
    if kind is None:
        what = _LABEL.get(format, "ULog, DataFlash or blackbox log")
        if not data:
            raise ValueError(f"{p} is empty: not a readable {what}")
        raise ValueError(f"{p} is not a readable {what} (unrecognised first bytes {data[:8]!r})")
    if format is not None and kind != format:
        raise ValueError(f"{p} is a {kind} log, not {format}")
    if log_index is not None and kind != "blackbox":
        raise ValueError(f"log_index applies to blackbox files only; {p} is a {kind} log")
    key = (hashlib.sha256(data).hexdigest(), log_index, str(p.resolve()))
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
    if hit is not None:
        for msg in hit.info.get("parse_warnings", ()):
            warnings.warn(msg, LogWarning, stacklevel=2)
        return hit
    if kind == "dataflash":
        from quadhinf.io.dataflash import parse_log
    elif kind == "ulog":
        from quadhinf.io.ulog import parse_log
    else:
        from quadhinf.io.blackbox import parse_log
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = parse_log(p, data, log_index=log_index) if kind == "blackbox" else parse_log(p, data)
    log.info["sha256"] = key[0]
    log.info["parse_warnings"] = [str(w.message) for w in caught]
    for w in caught:
        warnings.warn(w.message, w.category if issubclass(w.category, Warning) else LogWarning, stacklevel=2)
    with _LOCK:
        _CACHE[key] = log
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return log

