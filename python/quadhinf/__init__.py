"""quadhinf: from quadrotor flight data to a robust H-infinity attitude controller at 1 kHz.

Sub-modules follow the workflow: ``datasets``/``io``/``sim`` (flight data), ``ident`` (frequency response and
transfer-function fitting), ``uncertainty`` (multiplicative cover), ``design`` (weights, ``mixsyn``, ``musyn``,
``pid``, ``reduce``, ``discretize``), ``analysis`` (norms, step metrics, mu), ``runtime`` (the 1 kHz
controller), ``fmu`` (FMI 2.0 export).
"""

from quadhinf._core import __version__
from quadhinf.experiment import Experiment

__all__ = ["Experiment", "__version__"]
