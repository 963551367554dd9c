import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import hinfnorm, sweep_peak


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_matches_dense_sweep_and_slycot_on_paper_loops(axis):
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    T = ct.feedback(G * paper.hinf_controller(axis), 1)
    WT = ct.minreal(ct.ss(W) * ct.ss(T), verbose=False)
    norm, w = hinfnorm(WT, return_frequency=True)
    dense, wd = sweep_peak(WT, np.concatenate([[0.0], np.logspace(-2, 4, 3001)]))
    assert norm == pytest.approx(dense, rel=1e-6)
    assert norm >= dense * (1 - 1e-12)
    assert w == pytest.approx(wd, rel=1e-2, abs=1e-3)
    assert norm == pytest.approx(ct.linfnorm(ct.ss(WT))[0], rel=1e-6)


def test_known_values_and_special_cases():
    s = ct.tf("s")
    zeta, wn = 0.05, 3.0
    res = wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)
    assert hinfnorm(res) == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-9)
    assert hinfnorm(2.5) == pytest.approx(2.5)
    assert hinfnorm(1 / (s - 1)) == np.inf  # unstable: no H-inf norm
    assert hinfnorm(1 / (s - 1), linf=True) == pytest.approx(1.0)
    assert hinfnorm(1 / s) == np.inf
    # discrete: the ZOH of a stable lag keeps its DC gain as the peak
    Gd = ct.sample_system(ct.tf([4.0], [1, 2]), 0.01)
    n, w = hinfnorm(Gd, return_frequency=True)
    assert n == pytest.approx(2.0, rel=1e-9) and w == pytest.approx(0.0, abs=1e-6)
    # discrete resonance against a dense sweep up to Nyquist
    Rd = ct.sample_system(res, 0.05, method="tustin")
    assert hinfnorm(Rd) == pytest.approx(sweep_peak(Rd, np.linspace(0, np.pi / 0.05, 3001))[0], rel=1e-6)


def test_mimo_and_bad_input():
    sys = ct.ss(np.diag([-1.0, -2.0]), np.eye(2), np.array([[1.0, 1.0], [0.0, 3.0]]), np.zeros((2, 2)))
    sv = max(np.linalg.svd(np.array([[1.0, 0.5], [0.0, 1.5]]), compute_uv=False))
    assert hinfnorm(sys) == pytest.approx(sv, rel=1e-9)  # peak at DC
    with pytest.raises(TypeError, match="sys"):
        hinfnorm("not a system")
    with pytest.raises(ValueError, match="tol"):
        hinfnorm(1.0, tol=0.5)
    with pytest.raises(ValueError, match="dt=True"):
        hinfnorm(ct.tf([1], [1, 0.5], True))


def test_random_systems_agree_with_ab13dd():
    rng = np.random.default_rng(7)
    for _ in range(40):
        n, m, p = (int(v) for v in rng.integers(1, [10, 3, 3]))
        M = rng.standard_normal((n, n))
        A = (M - (np.max(np.linalg.eigvals(M).real) + rng.uniform(0.05, 2.0)) * np.eye(n)) * 10 ** rng.uniform(-2, 2)
        sys = ct.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m)))
        if rng.random() < 0.3:
            sys = ct.sample_system(sys, 0.01)
        assert hinfnorm(sys, linf=True) == pytest.approx(ct.linfnorm(sys)[0], rel=1e-6)


@pytest.mark.parametrize("wn", [1e80, 1e120])
def test_extreme_magnitudes_return_the_scale_free_norm(wn):
    # issue 13: these looped forever in the balancing once squared norms overflowed
    assert hinfnorm(ct.ss([[-1e78]], [[1]], [[1e78]], [[0]])) == pytest.approx(1.0, rel=1e-9)
    zeta = 0.1
    res = ct.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    norm, w = hinfnorm(res, return_frequency=True)
    assert norm == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-7)
    assert w == pytest.approx(wn * np.sqrt(1 - 2 * zeta**2), rel=1e-3)
