"""The one H-inf synthesis call: ``hinfsyn(P, gamma=None)`` over SLICOT ``sb10ad``, with the one gamma search.

Every design path (``mixsyn``, ``tune_a``, the K-step of ``musyn``) builds a
:class:`~quadhinf.design.plant.GeneralizedPlant` and calls :func:`hinfsyn`. The optimal gamma is found by
geometric bisection on the existence of an admissible (stabilising) central controller, from an upper bound found
by doubling (or halving) from ``gamma_hi``. The controller is built a small relative margin above the optimum:
exactly at gamma_opt the X/Y Riccati solutions blow up and one controller pole runs off to infinity.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf.design._blas import single_thread
from quadhinf.design.plant import GeneralizedPlant
from quadhinf.errors import SynthesisError

__all__ = ["GAMMA_MARGIN", "HinfSolution", "hinfsyn"]

#: Default relative margin of the final gamma above the optimum (gamma = gamma_opt (1 + margin)).
GAMMA_MARGIN = 2e-4
#: Largest gamma the search tries before declaring the problem infeasible.
GAMMA_CEILING = 1.3e8

_SB10AD_REASONS = {
    1: "the control channel [A - jwI, B2; C1, D12] loses column rank on the imaginary axis: the weighted "
    "control channel has a zero (or an unobservable mode) on the jw axis",
    2: "the measurement channel [A - jwI, B1; C2, D21] loses row rank on the imaginary axis: a plant or weight "
    "mode on the jw axis is not excited by the exogenous input",
    3: "D12 is not of full column rank",
    4: "D21 is not of full row rank",
    5: "an SVD did not converge",
    9: "Im2 + Tu D11hat Ty D22 is singular",
    10: "numerical trouble with the D11 singular values",
    11: "Inp2 - D22 DK or Im2 - DK D22 is singular",
    12: "the central controller does not stabilise the loop (or is not finite) at any gamma tried",
}


@dataclass(frozen=True, repr=False)
class HinfSolution:
    """The central H-inf controller of a generalized plant.

    ``controller`` maps the measurement y to the control u (u = K y); ``gamma`` is the level it was built at,
    ``gamma_opt`` the optimum found by the search (None when a gamma was given), ``rcond`` sb10ad's reciprocal
    condition numbers of the four Riccati/inversion steps.
    """

    controller: ct.StateSpace
    gamma: float
    gamma_opt: float | None
    rcond: np.ndarray

    def __repr__(self) -> str:
        opt = "" if self.gamma_opt is None else f", gamma_opt={self.gamma_opt:.6g}"
        return f"HinfSolution(order={self.controller.nstates}, gamma={self.gamma:.6g}{opt})"


def _central(P: GeneralizedPlant, gamma: float):
    """sb10ad's central controller at ``gamma`` as ((Ak, Bk, Ck, Dk), rcond), or sb10ad's failure code (int)."""
    from slycot import sb10ad
    from slycot.exceptions import SlycotArithmeticError

    n, m = P.B.shape
    try:
        out = sb10ad(n, m, P.nz + P.ny, P.ny, P.nu, gamma, P.A, P.B, P.C, P.D, job=4)
    except SlycotArithmeticError as exc:
        return int(getattr(exc, "info", -1))
    except ValueError:
        return -1
    ak, bk, ck, dk, ac = out[1], out[2], out[3], out[4], out[5]
    if not all(np.all(np.isfinite(x)) for x in (ak, bk, ck, dk, ac)):
        return 12
    if ac.size and np.max(np.linalg.eigvals(ac).real) >= 0:
        return 12
    return (ak, bk, ck, dk), np.asarray(out[9] if len(out) > 9 else np.zeros(4))


def check_margin(gamma_margin) -> float:
    """The relative margin above gamma_opt at which a controller is built, checked to lie in [0, 1)."""
    if isinstance(gamma_margin, bool) or not isinstance(gamma_margin, numbers.Real):
        raise TypeError(f"gamma_margin must be a real number, got {type(gamma_margin).__name__}")
    if not 0 <= gamma_margin < 1:
        raise ValueError(f"gamma_margin is a relative margin in [0, 1), got {gamma_margin}")
    return float(gamma_margin)


def explain(code: int, P: GeneralizedPlant) -> str:
    """What fails and what to change, from sb10ad's failure code and the problem data."""
    failures = P.assumption_failures()
    if failures and "D12" in failures[0]:
        if P.z_names == ("WsS", "WuU", "WT"):
            return ("D12 = 0: the control input reaches no error output at infinite frequency (Wu(inf) = 0 and "
                    "W(inf) G(inf) = 0), so the problem is singular. Make Wu biproper: a positive constant or a "
                    "transfer function of equal numerator and denominator degrees.")
        return f"{failures[0]}."
    if code in (1, 2):
        return (f"sb10ad: {_SB10AD_REASONS[code]}. Check that no weight has a pole or zero on the imaginary axis "
                "(move it slightly into the left half plane, e.g. s + 0.001) and that the plant has no jw-axis zero "
                "that Wu also has.")
    if code in _SB10AD_REASONS:
        return f"sb10ad: {_SB10AD_REASONS[code]}."
    return f"no stabilising controller was found for any gamma up to {GAMMA_CEILING:.1e}"


def _search(P: GeneralizedPlant, tol: float, gamma_hi: float):
    """(gamma_opt, solution at gamma_opt): the smallest feasible gamma to relative accuracy ``tol``.

    Brackets from ``gamma_hi`` by halving while feasible (never below sigma_max(D11), which no controller beats)
    or doubling until feasible, then bisects geometrically.
    """
    d11 = P.D11
    floor = float(np.linalg.svd(d11, compute_uv=False)[0]) if d11.size else 0.0
    hi = max(float(gamma_hi), floor * 1.01, 1e-12)
    best = _central(P, hi)
    if not isinstance(best, int):
        lo = hi
        for _ in range(60):  # down to ~1e-18 of the start: the optimum is not 0 unless the weights are
            cand = lo / 2.0
            if cand <= floor:
                lo = floor
                break
            trial = _central(P, cand)
            lo = cand
            if isinstance(trial, int):
                break
            hi, best = cand, trial
        else:
            return hi, best
    else:
        code = best
        while True:
            hi *= 2.0
            if hi > GAMMA_CEILING:
                raise SynthesisError(explain(code, P))
            best = _central(P, hi)
            if not isinstance(best, int):
                break
            code = best
        lo = hi / 2.0
    while hi / lo > 1.0 + tol:  # lo > 0 here: the floor, a halved level, or half a doubled one
        mid = math.sqrt(lo * hi)
        trial = _central(P, mid)
        if isinstance(trial, int):
            lo = mid
        else:
            hi, best = mid, trial
    return hi, best


def hinfsyn(
    P: GeneralizedPlant,
    gamma: float | None = None,
    *,
    tol: float = 1e-6,
    gamma_margin: float = GAMMA_MARGIN,
    gamma_hi: float = 1.0,
) -> HinfSolution:
    """The central H-inf controller of ``P`` (MATLAB ``hinfsyn``, python-control ``hinfsyn``).

    Parameters
    ----------
    P : GeneralizedPlant
        The continuous generalized plant [w; u] -> [z; y].
    gamma : float or None
        None searches the optimal level gamma_opt (relative accuracy ``tol``) and builds the controller at
        ``gamma_opt (1 + gamma_margin)``; a number builds the central controller at that level.
    tol : float
        Relative accuracy of the gamma search, in (0, 0.01].
    gamma_margin : float
        Relative margin in [0, 1) above the optimum at which the controller is built.
    gamma_hi : float
        Where the search starts (a good guess of the optimum saves sb10ad calls; the search brackets from it).

    Returns
    -------
    HinfSolution
        ``controller`` (u = K y), ``gamma``, ``gamma_opt``, ``rcond``.

    Raises
    ------
    SynthesisError
        When no stabilising controller exists (the message says which assumption fails), or ``gamma`` is below
        the optimum.
    """
    if not isinstance(P, GeneralizedPlant):
        raise TypeError(f"P must be a GeneralizedPlant, got {type(P).__name__}")
    if not (isinstance(tol, numbers.Real) and not isinstance(tol, bool) and 0 < tol <= 0.01):
        raise ValueError(f"tol must be in (0, 0.01], got {tol!r}")
    gamma_margin = check_margin(gamma_margin)
    if isinstance(gamma_hi, bool) or not isinstance(gamma_hi, numbers.Real) or not (0 < gamma_hi < GAMMA_CEILING):
        raise ValueError(f"gamma_hi must be a positive number below {GAMMA_CEILING:g}, got {gamma_hi!r}")
    failures = P.assumption_failures()
    if failures and "D12" in failures[0]:
        # sb10ad needs D12 of full column rank (and spends minutes failing without it): check first
        raise SynthesisError(explain(3, P))
    with single_thread():
        if gamma is None:
            gamma_opt, at_opt = _search(P, float(tol), float(gamma_hi))
            used = gamma_opt * (1.0 + gamma_margin)
            res = _central(P, used) if gamma_margin > 0 else at_opt
            if isinstance(res, int):  # the margin crossed a numerical edge: keep the search's last solution
                used, res = gamma_opt, at_opt
        else:
            if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real) or not (
                    gamma > 0 and math.isfinite(gamma)):
                raise ValueError(f"gamma must be a positive finite number or None, got {gamma!r}")
            gamma_opt, used = None, float(gamma)
            res = _central(P, used)
            if isinstance(res, int):
                try:
                    g_opt, _ = _search(P, float(tol), used)
                except SynthesisError:
                    raise SynthesisError(explain(res, P)) from None
                if used < g_opt:
                    raise SynthesisError(f"gamma={used:.6g} is below the optimum gamma_opt={g_opt:.6g}")
                raise SynthesisError(explain(res, P))
    (ak, bk, ck, dk), rcond = res
    return HinfSolution(ct.ss(ak, bk, ck, dk), used, gamma_opt, rcond)
