"""Batch transfer-function fitting: every structure for every flight in one parallel call into the Rust core."""

from __future__ import annotations

import itertools
import numbers
import os
import warnings
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._results import Record
from quadhinf._validate import as_1d_finite, as_int
from quadhinf.experiment import Experiment
from quadhinf.ident.frf import FRF, _from_core, _options

#: Evidence margin of :meth:`FitTable.best_rows`: structures whose criterion (BIC, AIC, FPE) is within this many
#: units of the lowest are not distinguishable by the data (Kass & Raftery: a BIC difference below 2 is "not worth
#: more than a bare mention"), and the one with the fewest parameters wins.
EVIDENCE_MARGIN = 2.0

#: Fits within this many fit-percent points of the best are "practically equal" under ``criterion="fit"``.
FIT_TIE_POINTS = 0.5


#: Highest fitted order: beyond it a fit has more parameters than any flight's band resolves (and the list of
#: structures, e.g. ``range(1, 10**12)``, would not fit in memory).
_MAX_ORDER = 64


def _int_range(name: str, value) -> list[int]:
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = [value]
    try:
        raw = list(itertools.islice(iter(value), _MAX_ORDER + 2))
    except TypeError:
        raise TypeError(f"{name} must be an int or an iterable of ints, got {type(value).__name__}") from None
    if len(raw) > _MAX_ORDER + 1:
        raise ValueError(f"{name} holds more than {_MAX_ORDER + 1} orders; orders go from 0 to {_MAX_ORDER}")
    try:
        vals = [int(v) for v in raw]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an int or an iterable of ints, got {raw!r}") from None
    if not vals:
        raise ValueError(f"{name} is empty")
    if any(v < 0 or v > _MAX_ORDER for v in vals) or any(v != float(x) for v, x in zip(vals, raw, strict=True)):
        raise ValueError(f"{name} must hold integers in 0..{_MAX_ORDER}, got {raw}")
    return sorted(set(vals))


def _status(row: dict) -> str:
    if row.get("error"):
        return f"failed: {row['error']}"
    if row.get("fit_percent_error"):
        return f"simulation failed: {row['fit_percent_error']}"
    if not row["converged"]:
        return row["reason"]
    return "converged"


@dataclass(frozen=True, repr=False, eq=False)
class FitRow(Record):
    """One fit's record (a frozen dataclass that also reads as a mapping: ``row["fit_percent"]`` or
    ``row.fit_percent``; the keys are the fields below and ``model``). See :class:`FitTable` for the meaning
    of each field. ``model`` (a control.TransferFunction of the rational part, None when the fit failed) is
    built on first access, since most rows of a campaign are looked at only through their numbers."""

    index: int
    n_poles: int
    n_zeros: int
    fit_percent: float
    frf_error: float
    stable: bool
    rhp_zeros: int
    poles: np.ndarray
    zeros: np.ndarray
    delay: float
    converged: bool
    iterations: int
    status: str
    dc_gain: float
    dc_gain_std: float
    pole_std: np.ndarray
    zero_std: np.ndarray
    delay_std: float
    sse: float
    method: str
    n_params: int
    n_residuals: int
    n_eff: float
    loss: float
    aic: float
    bic: float
    fpe: float
    bic_eff: float
    _coefficients: tuple | None = field(default=None, compare=False)

    @classmethod
    def _field_names(cls) -> tuple[str, ...]:
        names = tuple(n for n in super()._field_names() if not n.startswith("_"))
        return names[:3] + ("model",) + names[3:]

    @property
    def model(self) -> ct.TransferFunction | None:
        """The fitted rational transfer function (None when the fit failed), with the estimated input delay
        (s) as its ``io_delay`` attribute (MATLAB's ``IODelay``: python-control's TransferFunction has no
        delay, and arithmetic on the model drops the attribute; :meth:`FitTable.best` with ``pade`` gives the
        delay as a rational approximation instead)."""
        cached = self.__dict__.get("_model", _UNSET)
        if cached is _UNSET:
            cached = None if self._coefficients is None else ct.tf(*self._coefficients)
            if cached is not None:
                cached.io_delay = float(self.delay)
            object.__setattr__(self, "_model", cached)
        return cached

    def has_model(self) -> bool:
        """Whether the fit produced a model (without building it)."""
        return self._coefficients is not None

    def __reduce__(self):
        return (_row_from_state, (self._state(),))

    def _state(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_UNSET = object()


def _row_from_state(state: dict) -> FitRow:
    return FitRow(**state)


#: A pole counts as stable when Re p < -STABILITY_MARGIN * max(|p|, 1 rad/s): the constrained fit keeps every
#: pole in the open left half-plane, but one pushed against it (an integrator in disguise) is not accepted.
STABILITY_MARGIN = 1e-6


def _stable(poles: np.ndarray) -> bool:
    return bool(poles.size == 0 or np.all(poles.real < -STABILITY_MARGIN * np.maximum(np.abs(poles), 1.0)))


def centred(experiment: Experiment) -> tuple[np.ndarray, np.ndarray]:
    """(reference, output) of ``experiment`` with their means removed: the records every fit, fit percent and
    criterion of :func:`fit_tf` works on."""
    u = np.asarray(experiment.reference, float)
    y = np.asarray(experiment.output, float)
    return u - u.mean(), y - y.mean()


def _row_fields(raw: dict) -> dict:
    """A core row as the fields of :class:`FitRow` (criteria still to add)."""
    nan = float("nan")
    out = dict(index=raw["index"], n_poles=raw["n_poles"], n_zeros=raw["n_zeros"], status=_status(raw),
               _lags=raw.get("residual_lags"))
    if raw.get("error"):
        out.update(_coefficients=None, fit_percent=nan, frf_error=nan, stable=False, rhp_zeros=0,
                   poles=np.array([], complex), zeros=np.array([], complex), delay=0.0, converged=False,
                   iterations=0, dc_gain=nan, dc_gain_std=nan, pole_std=np.array([], complex),
                   zero_std=np.array([], complex), delay_std=nan, sse=nan, method="failed")
        return out
    poles = np.asarray(raw["poles"], complex)
    zeros = np.asarray(raw["zeros"], complex)
    num, den = np.asarray(raw["num"], float), np.asarray(raw["den"], float)
    unc = raw.get("uncertainty")
    nan_c = complex(nan, nan)
    out.update(
        _coefficients=(num, den),
        dc_gain=float(num[-1] / den[-1]) if den[-1] != 0 else nan,
        dc_gain_std=float(unc["dc_gain_std"]) if unc else nan,
        pole_std=np.asarray(unc["pole_std"], complex) if unc else np.full(poles.size, nan_c),
        zero_std=np.asarray(unc["zero_std"], complex) if unc else np.full(zeros.size, nan_c),
        delay_std=float(unc["delay_std"]) if unc else nan,
        # The output-error optimum's residual sum of squares (frequency-domain fits: from the fit percent).
        sse=float(unc["sse"]) if unc and unc["time_domain"] else nan,
        method="output error" if unc and unc["time_domain"] else "frequency",
        fit_percent=float(raw["fit_percent"]),
        frf_error=float(raw["frf_error"]),
        stable=_stable(poles),
        rhp_zeros=int(np.sum(zeros.real > 0)),
        poles=poles,
        zeros=zeros,
        delay=float(raw["delay"]),
        converged=bool(raw["converged"]),
        iterations=int(raw["lm_iterations"]),
    )
    return out


def _n_params(row: dict, delay_estimated: bool) -> int:
    """Free model parameters: denominator (monic) and numerator coefficients, plus the delay when estimated
    (initial states are nuisance parameters and not counted, as in MATLAB)."""
    return row["n_poles"] + row["n_zeros"] + 1 + int(delay_estimated)


def _set_criteria(row: dict, sse: float, n: int, n_eff: float, delay_estimated: bool,
                  white: tuple[float, int] | None = None) -> None:
    """MATLAB's criteria from the loss V = sse / N of N residuals and d free parameters:
    aic = N ln V + 2 d + N (ln 2 pi + 1), bic = N ln V + N (ln 2 pi + 1) + d ln N, fpe = V (1 + d/N) / (1 - d/N);
    and bic_eff, the same bic on ``white`` = (sum of squares, count) of the residual whitened by the item's
    noise model (:func:`noise_model`), or without one on the N residuals."""
    d = _n_params(row, delay_estimated)
    nan = float("nan")
    row.update(n_params=d, n_residuals=n, n_eff=float(n_eff))
    if not (np.isfinite(sse) and sse > 0 and n > d):
        row.update(loss=nan, aic=nan, bic=nan, fpe=nan, bic_eff=nan)
        return
    v = sse / n
    row.update(loss=float(v), aic=float(n * np.log(v) + 2 * d + n * (np.log(2 * np.pi) + 1.0)),
               bic=_bic(sse, n, d), fpe=float(v * (1 + d / n) / (1 - d / n)), bic_eff=_bic(*(white or (sse, n)), d))


def _bic(sse: float, n: int, d: int) -> float:
    if not (np.isfinite(sse) and sse > 0 and n > d):
        return float("nan")
    v = sse / n
    return float(n * np.log(v) + n * (np.log(2 * np.pi) + 1.0) + d * np.log(n))


def _autocovariance(e: np.ndarray, lags: int) -> np.ndarray:
    """sum_k (e_k - mean)(e_{k+l} - mean) for l = 0..``lags`` (one FFT of a fast length holding 2N)."""
    from scipy.fft import irfft, next_fast_len, rfft

    e = e - e.mean()
    size = next_fast_len(2 * e.size, real=True)
    return irfft(np.abs(rfft(e, size)) ** 2, size)[: lags + 1]


def effective_samples(residual: np.ndarray) -> float:
    """Effective number of independent samples of a residual sequence: N_eff = N / (1 + 2 sum_k w_k rho_k),
    rho_k its autocorrelation at lag k = 1..M and w_k = 1 - k / (M + 1) the Bartlett window, M = floor(sqrt(N))
    (the variance of a mean of correlated samples, as for the effective sample size of a time series). White
    residuals give N_eff close to N; residuals coloured by unmodelled dynamics give far fewer. Clipped to
    [1, N]. Reported in the rows' ``n_eff`` (how coloured the best model's residual is); the selection uses
    the whitened residuals of :func:`noise_model` instead (see :meth:`FitTable.best_rows`)."""
    e = np.asarray(residual, float)
    if e.size < 4:
        return float(e.size)
    return _effective_from(_autocovariance(e, int(np.sqrt(e.size))), e.size)


def _effective_from(ac: np.ndarray, n: int) -> float:
    """:func:`effective_samples` from the residual's autocovariance ``ac`` (lags 0..at least sqrt(N))."""
    m = int(np.sqrt(n))
    if n < 4 or not ac[0] > 0:
        return float(n)
    k = np.arange(1, m + 1)
    tau = 1.0 + 2.0 * float(np.sum((1.0 - k / (m + 1.0)) * ac[1:m + 1] / ac[0]))
    return float(min(n, max(1.0, n / max(tau, 1e-12))))


#: Highest order of the autoregressive noise model of :func:`noise_model` (also at most sqrt(N)).
NOISE_MODEL_MAX_ORDER = 20


def noise_model(residual: np.ndarray, max_order: int = NOISE_MODEL_MAX_ORDER) -> np.ndarray:
    """The whitening filter of a residual sequence: the autoregressive model e_k = sum_i c_i e_{k-i} + w_k
    (Yule-Walker, by the Levinson-Durbin recursion: always a stable model), of the order
    0..min(``max_order``, sqrt(N)) with the lowest BIC N ln var(w) + p ln N; returned as the FIR coefficients
    [1, -c_1, .., -c_p] that turn e into w ([1.0] for white residuals)."""
    e = as_1d_finite("residual", residual)
    top = min(int(max_order), int(np.sqrt(e.size)))
    return _whitening_from(_autocovariance(e, max(top, 0)), e.size, top)


def _whitening_from(ac: np.ndarray, n: int, top: int) -> np.ndarray:
    """:func:`noise_model` of order at most ``top`` from the residual's autocovariance ``ac`` (lags 0..top)."""
    r = ac[:max(top, 0) + 1] / max(n, 1)
    if top < 1 or not r[0] > 0:
        return np.array([1.0])
    a, var = np.array([1.0]), float(r[0])
    best, best_a = n * np.log(var), a
    for p in range(1, top + 1):
        k = -float(a @ r[p:0:-1]) / var  # reflection coefficient
        a = np.concatenate([a, [0.0]]) + k * np.concatenate([[0.0], a[::-1]])
        var *= 1.0 - k * k
        if not var > 0:
            break
        score = n * np.log(var) + p * np.log(n)
        if score < best:
            best, best_a = score, a
    return best_a


def _eligible(r: dict) -> bool:
    return _has_model(r) and r["stable"] and r["rhp_zeros"] == 0 and r["status"] == "converged"


def _residual(r: dict, experiment, hold: str) -> np.ndarray | None:
    """The row's simulation error on the experiment, None for a model the record's sample time cannot
    simulate (a frequency-domain fit may put a pole far beyond the Nyquist frequency)."""
    num, den = r["_coefficients"]
    try:
        return _core.ident_residual(num, den, *centred(experiment), experiment.dt, delay=r["delay"], hold=hold)
    except (ValueError, RuntimeError):
        return None


def _reference(rows: list[dict]) -> dict | None:
    """The item's best-fitting (lowest loss) eligible row: the one whose residual is closest to the noise."""
    cand = [r for r in rows if _eligible(r) and np.isfinite(r["_sse"])] or \
        [r for r in rows if _has_model(r) and np.isfinite(r["_sse"])]
    return min(cand, key=lambda r: (r["_sse"], r["n_poles"] + r["n_zeros"])) if cand else None


def _add_criteria(rows: list[dict], frfs: Sequence[FRF], delay_estimated: bool, hold: str) -> None:
    """Each row's criteria on its item's time-domain residual (the simulation error of the fit percent, N
    samples), or without an experiment on the weighted complex FRF residual (N = 2 x used frequencies, taken
    as independent: N_eff = N). On an experiment ``bic_eff`` is the bic of the row's residual whitened by the
    item's noise model (:func:`noise_model` of its reference row's residual, :func:`_reference`)."""
    stats = []
    for f in frfs:
        if f.experiment is not None:
            y = centred(f.experiment)[1]
            stats.append(("time", float(np.sum(y ** 2)), y.size))
        else:
            w = f.weights()
            stats.append(("frf", float(np.sum((w * np.abs(f.response)) ** 2)), 2 * int(np.sum(w > 0))))
    for r in rows:
        kind, scale, _ = stats[r["index"]]
        if kind == "time" and np.isfinite(r.get("sse", np.nan)):
            r["_sse"] = r["sse"]  # the output-error optimum's own residual
        elif kind == "time":
            r["_sse"] = ((1.0 - r["fit_percent"] / 100.0) ** 2) * scale
        else:
            r["_sse"] = r["frf_error"] ** 2 * scale
    by_item: dict[int, list[dict]] = {}
    for r in rows:
        by_item.setdefault(r["index"], []).append(r)

    def item_criteria(i: int, item_rows: list[dict]) -> None:
        kind, _, n = stats[i]
        n_eff, filt, white = float(n), None, {}
        ref = _reference(item_rows) if kind == "time" else None
        e_ref = None if ref is None else _residual(ref, frfs[i].experiment, hold)
        if e_ref is not None:
            # One autocovariance of the reference residual serves both (lags up to sqrt(N)).
            e_ref = as_1d_finite("residual", e_ref)
            top = min(NOISE_MODEL_MAX_ORDER, int(np.sqrt(e_ref.size)))
            ac = _autocovariance(e_ref, max(int(np.sqrt(e_ref.size)), top))
            n_eff, filt = _effective_from(ac, e_ref.size), _whitening_from(ac, e_ref.size, top)
            # every row's residual through the filter, from the lag products the batch kept of it (None: not
            # simulable)
            for r in item_rows:
                lags = r.get("_lags")
                white[id(r)] = (_core.ident_lags_sse(lags, filt) if _has_model(r) and lags is not None
                                else (float("nan"), n))
        elif kind == "time":
            n_eff = float("nan")
        for r in item_rows:
            r.pop("_lags", None)
            _set_criteria(r, r.pop("_sse"), n, n_eff, delay_estimated, white.get(id(r)))

    # Items are independent, and their heavy parts (the reference row's simulation in the core, numpy's FFTs)
    # release the GIL: one thread per CPU overlaps them.
    with ThreadPoolExecutor(max_workers=max(1, min(len(by_item), os.cpu_count() or 1))) as pool:
        list(pool.map(lambda kv: item_criteria(*kv), by_item.items()))


def _has_model(r) -> bool:
    if isinstance(r, FitRow):
        return r.has_model()
    if "_coefficients" in r:
        return r["_coefficients"] is not None
    return r.get("model") is not None


def _why_rejected(r: dict) -> str:
    if not _has_model(r):
        return r["status"]
    return "unstable" if not r["stable"] else "right-half-plane zeros"


class FitTable:
    """All fits of a campaign: ``rows`` holds one dict per (data item, n_poles, n_zeros) with ``index``,
    ``n_poles``, ``n_zeros``, ``model`` (control.TransferFunction, rational part; None when the fit failed),
    ``fit_percent`` (time-domain NRMSE fit on the item's experiment, NaN without one), ``frf_error`` (coherence-
    weighted RMS error relative to the FRF), ``stable``, ``rhp_zeros``, ``poles``, ``zeros``, ``delay`` (s,
    modelled as exp(-s delay)), ``converged``, ``iterations`` and ``status`` ("converged", or the reason it did not).
    ``frfs`` are the frequency responses the fits were made to, one per data item.

    Evidence per row (MATLAB's definitions, from the loss V = sse / N of the N residuals - the simulation error
    of the fit percent, or without an experiment the weighted complex FRF residual - and d = ``n_params`` =
    n_poles + n_zeros + 1 (+1 for an estimated delay)): ``loss`` V, ``aic`` = N ln V + 2 d + N (ln 2 pi + 1),
    ``bic`` = N ln V + N (ln 2 pi + 1) + d ln N and ``fpe`` = V (1 + d/N) / (1 - d/N); ``bic_eff``, the default
    selection criterion (see :meth:`best_rows`): the same bic of the row's residual whitened by the item's
    noise model (:func:`noise_model` of the residual of its best-fitting eligible model), N then the number of
    whitened samples; and ``n_eff``, how coloured that reference residual is (:func:`effective_samples`; N for
    FRF-only items, whose ``bic_eff`` is their bic).

    Uncertainty per row (``method`` says which residual it comes from): ``dc_gain`` and ``dc_gain_std``,
    ``pole_std`` and ``zero_std`` aligned with ``poles``/``zeros`` (complex: std of the real part + 1j std of
    the imaginary part, rad/s), ``delay_std`` (s, NaN unless the delay was estimated): the parameter covariance
    residual variance x (J'J)^-1 from the Jacobian at the optimum, propagated to first order, as MATLAB's
    ``getcov``/``present``. For output-error fits ("output error") J is the simulation error's (initial
    condition projected out); for frequency-domain fits ("frequency", FRF-only data) the weighted complex
    response error's, its real and imaginary parts counted as independent residuals.
    """

    def __init__(self, rows: list[dict], frfs: list[FRF], *, hold: str = "foh"):
        self.rows = rows
        self.frfs = frfs
        self.hold = hold

    @property
    def n_items(self) -> int:
        return len(self.frfs)

    def __len__(self) -> int:
        return len(self.rows)

    def item_rows(self, index: int) -> list[dict]:
        """The rows of data item ``index``."""
        if not 0 <= index < self.n_items:
            raise ValueError(f"index must be in 0..{self.n_items - 1}, got {index}")
        return [r for r in self.rows if r["index"] == index]

    _eligible = staticmethod(_eligible)

    def best_rows(self, *, criterion: str = "evidence", margin: float | None = None) -> list[dict]:
        """The selected row of every data item.

        Rule: drop failed, unstable and right-half-plane-zero models (the quadrotor shows no non-minimum-phase
        behaviour), and models whose fit did not converge (used only, with a warning, when nothing else is
        left). Among the rest, every structure whose ``criterion`` is within ``margin`` of the best is supported
        equally well by the data; of those the one with the fewest parameters wins (then fewer poles, then the
        better criterion).

        ``criterion="evidence"`` (the default) ranks by ``bic_eff``, margin :data:`EVIDENCE_MARGIN`: the BIC of
        each structure's simulation error after the item's noise model has whitened it. The noise model is an
        autoregression fitted to the residual of the best-fitting eligible structure (the estimate of the noise
        closest to it; order by BIC, :func:`noise_model`), the same filter for every structure of the item, so
        their criteria are Gaussian log-likelihoods under one noise spectrum (the Whittle / feasible-GLS form
        of the likelihood of a coloured residual, as a Box-Jenkins model with its noise part fixed) and the
        penalty counts the whitened samples, which are independent. With white residuals (the model class
        holds the truth) the filter is 1 and this is the BIC. The rule is then "the smallest structure whose
        evidence is within the noise of the best".

        Why not the BIC with an effective sample count N_eff = N / (1 + 2 sum rho_k) (the rule before, kept as the
        rows' ``n_eff``): N_eff is the long-run (zero-frequency) variance ratio, so it scales the evidence of every
        parameter by the residual's colour at the lowest frequencies. On a short, slowly logged flight that is far
        more than the colour where the structures differ: on the ArduPilot log's roll window at 109.8-122.5 s (299
        samples at 23.6 Hz, N_eff = 46) it judged the (2,2) + delay fit (94.13 %) no better than the (2,1) + delay
        (93.79 %, bic_eff 1.6 apart), and the chosen model simulated worse than a plain ARX(2,2) (93.83 %); the
        whitened BIC prefers the (2,2) (an AR(2) noise model). On every excitation window of the shared real logs
        the whitened rule's choice simulates at least as well as ARX(2,2) (tests/test_ident_logs.py; ArduPilot roll
        94.13/92.29/94.53 % against 93.83/91.92/94.33 %, pitch 94.91/90.66 % against 94.55/90.21 %, PX4 roll/pitch
        88.27/89.92 % against 88.16/87.57 %, Betaflight roll/pitch 78.27/70.16 % against 71.20/63.82 %). On the
        synthetic truths it picks the truth's structure (white residuals, tests/test_ident_fit.py); on the simulated
        campaign (a closed loop of higher order than every candidate, AR(20) noise models at 500 Hz) it picks 3
        poles and no zero on 6 of 8 pitch and 6 of 9 roll flights (the N_eff rule: 5/8 and 6/9;
        tests/test_ident_campaign.py), where the plain BIC on all N samples picks 4-5 poles (4/8 and 1/9).

        "bic", "aic" and "fpe" use MATLAB's criteria with all N residuals (for "fpe", whose scale is the loss, read
        on N ln(fpe)); "fit" is the paper's rule, the best fit percent, with margin :data:`FIT_TIE_POINTS` points
        (by ``frf_error`` relative margin of that many percent for items without an experiment). Raises ValueError
        naming the item when no stable minimum-phase model exists.
        """
        if criterion not in ("evidence", "fit", "bic", "aic", "fpe"):
            raise ValueError(f"criterion must be 'evidence', 'fit', 'bic', 'aic' or 'fpe', got {criterion!r}")
        if margin is None:
            margin = FIT_TIE_POINTS if criterion == "fit" else EVIDENCE_MARGIN
        if isinstance(margin, bool) or not isinstance(margin, numbers.Real) or not margin >= 0:
            raise ValueError(f"margin must be a non-negative number, got {margin!r}")
        frf_only = [f.experiment is None for f in self.frfs]

        def score(r):
            if criterion == "fit":
                if frf_only[r["index"]] or not np.isfinite(r["fit_percent"]):
                    v = 100.0 * np.log(r["frf_error"]) if r["frf_error"] > 0 else -np.inf
                else:
                    v = -r["fit_percent"]
                return v if np.isfinite(v) else np.inf
            v = r.get("bic_eff" if criterion == "evidence" else criterion, np.nan)
            if criterion == "fpe":
                v = r["n_residuals"] * np.log(v)
            return v if np.isfinite(v) else np.inf

        out = []
        for i in range(self.n_items):
            rows = self.item_rows(i)
            cand = [r for r in rows if self._eligible(r)]
            if not cand:
                cand = [r for r in rows if _has_model(r) and r["stable"] and r["rhp_zeros"] == 0]
                if cand:
                    warnings.warn(f"data item {i}: no fit converged; selecting among non-converged fits",
                                  RuntimeWarning, stacklevel=3)
            if not cand:
                reasons = "; ".join(f"({r['n_poles']},{r['n_zeros']}): {_why_rejected(r)}" for r in rows)
                raise ValueError(f"data item {i}: no stable minimum-phase model among the fits ({reasons})")
            top = min(score(r) for r in cand)
            close = [r for r in cand if score(r) <= top + margin] if np.isfinite(top) else cand
            out.append(min(close, key=lambda r: (r.get("n_params", 0), r["n_poles"], score(r))))
        return out

    def best(self, *, criterion: str = "evidence", margin: float | None = None,
             pade: int | None = None) -> list[ct.TransferFunction]:
        """One model per data item, chosen by :meth:`best_rows`'s rule.

        Each is the row's ``model``: the rational part, with the estimated input delay (s) in its ``io_delay``
        attribute (the response of the fit is ``model(s) exp(-s io_delay)``; a python-control TransferFunction
        cannot hold a delay: ``uncertainty.cover`` and ``ident.compare`` take it into the response, the design
        and simulation steps refuse it rather than drop it, and ``ident.select_nominal`` returns the nominal's
        rational part, the design plant). With ``pade`` (an order >= 1) the delay is folded in instead as
        ``control.pade(io_delay, pade)``: a model with ``pade`` more poles and right-half-plane zeros, and
        ``io_delay`` 0."""
        if pade is not None and (isinstance(pade, bool) or not isinstance(pade, numbers.Integral) or pade < 1):
            raise ValueError(f"pade must be None or an order >= 1, got {pade!r}")
        models = [r["model"] for r in self.best_rows(criterion=criterion, margin=margin)]
        if pade is None:
            return models
        out = []
        for m in models:
            delay = getattr(m, "io_delay", 0.0)
            g = m * ct.tf(*ct.pade(delay, int(pade))) if delay > 0 else ct.tf(m.num, m.den)
            g.io_delay = 0.0
            out.append(g)
        return out

    def cross_validation(self) -> np.ndarray:
        """Fit percents (n_items, n_items): entry (i, j) is item i's best model (:meth:`best_rows`, with its
        delay) simulated on item j's experiment, initial state estimated, as the rows' fit percent (the diagonal
        is the rows' own). Flights of one campaign validate each other: a model that only fits its own record
        shows a low row. Raises ValueError when an item has no experiment."""
        missing = [i for i, f in enumerate(self.frfs) if f.experiment is None]
        if missing:
            raise ValueError(f"cross_validation needs an experiment per data item; items {missing} have none")
        best = self.best_rows()
        out = np.empty((self.n_items, self.n_items))
        for i, r in enumerate(best):
            m = r["model"]
            num, den = np.asarray(m.num[0][0], float), np.asarray(m.den[0][0], float)
            for j, f in enumerate(self.frfs):
                e = f.experiment
                try:
                    out[i, j] = _core.ident_fit_percent(num, den, *centred(e), e.dt, delay=r["delay"],
                                                        hold=self.hold)
                except ValueError:
                    out[i, j] = np.nan  # a model too fast for item j's sample time
        return out

    def to_frame(self):
        """The rows as a pandas DataFrame (pandas is optional; ImportError without it)."""
        import pandas as pd

        cols = ["index", "n_poles", "n_zeros", "fit_percent", "frf_error", "aic", "bic", "fpe", "bic_eff", "stable",
                "rhp_zeros", "delay", "converged", "iterations", "status", "model"]
        return pd.DataFrame([{c: r[c] for c in cols} for r in self.rows], columns=cols)

    def __repr__(self) -> str:
        try:
            chosen = {id(r) for r in self.best_rows()}
        except ValueError:
            chosen = set()
        lines = [f"FitTable: {self.n_items} data item(s) x {len(self.rows) // max(self.n_items, 1)} structures "
                 f"(* = best: fewest parameters within {EVIDENCE_MARGIN} of the lowest bic_eff)",
                 f"{'item':>4} {'poles':>5} {'zeros':>5} {'fit %':>8} {'frf err':>8} {'aic':>11} {'bic':>11} "
                 f"{'fpe':>10} {'bic_eff':>11} {'stable':>6} {'rhp z':>5}  status"]
        for r in self.rows:
            mark = "*" if id(r) in chosen else " "
            lines.append(f"{r['index']:>4} {r['n_poles']:>5} {r['n_zeros']:>5} {r['fit_percent']:>8.2f} "
                         f"{r['frf_error']:>8.4f} {r.get('aic', np.nan):>11.5g} {r.get('bic', np.nan):>11.5g} "
                         f"{r.get('fpe', np.nan):>10.4g} {r.get('bic_eff', np.nan):>11.5g} "
                         f"{('yes' if r['stable'] else 'no'):>6} {r['rhp_zeros']:>5} "
                         f"{mark} {r['status']}")
        return "\n".join(lines)


def _items(data) -> list:
    if isinstance(data, (Experiment, FRF)):
        return [data]
    if isinstance(data, (str, bytes)) or not isinstance(data, Iterable):
        raise TypeError(f"data must be an Experiment, an FRF or a list of them, got {type(data).__name__}")
    items = list(data)
    if not items:
        raise ValueError("data is empty")
    for i, d in enumerate(items):
        if not isinstance(d, (Experiment, FRF)):
            raise TypeError(f"data[{i}] must be an Experiment or an FRF, got {type(d).__name__}")
    return items


def _delay_for(item, delay) -> float:
    if delay == "auto":
        from quadhinf.ident.checks import estimate_delay

        est = estimate_delay(item)
        return est.delay if est.significant else 0.0
    if isinstance(delay, bool) or not isinstance(delay, numbers.Real) or not np.isfinite(delay) or delay < 0:
        raise ValueError(f"delay must be a non-negative number (s) or 'auto', got {delay!r}")
    return float(delay)


def fit_tf(data, *, poles: Iterable[int] | int = range(2, 6), zeros: Iterable[int] | int = range(0, 4),
           delay: float | str = 0.0, fmin_hz: float | None = None, fmax_hz: float | None = None,
           hold: str = "foh", refine: str | None = "time+delay") -> FitTable:
    """Fit every structure (n_poles in ``poles``, n_zeros in ``zeros``, n_zeros <= n_poles) to every item of
    ``data`` (an Experiment, an FRF, or a list of either) in one parallel call into the Rust core.

    Experiments get their FRF by :func:`estimate_frf` (``fmin_hz``/``fmax_hz`` override the automatic band).
    Their reference and output enter the fits with their means removed (MATLAB's ``detrend(data, 0)`` before
    ``tfest``: a trim offset of the output, e.g. the steady angle a loop without integral action holds, is not
    part of the reference -> output dynamics, and a model left to explain it would spend a slow pole-zero pair
    on it); the fit percent, the criteria and :meth:`FitTable.cross_validation` use the same centred records,
    as :func:`quadhinf.ident.compare` does by default.
    Each structure is first fitted to the FRF (coherence-weighted relative error over the band, stable-by-
    construction parametrisation: vector fitting, then Levenberg-Marquardt). On an Experiment every fit then
    ends at the output-error optimum, the maximum-likelihood estimate under white output noise and what
    MATLAB's ``tfest`` computes from time-domain data (with ``IODelay`` free): Levenberg-Marquardt on
    y - y_hat (exact discretisation with ``hold`` "foh" or "zoh", exact Jacobian from the sensitivity
    equations; the numerator and the initial condition, which enter linearly, take their least-squares values
    at every step: variable projection), started from the best of the frequency-domain fit and the smaller
    neighbouring structures' optima (on a long, fast-sampled record first on its means over blocks that still
    resolve the band, the input corrected for the coarser hold, then on every sample) and, with the delay
    estimated, refitted from the optimum one real pole larger with that pole turned into delay where that start
    is already better (the delay has several basins: a slow pole and the delay trade lag), stopped by a gradient
    criterion (the Gauss-Newton decrease left is below 0.1 of the residual variance cost / N: the parameters
    are within a third of a standard deviation of the optimum) or a relative-cost one (the last two accepted
    steps together, or on the whole record after the block means the last one, gain less than 0.1 of it: far
    below the criteria's resolution), not an iteration cap (100 is a safety limit reported as non-convergence).
    ``refine="time+delay"`` (the default) estimates the input delay with the rational part (0..0.5 s; in the
    rows' ``delay`` and ``delay_std``, the ``model`` being the rational part: logged setpoints reach the
    output through logging, scheduling and filter delays that a minimum-phase rational model cannot carry);
    ``refine="time"`` keeps the delay at ``delay``; ``refine=None`` keeps the frequency-domain fits (FRF-only
    data always does; their rows' uncertainty then comes from the frequency-domain fit's Jacobian). The fit
    percent is the model simulated on the experiment's reference (initial state estimated) against its output.
    ``delay`` (s) is modelled as exp(-s delay) (the start of the estimate with the default ``refine``); "auto"
    uses the estimate of :func:`quadhinf.ident.estimate_delay` (phase excess over minimum-phase models) where it
    is significant. Rows carry the evidence (``aic``, ``bic``, ``fpe``, ``bic_eff``) and the uncertainty
    (``dc_gain_std``, ``pole_std``, ``zero_std``, ``delay_std``) described in
    :class:`FitTable`. One parallel task per fit; the rows do not depend on the thread count.
    """
    items = _items(data)
    p_list = _int_range("poles", poles)
    z_list = _int_range("zeros", zeros)
    if 0 in p_list:
        raise ValueError("poles must be >= 1")
    structs = [(p, z) for p in p_list for z in z_list if z <= p]
    if not structs:
        raise ValueError(f"no structure with n_zeros <= n_poles from poles={p_list}, zeros={z_list}")
    if hold not in ("foh", "zoh"):
        raise ValueError(f"hold must be 'foh' or 'zoh', got {hold!r}")
    if delay != "auto" and isinstance(delay, str):
        raise ValueError(f"delay must be a non-negative number (s) or 'auto', got {delay!r}")
    if refine not in (None, "time", "time+delay"):
        raise ValueError(f"refine must be None, 'time' or 'time+delay', got {refine!r}")
    refine_time = 100 if refine else 0
    refine_delay = refine == "time+delay"
    delays = [_delay_for(it, delay) for it in items]
    if all(isinstance(it, Experiment) for it in items):
        records = [(*centred(e), e.dt) for e in items]
        fopts = [_options(fmin_hz, fmax_hz, None, e.dt) for e in items]
        try:
            raw_frfs, raw_rows = _core.ident_identify(records, structs, frf_options=fopts, delays=delays, hold=hold,
                                                      refine_time=refine_time, refine_delay=refine_delay,
                                                      residual_lags=NOISE_MODEL_MAX_ORDER)
        except ValueError as exc:
            raise ValueError(f"data: {exc}") from None
        frfs = [_from_core(d, e) for d, e in zip(raw_frfs, items, strict=True)]
    else:
        from quadhinf.ident.frf import estimate_frf

        frfs = []
        for i, it in enumerate(items):
            if isinstance(it, Experiment):
                try:
                    it = estimate_frf(it, fmin_hz=fmin_hz, fmax_hz=fmax_hz)
                except ValueError as exc:
                    raise ValueError(f"data item {i}: {exc}") from None
            frfs.append(it)
        raw_rows = _core.ident_fit_batch(
            [(f.omega, f.response.real.copy(), f.response.imag.copy(), f.weights(),
              None if f.experiment is None else (*centred(f.experiment), f.experiment.dt), d)
             for f, d in zip(frfs, delays, strict=True)],
            structs, hold=hold, refine_time=refine_time, refine_delay=refine_delay,
            residual_lags=NOISE_MODEL_MAX_ORDER)
    _check_enough(frfs, structs)
    fields_ = [_row_fields(r) for r in raw_rows]
    _add_criteria(fields_, frfs, refine_delay, hold)
    return FitTable([FitRow(**f) for f in fields_], frfs, hold=hold)


def _check_enough(frfs: Sequence[FRF], structs) -> None:
    """Too little data for even the smallest order asked is a usage error, not a per-fit failure (larger
    structures the data cannot carry fail in their own rows)."""
    need = min(p + z + 2 for p, z in structs)
    for i, f in enumerate(frfs):
        n = int(np.sum(f.weights() > 0))
        if n < need:
            small = min(structs, key=lambda s: s[0] + s[1])
            raise ValueError(f"data item {i}: too little data for the order: {n} usable frequency points for "
                             f"{small[0]} poles and {small[1]} zeros (need at least {need})")


def fit_frequency_response(omega, response, *, n_poles: int, n_zeros: int = 0, weights=None,
                           delay: float = 0.0) -> tuple[ct.TransferFunction, dict]:
    """One stable fit of ``n_poles``/``n_zeros`` to complex ``response`` at ``omega`` (rad/s), minimising
    sum |weights (G - response)|^2 (default weights 1/|response|: relative error). Returns the model and the
    core's report (``converged``, ``reason``, ``cost``, ``poles``, ``zeros``, iterations)."""
    n_poles = as_int("n_poles", n_poles, minimum=1)
    n_zeros = as_int("n_zeros", n_zeros, minimum=0, maximum=n_poles)
    omega = as_1d_finite("omega", omega)
    response = np.asarray(response, complex)
    if weights is None:
        with np.errstate(divide="ignore"):
            weights = np.where(np.abs(response) > 0, 1.0 / np.abs(response), 0.0)
    weights = np.asarray(weights, float)
    d = _core.ident_fit_frequency_response(omega, response.real.copy(), response.imag.copy(), weights,
                                           n_poles, n_zeros, delay=float(delay))
    return ct.tf(np.asarray(d["num"]), np.asarray(d["den"])), d
