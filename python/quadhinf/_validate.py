"""Argument checks shared by the public functions: each error names the offending argument."""

from __future__ import annotations

import numbers

import numpy as np


def as_1d_finite(name: str, value, *, min_len: int = 1) -> np.ndarray:
    """Return ``value`` as a 1-D finite float64 array or raise naming ``name``."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be an array of numbers, not {type(value).__name__}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of real numbers ({exc})") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {arr.shape}")
    if arr.size < min_len:
        raise ValueError(f"{name} needs at least {min_len} samples, got {arr.size}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"{name} has a non-finite value (NaN or inf) at index {int(np.argmax(bad))}")
    return np.ascontiguousarray(arr)


def as_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite positive float or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, got {v}")
    return v


def as_real(name: str, value) -> float:
    """Return ``value`` as a float that is not NaN (infinities allowed: limits may be unbounded), or raise
    naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if v != v:
        raise ValueError(f"{name} must not be NaN")
    return v


def as_axis(axis) -> str:
    """Return the axis name ('roll' or 'pitch') or raise."""
    if not isinstance(axis, str):
        raise TypeError(f"axis must be 'roll' or 'pitch', got {type(axis).__name__}")
    a = axis.strip().lower()
    if a not in ("roll", "pitch"):
        raise ValueError(f"axis must be 'roll' or 'pitch', got {axis!r}")
    return a
