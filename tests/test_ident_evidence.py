"""Evidence and uncertainty of the identification: MATLAB's criteria, cross-validation, FRF random-error bounds,
and output-error parameter covariances that match the spread over noise realisations."""

import control as ct
import numpy as np
import pytest
from ident_synth import TRUTHS, chirp_flight
from quadhinf import Experiment, _core
from quadhinf.ident import effective_samples, estimate_frf, fit_tf, noise_model, select_nominal
from quadhinf.ident.fitting import centred

s = ct.tf("s")


def _white_flight(G, seed: int, n: int = 8000, fs: float = 100.0, noise: float = 0.1) -> Experiment:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    u = rng.standard_normal(n)
    y = ct.forced_response(G, t, u).outputs
    y = y + noise * np.std(y) * rng.standard_normal(n)
    return Experiment(t, u, y, axis="pitch")


def test_frf_bounds_cover_the_truth_at_their_level():
    G = 8.0 / (s + 4.0)
    inside_mag, inside_ph, total = 0, 0, 0
    for seed in range(4):
        frf = estimate_frf(_white_flight(G, seed), segment_s=10.0)
        # The samples see G through the simulation's first-order hold: compare with that discrete response.
        gd = ct.sample_system(G, 0.01, method="foh")
        g = np.asarray(gd(np.exp(1j * frf.omega * 0.01))).ravel()
        lo, hi = frf.magnitude_bounds(0.95)
        plo, phi = frf.phase_bounds(0.95)
        assert np.all(lo <= np.abs(frf.response)) and np.all(np.abs(frf.response) <= hi)
        inside_mag += int(np.sum((np.abs(g) >= lo) & (np.abs(g) <= hi)))
        ph = np.angle(g) + 2 * np.pi * np.round((plo + phi) / 2 / (2 * np.pi) - np.angle(g) / (2 * np.pi))
        inside_ph += int(np.sum((ph >= plo) & (ph <= phi)))
        total += frf.omega.size
    assert 0.88 < inside_mag / total < 0.995
    assert 0.88 < inside_ph / total < 0.995
    # Wider at a higher level, and a single average says nothing.
    lo99, hi99 = frf.magnitude_bounds(0.99)
    assert np.all(hi99 >= hi) and np.all(lo99 <= lo)
    with pytest.raises(ValueError, match="level"):
        frf.magnitude_bounds(1.5)


def test_criteria_follow_matlab_definitions_and_repr_shows_them():
    e = chirp_flight(TRUTHS["2p"], seed=1, periods=1, period_s=20.0, fs=100.0)
    table = fit_tf(e, poles=[1, 2, 3], zeros=[0, 1])
    y = np.asarray(e.output)
    for r in table.rows:
        n, d = y.size, r["n_poles"] + r["n_zeros"] + 2  # the delay is estimated too
        v = ((1 - r["fit_percent"] / 100) * np.linalg.norm(y - y.mean())) ** 2 / n
        assert r["loss"] == pytest.approx(v, rel=1e-6)
        assert r["aic"] == pytest.approx(n * np.log(v) + 2 * d + n * (np.log(2 * np.pi) + 1), rel=1e-9)
        assert r["bic"] == pytest.approx(n * np.log(v) + n * (np.log(2 * np.pi) + 1) + d * np.log(n), rel=1e-9)
        assert r["fpe"] == pytest.approx(v * (1 + d / n) / (1 - d / n), rel=1e-9)
    # bic_eff: the bic of each residual whitened by the noise model of the best-fitting eligible row's residual.
    u, yc = centred(e)
    ref = min((r for r in table.rows if table._eligible(r)), key=lambda r: r["sse"])

    def residual(r):
        return _core.ident_residual(r["model"].num[0][0], r["model"].den[0][0], u, yc, e.dt, delay=r["delay"])

    filt = noise_model(residual(ref))
    for r in table.rows:
        d = r["n_poles"] + r["n_zeros"] + 2
        w = np.convolve(residual(r), filt, mode="valid")
        m = w.size
        assert r["bic_eff"] == pytest.approx(m * np.log(w @ w / m) + m * (np.log(2 * np.pi) + 1) + d * np.log(m),
                                             rel=1e-9)
    for criterion in ("evidence", "bic"):
        best = table.best_rows(criterion=criterion)[0]
        assert (best["n_poles"], best["n_zeros"]) == (2, 0)
    assert "bic" in repr(table) and "aic" in repr(table) and "bic_eff" in repr(table)
    with pytest.raises(ValueError, match="criterion"):
        table.best_rows(criterion="r2")


def test_whitened_sse_batch_matches_numpy_and_names_bad_input():
    e = chirp_flight(TRUTHS["2p"], seed=2, periods=1, period_s=10.0, fs=100.0)
    u, y = centred(e)
    models = [([40.0], [1.0, 8.0, 40.0], 0.01), ([5.0], [1.0, 5.0], 0.0), ([1.0], [1.0, 2.0], float("nan"))]
    filt = np.array([1.0, -0.6, 0.1])
    out = _core.ident_whitened_sse(models, u, y, e.dt, filt)
    for (num, den, delay), got in zip(models[:2], out[:2], strict=True):
        w = np.convolve(_core.ident_residual(num, den, u, y, e.dt, delay=delay), filt, mode="valid")
        assert got[1] == w.size and got[0] == pytest.approx(w @ w, rel=1e-12)
    assert out[2] is None  # a model that cannot be simulated (NaN delay) fails alone
    with pytest.raises(ValueError, match="filt"):
        _core.ident_whitened_sse(models, u, y, e.dt, [1.0, np.nan])
    with pytest.raises(ValueError, match="filt"):
        _core.ident_whitened_sse(models, u, y, e.dt, [])
    with pytest.raises(ValueError, match="lengths differ"):
        _core.ident_whitened_sse(models, u[:-1], y, e.dt, filt)


def test_batch_rows_keep_the_lag_products_of_their_residual():
    # The batch keeps each row's simulation-error lag products (residual_lags=L); any filter of up to L + 1
    # taps then gives the whitened sum of squares the residual itself gives, without simulating again.
    e = chirp_flight(TRUTHS["2p"], seed=3, periods=1, period_s=10.0, fs=100.0)
    u, y = centred(e)
    _, rows = _core.ident_identify([(u, y, e.dt)], [(2, 0), (3, 1)], residual_lags=4)
    filt = np.array([1.0, -0.6, 0.1, 0.05, -0.02])
    for r in rows:
        sse, count = _core.ident_lags_sse(r["residual_lags"], filt)
        want = _core.ident_whitened_sse([(r["num"], r["den"], r["delay"])], u, y, e.dt, filt)[0]
        assert count == want[1] and sse == pytest.approx(want[0], rel=1e-10)
    with pytest.raises(ValueError, match="coefficients"):
        _core.ident_lags_sse(rows[0]["residual_lags"], np.ones(6))  # more taps than lags + 1
    sums, head, tail, n = rows[0]["residual_lags"]
    with pytest.raises(ValueError, match="residual lags"):
        _core.ident_lags_sse((sums, head[:-1], tail, n), [1.0])
    # without the option the rows carry none; a lag count past the bound is refused before any work
    _, plain = _core.ident_identify([(u, y, e.dt)], [(2, 0)])
    assert plain[0]["residual_lags"] is None
    with pytest.raises(ValueError, match="residual_lags"):
        _core.ident_identify([(u, y, e.dt)], [(2, 0)], residual_lags=10**9)


def test_cross_validation_matrix_and_nominal_choice():
    flights = [chirp_flight(TRUTHS["2p"], seed=i, periods=1, period_s=20.0, fs=100.0) for i in range(3)]
    flights.append(chirp_flight(TRUTHS["3p"], seed=5, periods=1, period_s=20.0, fs=100.0))
    table = fit_tf(flights, poles=[2, 3], zeros=[0])
    cv = table.cross_validation()
    assert cv.shape == (4, 4)
    fp = [r["fit_percent"] for r in table.best_rows()]
    assert np.allclose(np.diag(cv), fp, atol=1e-6)
    # The two flights of one system validate each other; the odd one out does not.
    assert cv[0, 1] > 97 and cv[1, 0] > 97 and cv[0, 3] < cv[0, 1] and cv[3, 0] < cv[1, 0]
    i, _ = select_nominal(table.best(), cross_validation=cv)
    assert i in (0, 1, 2)


def test_noise_model_whitens_an_autoregression_and_leaves_white_noise_alone():
    rng = np.random.default_rng(4)
    white = rng.standard_normal(20000)
    assert np.array_equal(noise_model(white), [1.0])
    ar = np.zeros(white.size)
    for k in range(2, ar.size):
        ar[k] = 1.5 * ar[k - 1] - 0.7 * ar[k - 2] + white[k]
    filt = noise_model(ar)
    assert filt.size == 3 and np.allclose(filt, [1.0, -1.5, 0.7], atol=0.02)
    w = np.convolve(ar, filt, mode="valid")
    assert abs(np.corrcoef(w[1:], w[:-1])[0, 1]) < 0.03
    assert noise_model(ar, max_order=1).size == 2
    with pytest.raises(ValueError, match="residual"):
        noise_model(np.array([1.0, np.nan]))


def test_effective_samples_of_white_and_coloured_residuals():
    rng = np.random.default_rng(3)
    white = rng.standard_normal(20000)
    assert 0.9 < effective_samples(white) / white.size <= 1.0
    # An AR(1) with coefficient a: N_eff / N -> (1 - a) / (1 + a) = 1/19 for a = 0.9.
    ar = np.zeros(20000)
    for k in range(1, ar.size):
        ar[k] = 0.9 * ar[k - 1] + white[k]
    assert 0.035 < effective_samples(ar) / ar.size < 0.075


def test_frf_only_rows_report_the_frequency_fit_uncertainty():
    e = chirp_flight(TRUTHS["2p"], seed=4, noise=0.05, periods=1, period_s=20.0, fs=100.0)
    frf = estimate_frf(e)
    bare = type(frf)(frf.omega, frf.response, frf.coherence)
    r = fit_tf(bare, poles=2, zeros=0).rows[0]
    assert r["method"] == "frequency"
    assert np.isfinite(r["dc_gain_std"]) and r["dc_gain_std"] > 0
    assert np.all(np.isfinite(r["pole_std"].real)) and np.all(r["pole_std"].real > 0)
    # The truth lies within a few standard deviations of the frequency-domain estimate.
    assert abs(r["dc_gain"] - ct.dcgain(TRUTHS["2p"])) < 5 * r["dc_gain_std"] + 0.01


def test_reported_std_matches_the_spread_over_noise_realisations():
    G = TRUTHS["2p"]
    dc, dc_std, pre, pre_std = [], [], [], []
    for seed in range(16):
        e = chirp_flight(G, seed=seed, noise=0.05, periods=1, period_s=20.0, fs=100.0)
        r = fit_tf(e, poles=2, zeros=0).rows[0]
        assert r["method"] == "output error" and r["converged"]
        dc.append(r["dc_gain"])
        dc_std.append(r["dc_gain_std"])
        k = int(np.argmax(r["poles"].imag))
        pre.append(r["poles"][k])
        pre_std.append(r["pole_std"][k])
    pre, pre_std = np.array(pre), np.array(pre_std)
    for spread, reported in ((np.std(dc, ddof=1), np.mean(dc_std)),
                             (np.std(pre.real, ddof=1), np.mean(pre_std.real)),
                             (np.std(pre.imag, ddof=1), np.mean(pre_std.imag))):
        assert 0.5 < spread / reported < 2.0, (spread, reported)


def test_zero_and_delay_std_match_the_spread_over_noise_realisations():
    # The zero's and the delay's standard deviations, from the same covariance (the delay's column being the
    # sensitivity of the interpolated delayed input), calibrated as the poles' are.
    z, z_std, d, d_std = [], [], [], []
    for seed in range(16):
        e = chirp_flight(TRUTHS["2p1z"], seed=seed, noise=0.05, periods=1, period_s=20.0, fs=100.0, delay=0.03)
        r = fit_tf(e, poles=2, zeros=1).rows[0]
        assert r["method"] == "output error" and r["converged"]
        z.append(r["zeros"][0].real)
        z_std.append(r["zero_std"][0].real)
        d.append(r["delay"])
        d_std.append(r["delay_std"])
    assert abs(np.mean(z) + 5.0) < 3 * np.std(z) and abs(np.mean(d) - 0.03) < 3 * np.std(d)
    for spread, reported in ((np.std(z, ddof=1), np.mean(z_std)), (np.std(d, ddof=1), np.mean(d_std))):
        assert 0.5 < spread / reported < 2.0, (spread, reported)
