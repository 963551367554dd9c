"""Structured singular value (mu) of the SISO attitude loop with multiplicative uncertainty.

The uncertain plant is ``G (1 + W Delta)`` with ``|Delta(jw)| <= 1``, the controller acts on the error,
``u = K (r - y)``, and performance is measured by ``[Ws S; Wu K S]``. Robust stability (RS) is mu for the single
uncertainty block, exactly ``|W T|``; robust performance (RP) is mu for the uncertainty block plus a full
performance block, computed in the compiled core as a D-scaled upper bound (optimised per frequency) and a
power-iteration lower bound. RS < 1 at every frequency means the loop is stable for every admissible Delta;
RP < 1 means additionally ``||[Ws S; Wu K S]||_inf < 1`` for every admissible Delta.

With ``real_gain=(lo, hi)`` the plant is ``g G (1 + W Delta)`` with a real gain ``g`` in ``[lo, hi]`` (e.g. the
spread of DC gains over the flights) beside the complex cover: ``g = g0 (1 + r delta_r)``, ``g0 = (lo + hi) / 2``,
``r = (hi - lo) / (hi + lo)``, ``delta_r`` in [-1, 1], and mu is mixed real/complex (:func:`quadhinf.analysis.ssv`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadhinf import _core
from quadhinf._lti import common_dt, siso_ss
from quadhinf._results import Record
from quadhinf._validate import as_1d_finite
from quadhinf.analysis.ssv import ssv

__all__ = ["MuResult", "mu", "siso_ss", "common_dt", "real_gain_split", "mixed_loop_matrices"]

#: The fields a :class:`MuResult` has only when the loop was analysed with a real gain range.
_REAL_GAIN_ONLY = ("robust_stability_lower", "real_gain_nominal", "real_gain_spread", "rs_lower_peak")

#: Block structures of the loop with a real gain: RS [delta_r, Delta]; RP adds the 2x2 (padded 2x1) performance block.
RS_BLOCKS = [("real", 1), ("complex", 1)]
RP_BLOCKS = [("real", 1), ("complex", 1), ("complex", 2)]


@dataclass(frozen=True, repr=False, kw_only=True)
class MuResult(Record):
    """:func:`mu` of a loop, readable as attributes or as the dict keys the API names (``r.rp_peak``,
    ``r["robust_performance"]``).

    Arrays over ``omega`` (rad/s): ``robust_stability`` (RS mu = |W T|, exact), ``robust_performance`` (RP mu,
    D-scaled upper bound) and ``robust_performance_lower`` (lower bound), ``nominal_performance``
    (|[Ws S; Wu K S]|), ``d_scale`` (optimal D scaling); ``closed_loop_poles``. Peaks ``rs_peak``, ``rp_peak``,
    ``rp_lower_peak``, ``np_peak`` with their frequencies ``rs_peak_omega``, ``rp_peak_omega``, ``np_peak_omega``
    (rad/s). With a real gain range only (``None`` otherwise, and then absent from the mapping):
    ``robust_stability_lower``, ``real_gain_nominal`` (g0), ``real_gain_spread`` (r), ``rs_lower_peak``.
    """

    omega: np.ndarray
    robust_stability: np.ndarray
    robust_performance: np.ndarray
    robust_performance_lower: np.ndarray
    nominal_performance: np.ndarray
    d_scale: np.ndarray
    closed_loop_poles: np.ndarray
    robust_stability_lower: np.ndarray | None = None
    real_gain_nominal: float | None = None
    real_gain_spread: float | None = None
    rs_peak: float
    rs_peak_omega: float
    rp_peak: float
    rp_peak_omega: float
    rp_lower_peak: float
    rs_lower_peak: float | None = None
    np_peak: float
    np_peak_omega: float

    def _field_names(self) -> tuple[str, ...]:
        return tuple(k for k in super()._field_names() if k not in _REAL_GAIN_ONLY or getattr(self, k) is not None)

    def __repr__(self) -> str:
        mixed = "" if self.real_gain_nominal is None else (
            f", real gain {self.real_gain_nominal:.4g} (1 +- {self.real_gain_spread:.3g})")
        return (f"MuResult(rs_peak={self.rs_peak:.4g} at {self.rs_peak_omega:.4g} rad/s, rp_peak={self.rp_peak:.4g} "
                f"at {self.rp_peak_omega:.4g} rad/s (lower {self.rp_lower_peak:.4g}), np_peak={self.np_peak:.4g} "
                f"at {self.np_peak_omega:.4g} rad/s, {self.omega.size} frequencies{mixed})")


def _peak(omega: np.ndarray, values: np.ndarray, refine=None) -> tuple[float, float]:
    """Grid maximum; with ``refine(grid) -> values``, re-sampled finely between the neighbours of an interior
    maximum (a peak between grid points is otherwise under-reported)."""
    i = int(np.argmax(values))
    best, where = float(values[i]), float(omega[i])
    if refine is not None and 0 < i < omega.size - 1 and omega[i - 1] < omega[i + 1]:
        fine = np.geomspace(omega[i - 1], omega[i + 1], 41)
        v = refine(fine)
        j = int(np.argmax(v))
        if v[j] > best:
            best, where = float(v[j]), float(fine[j])
    return best, where


def real_gain_split(real_gain) -> tuple[float, float]:
    """``(g0, r)`` of a gain range ``(lo, hi)``: ``g = g0 (1 + r delta)``, ``delta`` in [-1, 1]."""
    try:
        lo, hi = (float(v) for v in real_gain)
    except (TypeError, ValueError):
        raise ValueError(f"real_gain must be a pair (lo, hi) of numbers, got {real_gain!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or not 0 < lo <= hi:
        raise ValueError(f"real_gain must satisfy 0 < lo <= hi (finite), got ({lo}, {hi})")
    return 0.5 * (lo + hi), (hi - lo) / (hi + lo)


def mixed_loop_matrices(mats: dict, omega: np.ndarray, dt, r: float) -> np.ndarray:
    """Loop matrices ``M(jw)`` (n, 4, 4) from ``[w_r, w_c, ref, 0]`` to ``[z_r, z_c, z_s, z_u]`` of the loop with
    a real gain ``(1 + r delta_r)`` and the complex cover ``(1 + W Delta)`` at the plant input (``mats["G"]`` is
    the nominal ``g0 G``). The zero column pads the 2x1 performance block to a square 2x2 one (same mu)."""
    return _core.mixed_loop_matrices(mats, omega, r, dt)


def _mixed(mats: dict, omega: np.ndarray, dt, r: float) -> dict:
    m = mixed_loop_matrices(mats, omega, dt, r)
    rs_u, rs_l = ssv(m[:, :2, :2], RS_BLOCKS)
    rp_u, rp_l = ssv(m, RP_BLOCKS)
    return {"robust_stability": rs_u, "robust_stability_lower": rs_l, "rp_upper": rp_u, "rp_lower": rp_l}


def mu(G, W, K, *, Ws, Wu, omega=None, refine_peaks: bool = True, real_gain=None) -> MuResult:
    """Robust-stability and robust-performance mu of the loop ``u = K (r - y)`` around ``G (1 + W Delta)``.

    Parameters
    ----------
    G, W, K:
        Nominal plant, multiplicative uncertainty weight and controller (SISO TransferFunction / StateSpace,
        one time base; weights must be stable). K must stabilise G: otherwise mu has no meaning and a
        ValueError says so.
    Ws, Wu:
        Performance weights on the error ``e = r - y`` and the control ``u`` (a model or a number).
    omega:
        Frequency grid in rad/s, positive (default: 2000 points log-spaced on 1e-2..1e4 rad/s).
    real_gain:
        Optional range ``(lo, hi)`` of a real gain multiplying G (dimensionless, ``0 < lo <= hi``): the loop is
        analysed around ``g0 G``, ``g0 = (lo + hi) / 2``, with mixed real/complex mu; RS and RP then come with
        certified lower bounds ``robust_stability_lower``, ``robust_performance_lower``.

    Returns
    -------
    MuResult (also a read-only mapping): ``omega``; ``robust_stability`` (RS mu = |W T|, exact);
    ``robust_performance`` (RP mu, D-scaled upper bound) and ``robust_performance_lower`` (power-iteration lower
    bound); ``nominal_performance`` (|[Ws S; Wu K S]|); ``d_scale`` (optimal D scaling per frequency); the peaks
    ``rs_peak``, ``rp_peak``, ``rp_lower_peak``, ``np_peak`` with their frequencies ``rs_peak_omega``,
    ``rp_peak_omega``, ``np_peak_omega`` (rad/s); and ``closed_loop_poles``. With ``refine_peaks`` an interior
    peak is re-sampled on 41 points between its grid neighbours, so the peaks may exceed the arrays' maxima
    slightly. With ``real_gain`` also ``real_gain_nominal`` (g0), ``real_gain_spread`` (r), ``rs_lower_peak``.
    """
    if omega is None:
        omega = np.logspace(-2, 4, 2000)
    om = as_1d_finite("omega", omega)
    if np.any(om <= 0):
        i = int(np.argmax(om <= 0))
        raise ValueError(f"omega must be positive (rad/s), got {om[i]} at index {i}")
    split = None if real_gain is None else real_gain_split(real_gain)
    models = {"G": G, "K": K, "W": W, "Ws": Ws, "Wu": Wu}
    mats, dts = {}, {}
    for name, sys in models.items():
        mats[name], dts[name] = siso_ss(name, sys)
    dt = common_dt(dts)
    if split is not None:
        a, b, c, d = mats["G"]
        mats["G"] = (a, b * split[0], c, d * split[0])
    # The complex-only core also checks the stability of the (nominal) loop and of the weights.
    r = _core.mu_loop(mats, om, dt)
    if split is not None:
        r.update(_mixed(mats, om, dt, split[1]))
    out = {
        "omega": om,
        "robust_stability": r["robust_stability"],
        "robust_performance": r["rp_upper"],
        "robust_performance_lower": r["rp_lower"],
        "nominal_performance": r["nominal_performance"],
        "d_scale": r["d_scale"],
        "closed_loop_poles": _core.closed_loop_poles(mats["G"], mats["K"]),
    }
    if split is not None:
        out["robust_stability_lower"] = r["robust_stability_lower"]
        out["real_gain_nominal"], out["real_gain_spread"] = split

    def curve(key):
        if not refine_peaks:
            return None
        if split is not None and key != "nominal_performance":
            return lambda grid: _mixed(mats, grid, dt, split[1])[key]
        return lambda grid: _core.mu_loop(mats, grid, dt)[key]

    out["rs_peak"], out["rs_peak_omega"] = _peak(om, out["robust_stability"], curve("robust_stability"))
    out["rp_peak"], out["rp_peak_omega"] = _peak(om, out["robust_performance"], curve("rp_upper"))
    out["rp_lower_peak"], _ = _peak(om, out["robust_performance_lower"], curve("rp_lower"))
    if split is not None:
        out["rs_lower_peak"], _ = _peak(om, out["robust_stability_lower"], curve("robust_stability_lower"))
    out["np_peak"], out["np_peak_omega"] = _peak(om, out["nominal_performance"], curve("nominal_performance"))
    return MuResult(**out)
