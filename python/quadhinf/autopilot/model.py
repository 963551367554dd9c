"""A firmware's attitude controller as a linear discrete model: the rate loop and the angle loop around it.

The rate loop is a two-degree-of-freedom controller ``u = sum_i g_i (R_i(z) r - Y_i(z) y)``: every term (P, I, D,
feed-forward) has its own filter on the setpoint ``r`` and on the measurement ``y`` (D on the measurement has no
setpoint path, feed-forward no measurement path). ``r`` and ``y`` are in rad/s, ``u`` in the firmware's
normalised actuator unit (the roll/pitch command the mixer takes, full scale +-1). The angle loop maps the angle
setpoint and angle (rad) to the rate setpoint (rad/s) the same way.

``y`` is the rate the firmware logs (after its gyro filter), so a plant identified from the actuator command to
the logged rate contains that filter already and the loop here closes directly around it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf.autopilot.filters import Poly, cascade

DEG = math.pi / 180.0


Factors = tuple[Poly, ...]


@dataclass(frozen=True)
class Term:
    """One controller term: ``gain * (setpoint(z) r - measurement(z) y)``, each filter a tuple of the firmware's
    filter factors (``()`` is 1); ``None`` drops that path."""

    gain: float
    setpoint: Factors | None
    measurement: Factors | None


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return len(a) == len(b) and bool(np.allclose(a, b, rtol=0.0, atol=1e-15))


def _normalised(f: Poly) -> Poly:
    n, d = np.asarray(f[0], float), np.asarray(f[1], float)
    return n / d[0], d / d[0]


def _combine(paths: list[list[tuple[float, Factors]]]) -> tuple[list[np.ndarray], np.ndarray]:
    """Numerators of several sums ``sum_i g_i prod_j n_ij/d_ij`` over their least common denominator, found on
    the filters' own factors (exact, so a filter shared by several terms is one set of states)."""
    lcm: list[np.ndarray] = []
    for path in paths:
        for g, factors in path:
            if g == 0.0:
                continue
            free = list(range(len(lcm)))
            for _, d in map(_normalised, factors):
                hit = next((i for i in free if _same(lcm[i], d)), None)
                if hit is None:
                    lcm.append(d)
                else:
                    free.remove(hit)
    den = cascade(*[(np.array([1.0]), d) for d in lcm])[1]
    nums = []
    for path in paths:
        num = np.array([0.0])
        for g, factors in path:
            if g == 0.0:
                continue
            rest = list(lcm)
            n = np.array([g])
            for fn, fd in map(_normalised, factors):
                rest.pop(next(i for i, e in enumerate(rest) if _same(e, fd)))
                n = np.polymul(n, fn)
            num = np.polyadd(num, cascade((n, np.array([1.0])), *[(e, np.array([1.0])) for e in rest])[0])
        nums.append(num)
    # a difference's 1/z against a first-order filter's z: drop the common factors z (poles at 0 that do nothing)
    while len(den) > 1 and den[-1] == 0.0 and all(len(n) > 1 and abs(n[-1]) < 1e-300 for n in nums):
        den, nums = den[:-1], [n[:-1] for n in nums]
    return nums, den


def _observable_ss(nums: list[np.ndarray], den: np.ndarray, dt: float) -> ct.StateSpace:
    """One output, one input per numerator, over the monic ``den``: the observable canonical form."""
    n = len(den) - 1
    a = den / den[0]
    cols, dcol = [], []
    for num in nums:
        if len(num) > n + 1:
            raise ValueError("an improper controller term (more zeros than poles) cannot run in a firmware")
        b = np.concatenate([np.zeros(n + 1 - len(num)), num])
        dcol.append(b[0])
        cols.append(b[1:] - a[1:] * b[0])
    A = np.zeros((n, n))
    if n:
        A[:, 0] = -a[1:]
        A[:-1, 1:] = np.eye(n - 1)
    B = np.array(cols).T if n else np.zeros((0, len(nums)))
    C = np.zeros((1, n))
    if n:
        C[0, 0] = 1.0
    return ct.ss(A, B, C, np.array([dcol]), dt)


@dataclass(frozen=True)
class TwoDof:
    """``u = sum_i gain_i (R_i r - Y_i y)`` at sample time ``dt`` (s)."""

    dt: float
    terms: dict[str, Term]

    def _paths(self) -> tuple[list[tuple[float, Factors]], list[tuple[float, Factors]]]:
        r = [(t.gain, t.setpoint) for t in self.terms.values() if t.setpoint is not None]
        y = [(t.gain, t.measurement) for t in self.terms.values() if t.measurement is not None]
        return r, y

    def setpoint_tf(self) -> ct.TransferFunction:
        """``C_r(z)``: u per unit setpoint."""
        (n,), d = _combine([self._paths()[0]])
        return ct.tf(n, d, self.dt)

    def feedback_tf(self) -> ct.TransferFunction:
        """``C_y(z)``: u = C_r r - C_y y; the loop's sensitivity is ``1 / (1 + G C_y)``."""
        (n,), d = _combine([self._paths()[1]])
        return ct.tf(n, d, self.dt)

    def controller(self) -> ct.StateSpace:
        """The controller with inputs ``[r, y]`` and output ``u`` at ``dt``: one realisation of the least common
        denominator of its terms (shared filters and integrators appear once)."""
        r, y = self._paths()
        (nr, ny), d = _combine([r, [(-g, p) for g, p in y]])
        return _observable_ss([nr, ny], d, self.dt)


@dataclass(frozen=True)
class FirmwareController:
    """A firmware's roll or pitch controller built from its parameters.

    Attributes
    ----------
    firmware, version, axis : str
        ``"ardupilot"``, ``"px4"`` or ``"betaflight"``; the version string the parameters came with; roll/pitch.
    dt : float
        Controller period (s), the firmware's loop rate.
    params : dict
        The parameters (firmware names, raw values) the model was built from.
    rate : TwoDof
        Rate loop: rate setpoint and rate (rad/s) -> normalised actuator command.
    angle : TwoDof or None
        Angle loop: angle setpoint and angle (rad) -> rate setpoint (rad/s); ``None`` where the firmware flies
        rate mode (Betaflight acro).
    gains : dict
        The same controller in SI units, for comparison across firmwares: ``kp`` (1/(rad/s)), ``ki`` (1/rad),
        ``kd`` (s/rad), ``kff`` (feed-forward: 1/(rad/s) on the setpoint, or s/rad on its derivative for
        Betaflight), ``angle_p`` (1/s), all per unit of full-scale actuator command.
    tunable : dict
        The gain parameters a retune may change, each with the firmware's allowed ``(min, max)``.
    angle_tunable : dict
        The same for the angle loop (``ATC_ANG_*_P``, ``MC_*_P``; empty without an angle loop).
    """

    firmware: str
    version: str
    axis: str
    dt: float
    params: dict[str, float]
    rate: TwoDof
    angle: TwoDof | None
    gains: dict[str, float]
    tunable: dict[str, tuple[float, float]]
    _rebuild: Callable[[Mapping[str, float]], FirmwareController] = field(repr=False, compare=False)
    angle_tunable: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def loop_rate_hz(self) -> float:
        """The controller's rate (Hz)."""
        return 1.0 / self.dt

    def with_params(self, updates: Mapping[str, float]) -> FirmwareController:
        """The same firmware with some parameters changed (names must be known to it)."""
        unknown = [k for k in updates if k not in self.params]
        if unknown:
            raise ValueError(f"updates names parameters this {self.firmware} model does not use: {unknown}")
        merged = dict(self.params)
        merged.update({k: float(v) for k, v in updates.items()})
        return self._rebuild(merged)

    def tuned_values(self) -> dict[str, float]:
        """The current values of the tunable parameters (rate loop, then angle loop)."""
        return {k: float(self.params[k]) for k in (*self.tunable, *self.angle_tunable)}


def param(params: Mapping[str, float], name: str, default: float | None = None) -> float:
    """``params[name]`` as a finite float; ``default`` when absent; a ValueError naming it otherwise."""
    if name not in params:
        if default is None:
            raise ValueError(f"params lacks {name}, which the controller model needs")
        return float(default)
    return number(f"params[{name!r}]", params[name])


def number(label: str, value) -> float:
    """``value`` (a number, or its text as logs and parameter files hold it) as a finite float; a ValueError
    naming ``label`` otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{label} must be finite, got {value}")
    return v


def check_params(params) -> dict[str, float]:
    """A plain dict copy of ``params`` (a mapping of names to values)."""
    if not isinstance(params, Mapping):
        raise TypeError(f"params must be a mapping of parameter names to values, got {type(params).__name__}")
    return dict(params)
