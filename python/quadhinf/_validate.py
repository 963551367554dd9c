"""Argument checks shared by the public functions: each error names the offending argument."""

from __future__ import annotations

import math
import numbers
import os

import numpy as np


def as_1d_finite(name: str, value, *, min_len: int = 1, copy: bool = False) -> np.ndarray:
    """Return ``value`` as a 1-D finite float64 array or raise naming ``name``.

    Complex input is refused (casting would drop the imaginary part). ``copy=True`` always returns a new array,
    never a view of the caller's.
    """
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be an array of numbers, not {type(value).__name__}")
    try:
        raw = np.asarray(value)
        complex_ = np.iscomplexobj(raw)
        arr = None if complex_ else raw.astype(np.float64, copy=copy)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of real numbers ({exc})") from None
    if complex_:
        raise TypeError(f"{name} must be real, got complex values (dtype {raw.dtype}); pass .real explicitly")
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {arr.shape}")
    if arr.size < min_len:
        raise ValueError(f"{name} needs at least {min_len} samples, got {arr.size}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"{name} has a non-finite value (NaN or inf) at index {int(np.argmax(bad))}")
    return np.ascontiguousarray(arr)


def as_samples(name: str, value, n: int | None = None) -> np.ndarray:
    """``value`` as a finite 1-D float64 array of samples; with ``n``, a scalar is held for ``n`` samples and an
    array must have ``n`` (one per step)."""
    if n is not None and np.ndim(value) == 0 and not isinstance(value, (str, bytes)):
        value = np.full(n, as_real(name, value))
    arr = as_1d_finite(name, value, min_len=0)
    if n is not None and arr.size != n:
        raise ValueError(f"{name} must be a scalar or an array of {n} samples (one per step), got {arr.size}")
    return arr


def as_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite positive float or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, got {v}")
    return v


def as_finite(name: str, value) -> float:
    """Return ``value`` as a finite float, or raise naming ``name`` (TypeError: not a real number; ValueError:
    NaN or infinite)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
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


def as_int(name: str, value, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as a Python int in [minimum, maximum] or raise naming ``name`` (no silent truncation of
    1.9 to 1, no OverflowError from a later C conversion)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise TypeError(f"{name} must be an integer, got {value!r}")
        if not float(value).is_integer():
            raise ValueError(f"{name} must be a whole number, got {value!r}")
        value = int(value)
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {v}")
    return v


def as_seed(value, name: str = "seed") -> int:
    """A random seed: an integer in [0, 2**64)."""
    return as_int(name, value, minimum=0, maximum=2**64 - 1)


def as_pair(name: str, value) -> tuple[float, float]:
    """A pair of finite reals (e.g. a frequency range) or raise naming ``name``."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be a pair of numbers, got {value!r}")
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    out = []
    for i, v in enumerate((lo, hi)):
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(float(v)):
            raise ValueError(f"{name}[{i}] must be a finite real number, got {v!r}")
        out.append(float(v))
    return out[0], out[1]


# ------------------------------------------------------------------------------------------------- memory budget

def memory_budget() -> int:
    """Bytes a single allocation may take: the memory the system has available (``MemAvailable``), capped by
    what the address-space limit (``RLIMIT_AS``) leaves this process."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 1 << 62
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            used = 0
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("VmSize:"):
                        used = int(line.split()[1]) * 1024
                        break
            avail = min(avail, max(0, soft - used))
    except (ImportError, OSError, ValueError):
        pass
    return int(avail)


def _bytes(n: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def require_memory(name: str, value, nbytes: float, what: str) -> None:
    """Raise a ValueError naming ``name`` when ``nbytes`` (the memory ``what`` needs for ``name=value``) exceeds
    :func:`memory_budget`; called before anything of that size is allocated."""
    budget = memory_budget()
    if not np.isfinite(nbytes) or nbytes > budget:
        raise ValueError(f"{name}={value!r} needs {_bytes(nbytes)} ({nbytes:.4g} bytes) for {what}, more than "
                         f"the {_bytes(budget)} available")
