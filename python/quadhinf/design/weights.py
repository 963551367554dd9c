"""Performance weights of the mixed-sensitivity problem (paper section 3, eqs. 3.13-3.18)."""

from __future__ import annotations

import math
import numbers

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete
from quadhinf._validate import as_positive


def damping_from_overshoot(overshoot: float) -> float:
    """zeta of a second-order loop with peak overshoot ``overshoot`` (a fraction, 0 <= Mp < 1)."""
    if isinstance(overshoot, bool) or not isinstance(overshoot, numbers.Real) or not np.isfinite(overshoot):
        raise TypeError(f"overshoot must be a real number, got {overshoot!r}")
    if not 0.0 <= overshoot < 1.0:
        raise ValueError(f"overshoot is a fraction in [0, 1) (1e-6 for the paper, not percent), got {overshoot}")
    if overshoot == 0.0:
        return 1.0
    lm = math.log(overshoot)
    return -lm / math.sqrt(math.pi**2 + lm**2)


def ideal_loop(*, ts: float, overshoot: float) -> ct.TransferFunction:
    """T_id = wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta from the overshoot, wn from the 1 % settling rule.

    ts = ln(100) / (zeta wn): the rule the paper's numbers follow (247.3 = wn^2 with wn = 15.73 rad/s for
    ts = 0.3 s), not the 4 / (zeta wn) of its text.
    """
    ts = as_positive("ts", ts)
    zeta = damping_from_overshoot(overshoot)
    wn = math.log(100.0) / (zeta * ts)
    if not wn * wn < 1e300:  # wn**2 would overflow (OverflowError) or the weight's coefficients would
        raise ValueError(f"ts={ts} s is too short: the ideal loop's natural frequency {wn:.3g} rad/s is not "
                         "representable")
    return ct.tf([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn])


def sensitivity_weight(
    *, ts: float, overshoot: float, a: float = 1.0, fast_pole: float = 1000.0, slow_pole: float = 1e-3
) -> ct.TransferFunction:
    """Ws = a / S_id made strictly proper and stable (eq. 3.18 with its low-frequency gain kept).

    With S_id = 1 - T_id = s (s + 2 zeta wn) / (s^2 + 2 zeta wn s + wn^2), the integrator is moved to
    ``-slow_pole`` and a non-dominant pole is put at ``-fast_pole`` (rad/s); the gain ``fast_pole`` keeps
    |Ws(jw)| = a / |S_id(jw)| for slow_pole << w << fast_pole:

        Ws = a fast_pole (s^2 + 2 zeta wn s + wn^2) / ((s + fast_pole)(s + 2 zeta wn)(s + slow_pole)).

    The paper's printed eq. 3.18 omits that factor (its Ws is 1000x too small at low frequency).
    ``ts`` in s, ``overshoot`` a fraction, poles in rad/s, ``a`` the performance gain (<= 1 in the paper).
    """
    T = ideal_loop(ts=ts, overshoot=overshoot)
    a = as_positive("a", a)
    fast_pole = as_positive("fast_pole", fast_pole)
    slow_pole = as_positive("slow_pole", slow_pole)
    den_T = np.asarray(T.den[0][0], dtype=float).ravel()
    two_zeta_wn = float(den_T[1])
    if not slow_pole < two_zeta_wn < fast_pole:
        raise ValueError(
            f"need slow_pole < 2 zeta wn < fast_pole (the weight's shape), got slow_pole={slow_pole}, "
            f"2 zeta wn={two_zeta_wn:.4g} rad/s, fast_pole={fast_pole}"
        )
    num = a * fast_pole * den_T
    den = np.polymul(np.polymul([1.0, fast_pole], [1.0, two_zeta_wn]), [1.0, slow_pole])
    return ct.tf(num, den)


def control_weight(Wu, *, name: str = "Wu") -> ct.StateSpace:
    """A control-effort weight from a positive constant or a proper stable continuous transfer function."""
    if isinstance(Wu, numbers.Real) and not isinstance(Wu, bool):
        as_positive(name, Wu)
    W = as_ss(name, Wu)
    check_weight(name, W)
    return W


def check_weight(name: str, W) -> None:
    """Refuse a weight a mixed-sensitivity problem cannot use: discrete, unstable, poles on the jw axis."""
    if is_discrete(W):
        raise ValueError(f"{name} is discrete (dt={W.dt}); the weights must be continuous-time like the plant")
    p = np.linalg.eigvals(np.asarray(W.A, dtype=float)) if W.nstates else np.zeros(0)
    scale = 1.0 + (np.max(np.abs(p)) if p.size else 0.0)
    on_axis = p[np.abs(p.real) <= 1e-12 * scale]
    if on_axis.size:
        raise ValueError(
            f"{name} has a pole on the imaginary axis at {complex(on_axis[0]).imag:.4g}j: the weighted closed loop "
            "cannot be stable; shift it slightly into the left half plane (the paper uses s + 0.001 for the integrator)"
        )
    if np.any(p.real > 0):
        raise ValueError(
            f"{name} is unstable (pole at {p[np.argmax(p.real)]:.4g}); weights must be stable, and a minimum-phase "
            "stable weight with the same magnitude is obtained by reflecting the pole"
        )
