"""Turn python-control models into the matrices the FMU library runs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf._lti import as_ss, is_discrete, sample_time
from quadhinf._validate import as_real


@dataclass(frozen=True)
class FmuModel:
    """x+ = a x + b u (discrete, one tick every ``dt`` s) or x' = a x + b u (``continuous``; ``dt`` is then only
    the default communication step), y = c x + d u (single output)."""

    a: np.ndarray  # (n, n)
    b: np.ndarray  # (n, m)
    c: np.ndarray  # (n,)
    d: np.ndarray  # (m,)
    dt: float
    continuous: bool = False

    @property
    def n(self) -> int:
        return self.a.shape[0]


def _ss(name: str, sys) -> ct.StateSpace:
    """A SISO python-control model as a StateSpace (coefficients checked before python-control sees them)."""
    if not isinstance(sys, (ct.StateSpace, ct.TransferFunction)):
        raise TypeError(f"{name} must be a control.StateSpace or control.TransferFunction, got {type(sys).__name__}")
    return as_ss(name, sys)


def controller_model(K) -> FmuModel:
    """The controller's discrete realisation: input the error r - y, output the command."""
    if isinstance(K, (ct.StateSpace, ct.TransferFunction)) and not is_discrete(K):
        raise ValueError(
            "K must be a discrete controller (K.dt > 0, e.g. the 1 kHz controller from "
            "control.sample_system(K, 1e-3, 'tustin')); got a continuous one"
        )
    ss = _ss("K", K)
    dt = sample_time("K", K)
    return FmuModel(
        a=np.array(ss.A, dtype=float).reshape(ss.nstates, ss.nstates),
        b=np.array(ss.B, dtype=float).reshape(ss.nstates, 1),
        c=np.array(ss.C, dtype=float).reshape(ss.nstates),
        d=np.array(ss.D, dtype=float).reshape(1),
        dt=dt,
    )


def plant_model(G, dt: float, disturbance: str) -> FmuModel:
    """The plant with inputs (command, disturbance): continuous as given (the FMU integrates it exactly over each
    communication step), or discrete with sample time ``dt``.

    ``disturbance="input"`` adds the disturbance to the command at the plant input, ``"output"`` to the angle.
    """
    ss = _ss("G", G)
    dt = as_real("dt", dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite (s), got {dt}")
    if disturbance not in ("input", "output"):
        raise ValueError(f"disturbance must be 'input' or 'output', got {disturbance!r}")
    g_dt = sample_time("G", G) or None
    if g_dt is not None and not math.isclose(g_dt, dt, rel_tol=1e-12):
        raise ValueError(f"G is discrete with dt={g_dt} s but dt={dt} s was asked; pass a continuous G or dt={g_dt}")
    n = ss.nstates
    a = np.array(ss.A, dtype=float).reshape(n, n)
    b = np.array(ss.B, dtype=float).reshape(n, 1)
    c = np.array(ss.C, dtype=float).reshape(n)
    d = float(np.asarray(ss.D, dtype=float).reshape(()))
    if disturbance == "input":
        b2, d2 = np.hstack([b, b]), np.array([d, d])
    else:
        b2, d2 = np.hstack([b, np.zeros((n, 1))]), np.array([d, 1.0])
    return FmuModel(a=a, b=b2, c=c, d=d2, dt=dt, continuous=g_dt is None)
