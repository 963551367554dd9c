"""Report figures draw what the models are: an identified model's estimated input delay is in its Bode curve."""

import control as ct
import numpy as np
from ident_synth import TRUTHS, chirp_flight
from quadhinf._lti import freqresp
from quadhinf.ident import estimate_frf, fit_tf


def test_bode_curve_of_an_identified_model_carries_its_delay():
    e = chirp_flight(TRUTHS["3p"], seed=3, noise=0.02, periods=1, period_s=20.0, delay=0.02)
    G = fit_tf(e, poles=3, zeros=0).best()[0]
    assert G.io_delay > 0.005
    w = np.logspace(-1, 1.5, 50)
    rational = np.asarray(ct.frequency_response(G, w).complex).ravel()
    drawn = freqresp(G, w)
    np.testing.assert_allclose(np.abs(drawn), np.abs(rational), rtol=1e-12)
    np.testing.assert_allclose(np.unwrap(np.angle(drawn) - np.angle(rational)), -w * G.io_delay, atol=1e-9)
    # a model without an estimated delay (python-control's own) is drawn as it is
    np.testing.assert_allclose(freqresp(ct.tf([1.0], [1.0, 1.0]), w),
                               np.asarray(ct.frequency_response(ct.tf([1.0], [1.0, 1.0]), w).complex).ravel())


def test_frf_plot_draws_a_fit_with_its_delay():
    import matplotlib

    matplotlib.use("Agg")
    e = chirp_flight(TRUTHS["3p"], seed=4, noise=0.02, periods=1, period_s=20.0, delay=0.02)
    G = fit_tf(e, poles=3, zeros=0).best()[0]
    frf = estimate_frf(e)
    fig = frf.plot([G])
    phase = fig.axes[1].get_lines()[1].get_ydata()  # the model's phase curve (after the FRF's points)
    want = np.degrees(np.unwrap(np.angle(freqresp(G, frf.omega))))
    np.testing.assert_allclose(phase, want, atol=1e-9)
    rational = np.degrees(np.unwrap(np.angle(np.asarray(G(1j * frf.omega)).ravel())))
    assert np.max(np.abs(phase - rational)) > 10.0  # the delay's phase is there
