"""Analysis: H-inf norms (compiled core), step metrics, structured singular values (mixed mu), robust stability."""

from quadhinf.analysis.mu import MuResult, mu
from quadhinf.analysis.norms import hinfnorm, sweep_peak
from quadhinf.analysis.robstab import RobustStability, robstab
from quadhinf.analysis.ssv import SsvResult, ssv
from quadhinf.analysis.step import StepMetrics, step_metrics

__all__ = ["MuResult", "RobustStability", "SsvResult", "StepMetrics", "hinfnorm", "mu", "robstab", "ssv",
           "step_metrics", "sweep_peak"]
