"""H-infinity norm through the compiled core (Hamiltonian two-step algorithm), and a dense-sweep cross-check."""

from __future__ import annotations

import math

import numpy as np

from quadhinf import _core
from quadhinf._lti import as_ss, matrices, sample_time


def hinfnorm(sys, *, tol: float = 1e-10, return_frequency: bool = False, linf: bool = False):
    """H-inf norm of a continuous or discrete linear model (python-control TF/SS or a number).

    Computed in Rust by the Boyd-Balakrishnan / Bruinsma-Steinbuch two-step algorithm to relative accuracy
    ``tol``. An unstable model has no H-inf norm: ``inf`` is returned, unless ``linf=True`` asks for the
    L-inf norm (peak gain along the imaginary axis / unit circle; still ``inf`` with poles on it).
    With ``return_frequency=True`` returns ``(norm, omega_peak)``, omega in rad/s (``inf`` when the peak is
    the feed-through of a continuous model).
    """
    ss = as_ss("sys", sys, siso=False)
    dt = sample_time("sys", ss)
    if not (isinstance(tol, float | int) and 0 < tol < 0.1):
        raise ValueError(f"tol must be in (0, 0.1), got {tol!r}")
    A, B, C, D = matrices(ss)
    norm, omega, stable = _core.hinfnorm((A, B, C, D), dt if dt > 0 else None, float(tol))
    if not stable and not linf:
        norm = math.inf
    return (norm, omega) if return_frequency else norm


def sweep_peak(sys, omega=None, *, refine: bool = True) -> tuple[float, float]:
    """Peak gain of a SISO model over a frequency grid (rad/s): ``(max |G(jw)|, w at the max)``.

    The brute-force check of :func:`hinfnorm`: a dense log grid by default (1e-4..1e6 rad/s, up to Nyquist for
    discrete models); ``refine`` then re-samples finely between the neighbours of the best grid point.
    """
    ss = as_ss("sys", sys)
    dt = sample_time("sys", ss)
    if omega is None:
        top = math.pi / dt if dt > 0 else 1e6
        omega = np.logspace(-4, math.log10(top), 4000)
    omega = np.sort(np.asarray(omega, dtype=float))
    A, B, C, D = matrices(ss)
    mag = np.abs(_freqresp(A, B, C, D, omega, dt))
    i = int(np.argmax(mag))
    best, w_best = float(mag[i]), float(omega[i])
    if refine and omega.size > 2:
        lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, omega.size - 1)]
        for _ in range(3):
            grid = np.linspace(lo, hi, 201)
            m = np.abs(_freqresp(A, B, C, D, grid, dt))
            j = int(np.argmax(m))
            if m[j] > best:
                best, w_best = float(m[j]), float(grid[j])
            lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    return best, w_best


def _freqresp(A, B, C, D, omega, dt) -> np.ndarray:
    """SISO frequency response from the state-space matrices via an eigen-decomposition-free solve per point."""
    s = np.exp(1j * omega * dt) if dt > 0 else 1j * omega
    n = A.shape[0]
    if n == 0:
        return np.full(omega.shape, D[0, 0], dtype=complex)
    # Hessenberg form makes each solve cheap and accurate
    from scipy.linalg import hessenberg

    H, Q = hessenberg(A, calc_q=True)
    b = Q.T @ B[:, 0]
    c = C[0] @ Q
    eye = np.eye(n)
    out = np.empty(omega.shape, dtype=complex)
    for k, sk in enumerate(s):
        out[k] = c @ np.linalg.solve(sk * eye - H, b) + D[0, 0]
    return out
