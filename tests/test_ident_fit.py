"""Batch fitting and selection on synthetic log-sweep flights from known models (one aperiodic 0.05..5 Hz sweep,
2-5 % output noise): the default (output-error) best model has the truth's structure and response."""

import control as ct
import numpy as np
import pytest
from ident_synth import TRUTHS, chirp_flight, with_delay
from quadhinf.ident import (
    EVIDENCE_MARGIN,
    FRF,
    cancellation_report,
    estimate_frf,
    fit_frequency_response,
    fit_tf,
    pole_distribution,
    select_nominal,
)


@pytest.fixture(scope="module")
def table():
    flights = [chirp_flight(TRUTHS[k], seed=i, noise=noise, periods=1, period_s=60.0)
               for i, (k, noise) in enumerate((("3p", 0.02), ("4p1z", 0.05), ("2p", 0.03), ("2p1z", 0.04)))]
    return fit_tf(flights)


def _band(frf):
    return frf.omega[(frf.omega >= 2 * np.pi * 0.05) & (frf.omega <= 2 * np.pi * 5.0)]


@pytest.mark.parametrize("i,key", [(0, "3p"), (1, "4p1z"), (2, "2p"), (3, "2p1z")])
def test_selected_model_matches_the_truth(table, i, key):
    best = table.best_rows()[i]
    truth = TRUTHS[key]
    w = _band(table.frfs[i])
    g = np.asarray(best["model"](1j * w)).ravel()
    g0 = np.asarray(truth(1j * w)).ravel()
    assert (best["n_poles"], best["n_zeros"]) == (len(truth.poles()), len(truth.zeros()))
    assert np.max(np.abs(g / g0 - 1)) < 0.005
    assert abs(ct.dcgain(best["model"]) / ct.dcgain(truth) - 1) < 0.005
    assert best["stable"] and best["rhp_zeros"] == 0 and best["converged"]
    assert best["method"] == "output error" and best["status"] == "converged"
    assert best["fit_percent"] > 94.0


def test_three_pole_truth_poles_within_3_percent(table):
    best = table.best_rows()[0]
    assert (best["n_poles"], best["n_zeros"]) == (3, 0)
    for p0 in TRUTHS["3p"].poles():
        assert np.min(np.abs(best["poles"] - p0)) < 0.03 * abs(p0)


def test_table_shape_rows_and_repr(table):
    assert len(table.rows) == 4 * 15
    structs = {(r["n_poles"], r["n_zeros"]) for r in table.rows}
    assert structs == {(p, z) for p in range(2, 6) for z in range(4) if z <= p}
    for r in table.rows:
        assert set(r) >= {"index", "n_poles", "n_zeros", "model", "fit_percent", "frf_error", "stable",
                          "rhp_zeros", "status"}
        if r["model"] is not None:  # stable by construction (marginal poles are flagged, never returned RHP)
            assert np.all(r["poles"].real < 0)
    text = repr(table)
    assert "*" in text and "fit %" in text
    assert len(table.best()) == 4


def test_best_is_the_smallest_structure_within_the_evidence_margin(table):
    for i, best in enumerate(table.best_rows()):
        eligible = [r for r in table.item_rows(i) if r["model"] is not None and r["stable"] and r["rhp_zeros"] == 0
                    and r["converged"]]
        top = min(r["bic_eff"] for r in eligible)
        assert best["bic_eff"] <= top + EVIDENCE_MARGIN
        assert all(r["n_params"] >= best["n_params"] for r in eligible if r["bic_eff"] <= top + EVIDENCE_MARGIN)
        # The evidence separates the truth from the structures around it (nested ones are worse or penalised).
        assert sum(r["bic_eff"] <= top + EVIDENCE_MARGIN for r in eligible) <= 3
        # White residuals at the truth's structure: the effective sample count is close to the sample count.
        assert best["n_eff"] > 0.8 * best["n_residuals"]


def test_nominal_and_pole_distribution(table):
    models = table.best()
    i, m = select_nominal(models + [models[0]])
    assert 0 <= i <= 4
    d = pole_distribution(table)
    assert d["real_parts"].size == 4 * 3 and d["counts"].sum() == 12
    assert isinstance(cancellation_report(table), list)


def test_fit_on_frf_data_and_single_fit():
    e = chirp_flight(TRUTHS["2p"], seed=7)
    frf = estimate_frf(e)
    tab = fit_tf(frf, poles=[2, 3], zeros=[0])
    assert len(tab.rows) == 2 and np.isfinite(tab.rows[0]["fit_percent"])
    bare = FRF(frf.omega, frf.response, frf.coherence)
    tab2 = fit_tf([bare], poles=2, zeros=0)
    assert np.isnan(tab2.rows[0]["fit_percent"]) and tab2.best()[0] is not None
    m, rep = fit_frequency_response(frf.omega, frf.response, n_poles=2)
    assert rep["converged"]
    assert abs(ct.dcgain(m) / ct.dcgain(TRUTHS["2p"]) - 1) < 0.02


def test_bad_input_is_a_value_error():
    e = chirp_flight(TRUTHS["2p"], seed=2)
    with pytest.raises(ValueError, match="too little data"):
        fit_tf(e, fmin_hz=1.0, fmax_hz=1.1, poles=[5], zeros=[3])
    with pytest.raises(TypeError, match="data"):
        fit_tf("flight.csv")
    with pytest.raises(ValueError, match="empty"):
        fit_tf([])
    with pytest.raises(ValueError, match="poles"):
        fit_tf(e, poles=[0])
    with pytest.raises(ValueError, match="delay"):
        fit_tf(e, delay=-1.0)
    with pytest.raises(ValueError, match="non-finite"):
        fit_frequency_response([1.0, 2.0, 3.0, 4.0, 5.0], [1, 1, np.nan, 1, 1], n_poles=1)


def test_compare_scores_like_the_fit_table():
    # ident.compare is the fit table's own fit percent (MATLAB compare), usable on any model and record
    import quadhinf as qh

    e = qh.datasets.paper_flights("pitch", seed=0)[0]
    table = qh.ident.fit_tf([e], poles=3, zeros=0)
    row = table.rows[0]
    cmp = qh.ident.compare(row["model"], e)
    assert cmp.fit_percent == pytest.approx(row["fit_percent"], abs=0.05)
    assert cmp["y_hat"].shape == e.output.shape
    with pytest.raises(TypeError, match="experiment"):
        qh.ident.compare(row["model"], e.output)


def test_nominal_choice_compares_what_the_flights_predict_delays_included():
    # Three flights fitted in the delay's other basin: 60 ms of delay instead of a slow pole (each predicts
    # about what the plain fits predict over the band), two plain fits with the pole and no delay. By rational
    # parts alone the delayed fits are the majority and the median, and one of them would be the nominal: a
    # rational part without the lag its flight has. With the delays the median is the common prediction, and
    # the nominal the design takes (a rational part) is a plain fit.
    s = ct.tf("s")
    g = 400 / ((s + 4) * (s**2 + 12 * s + 400))
    tau = 0.06
    delayed = [with_delay(g * k, tau) for k in (0.99, 1.0, 1.01)]
    plain = [with_delay(g * k / (1 + tau * s), 0.0) for k in (1.005, 0.995)]
    models = delayed + plain
    w = np.logspace(-1, np.log10(5.0), 100)
    i, m = select_nominal(models, omega=w)
    assert i in (3, 4), i
    # The median is of the full responses: the delayed fits' delays included.
    from quadhinf.ident.selection import median_response
    med = median_response(models, w)
    want = np.asarray(g(1j * w)).ravel() * np.exp(-1j * w * tau)
    assert np.max(np.abs(med / want - 1)) < 0.02
