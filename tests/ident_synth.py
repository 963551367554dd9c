"""Synthetic chirp flights from known models for the identification tests (the paper's excitation)."""

from __future__ import annotations

import control as ct
import numpy as np
from quadhinf import Experiment

s = ct.tf("s")

#: The truths of the tests: the paper's pitch structure, one with a zero, a second-order one with and without a zero.
TRUTHS = {
    "3p": 1547.4 / ((s + 5.373) * (s**2 + 10.12 * s + 390.4)),
    "4p1z": 2400.0 * (s + 3.0) / ((s + 4.0) * (s + 12.0) * (s**2 + 14.0 * s + 625.0)),
    "2p": 380.0 / (s**2 + 18.0 * s + 400.0),
    "2p1z": 60.0 * (s + 5.0) / (s**2 + 9.0 * s + 150.0),
}


def periodic_chirp(*, periods: int = 3, period_s: float = 40.0, fs: float = 500.0, f0: float = 0.05,
                   f1: float = 5.0, amplitude_deg: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """A logarithmic sweep f0..f1 Hz repeated ``periods`` times: (t, reference in rad)."""
    n = int(round(period_s * fs))
    tp = np.arange(n) / fs
    k = np.log(f1 / f0) / period_s
    one = np.sin(2 * np.pi * f0 * (np.exp(k * tp) - 1.0) / k)
    ref = np.radians(amplitude_deg) * np.tile(one, periods)
    return np.arange(ref.size) / fs, ref


def chirp_flight(G, *, noise: float = 0.02, seed: int = 0, axis: str = "pitch", delay: float = 0.0,
                 **chirp) -> Experiment:
    """``G`` flown on the periodic chirp, output noise std ``noise`` x RMS of the clean output; ``delay`` (s, a
    whole number of samples) is a pure input delay (the reference shifted, zero before it starts)."""
    t, r = periodic_chirp(**chirp)
    lag = int(round(delay / (t[1] - t[0])))
    if abs(lag * (t[1] - t[0]) - delay) > 1e-9:
        raise ValueError(f"delay must be a whole number of samples, got {delay}")
    u = np.concatenate([np.zeros(lag), r[:r.size - lag]]) if lag else r
    y = ct.forced_response(G, t, u).outputs
    rng = np.random.default_rng(seed)
    y = y + noise * np.sqrt(np.mean(y**2)) * rng.standard_normal(y.size)
    return Experiment(t, r, y, axis=axis, name=f"synthetic seed={seed}")


def with_delay(g, delay):
    """A TransferFunction copy of ``g`` carrying the input delay ``delay`` (s) as ``io_delay``, as identified
    models do."""
    out = ct.tf(g.num, g.den)
    out.io_delay = delay
    return out
