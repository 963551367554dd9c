"""Shared pieces of the FMU tests: the paper's models as exported in tests, and a subprocess runner."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import control as ct
import numpy as np
from quadhinf import paper
from quadhinf.design import discretize


def discrete_controller(axis: str = "pitch", dt: float = 1e-3) -> ct.StateSpace:
    """The paper's printed reduced controller at 1 kHz (Tustin), as a well-scaled state-space model."""
    return discretize(paper.reduced_controller(axis), dt, method="tustin")


def plant(axis: str = "pitch") -> ct.TransferFunction:
    return paper.nominal_model(axis)


def ss_loop(K: ct.StateSpace, e: np.ndarray, u_min: float = -np.inf, u_max: float = np.inf) -> np.ndarray:
    """u_k = sat(C x_k + D e_k), x_{k+1} = A x_k + B e_k: the discrete controller stepped in numpy."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (K.A, K.B, K.C, K.D))
    x = np.zeros(A.shape[0])
    u = np.empty(len(e))
    for k, ek in enumerate(e):
        u[k] = min(max(float(C[0] @ x + D[0, 0] * ek), u_min), u_max)
        x = A @ x + B[:, 0] * ek
    return u


def run_child(code: str, *args: str, timeout: float = 120) -> dict:
    """Run ``code`` in a fresh interpreter (so a crash fails the test instead of killing pytest); the code prints
    one JSON object on its last stdout line."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"child exited with {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])
