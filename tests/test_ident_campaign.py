"""The embedded simulated campaign (quadhinf.datasets.paper_flights): structure and nominal vs the paper."""

import control as ct
import numpy as np
import pytest
from quadhinf import datasets, paper
from quadhinf.ident import fit_tf, select_nominal


@pytest.fixture(scope="module", params=["pitch", "roll"])
def campaign(request):
    axis = request.param
    table = fit_tf(datasets.paper_flights(axis, seed=0))
    return axis, table


@pytest.mark.parametrize("criterion", ["evidence", "fit"])
def test_best_models_are_mostly_three_poles_no_zero(campaign, criterion):
    # The paper's finding, under both rules: the default evidence rule (BIC on the effective sample count) is the
    # one a user gets and the one that is statistically sound here (the simulated closed loop is of higher order
    # than every candidate, so the residuals stay coloured and the plain BIC on all 30-60k samples would reward
    # 4-5 poles); "fit" is the paper's own rule (best fit percent), the one the reproduction pipeline applies.
    axis, table = campaign
    rows = table.best_rows(criterion=criterion)
    n30 = sum((r["n_poles"], r["n_zeros"]) == (3, 0) for r in rows)
    assert n30 > len(rows) / 2, [(r["n_poles"], r["n_zeros"]) for r in rows]
    assert all(r["method"] == "output error" and r["converged"] for r in rows)
    # The residuals are coloured: far fewer effective samples than samples.
    assert all(r["n_eff"] < 0.2 * r["n_residuals"] for r in rows)


def test_nominal_is_close_to_the_papers_model(campaign):
    axis, table = campaign
    _, g0 = select_nominal(table.best())
    gp = paper.nominal_model(axis)
    assert abs(ct.dcgain(g0) / ct.dcgain(gp) - 1) < 0.05
    for p in gp.poles():
        assert np.min(np.abs(g0.poles() - p)) < 0.15 * abs(p)
    w = 2 * np.pi * np.logspace(np.log10(0.05), np.log10(5.0), 100)
    rel = np.abs(np.asarray(g0(1j * w)).ravel() / np.asarray(gp(1j * w)).ravel() - 1)
    assert np.max(rel) < 0.3
