"""Analysis: H-inf norms (compiled core), step-response metrics, structured singular values (mu)."""

from quadhinf.analysis.mu import mu  # noqa: F401
from quadhinf.analysis.norms import hinfnorm, sweep_peak
from quadhinf.analysis.step import StepMetrics, step_metrics

__all__ = ["StepMetrics", "hinfnorm", "mu", "step_metrics", "sweep_peak"]
