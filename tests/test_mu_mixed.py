"""Loop-level mixed mu (a real gain range beside the complex cover) and robstab's margin and perturbation."""

import control as ct
import numpy as np
import pytest
from paper_loops import paper_problem, response
from quadhinf import paper
from quadhinf._lti import siso_ss
from quadhinf.analysis import mu, robstab, ssv
from quadhinf.analysis.mu import mixed_loop_matrices
from quadhinf.analysis.robstab import allpass_with_value

OMEGA = np.logspace(-1, 3, 250)


def test_real_gain_raises_mu_and_bounds_are_close():
    G, W, K, Ws = paper_problem("pitch")
    c = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA)
    m = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA, real_gain=(0.8, 1.2))
    assert m["real_gain_nominal"] == pytest.approx(1.0) and m["real_gain_spread"] == pytest.approx(0.2)
    assert np.all(m["robust_stability"] >= c["robust_stability"] * (1 - 1e-9))
    assert np.all(m["robust_performance"] >= c["robust_performance"] * (1 - 1e-6))
    for up, lo in (("robust_stability", "robust_stability_lower"), ("robust_performance", "robust_performance_lower")):
        assert np.all(m[lo] <= m[up] * (1 + 1e-9))
        assert np.max(1 - m[lo] / m[up]) < 0.10
    # Mixed RS is below mu with the gain taken as a complex scalar (a relaxation of the same structure).
    mats = {n: siso_ss(n, v)[0] for n, v in {"G": G, "K": K, "W": W, "Ws": Ws, "Wu": paper.WU}.items()}
    mm = mixed_loop_matrices(mats, OMEGA, None, 0.2)[:, :2, :2]
    up_c, _ = ssv(mm, [("complex", 1), ("complex", 1)])
    assert np.all(m["robust_stability"] <= up_c * (1 + 1e-6))
    assert np.max(up_c / m["robust_stability"]) > 1.05


def test_stable_inside_the_margin_for_every_gain():
    # Inside the margin every real gain of the scaled range gives a loop whose complex RS is below 1/margin.
    G, W, K, _ = paper_problem("roll")
    rs = robstab(G, W, K, real_gain=(0.7, 1.3), omega=OMEGA)
    assert rs.margin_lower <= rs.margin_upper * (1 + 1e-9)
    assert rs.margin_upper <= rs.margin_lower * 1.1
    s = 0.98 * rs.margin_lower
    g, k, w = (response(x, OMEGA) for x in (G, K, W))
    for delta in np.linspace(-1, 1, 21):
        gain = 1.0 + 0.3 * s * delta
        assert np.all(np.real(ct.poles(ct.feedback(gain * G * K, 1))) < 0)
        T = gain * g * k / (1 + gain * g * k)
        assert s * np.max(np.abs(w * T)) < 1.0


@pytest.mark.parametrize("real_gain", [None, (0.8, 1.25)])
def test_destabilising_perturbation_puts_a_pole_on_the_axis(real_gain):
    G, W, K, _ = paper_problem("pitch")
    rs = robstab(G, W, K, real_gain=real_gain, omega=OMEGA)
    assert rs.delta_tf(1j * rs.critical_frequency) == pytest.approx(rs.delta, rel=1e-9)
    assert np.all(np.real(ct.poles(rs.delta_tf)) < 0)
    poles = ct.poles(ct.feedback(rs.perturbed_plant * K, 1))
    i = int(np.argmin(np.abs(poles - 1j * rs.critical_frequency)))
    assert abs(poles[i].real) < 1e-6 * rs.critical_frequency
    assert abs(poles[i].imag - rs.critical_frequency) < 1e-6 * rs.critical_frequency
    # The perturbation's size is the margin (upper bound): the largest normalised part is 1 / mu_lower.
    r = 0.0 if real_gain is None else (real_gain[1] - real_gain[0]) / sum(real_gain)
    g0 = 1.0 if real_gain is None else sum(real_gain) / 2
    size = max(abs(rs.delta), abs(rs.gain / g0 - 1) / r if r else 0.0)
    assert size == pytest.approx(rs.margin_upper, rel=1e-8)
    if real_gain is None:
        # Complex cover only: the margin is 1 / max |W T|, exactly.
        g, k, w = (response(x, OMEGA) for x in (G, K, W))
        assert rs.margin_lower == pytest.approx(1 / np.max(np.abs(w * g * k / (1 + g * k))), rel=1e-3)
    assert "margin in" in repr(rs)


def test_allpass_takes_the_value():
    for v in (0.5, -0.5, 0.3 - 0.2j, -1 + 1j, 2j, -2j):
        h = allpass_with_value(v, 7.0)
        assert complex(h(7j)) == pytest.approx(v, rel=1e-12, abs=1e-12)
        assert np.all(np.real(ct.poles(h)) < 0)
    assert allpass_with_value(0.0, 1.0)(1j) == 0


def test_bad_real_gain():
    G, W, K, Ws = paper_problem("pitch")
    for bad in ((1.2, 0.8), (0.0, 1.0), (np.nan, 1.0), (1.0,), "ab"):
        with pytest.raises(ValueError, match="real_gain"):
            mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=OMEGA, real_gain=bad)
    with pytest.raises(ValueError, match="real_gain"):
        robstab(G, W, K, real_gain=(2.0, 1.0))
    with pytest.raises(ValueError, match="does not stabilise"):
        robstab(G, W, 20.0 * K, omega=OMEGA)
