"""ArduPilot DataFlash (.BIN) logs of every era: a self-describing binary format read without pymavlink.

Each message is ``0xA3 0x95 <type>`` and a payload whose layout the log itself declares in FMT messages (type
128): a name (ATT, RATE, ...), a format string (one character per column) and the column names. ArduPilot 3.x
logs stamp ``TimeMS`` (ms, 32 bit), 3.3 and later ``TimeUS`` (us, 64 bit); both are read. Messages with an
instance column (4.x ``IMU`` with ``I``, marked ``#`` in FMTU) are split by instance; older logs name instances
``IMU2``, ``IMU3``.

The file is walked once in Rust (``quadcore::logscan``; message lengths come from the FMT table), then every
message type is decoded in one vectorised numpy step. Bytes that do not start a known message (corruption, a
zeroed block) are skipped to the next plausible header, and the log says how many were skipped; a last message
cut short is dropped with a warning saying how much was read.
"""

from __future__ import annotations

import re
import warnings

import numpy as np

from quadhinf.experiment import Experiment
from quadhinf.io._common import LogWarning, Stream, warn_time_jumps

FMT_TYPE = 128
FMT_LEN = 89  # 3 header + Type B, Length B, Name 4s, Format 16s, Columns 64s

# format character -> (numpy dtype, scale to the logged unit)
_TYPES = {
    "a": ("<i2", 1.0, 32), "b": ("i1", 1.0, 1), "B": ("u1", 1.0, 1), "h": ("<i2", 1.0, 1), "H": ("<u2", 1.0, 1),
    "i": ("<i4", 1.0, 1), "I": ("<u4", 1.0, 1), "f": ("<f4", 1.0, 1), "d": ("<f8", 1.0, 1), "n": ("S4", None, 1),
    "N": ("S16", None, 1), "Z": ("S64", None, 1), "c": ("<i2", 0.01, 1), "C": ("<u2", 0.01, 1),
    "e": ("<i4", 0.01, 1), "E": ("<u4", 0.01, 1), "L": ("<i4", 1e-7, 1), "M": ("u1", 1.0, 1), "q": ("<i8", 1.0, 1),
    "Q": ("<u8", 1.0, 1),
}
_INSTANCE_NAMES = ("I", "C", "Instance", "Inst")


def _text(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("ascii", errors="replace").strip()


class DataFlashFile:
    """The messages of one DataFlash log: ``formats[type] = (name, fmt, columns, length)`` and the byte offsets
    of every message by type; :meth:`table` decodes one message name into columns."""

    def __init__(self, data: bytes, source: str):
        self.data = data
        self.source = source
        self.formats: dict[int, tuple[str, str, list[str], int]] = {}
        self.by_name: dict[str, int] = {}
        self.skipped = 0
        self.skip_places = 0
        self.first_skip = None
        self.cut_short = None
        self._offsets: dict[int, np.ndarray] = {}
        self._tables: dict[str, dict] = {}
        self._walk()

    def _register_fmt(self, off: int) -> None:
        d = self.data
        typ, length = d[off + 3], d[off + 4]
        name = _text(d[off + 5:off + 9])
        fmt = _text(d[off + 9:off + 25])
        cols = [c for c in _text(d[off + 25:off + 89]).split(",") if c]
        if not name or length < 3:
            return
        self.formats[typ] = (name, fmt, cols, length)
        self.by_name[name] = typ

    def _walk(self) -> None:
        """One pass over the messages (in Rust: the walk is serial), then the offsets grouped by type."""
        from quadhinf import _core

        w = _core.dataflash_walk(self.data)
        offsets, types = np.asarray(w["offsets"], dtype=np.int64), np.asarray(w["types"])
        for off in offsets[types == FMT_TYPE]:  # in file order: a later FMT for a type overrides an earlier one
            self._register_fmt(int(off))
        order = np.argsort(types, kind="stable")
        bounds = np.flatnonzero(np.diff(types[order])) + 1
        for chunk in np.split(order, bounds) if order.size else []:
            self._offsets[int(types[chunk[0]])] = offsets[chunk]
        self.skipped, self.skip_places, self.first_skip = w["skipped"], w["skip_places"], w["first_skip"]
        if w["cut_short"] is not None:
            off, typ, length = w["cut_short"]
            name = "FMT" if typ == FMT_TYPE else self.formats.get(typ, ("?",))[0]
            self.cut_short = (off, len(self.data), name, length)

    def names(self) -> list[str]:
        return sorted(name for t, (name, *_rest) in self.formats.items() if len(self._offsets.get(t, ())))

    def table(self, name: str) -> dict[str, np.ndarray] | None:
        """Columns of every ``name`` message (numbers as float64 in the logged unit, text as str arrays), with
        ``time_s`` added from TimeUS or TimeMS; None if the log has no such message."""
        if name in self._tables:
            return self._tables[name]
        typ = self.by_name.get(name)
        offs = self._offsets.get(typ) if typ is not None else None
        if offs is None or len(offs) == 0:
            self._tables[name] = None
            return None
        _, fmt, cols, length = self.formats[typ]
        fields, scales = [], []
        for ch, col in zip(fmt, cols, strict=False):
            if ch not in _TYPES:
                raise ValueError(f"{self.source}: message {name} has an unknown format character {ch!r}")
            dt, scale, count = _TYPES[ch]
            fields.append((col, dt, (count,)) if count > 1 else (col, dt))
            scales.append(scale)
        dtype = np.dtype(fields)
        if dtype.itemsize != length - 3:
            warnings.warn(f"{self.source}: message {name} declares {length - 3} payload bytes but its format "
                          f"{fmt!r} takes {dtype.itemsize}; {name} is ignored", LogWarning, stacklevel=2)
            self._tables[name] = None
            return None
        buf = np.frombuffer(self.data, dtype=np.uint8)
        # every byte position as the start of a payload-sized row (a view, no copy), then the rows wanted
        rows = np.lib.stride_tricks.as_strided(buf, shape=(buf.size - dtype.itemsize + 1, dtype.itemsize),
                                               strides=(1, 1), writeable=False)
        rec = rows[np.asarray(offs, dtype=np.int64) + 3].view(dtype).reshape(-1)
        out: dict[str, np.ndarray] = {}
        for (col, *_), scale in zip(fields, scales, strict=True):
            v = rec[col]
            if scale is None:
                out[col] = np.array([_text(x) for x in v], dtype=object)
            elif v.ndim == 1:
                out[col] = v.astype(np.float64) * scale
            else:
                out[col] = v.astype(np.float64)
        if "TimeUS" in out:
            out["time_s"] = out["TimeUS"] * 1e-6
        elif "TimeMS" in out:
            out["time_s"] = out["TimeMS"] * 1e-3
        self._tables[name] = out
        return out

    def instance_column(self, name: str) -> str | None:
        """The instance column of message ``name``: marked '#' in its FMTU units, else a column named I/C."""
        typ = self.by_name.get(name)
        if typ is None:
            return None
        cols = self.formats[typ][2]
        fmtu = self.table("FMTU")
        if fmtu is not None and "FmtType" in fmtu and "UnitIds" in fmtu:
            hit = np.flatnonzero(fmtu["FmtType"] == typ)
            if hit.size:
                units = fmtu["UnitIds"][hit[-1]]
                for ch, col in zip(units, cols, strict=False):
                    if ch == "#":
                        return col
        for col in cols[1:2]:
            if col in _INSTANCE_NAMES:
                return col
        return None

    def instance(self, name: str, instance: int = 0) -> dict[str, np.ndarray] | None:
        """``table(name)`` restricted to one instance (4.x instance column, or the 3.x ``NAME2``-style names)."""
        tab = self.table(name)
        if tab is None:
            return self.table(f"{name}{instance + 1}") if instance > 0 else None
        col = self.instance_column(name)
        if col is None:
            return tab if instance == 0 else self.table(f"{name}{instance + 1}")
        keep = tab[col] == instance
        return {k: v[keep] for k, v in tab.items()}


def _first(tab: dict | None, *names: str) -> tuple[str, np.ndarray] | None:
    if tab is None:
        return None
    for nm in names:
        if nm in tab:
            return nm, tab[nm]
    return None


_AXIS = {"roll": ("R", "Roll", "RLL"), "pitch": ("P", "Pitch", "PIT")}
_DEG = np.pi / 180.0


def _loops(df: DataFlashFile) -> dict:
    from quadhinf.io.log import Loop

    loops = {}
    att, rate = df.table("ATT"), df.table("RATE")
    for axis in ("roll", "pitch"):
        a, full, pid = _AXIS[axis]
        rate_ref = rate_out = ctrl = None
        if rate is not None and "time_s" in rate:
            t = rate["time_s"]
            if f"{a}Des" in rate and a in rate:
                rate_ref = Stream.clean(t, rate[f"{a}Des"] * _DEG, f"RATE.{a}Des", "rad/s")
                rate_out = Stream.clean(t, rate[a] * _DEG, f"RATE.{a}", "rad/s")
            if f"{a}Out" in rate:
                ctrl = Stream.clean(t, rate[f"{a}Out"], f"RATE.{a}Out", "1 (normalised)")
        pidt = df.table(f"PID{a}")
        if pidt is not None and "time_s" in pidt:
            t = pidt["time_s"]
            if rate_ref is None:
                des = _first(pidt, "Tar", "Des")
                act = _first(pidt, "Act")
                if des is not None and act is not None:
                    rate_ref = Stream.clean(t, des[1] * _DEG, f"PID{a}.{des[0]}", "rad/s")
                    rate_out = Stream.clean(t, act[1] * _DEG, f"PID{a}.Act", "rad/s")
            if ctrl is None and all(k in pidt for k in ("P", "I", "D")):
                u = pidt["P"] + pidt["I"] + pidt["D"] + pidt.get("FF", 0.0)
                ctrl = Stream.clean(t, u, f"PID{a}.P+I+D+FF", "1 (normalised)")
        if rate_ref is not None:
            loops[("rate", axis)] = Loop(rate_ref, rate_out, ctrl)
        if ctrl is not None and rate_out is not None:
            loops[("actuator", axis)] = Loop(ctrl, rate_out, rate_ref)
        if att is not None and "time_s" in att:
            des = _first(att, f"Des{full}", f"{full}In")
            if des is not None and full in att:
                loops[("angle", axis)] = Loop(Stream.clean(att["time_s"], des[1] * _DEG, f"ATT.{des[0]}", "rad"),
                                              Stream.clean(att["time_s"], att[full] * _DEG, f"ATT.{full}", "rad"),
                                              rate_ref)
    return loops


# AP_SystemID axis numbers (ArduCopter mode_systemid.h): input, recover, rate and mixer injection per axis.
_SYSID_AXIS = {1: "roll", 4: "roll", 7: "roll", 10: "roll", 2: "pitch", 5: "pitch", 8: "pitch", 11: "pitch"}


def _markers(df: DataFlashFile, t_origin: float) -> list:
    """SystemID windows: each contiguous run of SIDD messages (gaps over 1 s split runs), with its axis from the
    latest SIDS (or SIDD's own Ax)."""
    sidd = df.table("SIDD")
    if sidd is None or "time_s" not in sidd or sidd["time_s"].size < 2:
        return []
    sids = df.table("SIDS")
    t = sidd["time_s"]
    breaks = np.flatnonzero(np.diff(t) > 1.0)
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, t.size - 1]
    out = []
    for s, e in zip(starts, ends, strict=True):
        ax = None
        if sids is not None and "Ax" in sids and "time_s" in sids:
            before = np.flatnonzero(sids["time_s"] <= t[s] + 1e-6)
            if before.size:
                ax = _SYSID_AXIS.get(int(sids["Ax"][before[-1]]))
        elif "Ax" in sidd:
            ax = _SYSID_AXIS.get(int(sidd["Ax"][s]))
        if e > s:
            out.append((float(t[s] - t_origin), float(t[e] - t_origin), ax))
    return out


_VERSION = re.compile(r"(ArduCopter|ArduPlane|ArduRover|ArduSub|APM:Copter|APM:Plane|APM:Rover|ArduHeli|Blimp|"
                      r"AntennaTracker)\s+V?(\d+\.\d+(?:\.\d+)?(?:[-\w.]*)?)\s*(?:\(([0-9a-fA-F]+)\))?")


def _firmware(df: DataFlashFile, params: dict) -> dict:
    fw: dict = {"name": "ArduPilot", "version": ""}
    msg = df.table("MSG")
    if msg is not None and "Message" in msg:
        for text in msg["Message"]:
            m = _VERSION.search(str(text))
            if m:
                fw["vehicle"] = m.group(1).replace("APM:", "Ardu")
                fw["version"] = m.group(2)
                if m.group(3):
                    fw["git_hash"] = m.group(3)
                break
        for text in msg["Message"]:
            if str(text).startswith("Frame:"):
                fw["frame"] = str(text).split(":", 1)[1].strip()
                break
    ver = df.table("VER")
    if ver is not None and not fw["version"] and all(k in ver for k in ("Maj", "Min", "Pat")):
        fw["version"] = f"{int(ver['Maj'][0])}.{int(ver['Min'][0])}.{int(ver['Pat'][0])}"
    if "SCHED_LOOP_RATE" in params:
        fw["loop_rate_hz"] = float(params["SCHED_LOOP_RATE"])
    elif fw["version"].startswith(("2.", "3.0", "3.1", "3.2")):
        fw["loop_rate_hz"] = 400.0  # the fixed fast loop of ArduCopter before SCHED_LOOP_RATE existed
    for key in ("INS_GYRO_FILTER", "ATC_RAT_RLL_FILT", "ATC_RAT_RLL_FLTD", "ATC_RAT_RLL_FLTT", "ATC_RAT_RLL_FLTE"):
        if key in params:
            fw.setdefault("filters", {})[key] = float(params[key])
    return fw


def _params(df: DataFlashFile, t_origin: float) -> tuple[dict, list]:
    """The first logged value of every parameter, and the later changes as (t, name, value)."""
    parm = df.table("PARM")
    params: dict = {}
    changes: list = []
    if parm is None or "Name" not in parm or "Value" not in parm:
        return params, changes
    times = parm.get("time_s", np.full(parm["Name"].size, np.nan))
    for name, value, t in zip(parm["Name"], parm["Value"], times, strict=True):
        v = float(str(np.float32(value)))  # the float32 as the firmware prints it: 0.135, not 0.13500000536
        if name not in params:
            params[name] = v
        elif v != params[name] and (not changes or changes[-1][1:] != (name, v)):
            changes.append((float(t - t_origin), str(name), v))
    return params, changes


def parse_log(p, data: bytes):
    """A :class:`quadhinf.io.log.Log` from the bytes of a DataFlash file ``p``."""
    from quadhinf.io.log import Log

    df = DataFlashFile(data, str(p))
    if df.cut_short is not None:
        off, n, name, length = df.cut_short
        warnings.warn(f"{p}: the log is cut short: its last message ({name}, {length} bytes) is incomplete at "
                      f"byte {off}; read {off} of {n} bytes ({100 * off / max(n, 1):.1f} %)", LogWarning,
                      stacklevel=3)
    if df.skipped:
        warnings.warn(f"{p}: skipped {df.skipped} bytes of unreadable data in {df.skip_places} place(s) (first at "
                      f"byte {df.first_skip}); the messages there are lost", LogWarning, stacklevel=3)
    if not df.formats:
        raise ValueError(f"{p}: no FMT messages: not a readable DataFlash log (corrupt or truncated header)")
    for name in ("ATT", "RATE"):
        tab = df.table(name)
        if tab is not None and "time_s" not in tab:
            raise ValueError(f"{p}: {name} messages carry no TimeUS or TimeMS column "
                             f"(columns: {', '.join(k for k in tab)})")
    loops = _loops(df)
    if not loops:
        raise ValueError(f"{p}: no ATT, RATE or PIDR/PIDP messages with setpoint and measurement in the DataFlash "
                         f"log (truncated, garbage or not logged); it holds {', '.join(df.names()[:30]) or 'none'}")
    # log clock: seconds since the first attitude-control message
    t_origin = min(lp.ref.t[0] for lp in loops.values())
    from quadhinf.io.log import Loop

    for k, lp in loops.items():
        loops[k] = Loop(*(None if s is None else Stream(s.t - t_origin, s.values, s.field, s.unit)
                          for s in (lp.ref, lp.out, lp.inp)))
    for name in ("ATT", "RATE"):
        tab = df.table(name)
        if tab is not None:
            warn_time_jumps(tab["time_s"] - t_origin, str(p), name)
    params, changes = _params(df, t_origin)
    log = Log(path=str(p), format="dataflash", firmware=_firmware(df, params), params=params, loops=loops,
              markers=_markers(df, t_origin))
    log.info.update({"time_origin_s": float(t_origin), "param_changes": changes,
                     "time_field": "TimeUS" if "TimeUS" in (df.table("ATT") or df.table("RATE") or {}) else "TimeMS"})
    return log


def read_dataflash(path, axis: str, *, t0: float | None = None, t1: float | None = None,
                   fs: float | None = None, signal: str = "angle") -> Experiment:
    """Read one axis of an ArduPilot DataFlash log (ArduPilot 3.x ``TimeMS`` and later ``TimeUS`` logs).

    Parameters
    ----------
    path : str or path-like
        The ``.BIN`` log.
    axis : {"roll", "pitch"}
    t0, t1 : float, optional
        Window (s on the log clock: seconds since the first attitude-control message).
    fs : float, optional
        Sample rate of the uniform grid (Hz); default the slower stream's median rate.
    signal : {"angle", "rate", "actuator"}
        ``angle``: ``ATT.DesRoll`` -> ``ATT.Roll`` (rad); ``rate``: ``RATE.RDes`` -> ``RATE.R`` (rad/s; PIDR
        ``Tar``/``Act`` when RATE is absent); ``actuator``: ``RATE.ROut`` (normalised) -> ``RATE.R`` (rad/s).

    Returns
    -------
    Experiment
        Resampled by linear interpolation; ``meta["params"]`` holds the logged parameters (``ATC_RAT_RLL_P``,
        ``RATE_RLL_P``, ...), ``meta["firmware"]`` name, version and loop rate.
    """
    from quadhinf.io.log import open_log

    return open_log(path, format="dataflash").experiment(axis, signal, t0=t0, t1=t1, fs=fs)
