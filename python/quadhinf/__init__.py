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
import pathlib


def _refuse_stale_extension() -> None:
    # The extension is abi3 (_core.abi3.so) since the stable-ABI build; a version-tagged one left in a source tree by
    # an older `maturin develop` would be imported instead (Python prefers it) and silently run old Rust code.
    here = pathlib.Path(__file__).parent
    stale = sorted(here.glob("_core.cpython-*.so"))
    if stale and (here / "_core.abi3.so").exists():
        raise ImportError(f"{stale[0]} is a stale build of quadhinf._core that shadows _core.abi3.so: delete it")


_refuse_stale_extension()

from quadhinf._core import __version__  # noqa: E402
from quadhinf.errors import ModelError, QuadhinfError, SynthesisError  # noqa: E402
from quadhinf.experiment import Experiment  # noqa: E402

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
