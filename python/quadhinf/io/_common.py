"""Shared by the log readers: path checks, gap detection, resampling onto a uniform grid, segment selection."""

from __future__ import annotations

import os
import pathlib
import warnings
from dataclasses import dataclass

import numpy as np

from quadhinf._validate import as_axis, as_finite
from quadhinf.experiment import Experiment

SIGNALS = ("angle", "rate", "actuator")
# The resampled record holds t, reference, output, input and np.interp's temporaries: about 6 float64 per sample.
_BYTES_PER_SAMPLE = 6 * 8
MAX_RECORD_BYTES = 1 << 30
# A sample interval this many times the stream's median is a gap in the log (dropped or lost data), not jitter.
GAP_FACTOR = 5.0


class LogWarning(UserWarning):
    """Data lost or doubtful in a flight log: gaps, time jumps, a file cut short, bytes skipped."""


def existing_file(path) -> pathlib.Path:
    """``path`` as a Path to an existing regular file (FileNotFoundError / TypeError otherwise)."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or path-like, got {type(path).__name__}")
    p = pathlib.Path(path)
    if not p.exists():
        raise FileNotFoundError(f"log file not found: {p}")
    if not p.is_file():
        raise ValueError(f"path is not a regular file: {p}")
    return p


def read_bytes(path) -> tuple[pathlib.Path, bytes]:
    """The whole content of the log file ``path``; a PermissionError says so (it is not a format problem)."""
    p = existing_file(path)
    try:
        return p, p.read_bytes()
    except PermissionError:
        raise PermissionError(f"cannot read {p}: permission denied") from None


def as_signal(signal) -> str:
    """``signal`` checked against 'angle', 'rate', 'actuator'."""
    if not isinstance(signal, str):
        raise TypeError(f"signal must be one of {SIGNALS}, got {type(signal).__name__}")
    s = signal.strip().lower()
    if s not in SIGNALS:
        raise ValueError(f"signal must be one of {SIGNALS}, got {signal!r}")
    return s


def _bound(name: str, value) -> float | None:
    """A window bound ``t0``/``t1`` (s, log time): None, or a finite number."""
    return None if value is None else as_finite(name, value)


@dataclass(frozen=True)
class Stream:
    """One logged channel: times ``t`` (s, log clock), ``values`` in SI units (rad, rad/s) or the firmware's own
    unit for controller outputs, the firmware ``field`` it came from and its ``unit``."""

    t: np.ndarray
    values: np.ndarray
    field: str
    unit: str

    @staticmethod
    def clean(t, values, field: str, unit: str) -> Stream:
        """Finite samples only, timestamps that break the sequence (a corrupted stamp) dropped with a warning,
        sorted by time, the first of each repeated timestamp kept."""
        t = np.asarray(t, dtype=float)
        v = np.asarray(values, dtype=float)
        keep = np.isfinite(t) & np.isfinite(v)
        t, v = t[keep], v[keep]
        odd = _stamp_outliers(t)
        if odd.any():
            shown = ", ".join(f"{x:.6g}" for x in t[odd][:3])
            warnings.warn(f"{field}: {int(odd.sum())} sample(s) with timestamps out of sequence dropped (t = {shown}"
                          f"{' ...' if odd.sum() > 3 else ''} s: corrupt data)", LogWarning, stacklevel=3)
            t, v = t[~odd], v[~odd]
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        t, first = np.unique(t, return_index=True)
        return Stream(t, v[first], field, unit)


def _stamp_outliers(t: np.ndarray) -> np.ndarray:
    """Samples whose timestamp is far from the median of its 5 neighbours in logging order: one corrupted stamp
    would otherwise stretch the record to its date (or open a false gap)."""
    if t.size < 5:
        return np.zeros(t.size, dtype=bool)
    d = np.diff(t)
    step = float(np.median(np.abs(d))) or 1e-3
    padded = np.pad(t, 2, mode="edge")
    med = np.median(np.lib.stride_tricks.sliding_window_view(padded, 5), axis=1)
    return np.abs(t - med) > max(1.0, 50.0 * step)


def gaps(t: np.ndarray, lo: float, hi: float) -> list[tuple[float, float]]:
    """Spans (s) within [lo, hi] where the stream ``t`` has an interval over GAP_FACTOR median intervals."""
    if t.size < 3:
        return []
    d = np.diff(t)
    med = float(np.median(d))
    big = np.flatnonzero(d > GAP_FACTOR * med)
    return [(float(t[i]), float(t[i + 1])) for i in big if t[i + 1] > lo and t[i] < hi]


def time_jumps(t_raw: np.ndarray) -> list[tuple[float, float]]:
    """(before, after) times (s) where a raw, unsorted timestamp sequence runs backwards."""
    t_raw = np.asarray(t_raw, dtype=float)
    t_raw = t_raw[np.isfinite(t_raw)]
    back = np.flatnonzero(np.diff(t_raw) < 0)
    return [(float(t_raw[i]), float(t_raw[i + 1])) for i in back]


def warn_time_jumps(t_raw: np.ndarray, source: str, what: str) -> None:
    jumps = time_jumps(t_raw)
    if jumps:
        shown = ", ".join(f"{a:.3f} -> {b:.3f} s" for a, b in jumps[:5])
        more = f" and {len(jumps) - 5} more" if len(jumps) > 5 else ""
        warnings.warn(f"{source}: the {what} timestamps run backwards {len(jumps)} time(s) ({shown}{more}); "
                      "samples were sorted by time", LogWarning, stacklevel=3)


def check_record_size(n: int, name: str = "fs") -> None:
    """Refuse a resampled record of ``n`` samples whose arrays would exceed MAX_RECORD_BYTES."""
    need = n * _BYTES_PER_SAMPLE
    if n > 0 and need > MAX_RECORD_BYTES:
        verb = "gives" if name == "fs" else "give"
        raise ValueError(f"{name} {verb} {n} samples, about {need / 2**30:.2f} GiB of arrays (limit "
                         f"{MAX_RECORD_BYTES / 2**30:.0f} GiB); lower {name} or select a shorter window with t0/t1")


def to_experiment(
    ref: Stream, out: Stream, *, axis: str, t0, t1, fs: float | None, source: str, name: str, meta: dict,
    inp: Stream | None = None,
) -> Experiment:
    """Resample ``ref`` -> ``out`` (and ``inp`` when given) onto one uniform grid over their overlap within
    [t0, t1] by linear interpolation between neighbouring samples, at ``fs`` (Hz) or the slower stream's median
    rate. Gaps longer than GAP_FACTOR sample intervals inside the window are named in a LogWarning (the
    interpolation bridges them with a straight line); a window that falls inside a gap is an error."""
    axis = as_axis(axis)
    t0, t1 = _bound("t0", t0), _bound("t1", t1)
    for nm, s in (("setpoint", ref), ("output", out)):
        if s.t.size < 2:
            raise ValueError(f"{source}: the {nm} stream {s.field} has fewer than 2 finite samples")
    lo, hi = max(ref.t[0], out.t[0]), min(ref.t[-1], out.t[-1])
    if hi <= lo:
        raise ValueError(f"{source}: the setpoint and output streams do not overlap in time")
    if t0 is not None:
        if t0 >= hi:
            raise ValueError(f"t0 = {t0} s is outside the log's data ({lo:.3f}..{hi:.3f} s)")
        lo = max(lo, t0)
    if t1 is not None:
        if t1 <= lo:
            raise ValueError(f"t1 = {t1} s is outside the log's data or not after t0 ({lo:.3f}..{hi:.3f} s)")
        hi = min(hi, t1)
    lost = []
    for s in (ref, out) + ((inp,) if inp is not None else ()):
        inside = int(np.count_nonzero((s.t >= lo) & (s.t <= hi)))
        if inside < 2:
            raise ValueError(f"{source}: the window {lo:.3f}..{hi:.3f} s holds {inside} sample(s) of {s.field} "
                             "(it falls in a gap of the log)")
        lost += [(a, b, s.field) for a, b in gaps(s.t, lo, hi)]
    if lost:
        shown = "; ".join(f"{a:.3f}..{b:.3f} s ({b - a:.3f} s, {f})" for a, b, f in lost[:6])
        more = f"; and {len(lost) - 6} more" if len(lost) > 6 else ""
        warnings.warn(f"{source}: {len(lost)} gap(s) in the data, bridged by linear interpolation: {shown}{more}",
                      LogWarning, stacklevel=3)
    fs_given = fs is not None
    if fs is None:
        fs = 1.0 / max(np.median(np.diff(ref.t)), np.median(np.diff(out.t)))
    else:
        if isinstance(fs, bool):
            raise TypeError("fs must be a number of Hz or None, got bool")
        try:
            fs = float(fs)
        except (TypeError, ValueError):
            raise TypeError(f"fs must be a number of Hz or None, got {type(fs).__name__}") from None
        if not np.isfinite(fs) or fs <= 0:
            raise ValueError(f"fs must be positive and finite, got {fs}")
    n = int(np.floor((hi - lo) * fs + 1e-9)) + 1
    check_record_size(n, "fs" if fs_given else "t0/t1")
    if n < 64:
        raise ValueError(
            f"{source}: segment {lo:.3f}..{hi:.3f} s holds {n} samples at {fs:.4g} Hz; at least 64 are needed"
        )
    t = lo + np.arange(n) / fs
    r = np.interp(t, ref.t, ref.values)
    y = np.interp(t, out.t, out.values)
    u = None if inp is None else np.interp(t, inp.t, inp.values)
    meta = {"source": source, "fs_hz": fs, "segment": (float(lo), float(t[-1])),
            "reference_field": ref.field, "reference_unit": ref.unit,
            "output_field": out.field, "output_unit": out.unit,
            **({"input_field": inp.field, "input_unit": inp.unit} if inp is not None else {}),
            "gaps": [(a, b) for a, b, _ in lost], **meta}
    return Experiment(t, r, y, axis=axis, input=u, name=name, meta=meta)
