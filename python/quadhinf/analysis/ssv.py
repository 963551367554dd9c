"""Mixed real/complex structured singular value (mu) bounds of a frequency stack of matrices.

``ssv(M, blocks)`` bounds ``mu(M) = 1 / min{sigma_max(Delta) : det(I - M Delta) = 0}`` over block-diagonal
``Delta`` with the blocks, in order along the diagonal:

- ``("real", k)``: a k-times repeated real scalar ``delta I_k``, ``delta`` in [-1, 1] (a parameter such as a gain);
- ``("complex", k)``: a full complex ``k x k`` block (``("complex", 1)`` is a complex scalar);
- ``("repeated_complex", k)``: a k-times repeated complex scalar ``delta I_k``.

A non-square full block (``p x q``) is posed as a ``max(p, q)`` square block on ``M`` padded with zero rows or
columns: padding does not change mu. The upper bound is the D-G scaling bound (Fan, Tits & Doyle 1991; Young,
Newlin & Doyle 1995), minimised per frequency in the compiled core; the lower bound is certified: it comes with a
structured ``Delta`` of norm ``1 / lower`` that makes ``I - M Delta`` singular (mixed power iteration, Young &
Doyle). Frequencies are processed in parallel.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadhinf import _core

__all__ = ["SsvResult", "ssv", "parse_blocks"]

_KINDS = ("real", "complex", "repeated_complex")


@dataclass(frozen=True)
class SsvResult:
    """Bounds of mixed mu per frequency and the certificates behind them.

    Attributes
    ----------
    upper, lower:
        Upper and lower bounds of mu, shape (n_freq,).
    perturbation:
        Destabilising structured ``Delta`` per frequency, shape (n_freq, n, n): ``sigma_max = 1 / lower`` and
        ``det(I - M Delta) = 0`` (zero where ``lower`` is 0).
    d, g:
        Scalings of the upper bound, shape (n_freq, n, n): ``M^H D M + j (G M - M^H G) <= upper^2 D``.
    """

    upper: np.ndarray
    lower: np.ndarray
    perturbation: np.ndarray
    d: np.ndarray
    g: np.ndarray

    @property
    def gap(self) -> np.ndarray:
        """Relative gap ``1 - lower / upper`` per frequency (0 where both are 0)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.upper > 0, 1.0 - self.lower / self.upper, 0.0)


def parse_blocks(blocks) -> list[tuple[str, int]]:
    """Validated ``[(kind, size), ...]`` (see the module docs); ValueError/TypeError naming ``blocks``."""
    if isinstance(blocks, (str, bytes)) or not isinstance(blocks, Sequence):
        raise TypeError(f"blocks must be a list of (kind, size) tuples, got {type(blocks).__name__}")
    if len(blocks) == 0:
        raise ValueError("blocks must hold at least one (kind, size) tuple")
    out = []
    for i, blk in enumerate(blocks):
        if isinstance(blk, (str, bytes)) or not isinstance(blk, Sequence) or len(blk) != 2:
            raise ValueError(f"blocks[{i}] must be a (kind, size) tuple, got {blk!r}")
        kind, size = blk
        if kind not in _KINDS:
            raise ValueError(f"blocks[{i}]: kind must be one of {', '.join(map(repr, _KINDS))}, got {kind!r}")
        if isinstance(size, bool) or not isinstance(size, numbers.Integral) or size < 1:
            raise ValueError(f"blocks[{i}]: size must be an integer >= 1, got {size!r}")
        out.append((str(kind), int(size)))
    return out


def ssv(M, blocks, *, full_output: bool = False):
    """Mixed real/complex mu upper and lower bounds of ``M`` for the block structure ``blocks``.

    Parameters
    ----------
    M:
        Complex matrices, shape (n_freq, n, n) (one per frequency); a single (n, n) matrix is taken as
        n_freq = 1.
    blocks:
        ``[(kind, size), ...]`` with kind ``"real"`` (repeated real scalar), ``"complex"`` (full complex block)
        or ``"repeated_complex"``; the sizes add up to n.
    full_output:
        Return an :class:`SsvResult` (bounds, destabilising perturbations, scalings) instead of the tuple.

    Returns
    -------
    (upper, lower):
        float arrays of shape (n_freq,), ``lower <= mu <= upper <= sigma_max(M)``.
    """
    spec = parse_blocks(blocks)
    arr = np.asarray(M)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number)):
        raise TypeError(f"M must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] != arr.shape[2]:
        raise ValueError(f"M must have shape (n_freq, n, n), got {np.shape(M)}")
    n = sum(size for _, size in spec)
    if arr.shape[1] != n:
        raise ValueError(f"M is {arr.shape[1]}x{arr.shape[2]} per frequency but the blocks add up to {n}x{n}")
    if arr.shape[0] == 0:
        raise ValueError("M must hold at least one frequency")
    arr = np.ascontiguousarray(arr, dtype=np.complex128)
    if not np.all(np.isfinite(arr)):
        k = int(np.argmax(~np.all(np.isfinite(arr), axis=(1, 2))))
        raise ValueError(f"M has non-finite entries at frequency index {k}")
    r = _core.ssv(arr, spec)
    if not full_output:
        return r["upper"], r["lower"]
    return SsvResult(upper=r["upper"], lower=r["lower"], perturbation=r["delta"], d=r["d"], g=r["g"])
