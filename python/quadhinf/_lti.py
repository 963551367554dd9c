"""The one model-conversion module: python-control models (and plain numbers) in, checked matrices out.

Every module that accepts a model goes through here, so "is it discrete?", "is it SISO?", "are its coefficients
finite?" are answered one way. Raw coefficients are checked *before* any python-control or SLICOT call: a NaN or
an overflowing coefficient can make ``control.ss()`` loop for minutes.
"""

from __future__ import annotations

import math
import numbers
import threading
from collections import OrderedDict
from typing import NamedTuple

import control as ct
import numpy as np

LTI = (ct.TransferFunction, ct.StateSpace)


def is_discrete(sys) -> bool:
    """True for a model with a sample time: a number > 0, or ``True`` (discrete, unspecified)."""
    dt = getattr(sys, "dt", 0)
    return dt is not None and dt is not False and dt != 0


class SisoArrays(NamedTuple):
    """A SISO state-space model as float64 arrays: ``a`` (n, n), ``b`` (n,), ``c`` (n,), scalar ``d``, and ``dt``
    (0.0 continuous, the sample time in s when discrete)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float
    dt: float


def sample_time(name: str, sys) -> float:
    """0.0 for continuous models, the sample time (s) of discrete ones; unspecified (True) is refused."""
    dt = getattr(sys, "dt", 0)
    if dt is None or dt == 0 or dt is False:
        return 0.0
    if dt is True:
        raise ValueError(f"{name} is discrete with an unspecified sample time (dt=True); give it a number")
    return float(dt)


def _check_time(name: str, sys, time: str | None) -> None:
    if time is None:
        return
    if time == "continuous" and is_discrete(sys):
        raise ValueError(f"{name} must be continuous-time (dt = 0), got dt={sys.dt!r}")
    if time == "discrete":
        if not is_discrete(sys):
            raise ValueError(f"{name} must be discrete with a sample time (dt > 0), got dt={getattr(sys, 'dt', 0)!r}; "
                             "discretise it first, e.g. quadhinf.design.discretize(K, dt=1e-3)")
        sample_time(name, sys)


def check_coefficients(name: str, sys) -> None:
    """Raise ``ValueError`` naming ``name`` when a TransferFunction's or StateSpace's raw coefficients are not
    finite float64 numbers, or a transfer function's are not representable once normalised (python-control and
    SLICOT divide by the leading denominator coefficient: 1e300 / 1e-300 overflows, a zero denominator has none).
    Checked before python-control sees them."""
    if isinstance(sys, ct.TransferFunction):
        parts = [("numerator", c) for row in sys.num for c in row]
        parts += [("denominator", c) for row in sys.den for c in row]
    else:
        parts = list(zip("ABCD", (sys.A, sys.B, sys.C, sys.D), strict=True))
    for part, coeffs in parts:
        arr = np.asarray(coeffs)
        if np.iscomplexobj(arr):
            raise TypeError(f"{name} has complex {part} coefficients; quadhinf models are real")
        with np.errstate(over="ignore", invalid="ignore"):
            vals = arr.astype(float)
        if not np.all(np.isfinite(vals)):
            raise ValueError(f"{name} has a non-finite {part} coefficient ({vals[~np.isfinite(vals)].flat[0]})")
    if isinstance(sys, ct.TransferFunction):
        for i, (nrow, drow) in enumerate(zip(sys.num, sys.den, strict=True)):
            for j, (num, den) in enumerate(zip(nrow, drow, strict=True)):
                where = name if sys.noutputs == sys.ninputs == 1 else f"{name}[{i}, {j}]"
                den = np.atleast_1d(np.asarray(den, dtype=float))
                nz = np.flatnonzero(den)
                if nz.size == 0:
                    raise ValueError(f"{where} has a zero denominator")
                with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                    scaled = np.concatenate([np.atleast_1d(np.asarray(num, dtype=float)), den]) / den[nz[0]]
                if not np.all(np.isfinite(scaled)):
                    raise ValueError(f"{where}'s coefficients are not representable in float64 once divided by the "
                                     f"leading denominator coefficient {den[nz[0]]:g}: rescale the model")


def checked_delay(name: str, d) -> float:
    """``d`` as an input delay (s): a ValueError naming ``name`` (the model it belongs to) unless it is a finite
    real >= 0."""
    if isinstance(d, bool) or not (isinstance(d, numbers.Real) and math.isfinite(d) and d >= 0):
        raise ValueError(f"{name}.io_delay must be a finite delay >= 0 (s), got {d!r}")
    return float(d)


def io_delay(name: str, sys) -> float:
    """The input delay (s) ``sys`` carries as its ``io_delay`` attribute (0 without one; the identified models of
    ``FitTable.best`` carry it), checked (:func:`checked_delay`)."""
    return checked_delay(name, getattr(sys, "io_delay", 0.0) or 0.0)


def rational_part(sys):
    """``sys`` without its input delay: a TransferFunction copy without ``io_delay``, or ``sys`` itself when it
    has none."""
    if not getattr(sys, "io_delay", 0.0):
        return sys
    return ct.tf(sys.num, sys.den)


def as_ss(name: str, sys, *, siso: bool = True, time: str | None = None, balance: bool = True,
          delay: str = "error") -> ct.StateSpace:
    """A python-control StateSpace from a StateSpace, TransferFunction or real number; errors name ``name``.

    ``time="continuous"`` or ``"discrete"`` also requires that time base (a number is a static gain in any).
    A transfer function's realisation is balanced (:func:`balanced_realization`) unless ``balance=False``.
    A model with an input delay (``io_delay`` > 0) is a ValueError (a state space cannot hold it, and dropping
    it silently would design or simulate another plant) unless ``delay="separate"``: the caller accounts for
    the delay itself (:func:`io_delay`).
    """
    if delay not in ("error", "separate"):
        raise ValueError(f"delay must be 'error' or 'separate', got {delay!r}")
    d = io_delay(name, sys)
    if d > 0 and delay == "error":
        raise ValueError(
            f"{name} has an input delay (io_delay = {d:.6g} s) that a state-space model cannot hold: fold it in "
            f"as a rational approximation (FitTable.best(pade=N), control.pade), or take the rational part "
            f"(control.tf({name}.num, {name}.den)) and cover the delay in the uncertainty (uncertainty.cover "
            f"compares the identified models with their delays)"
        )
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
        raise ValueError(f"{name} must be SISO (single-input single-output), got {sys.noutputs}x{sys.ninputs}")
    check_coefficients(name, sys)
    _check_time(name, sys, time)
    if isinstance(sys, ct.TransferFunction) and not siso:
        return ct.ss(sys)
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
                f"{name} must be proper: it is improper (numerator degree {len(num) - 1} > denominator degree "
                f"{len(den) - 1}); add fast poles to make it proper"
            )
        return _realise(num, den, sys.dt, balance)
    return sys


#: Realisations of transfer functions already converted (the designs convert the same weights and plants many
#: times; python-control's conversion is ~2 ms each), by (num, den, dt, balance). Bounded, least recently used
#: first out; each caller gets its own StateSpace with copies of the matrices.
_REALISATIONS: OrderedDict = OrderedDict()
_REALISATIONS_MAX = 512
_REALISATIONS_LOCK = threading.Lock()


def _realise(num: np.ndarray, den: np.ndarray, dt, balance: bool) -> ct.StateSpace:
    key = (num.astype(float).tobytes(), den.astype(float).tobytes(), dt, bool(balance))
    with _REALISATIONS_LOCK:
        hit = _REALISATIONS.get(key)
        if hit is not None:
            _REALISATIONS.move_to_end(key)
    if hit is None:
        realised = ct.ss(ct.tf(num, den, dt=dt))
        if balance:
            realised = balanced_realization(realised)
        hit = tuple(np.array(m, dtype=float, copy=True) for m in matrices(realised)) + (realised.dt,)
        with _REALISATIONS_LOCK:
            _REALISATIONS[key] = hit
            while len(_REALISATIONS) > _REALISATIONS_MAX:
                _REALISATIONS.popitem(last=False)
    A, B, C, D, sys_dt = hit
    return ct.ss(A.copy(), B.copy(), C.copy(), D.copy(), dt=sys_dt)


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
    """Complex frequency response of a SISO model at ``omega`` (rad/s), as a 1-D array, with the model's input
    delay ``io_delay`` (s) if it has one (as MATLAB's ``freqresp`` honours ``IODelay``; identified models carry
    it, python-control's own drop it), so an identified model's phase is the one compared with data."""
    omega = np.asarray(omega, dtype=float)
    resp = np.asarray(sys(1j * omega if not is_discrete(sys) else np.exp(1j * omega * sys.dt)),
                      dtype=complex).reshape(-1)
    delay = float(getattr(sys, "io_delay", 0.0) or 0.0)
    return resp * np.exp(-1j * omega * delay) if delay else resp


def siso_arrays(name: str, sys, *, time: str | None = None, balance: bool = False) -> SisoArrays:
    """The checked arrays of a SISO model (TransferFunction, StateSpace or real number), see :class:`SisoArrays`.

    A transfer function is realised by python-control, balanced when ``balance`` (as :func:`as_ss` does).
    """
    ss = as_ss(name, sys, time=time, balance=balance)
    A, B, C, D = matrices(ss)
    dt = 0.0 if isinstance(sys, numbers.Real) else sample_time(name, ss)
    return SisoArrays(np.ascontiguousarray(A), np.ascontiguousarray(B[:, 0]), np.ascontiguousarray(C[0]),
                      float(D[0, 0]), dt)


def siso_ss(name: str, sys) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, float], float | None]:
    """``((a, b, c, d), dt)`` of a SISO model for the compiled core, ``dt`` None for a static gain (compatible with
    any time base), 0 for continuous time; a dynamic model with ``dt=None`` is taken as continuous."""
    arr = siso_arrays(name, sys)
    dt = None if arr.a.shape[0] == 0 else arr.dt
    return (arr.a, arr.b, arr.c, arr.d), dt


def common_dt(dts: dict[str, float | None]) -> float | None:
    """The shared sample time of the models (None: continuous), or ValueError naming the mismatch."""
    known = {k: v for k, v in dts.items() if v is not None}
    values = set(known.values())
    if len(values) > 1:
        desc = ", ".join(f"{k}: {'continuous' if v == 0 else f'dt={v}'}" for k, v in known.items())
        raise ValueError(f"the models must share one time base, got {desc}")
    dt = values.pop() if values else 0.0
    return dt if dt else None
