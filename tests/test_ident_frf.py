"""FRF estimation on synthetic chirp flights from known models."""

import numpy as np
import pytest
from ident_synth import TRUTHS, chirp_flight
from quadhinf import Experiment
from quadhinf.ident import FRF, estimate_frf


@pytest.fixture(scope="module")
def flight3():
    return chirp_flight(TRUTHS["3p"], seed=3)


def test_periodic_chirp_is_period_averaged_and_matches_the_truth(flight3):
    frf = estimate_frf(flight3)
    assert frf.averaging == "periods" and frf.n_averages == 2
    lo, hi = frf.band_hz
    assert lo <= 0.05 and 5.0 <= hi < 6.0
    g = np.asarray(TRUTHS["3p"](1j * frf.omega)).ravel()
    excited = (frf.omega >= 2 * np.pi * 0.05) & (frf.omega <= 2 * np.pi * 5.0)
    err = np.abs(frf.response / g - 1)[excited]
    # Few periods of a sweep that spends 1/100 of its time per Hz at 5 Hz: the top bins are noisier.
    assert np.median(err) < 0.01 and np.max(err) < 0.25
    assert np.median(frf.coherence[excited]) > 0.99
    assert frf.experiment is flight3


def test_band_override_and_welch(flight3):
    frf = estimate_frf(flight3, fmin_hz=0.2, fmax_hz=2.0)
    assert frf.band_hz[0] >= 0.2 - 1e-9 and frf.band_hz[1] <= 2.0 + 1e-9
    w = estimate_frf(flight3, segment_s=16.0)
    assert w.averaging == "welch" and w.n_averages > 5
    g = np.asarray(TRUTHS["3p"](1j * w.omega)).ravel()
    mid = (w.omega > 2 * np.pi * 0.2) & (w.omega < 2 * np.pi * 4)
    assert np.median(np.abs(w.response / g - 1)[mid]) < 0.03


def test_bad_input_is_a_value_error(flight3):
    t = np.arange(4000) * 0.002
    flat = Experiment(t, np.full(t.size, 0.1), np.sin(t), axis="roll")
    with pytest.raises(ValueError, match="flat"):
        estimate_frf(flat)
    rng = np.random.default_rng(0)
    unrelated = Experiment(t, rng.standard_normal(t.size), rng.standard_normal(t.size), axis="roll")
    with pytest.raises(ValueError, match="no coherent band"):
        estimate_frf(unrelated)
    with pytest.raises(ValueError, match="fmin_hz"):
        estimate_frf(flight3, fmin_hz=-1.0)
    with pytest.raises(ValueError, match="fmin_hz"):
        estimate_frf(flight3, fmin_hz=3.0, fmax_hz=1.0)
    with pytest.raises(TypeError, match="experiment"):
        estimate_frf(np.zeros(100))
    with pytest.raises(ValueError, match="non-finite"):
        FRF([1.0, 2.0], [1.0, np.nan])


def test_plot_draws_bode_and_coherence(flight3):
    import matplotlib

    matplotlib.use("Agg")
    frf = estimate_frf(flight3)
    fig = frf.plot([TRUTHS["3p"]])
    assert len(fig.axes) == 3
    assert "FRF" in repr(frf)
