import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import hinfnorm
from quadhinf.design import SynthesisError, mixsyn, sensitivity_weight, tune_a

s = ct.tf("s")


def _roots_below(r, limit=5000.0):
    r = np.asarray(r, dtype=complex)
    return np.sort_complex(r[np.abs(r) < limit])


@pytest.fixture(scope="module", params=["pitch", "roll"])
def paper_design(request):
    axis = request.param
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    Ws = paper.sensitivity_weight_corrected(paper.A_GAIN[axis])
    return axis, mixsyn(G, Ws=Ws, Wu=paper.WU, W=W)


def test_gamma_opt_reproduces_the_paper(paper_design):
    axis, d = paper_design
    assert d.gamma_opt == pytest.approx(paper.GAMMA_OPT[axis], rel=3e-3)
    assert d.gamma == pytest.approx(d.gamma_opt * (1 + d.gamma_margin))
    assert d.peaks["total"] <= d.gamma * (1 + 1e-6)
    assert d.peaks["total"] >= d.gamma_opt * (1 - 1e-4)
    for k in ("WsS", "WuU", "WT"):
        assert d.peaks[k] <= d.peaks["total"] * (1 + 1e-9)
    assert d.order == 8
    assert "gamma_opt" in repr(d)


def test_controller_roots_match_the_printed_ones(paper_design):
    axis, d = paper_design
    K_paper = paper.hinf_controller(axis)
    for mine, printed in ((d.controller.poles(), K_paper.poles()), (d.controller.zeros(), K_paper.zeros())):
        mine, printed = _roots_below(mine), _roots_below(printed)
        assert mine.size == printed.size
        for r in printed:
            nearest = mine[np.argmin(np.abs(mine - r))]
            assert abs(nearest - r) <= 0.01 * abs(r), (r, nearest)


def test_nominal_step_meets_the_specs(paper_design):
    axis, d = paper_design
    m = d.step_metrics(2.0)
    assert m["overshoot"] <= 2.0
    assert m["settling_time"] <= 0.35
    assert abs(m["steady_state_error"]) < 1e-3
    # the paper's robustness margin: max |W T| well below 1 (0.42 pitch)
    assert d.peaks["WT"] == pytest.approx({"pitch": 0.418, "roll": 0.319}[axis], abs=0.005)


@pytest.mark.parametrize("axis, expected", [("pitch", 0.4231), ("roll", 0.3268)])
def test_printed_weight_gives_a_useless_optimum(axis, expected):
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    d = mixsyn(G, Ws=paper.sensitivity_weight_printed(paper.A_GAIN[axis]), Wu=paper.WU, W=W)
    assert d.gamma_opt == pytest.approx(expected, rel=3e-3)
    # pinned at DC by |W(0) T(0)| (0.418 pitch): the weighted sensitivity is slack, tracking is poor
    assert d.peaks["WT"] > 0.95 * d.gamma_opt
    assert d.peaks["WsS"] < 0.1 * d.gamma_opt
    assert abs(d.step_metrics(2.0)["steady_state_error"]) > 0.2


def test_given_gamma_and_the_optimum_edge():
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    Ws = paper.sensitivity_weight_corrected(0.88)
    d = mixsyn(G, Ws=Ws, Wu=0.05, W=W, gamma=1.2)
    assert d.gamma == 1.2 and d.gamma_opt is None
    assert d.peaks["total"] <= 1.2
    # closer to the optimum the fast controller pole runs away (towards -5e8 exactly at the edge)
    d_opt = mixsyn(G, Ws=Ws, Wu=0.05, W=W, tol=1e-8)
    fast = []
    for margin in (1e-3, 1e-4, 1e-5):
        p = mixsyn(G, Ws=Ws, Wu=0.05, W=W, gamma=d_opt.gamma_opt * (1 + margin)).controller.poles()
        fast.append(np.max(np.abs(p[np.abs(p + 2.477e4) > 1.0])))
    assert fast[0] < fast[1] < fast[2] and fast[2] > 1e5
    with pytest.raises(SynthesisError, match="below the optimum"):
        mixsyn(G, Ws=Ws, Wu=0.05, W=W, gamma=0.9)


def test_unstable_plants_are_designed_for():
    Ws = sensitivity_weight(ts=1.0, overshoot=0.05, a=0.5)
    W = 2 * (s + 10) / (s + 1000)
    d = mixsyn(10 / s**2, Ws=Ws, Wu=0.01, W=W)  # the double integrator of eq. 2.5
    assert d.notes and "imaginary axis" in d.notes[0]
    assert d.peaks["total"] < 0.6 and d.peaks["total"] <= 1.01 * d.gamma  # the true loop, not the shifted one
    m = d.step_metrics(5.0)
    assert m["settling_time"] < 1.5 and abs(m["steady_state_error"]) < 1e-2
    d = mixsyn(10 / ((s - 2) * (s + 5)), Ws=Ws, Wu=0.01, W=W)
    assert np.all(np.real(d.complementary_sensitivity().poles()) < 0)
    assert hinfnorm(d.sensitivity()) < np.inf


def test_infeasible_and_bad_problems_are_explained():
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    Ws = paper.sensitivity_weight_corrected(0.88)
    with pytest.raises(SynthesisError, match="D12"):
        mixsyn(G, Ws=Ws, Wu=1 / (s + 1), W=1 / (s + 100))
    with pytest.raises(ValueError, match="Ws has a pole on the imaginary axis"):
        mixsyn(G, Ws=1 / s, Wu=0.05, W=W)
    with pytest.raises(ValueError, match="W is unstable"):
        mixsyn(G, Ws=Ws, Wu=0.05, W=1 / (s - 1))
    with pytest.raises(ValueError, match="improper"):
        mixsyn(G, Ws=s**2 / (s + 1), Wu=0.05, W=W)
    with pytest.raises(ValueError, match="discrete"):
        mixsyn(ct.sample_system(G, 1e-3), Ws=Ws, Wu=0.05, W=W)
    with pytest.raises(ValueError, match="discrete"):
        mixsyn(G, Ws=ct.sample_system(Ws, 1e-3), Wu=0.05, W=W)
    with pytest.raises(ValueError, match="gamma_margin"):
        mixsyn(G, Ws=Ws, Wu=0.05, W=W, gamma_margin=2.0)
    with pytest.raises(TypeError, match="G must"):
        mixsyn("G", Ws=Ws, Wu=0.05, W=W)


def test_tune_a_finds_the_largest_admissible_gain():
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    a, d = tune_a(G, W=W, tol=1e-3)
    assert d.gamma <= 1.0
    # the weight from specs rounds ln(100) differently than the paper: a lands near its 0.88
    assert 0.8 < a < 0.95
    d_more = mixsyn(G, Ws=sensitivity_weight(ts=0.3, overshoot=1e-6, a=a * 1.01), Wu=0.05, W=W)
    assert d_more.gamma > 1.0
    with pytest.raises(SynthesisError, match="gamma_max"):
        tune_a(G, W=W * 10, tol=1e-2)
