"""mu-synthesis by D-K iteration on the paper's problems (small grids, few iterations)."""

import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import mu
from quadhinf.design.musyn import dk_plant, fit_dscale, musyn

s = ct.tf("s")
OMEGA = np.logspace(-3, 4, 150)


def _problem(axis, a=None):
    a = paper.A_GAIN[axis] if a is None else a
    return paper.nominal_model(axis), paper.uncertainty_weight(axis), paper.sensitivity_weight_corrected(a)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_musyn_beats_hinf_on_the_paper_problem(axis):
    G, W, Ws = _problem(axis)
    d = musyn(G, Ws=Ws, Wu=paper.WU, W=W, d_order=2, max_iter=3, omega=OMEGA)
    h = d.history
    assert len(h) >= 2 and h[0]["d_order"] == 0 and h[1]["d_order"] == 2
    assert h[0]["d_fit"] == "none" and h[1]["d_fit"].split("+")[0] in ("lsq", "core")
    # The D-scaled K-steps lower the RP peak below the unscaled (H-inf) iteration 0.
    best = min(x["mu_peak"] for x in h)
    assert best < 0.97 * h[0]["mu_peak"]
    ref = mu(G, W, paper.hinf_controller(axis), Ws=Ws, Wu=paper.WU, omega=OMEGA)
    final = mu(G, W, d.controller, Ws=Ws, Wu=paper.WU, omega=OMEGA)
    assert final["rp_peak"] == pytest.approx(best, rel=1e-9)
    assert final["rp_peak"] < ref["rp_peak"]
    assert final["rs_peak"] < 1.0
    assert d.order == d.controller.nstates == h[1]["controller_order"]
    # The achieved D-scaled norm bounds mu of its controller, and it meets the K-step's gamma to sb10ad's accuracy.
    for x in h:
        assert x["mu_peak"] <= x["scaled_norm"] * (1 + 1e-6)
        assert x["scaled_norm"] == pytest.approx(x["gamma"], rel=1e-4)
    assert d.peaks["rp_mu"] == pytest.approx(best, rel=1e-9)


def test_musyn_reaches_robust_performance_where_hinf_does_not():
    # a = 0.6 on pitch: the H-inf design misses RP (peak > 1), D-K brings it below 1.
    G, W, Ws = _problem("pitch", a=0.6)
    d = musyn(G, Ws=Ws, Wu=paper.WU, W=W, d_order=2, max_iter=3, omega=OMEGA)
    assert d.history[0]["mu_peak"] > 1.0
    assert d.mu["rp_peak"] < 1.0


def test_dk_plant_realises_the_scaled_objective():
    G, W, Ws = _problem("roll")
    K = paper.hinf_controller("roll")
    dsc = ct.tf([3.0, 30.0], [1.0, 2.0])
    P = dk_plant(G, W, Ws, paper.WU, dsc)
    cl = P.lft(ct.ss(K))
    om = np.logspace(-2, 3, 80)
    H = cl(1j * om)  # (3, 1, n)
    lhs = np.linalg.norm(H[:, 0, :], axis=0)
    g, k, w, ws, dd = (np.asarray(x(1j * om), complex).reshape(-1) for x in (G, K, W, Ws, dsc))
    S = 1 / (1 + g * k)
    col = np.stack([w * g * k * S, ws * S, paper.WU * k * S], axis=1)
    M = np.stack([-col, col], axis=2)
    M[:, 0, 1] *= dd
    M[:, 1:, 0] /= dd[:, None]
    rhs = np.linalg.svd(M, compute_uv=False)[:, 0]
    np.testing.assert_allclose(lhs, rhs, rtol=1e-6)


def test_fit_dscale_recovers_a_known_scaling():
    true = ct.tf(np.poly([-0.5, -40.0]) * 2.0, np.poly([-3.0, -900.0]))
    om = np.logspace(-2, 4, 200)
    mag = np.abs(np.asarray(true(1j * om), complex).reshape(-1))
    fit = fit_dscale(om, mag, order=2)
    got = np.abs(np.asarray(fit(1j * om), complex).reshape(-1))
    np.testing.assert_allclose(got, mag, rtol=1e-3)
    assert np.all(np.real(fit.poles()) < 0) and np.all(np.real(fit.zeros()) < 0)
    # A lightly damped pair: no real-factor model fits it, the core's fitter (with complex poles) must win.
    pair = ct.tf([1.0, 4.0, 400.0], [1.0, 40.0, 400.0]) * 3.0
    mag = np.abs(np.asarray(pair(1j * om), complex).reshape(-1))
    fit = fit_dscale(om, mag, order=2)
    got = np.abs(np.asarray(fit(1j * om), complex).reshape(-1))
    np.testing.assert_allclose(got, mag, rtol=1e-3)
    assert np.all(np.real(fit.poles()) < 0) and np.all(np.real(fit.zeros()) < 0)
    const = fit_dscale(om, np.full(om.size, 2.5), order=0)
    assert float(np.real(const(0.0))) == pytest.approx(2.5)


def test_musyn_bad_input():
    G, W, Ws = _problem("pitch")
    kw = {"Ws": Ws, "Wu": paper.WU, "W": W}
    with pytest.raises(ValueError, match="continuous"):
        musyn(ct.c2d(G, 1e-3), **kw)
    with pytest.raises(ValueError, match="d_order"):
        musyn(G, d_order=-1, **kw)
    with pytest.raises(ValueError, match="max_iter"):
        musyn(G, max_iter=0, **kw)
    with pytest.raises(ValueError, match="G must be SISO"):
        musyn(ct.ss(-np.eye(2), np.eye(2), np.eye(2), 0), **kw)
    with pytest.raises(ValueError, match="W must be stable"):
        musyn(G, Ws=Ws, Wu=paper.WU, W=1.0 / (s - 2.0), max_iter=1)
    with pytest.raises(ValueError, match="omega"):
        musyn(G, omega=[-1.0, 1.0], **kw)
    with pytest.raises(ValueError, match="d must be positive"):
        fit_dscale([1.0, 2.0], [1.0, -1.0])


def test_auto_d_order_history_and_reduced_controller():
    # D orders chosen per D-step by fit error, a peak that falls at every kept step, and a controller of order
    # <= 10 within 2 % of the full-order RP mu.
    G, W, Ws = _problem("pitch")
    d = musyn(G, Ws=Ws, Wu=paper.WU, W=W, d_order="auto", d_order_max=4, max_iter=4, omega=OMEGA, reduce_to=10)
    h = d.history
    peaks = [x["mu_peak"] for x in h]
    assert all(b < a for a, b in zip(peaks[:-2], peaks[1:-1], strict=True))  # every step but the last lowered it
    assert len(h) == 4 or peaks[-1] >= min(peaks[:-1]) * (1 - 1e-3)  # stopped because the peak stopped falling
    assert all(0 <= x["d_order"] <= 4 for x in h) and h[0]["d_order"] == 0
    assert d.full_controller is not None and d.full_rp_mu == pytest.approx(min(peaks), rel=1e-9)
    assert d.order <= 10 < d.full_controller.nstates
    final = mu(G, W, d.controller, Ws=Ws, Wu=paper.WU, omega=OMEGA)
    assert final["rp_peak"] == pytest.approx(d.mu["rp_peak"], rel=1e-9)
    assert final["rp_peak"] <= 1.02 * d.full_rp_mu
    text = repr(d)
    assert "mu peak" in text and "reduced: order" in text and text.count("\n") >= len(h) + 1


def test_musyn_order_arguments_are_checked():
    G, W, Ws = _problem("pitch")
    kw = {"Ws": Ws, "Wu": paper.WU, "W": W, "omega": OMEGA}
    with pytest.raises(ValueError, match="d_order"):
        musyn(G, d_order="lowest", **kw)
    with pytest.raises(ValueError, match="reduce_to"):
        musyn(G, reduce_to=0, **kw)
    with pytest.raises(ValueError, match="fit_tol"):
        musyn(G, fit_tol=-1.0, **kw)
    with pytest.raises(ValueError, match="reduce_tol"):
        musyn(G, reduce_tol=2.0, **kw)
