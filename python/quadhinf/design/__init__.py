"""Robust design: performance weights, H-inf mixed sensitivity, mu-synthesis (D-K iteration), PID baseline,
order reduction and discretisation; fixed-structure H-inf tuning (hinfstruct)."""

from quadhinf.design.discretize import discretize
from quadhinf.design.hinf import Design, SynthesisError, mixsyn, tune_a
from quadhinf.design.hinfstruct import StructuredDesign, hinfstruct
from quadhinf.design.hinfstruct_blocks import TunableSS, realp
from quadhinf.design.musyn import MuDesign, largest_rp_gain, musyn
from quadhinf.design.pid import cascade, pid
from quadhinf.design.plant import GeneralizedPlant
from quadhinf.design.reduce import Reduction, reduce, reduction
from quadhinf.design.synthesis import HinfSolution, hinfsyn
from quadhinf.design.weights import control_weight, ideal_loop, sensitivity_weight

__all__ = [
    "Design", "GeneralizedPlant", "HinfSolution", "MuDesign", "Reduction", "StructuredDesign", "SynthesisError",
    "TunableSS", "cascade", "control_weight", "discretize", "hinfstruct", "hinfsyn", "ideal_loop", "largest_rp_gain",
    "mixsyn", "musyn", "pid", "realp", "reduce", "reduction", "sensitivity_weight", "tune_a",
]
