"""Find the windows of a flight log worth identifying from: :func:`find_excitation`.

Where the firmware logged a system-identification run (ArduCopter's SystemID mode: ``SIDD`` messages, axis from
``SIDS``), its windows are returned. Otherwise the external setpoint of the chosen loop (the angle setpoint for
``signal="angle"``, the rate setpoint for ``"rate"`` and ``"actuator"``: the controller output is not an
excitation, it answers the disturbances) is scanned in windows of ``WINDOW_S``: a window is excited when the
setpoint's spread about its own straight-line trend (so slow ramps and offsets do not count) is at least
``K_NOISE`` times the setpoint's sample-to-sample noise and above an absolute floor (``FLOOR`` in rad or
rad/s: a bench log with a setpoint at rest has none). Excited windows closer than ``MERGE_S`` are joined;
spans shorter than ``MIN_SPAN_S`` are dropped.
"""

from __future__ import annotations

import os

import numpy as np

from quadhinf._validate import as_axis
from quadhinf.io._common import as_signal
from quadhinf.io.log import Log, open_log

WINDOW_S = 2.0
HOP_S = 0.5
K_NOISE = 5.0
FLOOR = {"angle": np.radians(2.0), "rate": np.radians(5.0)}
MERGE_S = 4.0
MIN_SPAN_S = 8.0
PAD_S = 1.0


def _activity(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Window start times and the spread (std about a fitted line) of ``x`` in each window."""
    fs = 1.0 / float(np.median(np.diff(t)))
    n = max(int(round(WINDOW_S * fs)), 8)
    hop = max(int(round(HOP_S * fs)), 1)
    grid = np.arange(t[0], t[-1], 1.0 / fs)
    if grid.size < n:
        return np.empty(0), np.empty(0)
    xs = np.interp(grid, t, x)
    starts = np.arange(0, grid.size - n + 1, hop)
    win = np.lib.stride_tricks.sliding_window_view(xs, n)[starts]
    k = np.arange(n) - (n - 1) / 2.0
    slope = win @ k / (k @ k)
    resid = win - win.mean(axis=1, keepdims=True) - slope[:, None] * k
    return grid[starts], resid.std(axis=1)


def find_excitation(path_or_log, axis: str, *, signal: str = "angle") -> list[tuple[float, float]]:
    """Windows ``(t0, t1)`` (s, the log's clock) where ``axis`` was excited, for ``Log.experiment``.

    Parameters
    ----------
    path_or_log : str, path-like or Log
        A flight log (any format :func:`open_log` reads) or an opened :class:`Log`.
    axis : {"roll", "pitch"}
    signal : {"angle", "rate", "actuator"}
        The loop to be identified; its external setpoint is what is scanned.

    Returns
    -------
    list of (float, float)
        SystemID windows where logged, otherwise the spans of broadband, stick or sweep content well above the
        log's background; empty when there is none (a bench log).
    """
    axis, signal = as_axis(axis), as_signal(signal)
    if isinstance(path_or_log, Log):
        log = path_or_log
    elif isinstance(path_or_log, (str, os.PathLike)):
        log = open_log(path_or_log)
    else:
        raise TypeError(f"path_or_log must be a path or a Log, got {type(path_or_log).__name__}")
    marked = [(float(a), float(b)) for a, b, ax in log.markers if ax in (axis, None) and b > a]
    if marked:
        return marked
    lp = log.loop(axis, signal)
    ref = lp.inp if signal == "actuator" else lp.ref
    if ref is None or ref.t.size < 16:
        return []
    starts, spread = _activity(ref.t, ref.values)
    if spread.size == 0:
        return []
    # the setpoint's own sample-to-sample noise (robust: the median absolute successive difference)
    d = np.diff(ref.values)
    noise = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(2.0)
    threshold = max(K_NOISE * noise, FLOOR["angle" if signal == "angle" else "rate"])
    active = spread >= threshold
    spans: list[list[float]] = []
    for t0 in starts[active]:
        t1 = t0 + WINDOW_S
        if spans and t0 - spans[-1][1] <= MERGE_S:
            spans[-1][1] = t1
        else:
            spans.append([t0, t1])
    lo, hi = float(ref.t[0]), float(ref.t[-1])
    out = []
    for a, b in spans:
        if b - a >= MIN_SPAN_S:
            out.append((max(lo, float(a) - PAD_S), min(hi, float(b) + PAD_S)))
    return out
