"""Analysis: H-inf norms (compiled core), step-response metrics."""

from quadhinf.analysis.norms import hinfnorm, sweep_peak
from quadhinf.analysis.step import step_metrics

__all__ = ["hinfnorm", "step_metrics", "sweep_peak"]
