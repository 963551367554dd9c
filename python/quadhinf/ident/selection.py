"""Choosing the campaign's nominal model and reading the fitted poles and zeros (the paper's Fig. 2.6)."""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np

from quadhinf._lti import check_coefficients, freqresp, rational_part


def _as_tf_list(models) -> list[ct.TransferFunction]:
    if isinstance(models, ct.TransferFunction):
        raise TypeError("models must be a sequence of TransferFunction, not a single one")
    models = list(models)
    if not models:
        raise ValueError("models is empty")
    for i, m in enumerate(models):
        if not isinstance(m, (ct.TransferFunction, ct.StateSpace)):
            raise TypeError(f"models[{i}] must be a control.TransferFunction, got {type(m).__name__}")
        if m.ninputs != 1 or m.noutputs != 1:
            raise ValueError(f"models[{i}] must be SISO")
        if m.isdtime(strict=True):
            raise ValueError(f"models[{i}] must be continuous-time")
        check_coefficients(f"models[{i}]", m)
    return models


def default_grid(models: Sequence, n: int = 300) -> np.ndarray:
    """A log grid (rad/s) a decade beyond the models' slowest and fastest poles/zeros."""
    mags = []
    for m in models:
        pz = np.concatenate([np.atleast_1d(m.poles()), np.atleast_1d(m.zeros())])
        pz = np.abs(pz[np.isfinite(pz)])
        mags.extend(pz[pz > 0])
    if not mags:
        return np.logspace(-1, 2, n)
    return np.logspace(np.log10(min(mags)) - 1, np.log10(max(mags)) + 1, n)


def _responses(models, omega) -> np.ndarray:
    """The models' responses at ``omega`` (rad/s), one row each, with their input delays (``io_delay``)."""
    return np.array([freqresp(m, omega) for m in models])


def median_response(models, omega) -> np.ndarray:
    """Frequency-wise median of the models' responses at ``omega`` (rad/s): median log-magnitude and median
    unwrapped phase (a complex median has no order; magnitude and phase do). Each response includes the
    model's input delay ``io_delay`` (s) when it has one: the median is of what the flights' models predict."""
    r = _responses(_as_tf_list(models), np.asarray(omega, float))
    logmag = np.median(np.log(np.abs(r)), axis=0)
    ph = np.unwrap(np.angle(r), axis=1)
    # Align every phase curve to the same branch at the first frequency before taking the median.
    ph -= 2 * np.pi * np.round((ph[:, :1] - ph[0, 0]) / (2 * np.pi))
    return np.exp(logmag + 1j * np.median(ph, axis=0))


def select_nominal(models, *, omega=None, cross_validation=None) -> tuple[int, ct.TransferFunction]:
    """The campaign's nominal model: its index and the model, as the design plant: the rational part of
    ``models[i]`` (without its ``io_delay``, which a state-space design cannot hold; ``uncertainty.cover``
    relative to it covers every flight's delay, the nominal flight's own included).

    By default the model nearest the median frequency response: minimising the RMS over ``omega`` (rad/s;
    default a log grid spanning the models' dynamics) of |G_i(jw) / G_med(jw) - 1|. The median is of the models'
    full responses, each with its input delay ``io_delay`` (s) when it has one, and G_i is the rational part, the
    plant the design takes: a model whose fit traded lag between its delay and its poles is not picked for a
    rational part that alone predicts the flights poorly. With ``cross_validation``
    (the (n, n) fit-percent matrix of :meth:`FitTable.cross_validation`, model i on flight j), the model that
    predicts the other flights best: the highest median of row i off the diagonal (ties to the median-response
    rule's order).
    """
    models = _as_tf_list(models)
    if cross_validation is not None:
        cv = np.asarray(cross_validation, float)
        n = len(models)
        if cv.shape != (n, n):
            raise ValueError(f"cross_validation must have shape ({n}, {n}) for {n} models, got {cv.shape}")
        if n == 1:
            return 0, rational_part(models[0])
        off = np.where(np.eye(n, dtype=bool), np.nan, cv)
        score = np.nanmedian(np.where(np.isfinite(off), off, -np.inf), axis=1)
        i = int(np.argmax(score))
        return i, rational_part(models[i])
    omega = default_grid(models) if omega is None else np.asarray(omega, float)
    if omega.ndim != 1 or omega.size == 0 or np.any(~np.isfinite(omega)) or np.any(omega <= 0):
        raise ValueError("omega must be a non-empty 1-D array of positive frequencies (rad/s)")
    with np.errstate(divide="ignore", invalid="ignore"):  # a pole on the grid is reported just below
        r = _responses([rational_part(m) for m in models], omega)
    bad = np.flatnonzero(~np.all(np.isfinite(r) & (r != 0), axis=1))
    if bad.size:
        # a pole (or zero) on the grid has no distance to the median: never pick or weigh it silently
        raise ValueError(f"models[{int(bad[0])}] has a non-finite or zero frequency response on omega; "
                         "drop it or give an omega that avoids its poles and zeros")
    med = median_response(models, omega)
    d = np.sqrt(np.mean(np.abs(r / med - 1.0) ** 2, axis=1))
    i = int(np.argmin(d))
    return i, rational_part(models[i])


def near_cancellations(model: ct.TransferFunction, *, rtol: float = 0.2, atol: float = 0.2) -> list[dict]:
    """Zero-pole pairs of ``model`` that nearly cancel: each zero whose nearest pole lies within
    atol + rtol |pole| (rad/s). Entries: ``zero``, ``pole``, ``distance``, ``dc_effect`` (how much the pair
    changes the DC gain: |p / z|)."""
    poles = np.atleast_1d(model.poles())
    out = []
    for z in np.atleast_1d(model.zeros()):
        if poles.size == 0 or not np.isfinite(z):
            continue
        j = int(np.argmin(np.abs(poles - z)))
        p = poles[j]
        dist = float(abs(p - z))
        if dist <= atol + rtol * abs(p):
            out.append({"zero": complex(z), "pole": complex(p), "distance": dist,
                        "dc_effect": float(abs(p / z)) if z != 0 else float("inf")})
    return out


def cancellation_report(table, *, zero_range=(-1.0, 1.0), rtol: float = 0.2, atol: float = 0.2) -> list[dict]:
    """The paper's check on a FitTable: every fitted model with a zero whose real part is in ``zero_range``
    and that nearly cancels a pole. Entries: ``index``, ``n_poles``, ``n_zeros`` and the pair fields of
    :func:`near_cancellations`."""
    lo, hi = zero_range
    out = []
    for r in table.rows:
        if r["model"] is None:
            continue
        for c in near_cancellations(r["model"], rtol=rtol, atol=atol):
            if lo <= c["zero"].real <= hi:
                out.append({"index": r["index"], "n_poles": r["n_poles"], "n_zeros": r["n_zeros"], **c})
    return out


def pole_distribution(source, *, n_poles: int | None = 3, n_zeros: int | None = 0, bins=20) -> dict:
    """Real parts of the poles (rad/s) of the fitted models, and their histogram (the paper's Fig. 2.6).

    ``source`` is a FitTable (its rows with the given ``n_poles``/``n_zeros``; None for all structures) or a
    sequence of models. Returns ``real_parts`` (1-D), ``counts`` and ``edges`` (numpy.histogram with ``bins``).
    """
    from quadhinf.ident.fitting import FitTable

    if isinstance(source, FitTable):
        models = [r["model"] for r in source.rows if r["model"] is not None
                  and (n_poles is None or r["n_poles"] == n_poles) and (n_zeros is None or r["n_zeros"] == n_zeros)]
    else:
        models = _as_tf_list(source)
    if not models:
        raise ValueError(f"no fitted model with n_poles={n_poles}, n_zeros={n_zeros}")
    re = np.concatenate([np.atleast_1d(m.poles()).real for m in models])
    counts, edges = np.histogram(re, bins=bins)
    return {"real_parts": re, "counts": counts, "edges": edges}
