"""Conversions and checks of linear models shared by ``analysis`` and ``design`` (python-control in and out)."""

from __future__ import annotations

import numbers

import control as ct
import numpy as np

LTI = (ct.TransferFunction, ct.StateSpace)


def is_discrete(sys) -> bool:
    """True for a model with a numeric sample time > 0."""
    dt = getattr(sys, "dt", 0)
    return dt is not None and dt is not True and dt != 0


def sample_time(name: str, sys) -> float:
    """0.0 for continuous models, the sample time (s) of discrete ones; unspecified (True) is refused."""
    dt = getattr(sys, "dt", 0)
    if dt is None or dt == 0 or dt is False:
        return 0.0
    if dt is True:
        raise ValueError(f"{name} is discrete with an unspecified sample time (dt=True); give it a number")
    return float(dt)


def as_ss(name: str, sys, *, siso: bool = True) -> ct.StateSpace:
    """A python-control StateSpace from a StateSpace, TransferFunction or real number; errors name ``name``."""
    if isinstance(sys, bool):
        raise TypeError(f"{name} must be a transfer function, state-space model or number, not bool")
    if isinstance(sys, numbers.Real):
        if not np.isfinite(float(sys)):
            raise ValueError(f"{name} must be finite, got {sys}")
        return ct.ss([], [], [], [[float(sys)]])
    if not isinstance(sys, LTI):
        raise TypeError(
            f"{name} must be a control.TransferFunction, control.StateSpace or number, got {type(sys).__name__}"
        )
    if siso and (sys.ninputs != 1 or sys.noutputs != 1):
        raise ValueError(f"{name} must be single-input single-output, got {sys.noutputs}x{sys.ninputs}")
    if isinstance(sys, ct.TransferFunction):
        num = np.atleast_1d(np.squeeze(sys.num[0][0]))
        den = np.atleast_1d(np.squeeze(sys.den[0][0]))
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError(f"{name} has non-finite coefficients")
        if np.all(num == 0):
            return ct.ss([], [], [], [[0.0]], dt=sys.dt)
        num = np.trim_zeros(num, "f")
        den = np.trim_zeros(den, "f")
        if len(num) > len(den):
            raise ValueError(
                f"{name} is improper (numerator degree {len(num) - 1} > denominator degree {len(den) - 1}); "
                "add fast poles to make it proper"
            )
        return balanced_realization(ct.ss(ct.tf(num, den, dt=sys.dt)))
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    for mname, m in zip("ABCD", (A, B, C, D), strict=True):
        if not np.all(np.isfinite(m)):
            raise ValueError(f"{name}.{mname} has a non-finite entry")
    return sys


def balanced_realization(sys: ct.StateSpace) -> ct.StateSpace:
    """The same model after a diagonal similarity that balances A (scipy ``matrix_balance``, powers of 2).

    The companion form python-control builds from a transfer function with poles from 1e-3 to 2e4 rad/s has
    entries spanning 20 decades; balancing makes later solves (Tustin, Riccati, eigenvalues) accurate.
    """
    from scipy.linalg import matrix_balance

    A, B, C, D = matrices(sys)
    if A.size == 0:
        return sys
    _, (scale, _) = matrix_balance(A, permute=False, separate=True)
    return ct.ss(A * scale[None, :] / scale[:, None], B / scale[:, None], C * scale[None, :], D, dt=sys.dt)


def matrices(sys: ct.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) as 2-D float64 arrays, with the right empty shapes for a static gain."""
    n = sys.nstates
    A = np.asarray(sys.A, dtype=float).reshape(n, n)
    B = np.asarray(sys.B, dtype=float).reshape(n, sys.ninputs)
    C = np.asarray(sys.C, dtype=float).reshape(sys.noutputs, n)
    D = np.asarray(sys.D, dtype=float).reshape(sys.noutputs, sys.ninputs)
    return A, B, C, D


def poles(sys) -> np.ndarray:
    """Poles of a model (eigenvalues of A for a state-space one)."""
    if isinstance(sys, ct.StateSpace):
        A = matrices(sys)[0]
        return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)
    return np.asarray(sys.poles(), dtype=complex)


def is_stable(sys, *, margin: float = 0.0) -> bool:
    """All poles strictly in the open left half plane (continuous) or unit disc (discrete)."""
    p = poles(sys)
    if p.size == 0:
        return True
    if is_discrete(sys):
        return bool(np.all(np.abs(p) < 1.0 - margin))
    return bool(np.all(p.real < -margin))


def freqresp(sys, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response of a SISO model at ``omega`` (rad/s), as a 1-D array."""
    omega = np.asarray(omega, dtype=float)
    return np.asarray(sys(1j * omega if not is_discrete(sys) else np.exp(1j * omega * sys.dt))).reshape(-1)
