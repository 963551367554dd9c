"""The embedded campaign end to end: identified nominal model, W from cover, tune_a, a controller that works."""

import numpy as np
import pytest
from quadhinf.analysis import hinfnorm
from quadhinf.datasets import paper_flights
from quadhinf.design import reduce, tune_a
from quadhinf.ident import estimate_frf, fit_tf, select_nominal
from quadhinf.uncertainty import cover, profiles


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_campaign_design(axis):
    flights = paper_flights(axis)
    best = fit_tf(flights).best()
    _, G0 = select_nominal(best)
    # cover over the band the chirps excited: beyond it the fitted models are extrapolations
    band = estimate_frf(flights[0]).omega
    omega = np.logspace(np.log10(band.min()), np.log10(band.max()), 300)
    W = cover(best, G0, order=2, omega=omega)
    assert np.all(np.abs(np.asarray(W(1j * omega)).ravel()) >= profiles(best, G0, omega).max(axis=0))
    assert np.all(np.real(W.poles()) < 0) and np.all(np.real(W.zeros()) < 0)
    a, d = tune_a(G0, W=W, tol=1e-3)
    assert 0.5 < a < 1.5
    assert d.gamma < 1.0 and d.peaks["total"] < 1.0
    m = d.step_metrics(3.0)
    assert m["settling_time"] <= 0.4
    assert m["overshoot"] <= 5.0
    # robust stability margin of the design: |W T| < 1
    assert hinfnorm(d.complementary_sensitivity() * W) < 1.0
    assert reduce(d, 6).nstates == 6
