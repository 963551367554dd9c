"""Shared by the log readers: path checks, resampling onto a uniform grid, segment selection."""

from __future__ import annotations

import os
import pathlib

import numpy as np

from quadhinf._validate import as_axis
from quadhinf.experiment import Experiment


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


def _bound(name: str, value) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number of seconds or None, got {type(value).__name__}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def to_experiment(
    t_ref: np.ndarray, ref: np.ndarray, t_out: np.ndarray, out: np.ndarray, *, axis: str, t0, t1,
    fs: float | None, source: str, name: str, meta: dict,
) -> Experiment:
    """Resample setpoint and angle (rad, times in s) onto one uniform grid over their overlap within
    [t0, t1] by linear interpolation, at ``fs`` (Hz) or the slower stream's median rate."""
    axis = as_axis(axis)
    t0, t1 = _bound("t0", t0), _bound("t1", t1)
    for nm, tt, yy in (("setpoint", t_ref, ref), ("attitude", t_out, out)):
        good = np.isfinite(tt) & np.isfinite(yy)
        if good.sum() < 2:
            raise ValueError(f"{source}: the {nm} stream has fewer than 2 finite samples")
    keep_r = np.isfinite(t_ref) & np.isfinite(ref)
    keep_o = np.isfinite(t_out) & np.isfinite(out)
    t_ref, ref, t_out, out = t_ref[keep_r], ref[keep_r], t_out[keep_o], out[keep_o]
    # logs occasionally repeat a timestamp: keep the first sample of each
    t_ref, i_r = np.unique(t_ref, return_index=True)
    t_out, i_o = np.unique(t_out, return_index=True)
    ref, out = ref[i_r], out[i_o]
    lo, hi = max(t_ref[0], t_out[0]), min(t_ref[-1], t_out[-1])
    if hi <= lo:
        raise ValueError(f"{source}: the setpoint and attitude streams do not overlap in time")
    if t0 is not None:
        if t0 >= hi:
            raise ValueError(f"t0 = {t0} s is outside the log's data ({lo:.3f}..{hi:.3f} s)")
        lo = max(lo, t0)
    if t1 is not None:
        if t1 <= lo:
            raise ValueError(f"t1 = {t1} s is outside the log's data or not after t0 ({lo:.3f}..{hi:.3f} s)")
        hi = min(hi, t1)
    if fs is None:
        fs = 1.0 / max(np.median(np.diff(t_ref)), np.median(np.diff(t_out)))
    else:
        fs = float(fs)
        if not np.isfinite(fs) or fs <= 0:
            raise ValueError(f"fs must be positive and finite, got {fs}")
    n = int(np.floor((hi - lo) * fs + 1e-9)) + 1
    if n < 64:
        raise ValueError(
            f"{source}: segment {lo:.3f}..{hi:.3f} s holds {n} samples at {fs:.4g} Hz; at least 64 are needed"
        )
    t = lo + np.arange(n) / fs
    r = np.interp(t, t_ref, ref)
    y = np.interp(t, t_out, out)
    meta = {"source": source, "fs_hz": fs, "segment": (float(lo), float(t[-1])), **meta}
    return Experiment(t, r, y, axis=axis, name=name, meta=meta)
