"""Checks the paper makes before identification: input-output delay (correlation analysis) and the
cross-axis coupling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadhinf import _core
from quadhinf._validate import as_1d_finite
from quadhinf.experiment import Experiment

#: A delay counts as significant when it adds at least this much phase lag (rad) at the top of the band.
DELAY_PHASE_THRESHOLD = 0.1


@dataclass(frozen=True)
class DelayEstimate:
    """Correlation-analysis delay: ``delay`` (s), ``significant`` (phase lag ``delay * omega_max`` at the band's
    upper edge >= DELAY_PHASE_THRESHOLD rad), the prewhitened impulse response ``impulse`` on the decimated
    sample time ``dt`` (s), its 99 % ``threshold``, and ``omega_max`` (rad/s)."""

    delay: float
    significant: bool
    impulse: np.ndarray
    threshold: float
    dt: float
    omega_max: float

    def __float__(self) -> float:
        return float(self.delay)


def estimate_delay(experiment: Experiment, *, fmax_hz: float | None = None, max_delay: float = 0.25,
                   ar_order: int = 10) -> DelayEstimate:
    """Input-output delay of ``experiment`` by correlation analysis.

    The data are block-averaged to about 20 samples per period of ``fmax_hz`` (default: the top of the
    automatic FRF band), the reference is prewhitened by an AR(``ar_order``) model and the output filtered
    alike; the impulse response is the cross-correlation, and the delay is the first lag where it leaves the
    99 % band, minus the one sample of a sampled strictly proper system. Lags up to ``max_delay`` s are examined.
    """
    if not isinstance(experiment, Experiment):
        raise TypeError(f"experiment must be a quadhinf.Experiment, got {type(experiment).__name__}")
    if fmax_hz is None:
        from quadhinf.ident.frf import estimate_frf

        fmax_hz = estimate_frf(experiment).band_hz[1]
    if not np.isfinite(fmax_hz) or fmax_hz <= 0:
        raise ValueError(f"fmax_hz must be positive, got {fmax_hz}")
    decimate = max(1, int(experiment.fs / (20.0 * fmax_hz)))
    dtd = experiment.dt * decimate
    max_lag = max(4, int(np.ceil(max_delay / dtd)) + 1)
    d = _core.ident_estimate_delay(np.asarray(experiment.reference), np.asarray(experiment.output), experiment.dt,
                                   decimate=decimate, max_lag=max_lag, ar_order=int(ar_order))
    wmax = 2 * np.pi * fmax_hz
    return DelayEstimate(delay=d["delay"], significant=bool(d["delay"] * wmax >= DELAY_PHASE_THRESHOLD),
                         impulse=d["impulse"], threshold=d["threshold"], dt=d["dt"], omega_max=wmax)


@dataclass(frozen=True)
class Coupling:
    """Cross-axis coupling of one flight: ``rms_ratio`` (RMS of the detrended other-axis angle over that of the
    excited axis; ``float()`` of the result), ``gain_ratio`` (median over the excited band of
    |H_cross| / |H_on|), ``max_gain_ratio`` and ``cross_coherence`` (median squared coherence reference ->
    other axis: low means the leak is not even linear in the reference)."""

    rms_ratio: float
    gain_ratio: float
    max_gain_ratio: float
    cross_coherence: float

    def __float__(self) -> float:
        return float(self.rms_ratio)


def coupling_ratio(experiment: Experiment, cross_output=None, *, fmin_hz: float | None = None,
                   fmax_hz: float | None = None) -> Coupling:
    """How much the excited axis leaks into the other one (the paper's Fig. 2.3 check); ``cross_output`` is the
    other axis's angle (rad) recorded during ``experiment`` (default ``experiment.meta["other_output"]``, as the
    simulator records it). The paper finds it negligible and leaves it to the uncertainty.
    """
    from quadhinf.ident.frf import estimate_frf

    if not isinstance(experiment, Experiment):
        raise TypeError(f"experiment must be a quadhinf.Experiment, got {type(experiment).__name__}")
    if cross_output is None:
        cross_output = experiment.meta.get("other_output")
        if cross_output is None:
            raise ValueError("cross_output is needed: the experiment's meta has no 'other_output' record")
    cross = as_1d_finite("cross_output", cross_output, min_len=64)
    if cross.size != len(experiment):
        raise ValueError(f"cross_output has {cross.size} samples but the experiment has {len(experiment)}")
    on = estimate_frf(experiment, fmin_hz=fmin_hz, fmax_hz=fmax_hz)
    lo, hi = on.band_hz
    d = _core.ident_estimate_frf(np.asarray(experiment.reference), cross, experiment.dt, fmin_hz=lo, fmax_hz=hi,
                                 coherence_min=0.0)
    n = min(len(on.omega), len(d["omega"]))
    ratio = np.abs(d["response"][:n]) / np.abs(on.response[:n])

    def rms(x):
        x = np.asarray(x, float)
        t = np.arange(x.size)
        return float(np.std(x - np.polyval(np.polyfit(t, x, 1), t)))

    return Coupling(rms_ratio=rms(cross) / rms(experiment.output), gain_ratio=float(np.median(ratio)),
                    max_gain_ratio=float(np.max(ratio)), cross_coherence=float(np.median(d["coherence"])))
