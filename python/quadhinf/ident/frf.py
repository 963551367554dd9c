"""Frequency-response estimates: the H1 estimate of one flight, its coherence and the band it is valid in."""

from __future__ import annotations

import numpy as np

from quadhinf import _core
from quadhinf._lti import freqresp
from quadhinf._validate import as_positive
from quadhinf.experiment import Experiment

_COH_CLIP = 0.999


class FRF:
    """A frequency response sampled at ``omega`` (rad/s): ``response`` (complex), squared ``coherence`` in [0, 1].

    ``band`` is the (low, high) frequency range in rad/s the estimate was restricted to (``band_hz`` in Hz).
    ``experiment`` is the flight it was estimated from (used by :func:`fit_tf` for the time-domain fit percent),
    ``averaging`` says how: ``"periods"`` (whole periods of a periodic reference, no window), ``"welch"``
    (Hann-windowed 50 % overlapping segments) or ``"given"`` (built from user data).
    """

    def __init__(self, omega, response, coherence=None, *, band=None, ref_power=None, averaging: str = "given",
                 n_averages: int = 0, experiment: Experiment | None = None):
        omega = np.asarray(omega, dtype=float)
        response = np.asarray(response, dtype=complex)
        if omega.ndim != 1 or omega.size < 1:
            raise ValueError(f"omega must be a non-empty 1-D array, got shape {omega.shape}")
        if response.shape != omega.shape:
            raise ValueError(f"response has shape {response.shape} but omega has {omega.shape}")
        if not np.all(np.isfinite(omega)) or np.any(omega <= 0) or np.any(np.diff(omega) <= 0):
            raise ValueError("omega must be finite, positive and strictly increasing (rad/s)")
        if not np.all(np.isfinite(response)):
            i = int(np.argmax(~np.isfinite(response)))
            raise ValueError(f"response has a non-finite value (NaN or inf) at index {i}")
        if coherence is None:
            coherence = np.ones_like(omega)
        coherence = np.asarray(coherence, dtype=float)
        if coherence.shape != omega.shape:
            raise ValueError(f"coherence has shape {coherence.shape} but omega has {omega.shape}")
        if not np.all(np.isfinite(coherence)) or np.any(coherence < 0) or np.any(coherence > 1):
            raise ValueError("coherence must lie in [0, 1]")
        if band is None:
            band = (float(omega[0]), float(omega[-1]))
        if experiment is not None and not isinstance(experiment, Experiment):
            raise TypeError(f"experiment must be an Experiment, got {type(experiment).__name__}")
        for a in (omega, response, coherence):
            a.flags.writeable = False
        self.omega = omega
        self.response = response
        self.coherence = coherence
        self.band = (float(band[0]), float(band[1]))
        self.ref_power = None if ref_power is None else np.asarray(ref_power, dtype=float)
        self.averaging = averaging
        self.n_averages = int(n_averages)
        self.experiment = experiment

    @property
    def band_hz(self) -> tuple[float, float]:
        """The band in Hz."""
        return (self.band[0] / (2 * np.pi), self.band[1] / (2 * np.pi))

    def weights(self) -> np.ndarray:
        """Residual weights of the fit: sqrt(gamma^2 / (1 - gamma^2)) / |H|, the inverse standard deviation of the
        H1 estimate relative to its magnitude (coherence clipped at 0.999)."""
        g = np.clip(self.coherence, 0.0, _COH_CLIP)
        mag = np.abs(self.response)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.sqrt(g / (1.0 - g)) / mag
        return np.where(np.isfinite(w) & (mag > 0), w, 0.0)

    def relative_std(self) -> np.ndarray:
        """Normalised random error of the estimate at each frequency (Bendat & Piersol, Table 9.6):
        eps = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d)), the standard deviation of |H| relative to |H| and of the
        phase in rad. ``n_d`` is the number of independent averages: the averaged periods, or for Welch's 50 %
        overlapping Hann segments their count / 1.056 (Welch's variance factor of that overlap). Raises
        ValueError with fewer than two averages (the coherence of one average is identically one)."""
        n_d = self.n_averages / (1.056 if self.averaging == "welch" else 1.0)
        if self.n_averages < 2:
            raise ValueError(f"n_averages must be >= 2 for random-error bounds, got {self.n_averages} "
                             f"(averaging={self.averaging!r})")
        g = np.clip(self.coherence, 1e-12, 1.0)
        return np.sqrt((1.0 - g) / g) / np.sqrt(2.0 * n_d)

    def _quantile(self, level: float) -> float:
        import numbers

        from scipy import stats

        if isinstance(level, bool) or not isinstance(level, numbers.Real) or not 0 < level < 1:
            raise ValueError(f"level must be a probability in (0, 1), got {level!r}")
        # Student's t with the 2 n_d - 2 degrees of freedom the coherence itself is estimated with: the
        # normal quantile would under-cover for the few averages of a short periodic record.
        n_d = self.n_averages / (1.056 if self.averaging == "welch" else 1.0)
        return float(stats.t.ppf(0.5 + level / 2.0, max(2.0 * n_d - 2.0, 1.0)))

    def magnitude_bounds(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided ``level`` confidence bounds on |H| at ``omega`` (absolute magnitudes, lower >= 0):
        |H| (1 -+ k eps) with eps from :meth:`relative_std` and k the Student-t quantile of ``level`` with
        2 n_d - 2 degrees of freedom (the random error only; bias from leakage or non-linearity is not in it)."""
        k = self._quantile(level)
        eps = self.relative_std()
        mag = np.abs(self.response)
        return np.maximum(mag * (1.0 - k * eps), 0.0), mag * (1.0 + k * eps)

    def phase_bounds(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Two-sided ``level`` confidence bounds on the phase (rad, unwrapped like ``np.unwrap(angle(H))``):
        phase -+ k eps, half-width capped at pi (see :meth:`magnitude_bounds` for k and eps)."""
        half = np.minimum(self._quantile(level) * self.relative_std(), np.pi)
        ph = np.unwrap(np.angle(self.response))
        return ph - half, ph + half

    def __len__(self) -> int:
        return int(self.omega.size)

    def __repr__(self) -> str:
        lo, hi = self.band_hz
        src = f" from {self.experiment.name!r}" if self.experiment is not None and self.experiment.name else ""
        return (f"<FRF{src} n={self.omega.size} band={lo:.3g}..{hi:.3g} Hz averaging={self.averaging}"
                f"({self.n_averages}) coherence median={np.median(self.coherence):.3f}>")

    def plot(self, models=(), *, ax=None, label: str = "estimate"):
        """Bode plot (magnitude dB, phase deg) with the coherence, optionally overlaying python-control models.

        Returns the matplotlib figure; ``ax`` may be a sequence of three axes to draw into.
        """
        import matplotlib.pyplot as plt

        if ax is None:
            fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7), gridspec_kw={"height_ratios": [3, 2, 1]})
        else:
            fig = ax[0].figure
        f = self.omega / (2 * np.pi)
        ax[0].semilogx(f, 20 * np.log10(np.abs(self.response)), ".", ms=3, label=label)
        ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(self.response))), ".", ms=3)
        for i, m in enumerate(models):
            g = freqresp(m, self.omega)  # with the fit's estimated delay: its phase is the data's
            ax[0].semilogx(f, 20 * np.log10(np.abs(g)), "-", label=f"model {i}")
            ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(g))), "-")
        ax[2].semilogx(f, self.coherence, "k-")
        ax[0].set_ylabel("|H| (dB)")
        ax[1].set_ylabel("phase (deg)")
        ax[2].set_ylabel("coherence")
        ax[2].set_ylim(0, 1.05)
        ax[2].set_xlabel("frequency (Hz)")
        ax[0].legend(loc="best", fontsize="small")
        for a in ax:
            a.grid(True, which="both", alpha=0.3)
        return fig


def _options(fmin_hz, fmax_hz, segment_s, dt) -> dict:
    opts: dict = {}
    for name, v in (("fmin_hz", fmin_hz), ("fmax_hz", fmax_hz)):
        if v is not None:
            opts[name] = as_positive(name, v)
    if fmin_hz is not None and fmax_hz is not None and fmin_hz >= fmax_hz:
        raise ValueError(f"fmin_hz ({fmin_hz}) must be less than fmax_hz ({fmax_hz})")
    if segment_s is not None:
        segment_s = as_positive("segment_s", segment_s)
        opts["segment"] = max(8, int(round(segment_s / dt)))
    return opts


def _from_core(d: dict, experiment: Experiment | None) -> FRF:
    lo, hi = d["band_hz"]
    return FRF(d["omega"], d["response"], d["coherence"], band=(2 * np.pi * lo, 2 * np.pi * hi),
               ref_power=d["ref_power"], averaging=d["averaging"], n_averages=d["n_averages"],
               experiment=experiment)


def estimate_frf(experiment: Experiment, *, fmin_hz: float | None = None, fmax_hz: float | None = None,
                 segment_s: float | None = None) -> FRF:
    """H1 frequency-response estimate of ``experiment`` (reference -> output).

    When the reference is periodic (a repeated chirp: autocorrelation >= 0.95 at one period) the spectra are
    averaged over whole periods without a window, dropping the first period as transient when there are three or
    more; otherwise Welch's method (Hann window, linear detrend, 50 % overlap; segment ``segment_s`` seconds, by
    default a quarter of the record or 4 / ``fmin_hz``). The band is where the reference has at least 1e-3 of
    its peak power and the squared coherence is >= 0.5 (the longest such run of bins); ``fmin_hz``/``fmax_hz``
    (Hz) override either edge. Raises ValueError for a flat reference or when no coherent band exists.
    """
    if not isinstance(experiment, Experiment):
        raise TypeError(f"experiment must be a quadhinf.Experiment, got {type(experiment).__name__}")
    opts = _options(fmin_hz, fmax_hz, segment_s, experiment.dt)
    if opts.get("segment", 0) > experiment.t.size:
        raise ValueError(f"segment_s={segment_s} s is longer than the record ({experiment.duration:.4g} s)")
    d = _core.ident_estimate_frf(np.asarray(experiment.reference), np.asarray(experiment.output), experiment.dt,
                                 **opts)
    return _from_core(d, experiment)
