"""The 1 kHz discrete controller runtime (compiled core) and its embedded C export.

``Controller(K)`` realises a discrete SISO controller ``u = K (reference - measurement)`` as a cascade of first- and
second-order sections in incremental form (x += F x + g e with F = A - I, so poles next to z = 1 keep their
precision in f32), built from K's poles, zeros and gain; complex pole pairs use the coupled form. Output limits use
conditional-integration anti-windup: while the output is clipped, the state update is skipped whenever it would
push the unclipped output further past the active limit.
"""

from __future__ import annotations

import math
import pathlib
import re

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._lti import as_ss, siso_arrays
from quadhinf._validate import as_real, as_samples

__all__ = ["Controller", "as_discrete_siso", "ss_arrays"]


def as_discrete_siso(K, name: str = "K") -> ct.StateSpace:
    """Return ``K`` as a discrete SISO ``control.StateSpace`` (sample time set) or raise naming ``name``."""
    if not isinstance(K, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"{name} must be a control.TransferFunction or control.StateSpace, got {type(K).__name__}")
    return as_ss(name, K, time="discrete", balance=False)


def ss_arrays(sys, name: str = "K") -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A (n, n), B (n,), C (n,), D)`` of a SISO model as float64, checked finite: the model tuple of
    ``quadhinf._core``."""
    arr = siso_arrays(name, sys)
    return arr.a, arr.b, arr.c, arr.d


def _core_attribute(name: str, doc: str) -> property:
    """A read-only property: the compiled controller's (``self._k``) attribute ``name``."""
    return property(lambda self: getattr(self._k, name), doc=doc)


class Controller:
    """A discrete controller stepping ``u = K (reference - measurement)`` at its sample time ``K.dt``.

    Parameters
    ----------
    K : control.TransferFunction | control.StateSpace
        Discrete SISO controller with a sample time (s).
    u_min, u_max : float
        Output limits (same unit as u); anti-windup by conditional integration.
    precision : {"f64", "f32"}
        Arithmetic of the runtime (f32 mimics a single-precision FPU such as the STM32F4's).
    """

    def __init__(self, K, *, u_min: float = -math.inf, u_max: float = math.inf, precision: str = "f64"):
        sys = as_discrete_siso(K)
        lo, hi = as_real("u_min", u_min), as_real("u_max", u_max)
        if lo > hi:
            raise ValueError(f"u_min ({lo}) must not exceed u_max ({hi})")
        if precision not in ("f32", "f64"):
            raise ValueError(f"precision must be 'f32' or 'f64', got {precision!r}")
        self._k = _core.RuntimeController(ss_arrays(sys), float(sys.dt), lo, hi, precision)
        self.K = K

    dt = _core_attribute("dt", "Sample time (s), float.")
    order = _core_attribute("order", "Number of states, int.")
    limits = _core_attribute("limits", "Output limits (u_min, u_max), a pair of floats.")
    precision = _core_attribute("precision", "Arithmetic of the runtime, 'f64' or 'f32'.")

    @property
    def state(self) -> np.ndarray:
        """The controller state (length ``order``)."""
        return self._k.state()

    @state.setter
    def state(self, value) -> None:
        self._k.set_state(as_samples("state", value))

    def step(self, reference: float, measurement: float) -> float:
        """One control step: the (clipped) output for this sample; advances the state."""
        r, y = float(reference), float(measurement)
        if not (math.isfinite(r) and math.isfinite(y)):
            raise ValueError("reference and measurement must be finite")
        return self._k.step(r, y)

    def run(self, reference, measurement) -> np.ndarray:
        """Steps over whole arrays in the compiled core (a scalar reference is held); returns u, float64."""
        y = as_samples("measurement", measurement)
        r = as_samples("reference", reference, y.size if np.ndim(reference) == 0 else None)
        if r.size != y.size:
            raise ValueError(f"reference ({r.size}) and measurement ({y.size}) must have the same length")
        return self._k.run(r, y)

    def reset(self) -> None:
        """Zero state."""
        self._k.reset()

    def to_statespace(self) -> ct.StateSpace:
        """The realised cascade as a discrete ``control.StateSpace`` (same transfer function as K)."""
        a, b, c, d = self._k.to_state_space()
        n = self.order
        return ct.ss(np.reshape(a, (n, n)), np.reshape(b, (n, 1)), np.reshape(c, (1, n)), [[d]], self.dt)

    def to_c(self, path, precision: str = "f32", *, name: str | None = None) -> tuple[pathlib.Path, pathlib.Path]:
        """Write a self-contained C99 ``<path>.h`` + ``<path>.c`` (float or double); returns both paths.

        The functions are ``<name>_reset(<name>_state *)`` and ``<name>_step(<name>_state *, r, y)``; ``name``
        defaults to the file stem.
        """
        if precision not in ("f32", "f64"):
            raise ValueError(f"precision must be 'f32' or 'f64', got {precision!r}")
        p = pathlib.Path(path)
        if p.suffix in (".c", ".h"):
            p = p.with_suffix("")
        name = name if name is not None else re.sub(r"\W", "_", p.name)
        header, source = self._k.c_code(name, precision)
        p.parent.mkdir(parents=True, exist_ok=True)
        h, c = p.with_name(p.name + ".h"), p.with_name(p.name + ".c")
        if name != p.name:
            # The source includes "<name>.h": keep the file names equal to the prefix.
            h, c = p.with_name(name + ".h"), p.with_name(name + ".c")
        h.write_text(header)
        c.write_text(source)
        return h, c

    def __repr__(self) -> str:
        lo, hi = self.limits
        return (f"Controller(order={self.order}, sections={self._k.n_sections}, dt={self.dt:g} s, "
                f"limits=[{lo:g}, {hi:g}], {self.precision})")
