"""mu-analysis of the paper's loops: RS exact, RP bounds tight, clear errors."""

import control as ct
import numpy as np
import pytest
from paper_loops import paper_problem, response
from quadhinf import paper
from quadhinf.analysis import MuResult, mu

s = ct.tf("s")
OMEGA = np.logspace(-2, 4, 600)


def _pid(axis):
    kp, ki, kd = paper.PID_GAINS[axis]
    return kp + ki / s + kd * 100.0 * s / (s + 100.0)


def test_result_is_a_typed_record_with_the_api_keys():
    G, W, K, Ws = paper_problem("roll")
    r = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA, refine_peaks=False)
    assert isinstance(r, MuResult)
    assert r.rp_peak == r["rp_peak"] and r.robust_stability is r["robust_stability"]
    keys = set(r)
    assert {"robust_stability", "robust_performance", "rs_peak", "rp_peak", "omega"} <= keys
    # the real-gain fields exist only for a real gain range, as the keys of the dict this record replaced
    assert not keys & {"robust_stability_lower", "rs_lower_peak", "real_gain_nominal", "real_gain_spread"}
    assert r.get("rs_lower_peak") is None and dict(r)["np_peak"] == r.np_peak
    assert repr(r).startswith(f"MuResult(rs_peak={r.rs_peak:.4g} at") and f"{OMEGA.size} frequencies" in repr(r)
    m = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA, refine_peaks=False, real_gain=(0.9, 1.1))
    assert set(m) == keys | {"robust_stability_lower", "rs_lower_peak", "real_gain_nominal", "real_gain_spread"}
    assert "real gain 1 (1 +- 0.1)" in repr(m)
    with pytest.raises(KeyError):
        r["rp_peaks"]


@pytest.mark.parametrize("axis", ["pitch", "roll"])
@pytest.mark.parametrize("which", ["hinf", "pid"])
def test_rs_is_wt_and_rp_bounds_meet(axis, which):
    G, W, _, Ws = paper_problem(axis)
    K = paper.hinf_controller(axis) if which == "hinf" else _pid(axis)
    r = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA)
    # Independent evaluation by python-control's transfer-function arithmetic.
    g, k, w, ws = (response(x, OMEGA) for x in (G, K, W, Ws))
    S = 1.0 / (1.0 + g * k)
    wt = np.abs(w * g * k * S)
    np.testing.assert_allclose(r["robust_stability"], wt, rtol=1e-6, atol=0)
    ub, lb = r["robust_performance"], r["robust_performance_lower"]
    assert np.all(lb <= ub * (1 + 1e-12))
    assert np.all(lb >= 0.95 * ub), f"bounds apart by {np.max(1 - lb / ub):.3%}"
    # This M is rank one, where mu = |W T| + |[Ws S; Wu K S]| exactly: the D-scaled bound must find it.
    perf = np.hypot(np.abs(ws * S), np.abs(paper.WU * k * S))
    np.testing.assert_allclose(ub, wt + perf, rtol=1e-6)
    np.testing.assert_allclose(r["nominal_performance"], perf, rtol=1e-6)
    assert np.all(ub >= np.maximum(wt, perf) * (1 - 1e-12))
    i = int(np.argmax(ub))
    # Peaks are refined between grid points: never below the grid maximum, close to it on this grid.
    assert ub[i] <= r["rp_peak"] <= ub[i] * 1.01
    assert OMEGA[max(i - 1, 0)] <= r["rp_peak_omega"] <= OMEGA[min(i + 1, OMEGA.size - 1)]
    assert wt.max() * (1 - 1e-9) <= r["rs_peak"] <= wt.max() * 1.01
    plain = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA, refine_peaks=False)
    assert plain["rp_peak"] == ub[i] and plain["rp_peak_omega"] == OMEGA[i]


def test_pid_pitch_rs_peak_near_20_rad_s():
    G, W, _, Ws = paper_problem("pitch")
    r = mu(G, W, _pid("pitch"), Ws=Ws, Wu=paper.WU, omega=np.logspace(0, 2, 400))
    assert r["rs_peak"] < 1.0
    assert 15.0 < r["rs_peak_omega"] < 25.0


def test_discrete_time_models():
    dt = 1e-3
    G, W, _, Ws = paper_problem("roll")
    Gd, Wd, Wsd = (ct.c2d(x, dt, "zoh") for x in (G, W, Ws))
    Kd = ct.c2d(_pid("roll"), dt, "tustin")
    om = np.logspace(-1, 3, 200)
    r = mu(Gd, Wd, Kd, Ws=Wsd, Wu=paper.WU, omega=om)
    z = np.exp(1j * om * dt)
    g, k, w = (np.asarray(x(z), dtype=complex).reshape(-1) for x in (Gd, Kd, Wd))
    np.testing.assert_allclose(r["robust_stability"], np.abs(w * g * k / (1 + g * k)), rtol=1e-6)
    with pytest.raises(ValueError, match="Nyquist"):
        mu(Gd, Wd, Kd, Ws=Wsd, Wu=paper.WU, omega=[1.0, 4000.0])


def test_bad_input():
    G, W, _, Ws = paper_problem("pitch")
    K = _pid("pitch")
    kw = {"Ws": Ws, "Wu": paper.WU}
    with pytest.raises(ValueError, match="omega must be positive"):
        mu(G, W, K, omega=[0.0, 1.0], **kw)
    with pytest.raises(ValueError, match="omega must be positive"):
        mu(G, W, K, omega=[-1.0, 1.0], **kw)
    with pytest.raises(ValueError, match="omega"):
        mu(G, W, K, omega=np.ones((2, 2)), **kw)
    with pytest.raises(ValueError, match="omega"):
        mu(G, W, K, omega=[1.0, np.nan], **kw)
    with pytest.raises(ValueError, match="G must be SISO"):
        mu(ct.ss(np.eye(2) * -1, np.eye(2), np.eye(2), 0), W, K, omega=OMEGA, **kw)
    with pytest.raises(ValueError, match="time base"):
        mu(G, W, ct.c2d(K, 1e-3), omega=OMEGA, **kw)
    with pytest.raises(ValueError, match="does not stabilise"):
        mu(G, W, 20.0 * K, omega=OMEGA, **kw)
    with pytest.raises(ValueError, match="Ws must be stable"):
        mu(G, W, K, Ws=1.0 / (s - 1.0), Wu=paper.WU, omega=OMEGA)
    with pytest.raises(ValueError, match="Ws must be proper"):
        mu(G, W, K, Ws=s + 1.0, Wu=paper.WU, omega=OMEGA)
    with pytest.raises(TypeError, match="K must be"):
        mu(G, W, "pid", omega=OMEGA, **kw)
