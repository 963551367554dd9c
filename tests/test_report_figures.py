"""Report figures draw what the models are: an identified model's estimated input delay is in its Bode curve."""

import control as ct
import numpy as np
from ident_synth import TRUTHS, chirp_flight
from quadhinf.ident import fit_tf
from quadhinf.report.figures import _delayed_response


def test_bode_curve_of_an_identified_model_carries_its_delay():
    e = chirp_flight(TRUTHS["3p"], seed=3, noise=0.02, periods=1, period_s=20.0, delay=0.02)
    G = fit_tf(e, poles=3, zeros=0).best()[0]
    assert G.io_delay > 0.005
    w = np.logspace(-1, 1.5, 50)
    rational = np.asarray(ct.frequency_response(G, w).complex).ravel()
    drawn = _delayed_response(G, w)
    np.testing.assert_allclose(np.abs(drawn), np.abs(rational), rtol=1e-12)
    np.testing.assert_allclose(np.unwrap(np.angle(drawn) - np.angle(rational)), -w * G.io_delay, atol=1e-9)
    # a model without an estimated delay (python-control's own) is drawn as it is
    np.testing.assert_allclose(_delayed_response(ct.tf([1.0], [1.0, 1.0]), w),
                               np.asarray(ct.frequency_response(ct.tf([1.0], [1.0, 1.0]), w).complex).ravel())
