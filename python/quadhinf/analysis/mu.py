"""Structured singular value (mu) of the SISO attitude loop with multiplicative uncertainty.

The uncertain plant is ``G (1 + W Delta)`` with ``|Delta(jw)| <= 1``, the controller acts on the error,
``u = K (r - y)``, and performance is measured by ``[Ws S; Wu K S]``. Robust stability (RS) is mu for the single
uncertainty block, exactly ``|W T|``; robust performance (RP) is mu for the uncertainty block plus a full
performance block, computed in the compiled core as a D-scaled upper bound (optimised per frequency) and a
power-iteration lower bound. RS < 1 at every frequency means the loop is stable for every admissible Delta;
RP < 1 means additionally ``||[Ws S; Wu K S]||_inf < 1`` for every admissible Delta.
"""

from __future__ import annotations

import numpy as np

from quadhinf import _core
from quadhinf._lti import common_dt, siso_ss
from quadhinf._validate import as_1d_finite

__all__ = ["mu", "siso_ss", "common_dt"]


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


def mu(G, W, K, *, Ws, Wu, omega=None, refine_peaks: bool = True) -> dict:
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

    Returns
    -------
    dict with ``omega``; ``robust_stability`` (RS mu = |W T|, exact); ``robust_performance`` (RP mu, D-scaled
    upper bound) and ``robust_performance_lower`` (power-iteration lower bound); ``nominal_performance``
    (|[Ws S; Wu K S]|); ``d_scale`` (optimal D scaling per frequency); the peaks ``rs_peak``,
    ``rp_peak``, ``rp_lower_peak``, ``np_peak`` with their frequencies ``rs_peak_omega``, ``rp_peak_omega``,
    ``np_peak_omega`` (rad/s); and ``closed_loop_poles``. With ``refine_peaks`` an interior peak is re-sampled
    on 41 points between its grid neighbours, so the peaks may exceed the arrays' maxima slightly.
    """
    if omega is None:
        omega = np.logspace(-2, 4, 2000)
    om = as_1d_finite("omega", omega)
    if np.any(om <= 0):
        i = int(np.argmax(om <= 0))
        raise ValueError(f"omega must be positive (rad/s), got {om[i]} at index {i}")
    models = {"G": G, "K": K, "W": W, "Ws": Ws, "Wu": Wu}
    mats, dts = {}, {}
    for name, sys in models.items():
        mats[name], dts[name] = siso_ss(name, sys)
    dt = common_dt(dts)
    r = _core.mu_loop(mats["G"], mats["K"], mats["W"], mats["Ws"], mats["Wu"], om, dt)
    out = {
        "omega": om,
        "robust_stability": r["robust_stability"],
        "robust_performance": r["rp_upper"],
        "robust_performance_lower": r["rp_lower"],
        "nominal_performance": r["nominal_performance"],
        "d_scale": r["d_scale"],
        "closed_loop_poles": _core.closed_loop_poles(mats["G"], mats["K"]),
    }
    def curve(key):
        if not refine_peaks:
            return None
        return lambda grid: _core.mu_loop(mats["G"], mats["K"], mats["W"], mats["Ws"], mats["Wu"], grid, dt)[key]

    out["rs_peak"], out["rs_peak_omega"] = _peak(om, out["robust_stability"], curve("robust_stability"))
    out["rp_peak"], out["rp_peak_omega"] = _peak(om, out["robust_performance"], curve("rp_upper"))
    out["rp_lower_peak"], _ = _peak(om, out["robust_performance_lower"], curve("rp_lower"))
    out["np_peak"], out["np_peak_omega"] = _peak(om, out["nominal_performance"], curve("nominal_performance"))
    return out
