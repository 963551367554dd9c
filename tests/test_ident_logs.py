"""Identification on the real flight logs (third-party data in ../shared/flightlogs; skipped when absent).

On the stick-input segments the README names, the default best continuous-time model's simulated fit percent
must beat a plain ARX(2,2) model (least squares, then simulated) on the same mean-removed segment.
"""


import numpy as np
import pytest
from quadhinf import Experiment
from quadhinf.ident import fit_tf
from shared_logs import LOGS

CASES = [("px4_testflight1.ulg", "read_ulog", 10.0, 50.0),
         ("ardupilot_erle_brain3.BIN", "read_dataflash", 180.0, 220.0)]


def arx_simulated_fit(u: np.ndarray, y: np.ndarray, na: int = 2, nb: int = 2, nk: int = 1) -> float:
    """ARX(na, nb, nk) by least squares on the one-step equation error, then simulated from the measured first
    samples; the NRMSE fit percent of the simulation."""
    k0 = max(na, nb + nk - 1)
    rows = np.array([[-y[t - i] for i in range(1, na + 1)] + [u[t - nk - j] for j in range(nb)]
                     for t in range(k0, y.size)])
    theta = np.linalg.lstsq(rows, y[k0:], rcond=None)[0]
    a, b = theta[:na], theta[na:]
    ys = np.zeros_like(y)
    ys[:k0] = y[:k0]
    for t in range(k0, y.size):
        ys[t] = -sum(a[i - 1] * ys[t - i] for i in range(1, na + 1)) + sum(b[j] * u[t - nk - j] for j in range(nb))
    return float(100 * (1 - np.linalg.norm(y - ys) / np.linalg.norm(y - y.mean())))


@pytest.mark.parametrize("fname,reader,t0,t1", CASES)
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_best_model_beats_arx22_on_stick_inputs(fname, reader, t0, t1, axis):
    path = LOGS / fname
    if not path.is_file():
        pytest.skip(f"{path} not available")
    import quadhinf.io as qio

    e = getattr(qio, reader)(path, axis, t0=t0, t1=t1)
    u = np.asarray(e.reference) - np.mean(e.reference)
    y = np.asarray(e.output) - np.mean(e.output)
    seg = Experiment(e.t, u, y, axis=axis, name=e.name)
    # Output-error fits with the delay estimated: the logs carry about one logging sample of delay,
    # which ARX(2,2, nk=1) contains by construction.
    table = fit_tf(seg, refine="time+delay")
    best = table.best_rows()[0]
    arx = arx_simulated_fit(u, y)
    assert best["stable"] and best["rhp_zeros"] == 0
    assert best["fit_percent"] > arx, f"{fname} {axis}: best {best['fit_percent']:.2f} % vs ARX(2,2) {arx:.2f} %"
