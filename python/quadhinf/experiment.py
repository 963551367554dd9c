"""One flight record: reference angle in, measured angle out."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadhinf._validate import as_1d_finite, as_axis

# Relative tolerance on the spread of sample intervals; logs resampled onto a grid pass easily.
_UNIFORM_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class Experiment:
    """A flight record for one axis: ``reference`` (rad) -> ``output`` (rad) sampled at times ``t`` (s).

    ``input`` is the inner-loop command where it was logged. ``meta`` carries free-form provenance
    (simulator parameters, log file, segment).
    """

    t: np.ndarray
    reference: np.ndarray
    output: np.ndarray
    axis: str
    input: np.ndarray | None = None
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __init__(self, t, reference, output, *, axis, input=None, name: str = "", meta: dict | None = None):
        t = as_1d_finite("t", t, min_len=64, copy=True)
        reference = as_1d_finite("reference", reference, min_len=64, copy=True)
        output = as_1d_finite("output", output, min_len=64, copy=True)
        for nm, arr in (("reference", reference), ("output", output)):
            if arr.size != t.size:
                raise ValueError(f"{nm} has {arr.size} samples but t has {t.size}")
        if input is not None:
            input = as_1d_finite("input", input, min_len=64, copy=True)
            if input.size != t.size:
                raise ValueError(f"input has {input.size} samples but t has {t.size}")
        d = np.diff(t)
        if np.any(d <= 0):
            i = int(np.argmax(d <= 0))
            raise ValueError(f"t must be strictly increasing (t[{i + 1}] = {t[i + 1]} <= t[{i}] = {t[i]})")
        dt = (t[-1] - t[0]) / (t.size - 1)
        if np.max(np.abs(d - dt)) > _UNIFORM_RTOL * dt + 1e-12:
            raise ValueError(
                f"t must be uniformly sampled: intervals range {d.min():.6g}..{d.max():.6g} s "
                "(resample onto a uniform grid first)"
            )
        if not isinstance(name, str):
            raise TypeError(f"name must be a str, got {type(name).__name__}")
        if meta is not None and not isinstance(meta, dict):
            raise TypeError(f"meta must be a dict, got {type(meta).__name__}")
        # Own copies, read-only: the record cannot change under a fit, and the caller's arrays stay writable.
        for arr in (t, reference, output) + ((input,) if input is not None else ()):
            arr.flags.writeable = False
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "reference", reference)
        object.__setattr__(self, "output", output)
        object.__setattr__(self, "axis", as_axis(axis))
        object.__setattr__(self, "input", input)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "meta", dict(meta or {}))

    @property
    def dt(self) -> float:
        """Sample interval (s)."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def fs(self) -> float:
        """Sample rate (Hz)."""
        return 1.0 / self.dt

    @property
    def duration(self) -> float:
        """Record length (s): last minus first sample time."""
        return float(self.t[-1] - self.t[0])

    def __len__(self) -> int:
        return int(self.t.size)

    def segment(self, t0: float | None = None, t1: float | None = None) -> Experiment:
        """The part of the record with ``t0 <= t <= t1`` (s), as a new Experiment."""
        lo = -np.inf if t0 is None else float(t0)
        hi = np.inf if t1 is None else float(t1)
        if lo >= hi:
            raise ValueError(f"t0 ({t0}) must be less than t1 ({t1})")
        keep = (self.t >= lo) & (self.t <= hi)
        if keep.sum() < 64:
            raise ValueError(f"segment t0={t0}, t1={t1} keeps {int(keep.sum())} samples; at least 64 are needed")
        return Experiment(
            self.t[keep], self.reference[keep], self.output[keep], axis=self.axis,
            input=None if self.input is None else self.input[keep], name=self.name,
            meta={**self.meta, "segment": (lo, hi)},
        )

    def __repr__(self) -> str:
        amp = np.degrees(np.max(np.abs(self.reference)))
        label = f" {self.name!r}" if self.name else ""
        return (
            f"<Experiment{label} axis={self.axis} n={self.t.size} fs={self.fs:.4g} Hz "
            f"duration={self.duration:.4g} s |ref|max={amp:.3g} deg>"
        )
