"""Controller order reduction by balanced truncation (slycot ``ab09md`` / ``ab09nd``).

An H-inf mixed-sensitivity controller inherits the near-integrator pole of Ws at -0.001 rad/s. Its Hankel
singular value is huge (gain / 0.001) and balancing it together with the -2e4 rad/s poles is badly conditioned,
so the poles slower than ``slow`` rad/s are split off and kept exactly (slycot's alpha-stability boundary);
only the remaining part is balanced and truncated.
"""

from __future__ import annotations

import numbers
import warnings
from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete, is_stable, matrices


@dataclass(frozen=True)
class Reduction:
    """Result of :func:`reduction`: the reduced controller and what the truncation did."""

    controller: ct.StateSpace
    hsv: np.ndarray  # Hankel singular values of the part that was balanced (slow poles excluded)
    n_slow: int  # poles slower than `slow`, kept exactly
    error_bound: float  # 2 * sum of the discarded Hankel singular values (H-inf bound on K - Kr)
    gamma: float | None = None  # ||[Ws S; Wu K S; W T]||inf with the reduced controller (when a design is given)


def reduction(K, order: int, *, match_dc: bool = False, slow: float = 0.01, gamma_max: float = 1.0) -> Reduction:
    """Reduce ``K`` (a StateSpace/TF, or a :class:`~quadhinf.design.Design`) to ``order`` states.

    ``match_dc=False`` (default) is plain square-root balanced truncation (exact at infinite frequency; on the
    paper's controllers it gives the published 6th-order roots), ``True`` singular-perturbation balanced
    truncation (keeps the DC gain exactly).
    Poles with real part above ``-slow`` (rad/s) are kept as they are. With a Design, the reduced loop is
    checked: unstable -> ``ValueError``, gamma >= ``gamma_max`` -> a warning (``Reduction.gamma`` has it).
    """
    from slycot import ab09md, ab09nd

    from quadhinf.design.hinf import Design, closed_loop_peaks

    design = K if isinstance(K, Design) else None
    Ks = as_ss("K", design.controller if design else K)
    if is_discrete(Ks):
        raise ValueError("K is discrete: reduce the continuous controller, then discretize")
    n = Ks.nstates
    if isinstance(order, bool) or not isinstance(order, numbers.Integral):
        raise TypeError(f"order must be an integer, got {type(order).__name__}")
    if not 0 < order < n:
        raise ValueError(f"order must be in 1..{n - 1} (K has {n} states), got {order}")
    if isinstance(slow, bool) or not isinstance(slow, numbers.Real) or not slow >= 0:
        raise ValueError(f"slow must be a non-negative frequency in rad/s, got {slow!r}")
    A, B, C, D = matrices(Ks)
    p = np.linalg.eigvals(A)
    n_slow = int(np.sum(p.real >= -slow))
    if order < n_slow:
        raise ValueError(
            f"order={order} is below the {n_slow} poles slower than {slow} rad/s that are kept exactly "
            f"({', '.join(f'{x:.3g}' for x in p[p.real >= -slow])}); raise order or lower slow"
        )
    m, q = B.shape[1], C.shape[0]
    if match_dc:
        nr, Ar, Br, Cr, Dr, ns, hsv = ab09nd("C", "B", "S", n, m, q, A, B, C, D, alpha=-slow, nr=order)
    else:
        nr, Ar, Br, Cr, ns, hsv = ab09md("C", "B", "S", n, m, q, A, B, C, alpha=-slow, nr=order)
        Dr = D
    if nr != order:
        raise ValueError(f"K has a minimal order of {nr} < order={order} in its fast part; ask for order <= {nr}")
    hsv = np.asarray(hsv[:ns], dtype=float)
    kept = order - n_slow
    bound = 2.0 * float(np.sum(hsv[kept:]))
    Kr = ct.ss(Ar[:nr, :nr], Br[:nr], Cr[:, :nr], Dr)
    gamma = None
    if design is not None:
        T = ct.feedback(ct.series(Kr, design.plant), 1)
        if not is_stable(T):
            raise ValueError(f"the order-{order} controller does not stabilise the nominal loop; raise order")
        gamma = closed_loop_peaks(design.plant, Kr, design.Ws, design.Wu, design.W)["total"]
        if gamma >= gamma_max:
            warnings.warn(f"the order-{order} controller gives gamma={gamma:.4g} >= {gamma_max}", stacklevel=2)
    return Reduction(controller=Kr, hsv=hsv, n_slow=n_slow, error_bound=bound, gamma=gamma)


def reduce(K, order: int, **kwargs) -> ct.StateSpace:
    """The reduced controller of :func:`reduction` (same arguments)."""
    return reduction(K, order, **kwargs).controller
