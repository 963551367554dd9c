"""Checks the paper makes before identification: input-output delay (the paper uses correlation analysis; the
estimate here is the phase excess over minimum-phase models, with the correlation onset kept beside it) and the
cross-axis coupling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadhinf import _core
from quadhinf._validate import as_1d_finite, as_positive
from quadhinf.experiment import Experiment

#: A delay counts as significant when it adds at least this much phase lag (rad) at the top of the band.
DELAY_PHASE_THRESHOLD = 0.1


@dataclass(frozen=True)
class DelayEstimate:
    """Input-output delay of one flight.

    ``delay`` (s) is the phase excess over stable minimum-phase models (see :func:`estimate_delay`), found with
    the structure ``structure`` = (n_poles, n_zeros); ``significant`` when the phase lag ``delay * omega_max``
    at the band's upper edge ``omega_max`` (rad/s) is >= DELAY_PHASE_THRESHOLD rad. From the correlation
    analysis (experiments only; empty/NaN for FRF input): the prewhitened impulse response ``impulse`` on the
    decimated sample time ``dt`` (s), its 99 % ``threshold``, and ``correlation_onset`` (s), the first lag
    where it is significant - not a delay estimate: with band-limited excitation it also counts the plant's
    rise (its relative degree), e.g. ~50 ms for a delay-free second-order plant on the paper's chirps.
    """

    delay: float
    significant: bool
    impulse: np.ndarray
    threshold: float
    dt: float
    omega_max: float
    structure: tuple[int, int] = (0, 0)
    correlation_onset: float = float("nan")

    def __float__(self) -> float:
        return float(self.delay)


#: Most delay grid points of :func:`estimate_delay` (each costs one fit per structure).
_MAX_DELAY_GRID = 1000


def estimate_delay(experiment, *, fmax_hz: float | None = None, max_delay: float = 0.25,
                   ar_order: int = 10) -> DelayEstimate:
    """Input-output delay of ``experiment`` (an Experiment, or an FRF) as the phase excess over minimum-phase
    models.

    A pure delay adds phase lag without changing the gain; a stable minimum-phase rational model cannot (its
    phase follows from its gain). So the frequency response (:func:`estimate_frf`, band up to ``fmax_hz`` when
    given) is fitted by every small structure (1..4 poles, 0..1 zero, stable, zeros in the left half-plane) on a
    grid of delays 0..``max_delay`` s, each refined around its best delay; the simplest structure within 10 %
    of the best cost gives the delay. It is not biased by the plant's relative degree, unlike the onset of the
    correlation impulse response (still computed for experiments, prewhitening AR order ``ar_order``, and
    reported as ``correlation_onset``).
    """
    from quadhinf.ident.frf import FRF, estimate_frf

    if isinstance(experiment, FRF):
        frf, exp = experiment, experiment.experiment
    elif isinstance(experiment, Experiment):
        frf, exp = None, experiment
    else:
        raise TypeError(f"experiment must be a quadhinf.Experiment or an FRF, got {type(experiment).__name__}")
    if fmax_hz is not None:
        fmax_hz = as_positive("fmax_hz", fmax_hz)
    max_delay = as_positive("max_delay", max_delay, allow_zero=True)
    if frf is None:
        frf = estimate_frf(exp, fmax_hz=fmax_hz)
    elif fmax_hz is not None:
        keep = frf.omega <= 2 * np.pi * fmax_hz
        frf = FRF(frf.omega[keep], frf.response[keep], frf.coherence[keep])
    wmax = float(frf.omega[-1])
    # Grid step: half a radian of phase at the band's top; each structure is then refined to a quarter of it.
    step = max(0.5 / wmax, 1e-5)
    # Bounded work: every grid delay costs a fit of every structure, and a delay beyond the record (or beyond
    # what the frequency spacing resolves without phase aliasing) cannot be estimated anyway.
    limit = _MAX_DELAY_GRID * step
    if frf.omega.size > 1:
        limit = min(limit, np.pi / float(np.min(np.diff(frf.omega))))
    if exp is not None:
        limit = min(limit, exp.duration / 2)
    if max_delay > limit:
        raise ValueError(f"max_delay={max_delay:g} s is beyond what this record resolves (at most {limit:.4g} s: "
                         f"{_MAX_DELAY_GRID} grid delays at the band's phase step, the frequency spacing, half the "
                         "record)")
    d = _core.ident_estimate_delay_frf(frf.omega, frf.response.real.copy(), frf.response.imag.copy(),
                                       frf.weights(), max_delay=float(max_delay), step=step)
    delay = float(d["delay"])
    impulse, threshold, dtd, onset = np.array([]), float("nan"), float("nan"), float("nan")
    if exp is not None:
        decimate = max(1, int(exp.fs / (20.0 * wmax / (2 * np.pi))))
        dtd = exp.dt * decimate
        max_lag = max(4, int(np.ceil(max_delay / dtd)) + 1)
        c = _core.ident_estimate_delay(np.asarray(exp.reference), np.asarray(exp.output), exp.dt,
                                       decimate=decimate, max_lag=max_lag, ar_order=int(ar_order))
        impulse, threshold, dtd, onset = c["impulse"], float(c["threshold"]), float(c["dt"]), float(c["delay"])
    return DelayEstimate(delay=delay, significant=bool(delay * wmax >= DELAY_PHASE_THRESHOLD), impulse=impulse,
                         threshold=threshold, dt=dtd, omega_max=wmax, structure=(int(d["n_poles"]),
                                                                               int(d["n_zeros"])),
                         correlation_onset=onset)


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
