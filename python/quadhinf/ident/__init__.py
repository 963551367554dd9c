"""Identification: frequency-response estimation, batch transfer-function fitting, model selection, checks.

``estimate_frf`` (H1 with period/Welch averaging, coherence, automatic band), ``fit_tf`` (every structure for
every flight in one parallel Rust call; a :class:`FitTable`), ``select_nominal`` (the model nearest the median
response), ``compare`` (MATLAB ``compare``: simulated fit percent), ``estimate_delay``/``coupling_ratio``
(the paper's pre-identification checks).
"""

from quadhinf.ident.checks import Coupling, DelayEstimate, coupling_ratio, estimate_delay
from quadhinf.ident.compare import Comparison, compare
from quadhinf.ident.fitting import (
    EVIDENCE_MARGIN,
    FIT_TIE_POINTS,
    FitRow,
    FitTable,
    effective_samples,
    fit_frequency_response,
    fit_tf,
    noise_model,
)
from quadhinf.ident.frf import FRF, estimate_frf
from quadhinf.ident.selection import (
    cancellation_report,
    median_response,
    near_cancellations,
    pole_distribution,
    select_nominal,
)

__all__ = [
    "EVIDENCE_MARGIN", "FIT_TIE_POINTS", "FRF", "Comparison", "Coupling", "DelayEstimate", "FitRow", "FitTable",
    "cancellation_report", "compare", "coupling_ratio", "effective_samples",
    "estimate_delay", "estimate_frf", "fit_frequency_response", "fit_tf", "median_response",
    "near_cancellations", "noise_model", "pole_distribution", "select_nominal",
]
