"""The section 4.2 comparison: simulation matches the recomputed reference; the findings hold together."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from quadhinf import paper  # noqa: E402
from quadhinf.analysis import compare as cmp  # noqa: E402


@pytest.mark.parametrize(("axis", "K", "overshoot", "settling"), [
    ("pitch", "hinf", 1.7, 0.317),  # REFERENCE.md: the printed 8th-order controller on the nominal model
    ("pitch", "pid", 10.1, 0.93),
    ("roll", "pid", 4.1, 0.70),
])
def test_step_metrics_match_the_reference(axis, K, overshoot, settling):
    ctrl = paper.hinf_controller(axis) if K == "hinf" else cmp._pid(axis)
    sim = cmp.simulate(paper.nominal_model(axis), ctrl, seed=1)
    assert sim["overshoot"] == pytest.approx(overshoot, abs=0.15)
    assert sim["settling_time"] == pytest.approx(settling, abs=0.02)
    # The noisy, disturbed run stays near the clean one before the disturbance and recovers after it.
    t, y, yc = sim["t"], sim["y"], sim["y_clean"]
    assert np.max(np.abs(y - yc)[t < cmp.T_DISTURBANCE]) < 0.05
    assert np.max(y[(t > cmp.T_DISTURBANCE) & (t < cmp.T_DISTURBANCE + 0.2)]) > 1.05


def test_compare_pitch_findings_and_figures():
    res = cmp.compare("pitch", a_rp=0.6, omega=np.logspace(-2, 3, 300), max_iter=2)
    f = res["findings"]
    for name in ("hinf", "pid", "mu", "mu_rp"):
        assert f[f"{name}_rs_peak"] < 1.0
    assert f["pid_rs_peak"] == max(f[f"{n}_rs_peak"] for n in ("hinf", "pid", "mu", "mu_rp"))
    assert 15 < f["pid_rs_peak_omega"] < 25
    # With the paper's weights no controller has RP < 1; mu-synthesis is the best of the three.
    assert min(f[f"{n}_rp_peak_paper"] for n in ("hinf", "pid", "mu")) > 1.0
    assert f["mu_rp_peak_paper"] < f["hinf_rp_peak_paper"] < f["pid_rp_peak_paper"]
    # With the relaxed weight only the controller designed for it reaches RP < 1.
    assert f["mu_rp_rp_peak_rp"] < 1.0 < f["hinf_rp_peak_rp"]
    # mu-synthesis is slower than H-inf on the nominal plant.
    assert f["mu_rp_settling_nominal"] > f["hinf_settling_nominal"]
    fig = cmp.plot_mu(res)
    assert all(ax.get_xlabel() == "frequency (rad/s)" and ax.get_legend() for ax in fig.axes)
    fig2 = cmp.plot_steps(res)
    assert all(ax.get_xlabel() == "time (s)" and ax.get_legend() for ax in fig2.axes)
