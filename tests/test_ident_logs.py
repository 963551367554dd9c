"""Identification on the real flight logs (third-party data in ../shared/flightlogs; skipped when absent).

On every excitation window the excitation finder reports, in every log and for both axes, the default best
continuous-time model's simulated fit percent must reach a plain ARX(2,2) model's (least squares, then
simulated) on the same mean-removed window. A log without excitation (the Betaflight bench log) is skipped with
the reason: there is nothing to identify.
"""


import numpy as np
import pytest
from quadhinf.ident import fit_tf
from shared_logs import LOGS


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


def _cases():
    """(file, log index, axis, signal, window) of every excitation window of every log in the shared folder
    (each log of a multi-log blackbox file), both axes; a log and axis without excitation give one case
    without a window (skipped with the reason)."""
    if not LOGS.is_dir():
        return []
    import warnings

    from quadhinf.io import find_excitation, open_log

    out = []
    for path in sorted(p for p in LOGS.iterdir() if p.suffix.lower() in (".ulg", ".bin", ".bfl", ".bbl")):
        blackbox = path.suffix.lower() in (".bfl", ".bbl")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "the file holds 2 logs": each is tested below
            count = open_log(path).info.get("log_count", 1) if blackbox else 1
        for index in range(1, count + 1) if blackbox else [None]:
            log = open_log(path, log_index=index)
            signal = "angle" if "angle" in log.signals else "rate"
            for axis in ("roll", "pitch"):
                tag = f"{path.name}-{index or 1}-{axis}"
                windows = find_excitation(log, axis, signal=signal) or [None]
                for w in windows:
                    out.append(pytest.param(path, index, axis, signal, w,
                                            id=tag + (f"-{w[0]:.0f}s" if w else "-none")))
    return out


@pytest.mark.parametrize("path,index,axis,signal,window",
                         _cases() or [pytest.param(None, None, None, None, None, id="no-logs")])
def test_default_best_model_beats_arx22_on_every_excitation_window(path, index, axis, signal, window):
    if path is None:
        pytest.skip(f"{LOGS} not available")
    if window is None:
        pytest.skip(f"{path.name} log {index or 1}: no excitation on {axis} ({signal} loop): nothing to identify")
    from quadhinf.ident.fitting import centred
    from quadhinf.io import open_log

    t0, t1 = window
    e = open_log(path, log_index=index).experiment(axis, signal, t0=t0, t1=t1)
    best = fit_tf(e).best_rows()[0]
    u, y = centred(e)  # the centred window the fits work on
    arx = arx_simulated_fit(u, y)
    assert best["stable"] and best["rhp_zeros"] == 0 and best["method"] == "output error"
    assert best["fit_percent"] >= arx, (f"{path.name} {axis} {t0:.1f}..{t1:.1f} s: best "
                                        f"{best['fit_percent']:.2f} % vs ARX(2,2) {arx:.2f} %")
