import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.design import control_weight, ideal_loop, sensitivity_weight
from quadhinf.design.weights import damping_from_overshoot


def test_ideal_loop_follows_the_one_percent_settling_rule():
    T = ideal_loop(ts=0.3, overshoot=1e-6)
    den = np.asarray(T.den[0][0]).ravel()
    zeta = damping_from_overshoot(1e-6)
    wn = np.sqrt(den[2])
    assert zeta == pytest.approx(0.9751, abs=1e-4)
    # paper: 2 zeta wn = 30.67, wn^2 = 247.3 (it rounded ln 100 to 4.6: 0.1 % apart)
    assert den[1] == pytest.approx(30.67, rel=2e-3)
    assert den[2] == pytest.approx(247.3, rel=3e-3)
    assert np.log(100) / (zeta * wn) == pytest.approx(0.3, rel=1e-12)


def test_weight_keeps_the_low_frequency_gain_of_a_over_s_ideal():
    a = 0.88
    Ws = sensitivity_weight(ts=0.3, overshoot=1e-6, a=a)
    T = ideal_loop(ts=0.3, overshoot=1e-6)
    S = 1 - T
    for w in (0.1, 1.0, 10.0):
        assert abs(Ws(1j * w)) == pytest.approx(a / abs(S(1j * w)), rel=0.02)
    # same shape as the corrected eq. 3.18; the printed one is 1000x smaller at low frequency
    for w in (0.01, 1.0, 100.0, 1e4):
        ref = abs(paper.sensitivity_weight_corrected(a)(1j * w))
        assert abs(Ws(1j * w)) == pytest.approx(ref, rel=5e-3)
        assert abs(paper.sensitivity_weight_printed(a)(1j * w)) == pytest.approx(ref / 1000, rel=1e-9)
    assert np.all(np.real(Ws.poles()) < 0)
    num, den = np.asarray(Ws.num[0][0]).ravel(), np.asarray(Ws.den[0][0]).ravel()
    assert len(den) > len(num)  # strictly proper


def test_bad_weight_arguments():
    with pytest.raises(ValueError, match="overshoot"):
        sensitivity_weight(ts=0.3, overshoot=10.0)
    with pytest.raises(ValueError, match="ts"):
        sensitivity_weight(ts=-1, overshoot=0.01)
    with pytest.raises(ValueError, match="slow_pole"):
        sensitivity_weight(ts=0.3, overshoot=0.01, slow_pole=50.0)
    with pytest.raises(TypeError, match="a must"):
        sensitivity_weight(ts=0.3, overshoot=0.01, a="big")
    with pytest.raises(ValueError, match="Wu"):
        control_weight(-0.05)
    s = ct.tf("s")
    with pytest.raises(ValueError, match="improper"):
        control_weight(s + 1)
    with pytest.raises(ValueError, match="imaginary axis"):
        control_weight(1 / (s**2 + 4))
    with pytest.raises(ValueError, match="unstable"):
        control_weight(1 / (s - 1))
    assert control_weight(0.05).D[0, 0] == pytest.approx(0.05)
