"""MATLAB ``compare``: a model simulated on an experiment's input, and its NRMSE fit percent (compiled core)."""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._lti import as_ss, io_delay
from quadhinf._results import Record
from quadhinf.experiment import Experiment

__all__ = ["Comparison", "compare"]


@dataclass(frozen=True, repr=False)
class Comparison(Record):
    """``fit_percent``: 100 (1 - |y - y_hat| / |y - mean(y)|) with the initial state estimated (as the fit
    table's); ``y_hat``: the model's response from rest on the experiment's clock (rad)."""

    fit_percent: float
    y_hat: np.ndarray


def compare(model, experiment: Experiment, *, hold: str = "foh", estimate_initial: bool = True,
            detrend: bool = True) -> Comparison:
    """Simulate the continuous SISO ``model`` (reference -> output) on ``experiment`` and score it.

    The model's input delay ``io_delay`` (s) is honoured when it has one (the models of :meth:`FitTable.best`
    carry the estimated delay there), so a row's model scores what the row reports.

    ``hold`` is the inter-sample behaviour of the reference ("foh" linear, "zoh" held), as in ``fit_tf``;
    ``estimate_initial`` fits the initial state before scoring (MATLAB ``compare``'s default), so a record that
    does not start at rest is not penalised; ``detrend`` removes the means of reference and output first, as
    ``fit_tf`` does (``y_hat`` is then the response to the centred reference, plus the output's mean). The same
    computation gives ``FitTable`` rows their ``fit_percent``.
    """
    if not isinstance(experiment, Experiment):
        raise TypeError(f"experiment must be a quadhinf.Experiment, got {type(experiment).__name__}")
    if hold not in ("foh", "zoh"):
        raise ValueError(f"hold must be 'foh' or 'zoh', got {hold!r}")
    tf = ct.tf(as_ss("model", model, time="continuous", delay="separate"))
    # The model's input delay (s), as MATLAB compare honours IODelay: the fit table's models carry it.
    delay = io_delay("model", model)
    num = np.ascontiguousarray(np.ravel(tf.num[0][0]), dtype=float)
    den = np.ascontiguousarray(np.ravel(tf.den[0][0]), dtype=float)
    if detrend:
        from quadhinf.ident.fitting import centred

        u, y = centred(experiment)
        offset = float(np.mean(experiment.output))
    else:
        u, y = np.ascontiguousarray(experiment.reference), np.ascontiguousarray(experiment.output)
        offset = 0.0
    fit = _core.ident_fit_percent(num, den, u, y, experiment.dt, delay=delay, hold=hold,
                                  estimate_initial=bool(estimate_initial))
    y_hat = _core.ident_simulate_tf(num, den, u, experiment.dt, delay=delay, hold=hold) + offset
    return Comparison(float(fit), np.asarray(y_hat))
