"""Monte-Carlo runs of the uncertain closed loop (linear) and of the nonlinear simulator, in the compiled core."""

import math
import os
import subprocess
import sys
import warnings

import control as ct
import numpy as np
import pytest
from quadhinf import design, paper
from quadhinf.runtime import Controller
from quadhinf.sim import monte_carlo, monte_carlo_nonlinear
from quadhinf.sim.monte_carlo import _linear_shard

DT = 1e-3
s = ct.tf("s")


def tustin(K):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ct.c2d(ct.ss(K), DT, "tustin")


def hinf(axis):
    """The paper's printed reduced controller at 1 kHz."""
    return tustin(paper.reduced_controller(axis))


def designed_hinf(axis):
    """The paper's pipeline: mixed-sensitivity H-inf on the printed model and weights, reduced to 6th order,
    Tustin at 1 kHz."""
    G, W = plant(axis)
    Ws = design.sensitivity_weight(ts=0.3, overshoot=1e-6, a=paper.A_GAIN[axis])
    d = design.mixsyn(G, Ws=Ws, Wu=paper.WU, W=W)
    return design.discretize(design.reduce(d.controller, 6), DT)


def pid(axis):
    return design.discretize(design.pid(*paper.PID_GAINS[axis]), DT)


def plant(axis):
    return paper.nominal_model(axis), paper.uncertainty_weight(axis)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_nominal_run_equals_python_control_step_response(axis):
    G, W = plant(axis)
    Kd = hinf(axis)
    res = monte_carlo(G, W, Kd, n=2, nominal=True, disturbance=0.0, noise=0.0, keep=1)
    tr = res.traces[0]
    Gd = ct.c2d(ct.ss(G), DT, "zoh")
    ref = ct.step_response(ct.feedback(Gd * Kd, 1), tr["t"]).outputs
    assert np.max(np.abs(tr["y"] - ref)) <= 1e-9
    np.testing.assert_array_equal(tr["r"], np.ones_like(tr["t"]))
    assert tr["t"].size == 2000 and tr["u"].size == 2000
    # Both runs are the nominal loop, so identical; the metrics are those of the trace.
    assert res.overshoot[0] == res.overshoot[1]
    assert res.overshoot[0] == pytest.approx(max(0.0, (ref.max() - 1) * 100), rel=1e-9)
    outside = np.nonzero(np.abs(ref - 1) > 0.02)[0]
    assert res.settling_time[0] == pytest.approx((outside[-1] + 1) * DT)
    assert res.iae[0] == pytest.approx(np.sum(np.abs(1 - ref)) * DT, rel=1e-9)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_1000_uncertain_plants_hinf_stable_and_beside_pid(axis):
    G, W = plant(axis)
    # The paper's scenario (disturbance 0.1, noise 0.02), with the step-metric window [0, 2) s so the slower PID
    # loop has time to settle before the disturbance.
    kw = dict(n=1000, seed=5, horizon=3.0, disturbance_time=2.0)
    h = monte_carlo(G, W, designed_hinf(axis), label="H-inf", **kw)
    p = monte_carlo(G, W, pid(axis), label="PID", **kw)
    assert h.stable.all(), f"{(~h.stable).sum()} unstable runs"
    sh, sp = h.summary(), p.summary()
    for name in ("overshoot", "settling_time"):
        assert math.isfinite(sh[name]["median"]) and math.isfinite(sh[name]["p95"])
        assert math.isfinite(sp[name]["median"])
    # The paper's comparison: the H-inf loop overshoots and settles less than the PID one.
    assert sh["overshoot"]["median"] < sp["overshoot"]["median"]
    assert sh["settling_time"]["median"] < sp["settling_time"]["median"]
    # Same seed, same plants: the Delta draws are shared.
    np.testing.assert_array_equal(h.delta_gain, p.delta_gain)
    assert set(np.unique(h.delta_kind)) == {0, 1, 2}
    assert np.all(np.abs(h.delta_gain) <= 1)


def test_deterministic_per_seed_and_shard_independent():
    G, W = plant("pitch")
    Kd = hinf("pitch")
    a = monte_carlo(G, W, Kd, n=64, seed=3)
    b = monte_carlo(G, W, Kd, n=64, seed=3)
    c = monte_carlo(G, W, Kd, n=64, seed=4)
    np.testing.assert_array_equal(a.iae, b.iae)
    assert not np.array_equal(a.iae, c.iae)
    # Without the eigenvalue check the (stable) runs are the same runs.
    np.testing.assert_array_equal(monte_carlo(G, W, Kd, n=64, seed=3, check_poles=False).iae, a.iae)
    # Runs 40..63 computed alone are the same runs.
    from quadhinf.runtime import ss_arrays
    from quadhinf.sim.monte_carlo import _continuous
    settings = dict(horizon=2.0, dt=DT, disturbance=0.1, disturbance_time=None, noise=0.02, seed=3, u_limits=None,
                    keep=0)
    part = _linear_shard(_continuous("G", G), _continuous("W", W), (*ss_arrays(Kd), DT), settings,
                         dict(nominal=False, corner=(1.0, 1000.0)), 40, 24)
    np.testing.assert_array_equal(part["iae"], a.iae[40:])


def test_thread_count_does_not_change_results():
    code = ("import warnings, control as ct, numpy as np; warnings.simplefilter('ignore');"
            "from quadhinf import paper; from quadhinf.sim import monte_carlo;"
            "K = ct.c2d(ct.ss(paper.reduced_controller('roll')), 1e-3, 'tustin');"
            "r = monte_carlo(paper.nominal_model('roll'), paper.uncertainty_weight('roll'), K, n=48, seed=9);"
            "print(repr(float(np.sum(r.iae * np.arange(48)))))")
    env = {**os.environ, "RAYON_NUM_THREADS": "1"}
    single = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    here = monte_carlo(paper.nominal_model("roll"), paper.uncertainty_weight("roll"), hinf("roll"), n=48, seed=9)
    assert single.stdout.strip() == repr(float(np.sum(here.iae * np.arange(48))))


def test_unstable_runs_flagged_without_nan_summary():
    G, W = plant("pitch")
    Kd = tustin(8.0 * paper.reduced_controller("pitch"))  # far too much gain for most plants
    res = monte_carlo(G, W, Kd, n=200, seed=1)
    assert (~res.stable).any()
    assert np.all(np.isnan(res.overshoot[~res.stable]))
    summ = res.summary()
    assert summ["n_unstable"] == int((~res.stable).sum())
    for name in ("overshoot", "settling_time", "iae", "u_peak"):
        for q in ("median", "p95", "max"):
            v = summ[name][q]
            assert v is None or not math.isnan(v)
    assert "MonteCarloResult" in repr(res)


def test_actuator_limits_traces_and_progress():
    G, W = plant("roll")
    seen = []
    res = monte_carlo(G, W, Controller(hinf("roll")), n=30, seed=2, u_limits=(-3.0, 3.0), keep=3,
                      progress=lambda done, total: seen.append((done, total)))
    assert np.nanmax(res.u_peak) <= 3.0
    assert len(res.traces) == 3 and [t["index"] for t in res.traces] == [0, 1, 2]
    assert np.max(np.abs(res.traces[0]["u"])) <= 3.0
    assert seen[-1] == (30, 30)
    import matplotlib

    matplotlib.use("Agg")
    axes = res.plot(label="H-inf")
    assert len(axes) == 3 and len(axes[2].lines) == 3

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        monte_carlo(G, W, hinf("roll"), n=20_000, seed=2, progress=stop)


def test_bad_input():
    G, W = plant("pitch")
    Kd = hinf("pitch")
    with pytest.raises(ValueError, match="dt"):
        monte_carlo(G, W, paper.reduced_controller("pitch"), n=10)  # continuous controller
    with pytest.raises(ValueError, match="sample time"):
        monte_carlo(G, W, tustin(paper.reduced_controller("pitch")), n=10, dt=2e-3)
    with pytest.raises(ValueError, match="n must be"):
        monte_carlo(G, W, Kd, n=0)
    with pytest.raises(ValueError, match="n must be"):
        monte_carlo(G, W, Kd, n=-5)
    with pytest.raises(TypeError, match="n must be"):
        monte_carlo(G, W, Kd, n=2.5)
    with pytest.raises(ValueError, match="noise"):
        monte_carlo(G, W, Kd, n=10, noise=float("nan"))
    with pytest.raises(ValueError, match="disturbance"):
        monte_carlo(G, W, Kd, n=10, disturbance=float("inf"))
    with pytest.raises(ValueError, match="G must be continuous"):
        monte_carlo(ct.c2d(G, DT), W, Kd, n=10)
    with pytest.raises(ValueError, match="W must be stable"):
        monte_carlo(G, 1 / (s - 1), Kd, n=10)
    with pytest.raises(ValueError, match="u_limits"):
        monte_carlo(G, W, Kd, n=10, u_limits=(1.0, -1.0))
    with pytest.raises(ValueError, match="backend"):
        monte_carlo(G, W, Kd, n=10, backend="spark")
    with pytest.raises(ValueError, match="non-finite"):
        monte_carlo(ct.ss([[-1.0]], [[1.0]], [[np.nan]], [[0.0]]), W, Kd, n=10)


def test_nonlinear_monte_carlo():
    Kd = hinf("pitch")
    kw = dict(axis="pitch", n=4, horizon=1.0, seed=1, spread=0.15, disturbance=0.0)
    res = monte_carlo_nonlinear(Kd, keep=1, **kw)
    again = monte_carlo_nonlinear(Kd, **kw)
    assert res.stable.all()
    np.testing.assert_array_equal(res.iae, again.iae)
    tr = res.traces[0]
    assert tr["y"].size == 1000
    # The angle follows the 0.1 rad step.
    assert abs(np.mean(tr["y"][600:]) - 0.1) < 0.005
    assert np.all(np.isfinite(res.overshoot)) and np.median(res.settling_time) < 0.6
    with pytest.raises(ValueError, match="spread"):
        monte_carlo_nonlinear(Kd, n=2, spread=1.5)
    with pytest.raises(ValueError, match="axis"):
        monte_carlo_nonlinear(Kd, n=2, axis="yaw")


def test_limits_by_u_min_u_max_equal_the_pair():
    # one name for the actuator limits across the package: u_min/u_max, as Controller and export_controller
    G, W = plant("pitch")
    Kd = hinf("pitch")
    a = monte_carlo(G, W, Kd, n=4, seed=5, u_limits=(-2.0, 2.0), horizon=0.5)
    b = monte_carlo(G, W, Kd, n=4, seed=5, u_min=-2.0, u_max=2.0, horizon=0.5)
    np.testing.assert_array_equal(a.u_peak, b.u_peak)
    with pytest.raises(ValueError, match="not both"):
        monte_carlo(G, W, Kd, n=4, u_limits=(-2.0, 2.0), u_min=-1.0)
    with pytest.raises(ValueError, match="u_min"):
        monte_carlo(G, W, Kd, n=4, u_min=1.0, u_max=-1.0)
