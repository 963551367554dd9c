"""Step-response figures of merit (as MATLAB ``stepinfo``: relative to the final value)."""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from quadhinf._results import Record
from quadhinf._validate import as_1d_finite

__all__ = ["StepMetrics", "step_metrics"]


@dataclass(frozen=True, repr=False)
class StepMetrics(Record):
    """Figures of merit of a step response (MATLAB ``stepinfo``), readable as attributes or dict keys.

    ``overshoot`` percent; ``settling_time``, ``rise_time``, ``peak_time`` s; ``steady_state_error``, ``peak``
    and ``final_value`` in the output's unit. nan where the response has no such value.
    """

    overshoot: float
    settling_time: float
    rise_time: float
    steady_state_error: float
    peak: float
    peak_time: float
    final_value: float


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y crosses ``level`` upward (linear interpolation), nan if never."""
    above = np.nonzero(y >= level)[0]
    if above.size == 0:
        return float("nan")
    k = int(above[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - y0) / (y1 - y0))


def step_metrics(t, y, *, reference: float = 1.0, settling_band: float = 0.02) -> StepMetrics:
    """Overshoot, settling and rise times and steady-state error of a step response.

    ``t`` (s) and ``y`` are equal-length 1-D arrays with ``t`` strictly increasing; the response starts at
    ``y[0]`` and its final value is taken as ``y[-1]`` (simulate long enough). Returns a :class:`StepMetrics`
    (also a read-only mapping with these keys):

    - ``overshoot``: percent, 100 (max y - y_final) / |y_final - y[0]| (0 if the response never exceeds it),
    - ``settling_time``: s from ``t[0]`` until |y - y_final| stays within ``settling_band`` (2 %) of
      |y_final - y[0]|,
    - ``rise_time``: s from 10 % to 90 % of the way from ``y[0]`` to ``y_final``,
    - ``steady_state_error``: ``reference - y_final``,
    - ``peak``, ``peak_time``, ``final_value``.

    Figures that a flat response has no value for are nan.
    """
    t = as_1d_finite("t", t, min_len=2)
    y = as_1d_finite("y", y, min_len=2)
    if t.size != y.size:
        raise ValueError(f"t and y must have the same length, got {t.size} and {y.size}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if isinstance(reference, bool) or not isinstance(reference, numbers.Real) or not np.isfinite(reference):
        raise ValueError(f"reference must be a finite real number, got {reference!r}")
    if not (isinstance(settling_band, numbers.Real) and 0 < settling_band < 1):
        raise ValueError(f"settling_band must be a fraction in (0, 1), got {settling_band!r}")
    y0, yf = float(y[0]), float(y[-1])
    span = yf - y0
    out = {"final_value": yf, "steady_state_error": float(reference) - yf}
    # Work on the normalised response (0 -> 1) so negative steps behave like positive ones.
    if span == 0 or not np.isfinite(span):
        out.update(overshoot=float("nan"), settling_time=float("nan"), rise_time=float("nan"),
                   peak=float(np.max(np.abs(y))), peak_time=float(t[int(np.argmax(np.abs(y)))]))
        return StepMetrics(**out)
    yn = (y - y0) / span
    k = int(np.argmax(yn))
    out["peak"] = float(y[k])
    out["peak_time"] = float(t[k])
    out["overshoot"] = float(max(0.0, (yn[k] - 1.0) * 100.0))
    out["rise_time"] = _crossing(t, yn, 0.9) - _crossing(t, yn, 0.1)
    outside = np.nonzero(np.abs(yn - 1.0) > settling_band)[0]
    if outside.size == 0:
        out["settling_time"] = 0.0
    elif outside[-1] == yn.size - 1:
        out["settling_time"] = float("nan")  # never settles within the record
    else:
        j = int(outside[-1])
        e0, e1 = abs(yn[j] - 1.0), abs(yn[j + 1] - 1.0)
        frac = (e0 - settling_band) / (e0 - e1) if e0 != e1 else 1.0
        out["settling_time"] = float(t[j] + frac * (t[j + 1] - t[j]) - t[0])
    return StepMetrics(**out)
