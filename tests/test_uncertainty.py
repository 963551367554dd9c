import control as ct
import numpy as np
import pytest
from ident_synth import with_delay
from quadhinf import paper
from quadhinf.uncertainty import cover, cover_result, profiles

s = ct.tf("s")
G0 = paper.nominal_model("pitch")
OMEGA = np.logspace(-1, 3, 300)


def _mag(sys, w):
    return np.abs(np.asarray(sys(1j * w)).ravel())


def _perturbed_set():
    """Models like the paper's spread: gain, pole and resonance shifts around the pitch nominal."""
    out = []
    for k, (g, p, wn, z) in enumerate([(1.1, 5.0, 19.0, 0.25), (0.9, 6.0, 20.5, 0.27), (1.05, 4.5, 18.5, 0.3),
                                       (0.95, 5.8, 21.0, 0.22), (1.0, 5.373, 19.76, 0.256)]):
        m = g * 1547.4 * (5.373 * 390.4) / (p * wn**2) / ((s + p) * (s**2 + 2 * z * wn * s + wn**2))
        out.append(m * (1 + 0.02 * k * s / (s + 200)))
    return out


def test_profiles_are_relative_errors():
    d = 0.2 * (s + 5) / (s + 50)
    prof = profiles([G0 * (1 + d), G0, G0 * (1 - d)], G0, OMEGA)
    assert prof.shape == (3, OMEGA.size)
    np.testing.assert_allclose(prof[0], _mag(d, OMEGA), rtol=1e-9)
    np.testing.assert_allclose(prof[1], 0.0, atol=1e-12)
    np.testing.assert_allclose(prof[2], _mag(d, OMEGA), rtol=1e-9)


def test_profiles_include_the_models_delays():
    # An identified model is its rational part and its io_delay together: two flights that differ only in
    # delay differ by |exp(-jw d) - 1|, and a delayed nominal is compared as delayed too.
    prof = profiles([with_delay(G0, 0.02), with_delay(G0, 0.0)], G0, OMEGA)
    np.testing.assert_allclose(prof[0], np.abs(np.exp(-1j * OMEGA * 0.02) - 1.0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(prof[1], 0.0, atol=1e-12)
    same = profiles([with_delay(G0, 0.02)], with_delay(G0, 0.02), OMEGA)
    np.testing.assert_allclose(same, 0.0, atol=1e-12)
    # A state-space model keeps its delay through the conversion.
    ss = ct.ss(G0)
    ss.io_delay = 0.02
    np.testing.assert_allclose(profiles([ss], G0, OMEGA), prof[:1], rtol=1e-6, atol=1e-9)
    # The cover then holds the delay spread: above the band of the phase lag it reaches 2 near w = pi / d.
    W = cover([with_delay(G0, 0.02), G0 * 1.05], G0, order=2, omega=np.logspace(-1, 2, 200))
    assert _mag(W, np.array([100.0]))[0] >= np.abs(np.exp(-1j * 100.0 * 0.02) - 1.0)
    for bad in (-0.01, float("nan"), "x"):
        with pytest.raises(ValueError, match="io_delay"):
            profiles([with_delay(G0, 0.0)], with_delay(G0, bad), OMEGA)


def test_cover_recovers_a_known_weight():
    d = 0.2 * (s + 5) / (s + 50)
    res = cover_result([G0 * (1 + d), G0 * (1 - d)], G0, order=1, omega=OMEGA)
    assert res.margin >= 0
    assert res.tightness_db < 0.05  # the exact first-order weight is found
    np.testing.assert_allclose(np.sort(-res.W.poles().real), [50.0], rtol=0.02)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_cover_bounds_every_profile_and_is_stable_minimum_phase(order):
    models = _perturbed_set()
    W = cover(models, G0, order=order, omega=OMEGA)
    env = profiles(models, G0, OMEGA).max(axis=0)
    assert np.all(_mag(W, OMEGA) >= env)
    assert np.all(np.real(W.poles()) < 0) and np.all(np.real(W.zeros()) < 0)
    assert len(W.poles()) == order
    assert 0 <= W.tightness < 20
    assert W.cover.margin >= 0


def test_higher_order_is_at_least_as_tight_and_default_grid():
    models = _perturbed_set()
    t = [cover_result(models, G0, order=n, omega=OMEGA).tightness_db for n in (0, 1, 2, 3)]
    assert all(b <= a + 0.05 for a, b in zip(t, t[1:], strict=False))
    res = cover_result(models, G0)  # default grid spans the models' dynamics
    assert res.omega[0] <= 0.1 and res.omega[-1] >= 1000
    assert res.margin >= 0


def test_bad_input():
    with pytest.raises(ValueError, match="empty"):
        cover([], G0)
    with pytest.raises(TypeError, match="list"):
        cover(G0, G0)
    with pytest.raises(ValueError, match="order"):
        cover([G0 * 1.1], G0, order=-1)
    with pytest.raises(TypeError, match="order"):
        cover([G0 * 1.1], G0, order=1.5)
    with pytest.raises(ValueError, match="increasing"):
        cover([G0 * 1.1], G0, omega=OMEGA[::-1])
    with pytest.raises(ValueError, match="discrete"):
        cover([ct.sample_system(G0, 0.01)], G0)
    with pytest.raises(ValueError, match="no uncertainty"):
        cover([G0, G0], G0, omega=OMEGA)
