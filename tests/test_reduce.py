import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import step_metrics
from quadhinf.design import discretize, mixsyn, reduce
from quadhinf.design.discretize import discrete_loop, discrete_step
from quadhinf.design.reduce import reduction


@pytest.fixture(scope="module", params=["pitch", "roll"])
def design(request):
    axis = request.param
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    return axis, mixsyn(G, Ws=paper.sensitivity_weight_corrected(paper.A_GAIN[axis]), Wu=paper.WU, W=W)


def _settling(G, K):
    t = np.linspace(0, 2, 2001)
    return step_metrics(t, ct.step_response(ct.feedback(G * K, 1), t).outputs)["settling_time"]


def test_sixth_order_keeps_gamma_and_settling(design):
    axis, d = design
    r = reduction(d, 6)
    assert r.controller.nstates == 6
    assert r.n_slow == 1  # the near-integrator at -0.001 is kept exactly
    assert np.min(np.abs(r.controller.poles() + 1e-3)) < 1e-9
    assert r.gamma < 1.0
    assert np.all(np.diff(r.hsv) <= 0) and r.error_bound == pytest.approx(2 * r.hsv[5:].sum())
    ts_full = d.step_metrics()["settling_time"]
    assert _settling(d.plant, r.controller) == pytest.approx(ts_full, rel=0.10)
    # the roots of the paper's 6th-order controller (pitch: 461.5, 45.87, 5.903 / 1000, 25.13, 0.001)
    printed = paper.reduced_controller(axis)
    for mine, ref in ((r.controller.zeros(), printed.zeros()), (r.controller.poles(), printed.poles())):
        for z in ref[np.abs(ref) < 5000]:
            assert np.min(np.abs(mine - z)) <= 0.02 * abs(z)


def test_dc_matching_variant_and_bad_orders(design):
    axis, d = design
    r = reduction(d, 6, match_dc=True)
    assert r.gamma < 1.0
    K = d.controller
    assert abs(r.controller(1e-6j)) == pytest.approx(abs(K(1e-6j)), rel=1e-6)
    with pytest.raises(ValueError, match="order"):
        reduce(K, 8)
    with pytest.raises(ValueError, match="order"):
        reduce(K, 0)
    with pytest.raises(TypeError, match="order"):
        reduce(K, 6.0)
    with pytest.raises(ValueError, match="discrete"):
        reduce(discretize(K), 6)


def test_one_kilohertz_discrete_loop(design):
    axis, d = design
    G = d.plant
    Kr = reduce(d, 6)
    ts_full = d.step_metrics()["settling_time"]
    for method, kw in (("tustin", {}), ("tustin", {"prewarp": 50.0})):
        Kd = discretize(Kr, 1e-3, method, plant=G, **kw)
        assert Kd.dt == 1e-3
        T = discrete_loop(G, Kd)
        assert np.all(np.abs(T.poles()) < 1)
        t, y = discrete_step(G, Kd)
        assert step_metrics(t, y)["settling_time"] == pytest.approx(ts_full, rel=0.10)
    Kz = discretize(Kr, 1e-3, "zoh", plant=G)
    assert np.all(np.abs(discrete_loop(G, Kz).poles()) < 1)


def test_discretize_bad_input():
    K = ct.tf([1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="dt"):
        discretize(K, dt=0.0)
    with pytest.raises(ValueError, match="method"):
        discretize(K, method="euler")
    with pytest.raises(ValueError, match="prewarp"):
        discretize(K, 1e-3, prewarp=1e5)
    Kd = discretize(K, 1e-3)
    with pytest.raises(ValueError, match="already discrete"):
        discretize(Kd)
    with pytest.raises(ValueError, match="sample times differ"):
        discrete_loop(ct.sample_system(ct.tf([1.0], [1.0, 2.0]), 2e-3), Kd)
    # a loop that the slow sample time destabilises is refused when the plant is given
    fast = ct.tf([2000.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="unstable"):
        discretize(ct.tf([1.0], [1.0]), 1e-2, "zoh", plant=fast * 20)
