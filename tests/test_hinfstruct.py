"""design.hinfstruct: fixed-structure H-inf tuning on the paper's pitch problem and small known-optimum cases."""

import math

import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import hinfnorm
from quadhinf.design import GeneralizedPlant, mixsyn, pid
from quadhinf.design.hinfstruct import _generalized, _ProblemData, hinfstruct, structure_block
from quadhinf.design.hinfstruct_blocks import TunableSS, realp

AXIS = "pitch"


@pytest.fixture(scope="module")
def problem():
    G, W = paper.nominal_model(AXIS), paper.uncertainty_weight(AXIS)
    Ws = paper.sensitivity_weight_corrected(paper.A_GAIN[AXIS])
    return G, W, Ws


def _core_problem(G, Ws, W, block, per_decade=40):
    P = _generalized(0, G, Ws, paper.WU, W, block)
    tp = block.tape()
    data = _ProblemData(((P.A, P.B, P.C, P.D, P.nw, P.ny, None),), (tp.code, tp.a, tp.b, tp.value, *tp.entries),
                        block.names, (block.nk, block.ny, 1), tuple(block.lower), tuple(block.upper), per_decade)
    return P, data.build()


def test_core_norm_and_gradient_match_the_closed_loop(problem):
    G, W, Ws = problem
    block = structure_block("pid", tune_n=True)
    P, core = _core_problem(G, Ws, W, block)
    theta = np.array([0.02, 8.0, 1.2, 80.0])  # kd, ki, kp, n (block order: sorted names)
    assert block.names == ("kd", "ki", "kp", "n")
    ev = core.evaluate(list(theta))
    exact = hinfnorm(P.lft(block.value(theta)))
    assert ev["stable"] == [True]
    assert ev["norm"][0] == pytest.approx(exact, rel=1e-6)
    g = ev["grad"][0]
    for q in range(theta.size):
        h = 1e-6 * theta[q]
        tp, tm = theta.copy(), theta.copy()
        tp[q] += h
        tm[q] -= h
        fd = (core.evaluate(list(tp))["norm"][0] - core.evaluate(list(tm))["norm"][0]) / (2 * h)
        assert g[q] == pytest.approx(fd, rel=1e-4, abs=1e-8), block.names[q]


def test_tuned_pid_beats_the_paper_pid(problem):
    G, W, Ws = problem
    kp, ki, kd = paper.PID_GAINS[AXIS]
    paper_norm = hinfnorm(GeneralizedPlant.mixsyn(G, Ws=Ws, Wu=paper.WU, W=W).lft(pid(kp, ki, kd)))
    d = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kp": kp, "ki": ki, "kd": kd}, n_starts=2)
    assert d.norm < paper_norm - 0.1
    # the certified norm is the closed loop's, and the controller is design.pid's form at the gains
    assert d.norm == pytest.approx(hinfnorm(d.closed_loop()), rel=1e-9)
    ref = pid(d.gains["kp"], d.gains["ki"], d.gains["kd"])
    w = np.logspace(-2, 3, 50)
    np.testing.assert_allclose(d.controller(1j * w), ref(1j * w), rtol=1e-9)
    assert d.norm == pytest.approx(d.objective, rel=1e-5)
    assert set(d.peaks()) == {"WsS", "WuU", "WT", "total"}


def test_determinism_per_seed(problem):
    G, W, Ws = problem
    a = hinfstruct(G, "pdf", Ws=Ws, Wu=paper.WU, W=W, n_starts=3, seed=5, max_iter=30)
    b = hinfstruct(G, "pdf", Ws=Ws, Wu=paper.WU, W=W, n_starts=3, seed=5, max_iter=30)
    c = hinfstruct(G, "pdf", Ws=Ws, Wu=paper.WU, W=W, n_starts=3, seed=6, max_iter=30)
    assert a.gains == b.gains
    assert [r["start"] for r in a.starts] == [r["start"] for r in b.starts]
    assert [r["start"] for r in a.starts][1:] != [r["start"] for r in c.starts][1:]


def test_structure_containing_the_full_order_optimum_reaches_gamma_opt():
    # small problem: the full-order optimum K* is inside the family theta1 * K*(s) scaled in its output and
    # theta2 on its feed-through, optimum at (1, 1)
    s = ct.tf("s")
    G = 10 / ((s + 1) * (s + 4))
    Ws = 0.5 * (s + 10) / (s + 0.01) / 10
    W = 0.2 * (s + 2) / (s + 50)
    dsn = mixsyn(G, Ws=Ws, Wu=0.1, W=W)
    A, B, C, D = (np.asarray(m, float) for m in (dsn.controller.A, dsn.controller.B, dsn.controller.C,
                                                   dsn.controller.D))
    t1, t2 = realp("t1", 0.6, lower=0.0), realp("t2", 1.5, lower=0.0)
    block = TunableSS(A.tolist(), B.tolist(), [[t1 * c for c in C[0]]], [[t2 * D[0, 0]]], name="scaled K*")
    d = hinfstruct(G, block, Ws=Ws, Wu=0.1, W=W, n_starts=1)
    assert d.norm >= dsn.gamma_opt * (1 - 1e-6)
    assert d.norm <= dsn.gamma * (1 + 1e-4)
    assert d.gains["t1"] == pytest.approx(1.0, abs=0.02)


def test_bad_input_is_a_clear_error(problem):
    G, W, Ws = problem
    with pytest.raises(ValueError, match="x0 does not stabilise plants\\[0\\]"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kp": 50.0, "ki": 1.0, "kd": 1e-3})
    with pytest.raises(ValueError, match="x0: kp = -1"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kp": -1.0, "ki": 1.0, "kd": 1e-3})
    with pytest.raises(ValueError, match="bounds of kp"):
        realp("kp", 1.0, lower=2.0, upper=1.0)
    with pytest.raises(ValueError, match="structure must be one of"):
        hinfstruct(G, "lqg", Ws=Ws, Wu=paper.WU, W=W)
    with pytest.raises(ValueError, match="x0: unknown parameter"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kq": 1.0})
    with pytest.raises(TypeError, match="plants"):
        hinfstruct("G", "pid", Ws=Ws, Wu=paper.WU, W=W)
    with pytest.raises(ValueError, match="n_starts"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, n_starts=0)


def test_two_degree_of_freedom_and_discrete_structures(problem):
    G, W, Ws = problem
    d = hinfstruct(G, "pi-d", Ws=Ws, Wu=paper.WU, W=W, n_starts=1, max_iter=40)
    assert d.controller.ninputs == 2 and math.isfinite(d.norm)
    assert d.robust_stability() < 1.0
    dd = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, n_starts=1, dt=1e-3, max_iter=40)
    assert dd.controller.dt == 1e-3
    cont = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, n_starts=1, max_iter=40)
    # at 1 kHz the discrete tuning lands close to the continuous one
    assert dd.norm == pytest.approx(cont.norm, rel=0.05)


def test_constrained_pid_meets_the_paper_step_specs(problem):
    # the norm-optimal PID overshoots 12.9 %: a peak-|T| constraint trades a little norm for the paper's specs
    G, W, Ws = problem
    kp, ki, kd = paper.PID_GAINS[AXIS]
    paper_norm = hinfnorm(GeneralizedPlant.mixsyn(G, Ws=Ws, Wu=paper.WU, W=W).lft(pid(kp, ki, kd)))
    free = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kp": kp, "ki": ki, "kd": kd}, n_starts=1)
    d = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0={"kp": kp, "ki": ki, "kd": kd}, n_starts=1,
                   constraints={"max_complementary": 1.03})
    assert d.constraints["max_complementary"] <= 1 + 1e-6
    assert free.norm <= d.norm < paper_norm
    m, ref = d.step_metrics(), pid_step_metrics(G, kp, ki, kd)
    assert m["overshoot"] < ref["overshoot"] and m["settling_time"] < ref["settling_time"]


def pid_step_metrics(G, kp, ki, kd):
    from quadhinf.analysis.step import step_metrics

    t = np.arange(0, 2.0005, 1e-3)
    y = ct.forced_response(ct.feedback(G * pid(kp, ki, kd), 1), t, np.ones_like(t)).outputs
    return step_metrics(t, np.asarray(y).ravel())


def test_bad_constraints_are_clear_errors(problem):
    G, W, Ws = problem
    with pytest.raises(ValueError, match="unknown key"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, constraints={"overshoot": 5})
    with pytest.raises(ValueError, match="disk_margin"):
        hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, constraints={"disk_margin": -1})


def test_dask_starts_equal_local(problem):
    distributed = pytest.importorskip("dask.distributed")
    G, W, Ws = problem
    kw = dict(Ws=Ws, Wu=paper.WU, W=W, n_starts=3, seed=3, max_iter=20)
    local = hinfstruct(G, "pid", **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = hinfstruct(G, "pid", client=client, **kw)
    assert remote.gains == local.gains
    assert [r["theta"] for r in remote.starts] == [r["theta"] for r in local.starts]
