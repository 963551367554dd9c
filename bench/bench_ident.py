"""Identification speed (run by hand): the whole campaign batch, and one fit against scikit-rf's VectorFitting.

    python bench/bench_ident.py

1. 17 flights (8 pitch + 9 roll from quadhinf.datasets.paper_flights) x 15 structures in one fit_tf call,
   FRF estimation, output-error (maximum-likelihood) fits and fit-percent simulations included; target <= 1.5 s
   on 2 cores (the frequency-domain fits alone, refine=None, printed too). Then one 3-pole output-error fit
   (refine="time") against scipy.optimize.least_squares on the same problem, as a ratio.
2. One 3-pole fit to 400 noisy frequency points: quadhinf's core vs skrf.VectorFitting on the same data and
   pole count (strictly proper: 3 poles / 2 zeros vs skrf without constant term), unit weights for both, RMS
   error |G - H| reported for both; target >= 50x faster at equal or lower RMS error.
"""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
from quadhinf import _core
from quadhinf.ident import fit_tf
from timing import best_of


def campaign() -> None:
    try:
        from quadhinf.datasets import paper_flights

        flights = paper_flights("pitch") + paper_flights("roll")
        src = "paper_flights"
    except ImportError:
        import sys

        sys.path.insert(0, "tests")
        from ident_synth import TRUTHS, chirp_flight

        flights = [chirp_flight(TRUTHS["3p"], seed=i) for i in range(17)]
        src = "synthetic"
    import os
    import time

    t = best_of(lambda: fit_tf(flights), 3)
    c0 = time.process_time()
    fit_tf(flights)
    cpu = time.process_time() - c0
    tf = best_of(lambda: fit_tf(flights, refine=None), 3)
    n = sum(len(f) for f in flights)
    print(f"campaign ({src}): {len(flights)} flights ({n} samples) x 15 structures, default fit_tf (maximum "
          f"likelihood, delay estimated): {t * 1e3:.0f} ms wall, {cpu:.2f} s CPU on {os.cpu_count()} cores "
          f"(target 1500 ms: ratio {t / 1.5:.2f}); frequency-domain fits only: {tf * 1e3:.0f} ms")
    # What the same simulations cost with python-control: forced_response per model on its flight.
    table = fit_tf(flights[:1], poles=3, zeros=0)
    m, e = table.rows[0]["model"], flights[0]
    tc = best_of(lambda: ct.forced_response(m, e.t, e.reference), 3)
    tr = best_of(lambda: _core.ident_fit_percent(m.num[0][0], m.den[0][0], np.asarray(e.reference),
                                                 np.asarray(e.output), e.dt), 3)
    print(f"  one fit-percent simulation ({len(e)} samples): core {tr * 1e3:.2f} ms vs python-control "
          f"forced_response {tc * 1e3:.1f} ms: {tc / tr:.0f}x")


def output_error_vs_scipy() -> None:
    """One 3-pole output-error fit on one aperiodic sweep: the core (sensitivity-equation Jacobian, initial
    condition projected out) against scipy.optimize.least_squares on the same problem (same start: the
    frequency-domain fit; same model: foh discretisation, initial state estimated as free parameters; scipy's
    finite-difference Jacobian), both run to their own convergence."""
    import sys

    from scipy import optimize, signal

    sys.path.insert(0, "tests")
    from ident_synth import TRUTHS, chirp_flight
    from quadhinf.ident.fitting import centred

    e = chirp_flight(TRUTHS["3p"], seed=1, noise=0.02, periods=1, period_s=60.0)
    (u, y), dt = centred(e), e.dt  # the records fit_tf works on
    start = fit_tf(e, poles=3, zeros=0, refine=None).rows[0]
    t_ours = best_of(lambda: fit_tf(e, poles=3, zeros=0, refine="time"), 3)
    ours = fit_tf(e, poles=3, zeros=0, refine="time").rows[0]
    den0, num0 = start["model"].den[0][0], start["model"].num[0][0]
    n = len(den0) - 1

    def resid(th):
        den = np.concatenate([[1.0], th[:n]])
        num = th[n:n + len(num0)]
        A, B, C, D, _ = signal.cont2discrete(signal.tf2ss(num, den), dt, method="foh")
        _, yh, _ = signal.dlsim((A, B, C, D, dt), u, x0=th[n + len(num0):])
        return y - yh.ravel()

    th0 = np.concatenate([den0[1:], num0, np.zeros(n)])

    def theirs():
        return optimize.least_squares(resid, th0, x_scale="jac", xtol=1e-10, ftol=1e-10)

    t_scipy = best_of(theirs, 1)
    res = theirs()
    sse_ours, sse_scipy = ours["sse"], float(np.sum(res.fun ** 2))
    print(f"output-error 3-pole fit, {len(y)} samples: core {t_ours * 1e3:.1f} ms (FRF + frequency fit + ML) vs "
          f"scipy least_squares {t_scipy * 1e3:.0f} ms ({res.nfev} steps, {res.njev} Jacobians): "
          f"{t_scipy / t_ours:.0f}x; "
          f"residual sum of squares core {sse_ours:.6g} vs scipy {sse_scipy:.6g} (ratio {sse_ours / sse_scipy:.6f})")


def single_fit() -> None:
    import skrf

    rng = np.random.default_rng(0)
    g = 1547.4 / ((ct.tf("s") + 5.373) * (ct.tf("s") ** 2 + 10.12 * ct.tf("s") + 390.4))
    f_hz = np.linspace(0.05, 5.0, 400)
    w = 2 * np.pi * f_hz
    h0 = np.asarray(g(1j * w)).ravel()
    h = h0 * (1 + 0.02 * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size)))
    ones = np.ones_like(w)

    def ours():
        return _core.ident_fit_frequency_response(w, h.real.copy(), h.imag.copy(), ones, 3, 2)

    ntw = skrf.Network(frequency=skrf.Frequency.from_f(f_hz, unit="hz"), s=h.reshape(-1, 1, 1))

    def theirs():
        vf = skrf.vectorFitting.VectorFitting(ntw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vf.vector_fit(n_poles_real=1, n_poles_cmplx=1, fit_constant=False, fit_proportional=False)
        return vf

    t_ours = best_of(ours, 20)
    t_skrf = best_of(theirs, 5)
    d = ours()
    g_fit = np.polyval(d["num"], 1j * w) / np.polyval(d["den"], 1j * w)
    rms_ours = float(np.sqrt(np.mean(np.abs(g_fit - h) ** 2)))
    vf = theirs()
    h_vf = vf.get_model_response(0, 0, freqs=f_hz)
    rms_skrf = float(np.sqrt(np.mean(np.abs(h_vf - h) ** 2)))
    print(f"3-pole fit, 400 points: core {t_ours * 1e3:.3f} ms vs skrf VectorFitting {t_skrf * 1e3:.2f} ms: "
          f"{t_skrf / t_ours:.0f}x (target >= 50x); RMS error core {rms_ours:.4g} vs skrf {rms_skrf:.4g} "
          f"(ratio {rms_ours / rms_skrf:.3f}, target <= 1)")


if __name__ == "__main__":
    campaign()
    output_error_vs_scipy()
    single_fit()
