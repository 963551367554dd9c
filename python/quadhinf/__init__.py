"""quadhinf: from quadrotor flight data to a robust H-infinity attitude controller at 1 kHz.

Sub-modules follow the workflow: ``datasets``/``io``/``sim`` (flight data), ``ident`` (frequency response and
transfer-function fitting), ``uncertainty`` (multiplicative cover), ``design`` (weights, ``mixsyn``, ``musyn``,
``pid``, ``reduce``, ``discretize``), ``analysis`` (norms, step metrics, mu), ``runtime`` (the 1 kHz
controller), ``fmu`` (FMI 2.0 export), ``autopilot`` (ArduPilot / PX4 / Betaflight controller models and
parameter files), ``report`` (the paper pipeline). Every sub-module is reachable as an attribute after
``import quadhinf`` (``quadhinf.ident.fit_tf``) and is imported on first use (PEP 562), so ``import quadhinf``
stays cheap.
"""

from __future__ import annotations

import importlib

from quadhinf._core import __version__
from quadhinf.errors import ModelError, QuadhinfError, SynthesisError
from quadhinf.experiment import Experiment

#: The sub-modules loaded on first attribute access.
SUBMODULES = (
    "analysis", "autopilot", "datasets", "design", "errors", "fmu", "ident", "io", "paper", "report", "runtime",
    "sim", "uncertainty",
)

__all__ = ["Experiment", "ModelError", "QuadhinfError", "SynthesisError", "__version__", *SUBMODULES]


def __getattr__(name: str):
    if name in SUBMODULES:
        module = importlib.import_module(f"quadhinf.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'quadhinf' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(SUBMODULES))
