"""Input-output delay as the phase excess over minimum-phase models, on synthetic chirp flights (2 % output
noise, 500 Hz, the paper's chirps) from known truths with and without a pure delay."""

import control as ct
import numpy as np
import pytest
from ident_synth import TRUTHS, chirp_flight, with_delay
from quadhinf.experiment import Experiment
from quadhinf.ident import FRF, compare, estimate_delay, estimate_frf, fit_tf, select_nominal

DT = 1 / 500


@pytest.mark.parametrize("key", ["2p", "3p", "4p1z"])
def test_delay_free_truth_gives_no_delay(key):
    est = estimate_delay(chirp_flight(TRUTHS[key], seed=3))
    assert abs(est.delay) <= 2 * DT, f"{key}: {est.delay * 1e3:.1f} ms"
    assert not est.significant
    assert est.structure[0] >= 1


@pytest.mark.parametrize("key", ["2p", "3p", "4p1z"])
def test_known_20ms_delay_is_found(key):
    est = estimate_delay(chirp_flight(TRUTHS[key], seed=4, delay=0.020))
    assert abs(est.delay - 0.020) <= 0.004, f"{key}: {est.delay * 1e3:.1f} ms"
    assert est.significant


def test_relative_degree_does_not_bias_the_delay_but_does_bias_the_correlation_onset():
    # The second-order truth rises like t: the onset of its correlation impulse response lags, its delay not.
    est = estimate_delay(chirp_flight(TRUTHS["2p"], seed=5))
    assert est.delay <= 2 * DT
    assert est.correlation_onset > est.delay
    assert est.impulse.size > 0 and est.threshold > 0


def test_frf_input_auto_delay_and_bad_input():
    e = chirp_flight(TRUTHS["3p"], seed=6, delay=0.020)
    frf = estimate_frf(e)
    bare = FRF(frf.omega, frf.response, frf.coherence)
    est = estimate_delay(bare)
    assert abs(est.delay - 0.020) <= 0.004 and est.impulse.size == 0
    table = fit_tf(e, poles=3, zeros=0, delay="auto")
    row = table.rows[0]
    assert abs(row["delay"] - 0.020) <= 0.004
    # Started from the estimate or from 0, the output-error fit reaches the same optimum (the delay's exact
    # sensitivity: it used to stop short from 0).
    assert row["fit_percent"] == pytest.approx(fit_tf(e, poles=3, zeros=0).rows[0]["fit_percent"], abs=1e-6)
    with pytest.raises(TypeError, match="experiment"):
        estimate_delay(np.zeros(100))
    with pytest.raises(ValueError, match="max_delay"):
        estimate_delay(bare, max_delay=-1.0)
    with pytest.raises(ValueError, match="fmax_hz"):
        estimate_delay(bare, fmax_hz=0.0)
    with pytest.raises(ValueError, match="too little data"):
        estimate_delay(FRF(frf.omega[:2], frf.response[:2]))


def test_time_domain_refinement_converges_with_the_delay_held_at_its_bound():
    # The output led by two samples: the best delay would be negative, so it stays at its bound 0 and the other
    # parameters still converge (a clamped delay step used to stall the refinement at its iteration limit).
    e = chirp_flight(TRUTHS["3p"], seed=7)
    lead = Experiment(e.t[:-2], np.asarray(e.reference)[:-2], np.asarray(e.output)[2:], axis=e.axis)
    row = fit_tf(lead, poles=3, zeros=0, refine="time+delay").rows[0]
    assert row["delay"] == 0.0
    assert row["converged"], row["status"]
    assert row["fit_percent"] > 90.0


def _slow_flight(seed: int, fs: float = 23.6, n: int = 300, delay: float = 0.03) -> Experiment:
    """A short log at a slow logging rate (like the ArduPilot log's 23.6 Hz): a (2,1) truth driven through a
    fractional-sample delay by a broadband input, simulated 20x finer and sampled, 2 % output noise."""
    import control as ct

    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    u = np.convolve(rng.standard_normal(n), np.ones(4) / 4, mode="same")
    fine = np.arange(20 * n) / (20 * fs)
    yf = ct.forced_response(ct.tf([40.0, 200.0], [1.0, 27.0, 230.0]), fine,
                            np.interp(fine - delay, t, u, left=u[0])).outputs
    y = yf[::20] + 0.02 * np.std(yf) * rng.standard_normal(n)
    return Experiment(t, u, y, axis="roll")


def test_output_error_fit_with_the_delay_ends_at_a_stationary_point_at_a_slow_rate():
    # At a few samples per excited period the delay's sensitivity must be that of the interpolated input the
    # fit simulates: the derivative of a continuous delay stopped this fit 18 residual variances short of the
    # optimum in the delay alone ("converged (gradient criterion)" at 93.0 % instead of 95.3 %).
    from quadhinf import _core
    from quadhinf.ident.fitting import centred

    e = _slow_flight(0)
    row = fit_tf(e, poles=2, zeros=1).rows[0]
    u, y = centred(e)
    num, den = row["model"].num[0][0], row["model"].den[0][0]

    def cost(d):
        r = _core.ident_residual(num, den, u, y, e.dt, delay=d)
        return float(r @ r)

    d0, h = row["delay"], 1e-3 * e.dt
    assert 0.5 * e.dt < d0 < 2 * e.dt and row["status"] == "converged"
    c0, cp, cm = cost(d0), cost(d0 + h), cost(d0 - h)
    grad, curv = (cp - cm) / (2 * h), (cp - 2 * c0 + cm) / h ** 2
    decrement = 0.25 * grad ** 2 / curv  # the cost the delay alone could still gain (Gauss-Newton)
    assert curv > 0 and decrement < 0.01 * c0 / y.size
    # ... and the free delay does better than the true delay held fixed (which the interpolation distorts).
    fixed = fit_tf(e, poles=2, zeros=1, delay=0.03, refine="time").rows[0]
    assert row["fit_percent"] > fixed["fit_percent"]


def test_best_models_carry_the_estimated_delay():
    e = chirp_flight(TRUTHS["3p"], seed=6, delay=0.020)
    table = fit_tf(e, poles=3, zeros=[0, 1])
    row = table.best_rows()[0]
    g = table.best()[0]
    assert g.io_delay == row["delay"] and abs(g.io_delay - 0.020) <= 0.004
    assert all(r["model"].io_delay == r["delay"] for r in table.rows)
    # Folded in as a Pade approximation: the response with the delay, a model with two more poles.
    gp = table.best(pade=2)[0]
    assert gp.io_delay == 0.0 and len(gp.poles()) == len(g.poles()) + 2
    w = 2 * np.pi * np.logspace(-1, 0.7, 30)
    want = np.asarray(g(1j * w)).ravel() * np.exp(-1j * w * g.io_delay)
    assert np.max(np.abs(np.asarray(gp(1j * w)).ravel() / want - 1)) < 1e-3
    with pytest.raises(ValueError, match="pade"):
        table.best(pade=0)


def test_compare_honours_the_models_delay():
    # ident.compare of a delayed row's model scores what the row reports; its rational part alone scores worse.
    e = chirp_flight(TRUTHS["3p"], seed=6, delay=0.020)
    table = fit_tf(e, poles=3, zeros=0)
    row = table.rows[0]
    g = row["model"]
    assert g.io_delay > 0.01
    cmp = compare(g, e)
    assert abs(cmp.fit_percent - row["fit_percent"]) < 1e-6
    rational = compare(ct.tf(g.num, g.den), e)
    assert rational.fit_percent < row["fit_percent"] - 1.0
    # the simulated output is the rational part's, delayed
    k = int(round(g.io_delay / e.dt))
    assert np.corrcoef(cmp.y_hat[k + 200:], rational.y_hat[200:cmp.y_hat.size - k])[0, 1] > 0.999
    with pytest.raises(ValueError, match="io_delay"):
        compare(with_delay(g, -0.01), e)


def test_design_and_simulation_refuse_a_delay_they_would_drop():
    # A state space cannot hold io_delay: the design and simulation steps say so (naming the two ways on)
    # instead of designing or simulating the rational part as if it were the plant; select_nominal returns
    # the rational part, the design plant, and the cover holds the delays.
    from quadhinf import design, sim, uncertainty

    e = chirp_flight(TRUTHS["3p"], seed=6, delay=0.020)
    best = fit_tf(e, poles=3, zeros=0).best()
    g = best[0]
    assert g.io_delay > 0.01
    W = ct.tf([1, 2], [0.05, 20])
    with pytest.raises(ValueError, match=r"io_delay = 0\.0[12].*pade"):
        design.mixsyn(g, Ws=ct.tf([0.5, 10], [1, 0.01]), Wu=0.05, W=W)
    with pytest.raises(ValueError, match="io_delay"):
        sim.monte_carlo(g, W, ct.tf([1], [1]), n=2, horizon=0.1)
    _, g0 = select_nominal([g, g])
    assert getattr(g0, "io_delay", 0.0) == 0.0
    # the rational nominal designs; the cover relative to it includes the flight's 20 ms
    prof = uncertainty.profiles([g], g0, np.array([1.0, 3.0, 10.0, 30.0]))
    np.testing.assert_allclose(prof[0], np.abs(np.exp(-1j * np.array([1.0, 3.0, 10.0, 30.0]) * g.io_delay) - 1),
                               rtol=1e-9)
    design.mixsyn(g0, Ws=ct.tf([0.5, 10], [1, 0.01]), Wu=0.05, W=W)
