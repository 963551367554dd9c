"""One flight of the nonlinear attitude simulator (compiled core), returned as an :class:`Experiment`.

The simulator is the paper's eq. (2) (propeller and body gyroscopic terms), per-motor rotor lag
``T1/(s+T2)``, thrust ``b W^2`` and drag ``d W^2``, motor command limits, the on-board 500 Hz PD inner loop
with zero-order hold, IMU noise and optional wind torque, integrated by RK4 at 2 kHz. The derivation of the
default parameters is in ``docs/simulator.md``.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadhinf import _core
from quadhinf._validate import as_1d_finite, as_axis, as_positive, as_seed, require_memory
from quadhinf.experiment import Experiment

_D = _core.airframe_defaults()


def _vec(name: str):
    return field(default_factory=lambda: tuple(_D[name]))


@dataclass(frozen=True)
class Airframe:
    """Simulator parameters (SI units), defaults mirrored from the Rust core.

    Geometry/thrust: ``mass`` (kg), ``max_total_thrust`` (N), ``arm_length`` (m), ``omega_max`` (rad/s, rotor
    speed at full command), ``drag_factor`` (N m s^2), ``rotor_inertia`` (kg m^2), ``inertia`` (Ixx, Iyy, Izz,
    kg m^2), ``rotor_pole`` (T2 of motors 1..4, rad/s), ``cog_offset`` (dx, dy, m), ``thrust_drift`` (battery
    sag of the thrust factor, 1/s). Motor command limits ``u_min``/``u_max`` (normalised). Inner loop
    ``v = kp (kr r - angle) + ki int(r - angle) - kd rate`` per axis (``roll_*``, ``pitch_*``), yaw PD
    ``yaw_kp``/``yaw_kd``, anti-windup ``integral_limit``; ``control_rate``/``internal_rate`` (Hz). Sensors:
    ``angle_noise`` (rad), ``gyro_noise`` (rad/s), 1 sigma. Wind torque: ``wind_mean`` (roll, pitch, N m),
    gusts ``wind_std`` (N m) with correlation time ``wind_tau`` (s).
    """

    mass: float = _D["mass"]
    max_total_thrust: float = _D["max_total_thrust"]
    arm_length: float = _D["arm_length"]
    omega_max: float = _D["omega_max"]
    drag_factor: float = _D["drag_factor"]
    rotor_inertia: float = _D["rotor_inertia"]
    inertia: tuple = _vec("inertia")
    rotor_pole: tuple = _vec("rotor_pole")
    cog_offset: tuple = _vec("cog_offset")
    thrust_drift: float = _D["thrust_drift"]
    u_min: float = _D["u_min"]
    u_max: float = _D["u_max"]
    roll_kp: float = _D["roll_kp"]
    roll_kd: float = _D["roll_kd"]
    roll_ki: float = _D["roll_ki"]
    roll_kr: float = _D["roll_kr"]
    pitch_kp: float = _D["pitch_kp"]
    pitch_kd: float = _D["pitch_kd"]
    pitch_ki: float = _D["pitch_ki"]
    pitch_kr: float = _D["pitch_kr"]
    yaw_kp: float = _D["yaw_kp"]
    yaw_kd: float = _D["yaw_kd"]
    integral_limit: float = _D["integral_limit"]
    control_rate: float = _D["control_rate"]
    internal_rate: float = _D["internal_rate"]
    angle_noise: float = _D["angle_noise"]
    gyro_noise: float = _D["gyro_noise"]
    wind_mean: tuple = _vec("wind_mean")
    wind_std: float = _D["wind_std"]
    wind_tau: float = _D["wind_tau"]

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("inertia", "rotor_pole", "cog_offset", "wind_mean"):
                arr = np.asarray(v, dtype=float)
                if arr.ndim != 1 or arr.size != len(_D[f.name]):
                    raise ValueError(f"{f.name} needs {len(_D[f.name])} values, got {v!r}")
                object.__setattr__(self, f.name, tuple(float(x) for x in arr))
            elif isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"{f.name} must be a real number, got {type(v).__name__}")
            else:
                object.__setattr__(self, f.name, float(v))
        _core.airframe_validate(self.to_dict())

    def to_dict(self) -> dict:
        """The flat parameter dict the compiled core takes."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    def replace(self, **changes) -> Airframe:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    @property
    def thrust_factor(self) -> float:
        """Thrust factor b at full charge (N s^2)."""
        return self.max_total_thrust / (4.0 * self.omega_max**2)

    @property
    def hover_command(self) -> float:
        """Level-hover motor command (normalised) at full charge."""
        return float(np.sqrt(self.mass * 9.80665 / (4.0 * self.thrust_factor)) / self.omega_max)

    def linear_model(self, axis: str):
        """Continuous-time linearisation at hover (no sampling, PD part only), reference -> angle.

        ``A kp kr / (s^3 + T2 s^2 + A kd s + A kp)`` with ``A = 4 l b W_h T2 omega_max / I`` (see
        ``docs/simulator.md``), as a ``control.TransferFunction``.
        """
        import control as ct

        axis = as_axis(axis)
        if axis == "roll":
            inertia, t2 = self.inertia[0], 0.5 * (self.rotor_pole[1] + self.rotor_pole[3])
            kp, kd, kr = self.roll_kp, self.roll_kd, self.roll_kr
        else:
            inertia, t2 = self.inertia[1], 0.5 * (self.rotor_pole[0] + self.rotor_pole[2])
            kp, kd, kr = self.pitch_kp, self.pitch_kd, self.pitch_kr
        w_h = self.hover_command * self.omega_max
        a = 4.0 * self.arm_length * self.thrust_factor * w_h * t2 * self.omega_max / inertia
        return ct.tf([a * kp * kr], [1.0, t2, a * kd, a * kp])

    def __repr__(self) -> str:
        return (
            f"Airframe(mass={self.mass:.3g} kg, max thrust={self.max_total_thrust / 9.80665 * 1e3:.0f} g, "
            f"arm={self.arm_length * 100:.3g} cm, inertia={tuple(f'{i:.3g}' for i in self.inertia)} kg m^2, "
            f"rotor_pole={tuple(round(p, 2) for p in self.rotor_pole)} rad/s, hover={self.hover_command:.3f}, "
            f"roll PD kp={self.roll_kp:.4g} kd={self.roll_kd:.4g} kr={self.roll_kr:.4g}, "
            f"pitch PD kp={self.pitch_kp:.4g} kd={self.pitch_kd:.4g} kr={self.pitch_kr:.4g}, "
            f"{self.control_rate:.0f} Hz loop)"
        )


@dataclass(frozen=True)
class Wind:
    """Wind torque on roll/pitch: a mean (N m) plus first-order gusts of ``std`` (N m), correlation ``tau`` (s)."""

    mean_roll: float = 0.0
    mean_pitch: float = 0.0
    std: float = 0.0
    tau: float = 0.5

    def __post_init__(self):
        for name in ("mean_roll", "mean_pitch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v):
                raise ValueError(f"wind {name} must be a finite number, got {v!r}")
        as_positive("wind std", self.std, allow_zero=True)
        as_positive("wind tau", self.tau)


def _params(params) -> Airframe:
    if params is None:
        return Airframe()
    if isinstance(params, Airframe):
        return params
    if isinstance(params, dict):
        return Airframe(**params)
    raise TypeError(f"params must be an Airframe, a dict or None, got {type(params).__name__}")


#: Bytes per inner-loop tick of a simulated flight: the core's 14 float64 records and this module's tick
#: reference, index and Experiment copies.
_TICK_BYTES = 14 * 8 + 10 * 8


def _tick_reference(reference, fs: float, duration: float | None, rate: float) -> np.ndarray:
    """The reference (rad) sampled at each inner-loop tick (zero-order hold of the samples at ``fs``)."""
    if callable(reference):
        if duration is None:
            raise ValueError("duration (s) is required when reference is a callable")
        duration = as_positive("duration", duration)
        ticks = duration * rate
        require_memory("duration", duration, ticks * _TICK_BYTES, f"a {duration:g} s flight at {rate:g} Hz")
        t = np.arange(int(round(ticks))) / rate
        try:
            r = reference(t)
        except Exception as exc:  # the user's function: report which argument failed
            raise ValueError(f"reference(t) raised {type(exc).__name__}: {exc}") from exc
        r = np.broadcast_to(np.asarray(r, dtype=float), t.shape) if np.ndim(r) == 0 else r
        r = as_1d_finite("reference(t)", r, min_len=64)
        if r.size != t.size:
            raise ValueError(f"reference(t) returned {r.size} samples for {t.size} times")
        return np.ascontiguousarray(r)
    r = as_1d_finite("reference", reference, min_len=2)
    if duration is not None:
        raise ValueError("duration is only used with a callable reference; an array sets its own length")
    ticks = r.size / fs * rate
    require_memory("fs", fs, ticks * _TICK_BYTES,
                   f"a {r.size / fs:g} s flight ({r.size} reference samples at fs = {fs:g} Hz) at {rate:g} Hz")
    n = int(round(ticks))
    idx = np.minimum(np.floor(np.arange(n) / rate * fs + 1e-9).astype(int), r.size - 1)
    return np.ascontiguousarray(r[idx])


def simulate_flight(
    reference: np.ndarray | Callable[[np.ndarray], np.ndarray],
    *,
    axis: str = "pitch",
    fs: float = 500.0,
    duration: float | None = None,
    params: Airframe | dict | None = None,
    seed: int = 0,
    noise: bool = True,
    wind: Wind | float | None = None,
    other_reference: np.ndarray | None = None,
    name: str = "",
) -> Experiment:
    """Fly the simulated quadrotor under a reference on one axis; the other axis is held at zero.

    Parameters
    ----------
    reference : 1-D array (rad) sampled at ``fs`` (Hz), or a callable ``r(t)`` of time (s) with ``duration`` (s).
        It is held between samples (zero-order hold) and read by the 500 Hz inner loop.
    axis : "roll" or "pitch", the excited axis.
    params : :class:`Airframe` (or a dict of its fields); default the paper-matched airframe.
    seed : sensor-noise and gust stream.
    noise : False switches the IMU noise off.
    wind : a :class:`Wind`, a gust standard deviation (N m), or None (the airframe's own wind setting).
    other_reference : optional reference for the other axis (same sampling as ``reference``), default zero.

    Returns
    -------
    Experiment at the inner-loop rate (500 Hz by default): ``reference`` -> measured ``output`` (rad),
    ``input`` = the inner loop's axis command (normalised motor-command difference). ``meta`` holds the other
    axis (``other_reference``, ``other_output``), the true angle, motor commands, the parameters and the
    measured coupling (RMS of the other axis over RMS of this one).
    """
    axis = as_axis(axis)
    fs = as_positive("fs", fs)
    seed = as_seed(seed)
    if not isinstance(noise, bool):
        raise TypeError(f"noise must be a bool, got {type(noise).__name__}")
    p = _params(params)
    if not noise:
        p = p.replace(angle_noise=0.0, gyro_noise=0.0)
    if wind is not None:
        if isinstance(wind, Wind):
            p = p.replace(wind_mean=(wind.mean_roll, wind.mean_pitch), wind_std=wind.std, wind_tau=wind.tau)
        elif isinstance(wind, numbers.Real) and not isinstance(wind, bool):
            p = p.replace(wind_std=as_positive("wind", wind, allow_zero=True))
        else:
            raise TypeError(f"wind must be a Wind, a gust std in N m, or None, got {type(wind).__name__}")
    rate = p.control_rate
    r = _tick_reference(reference, fs, duration, rate)
    if r.size < 64:
        raise ValueError(f"reference covers {r.size} inner-loop ticks; at least 64 are needed")
    if other_reference is None:
        o = np.zeros(0)
    else:
        if callable(reference):
            raise ValueError("other_reference needs an array reference")
        o = _tick_reference(other_reference, fs, None, rate)
        if o.size != r.size:
            raise ValueError(f"other_reference gives {o.size} ticks but reference gives {r.size}")
    t_end = r.size / rate
    rr, rp = (r, o) if axis == "roll" else (o, r)
    f = _core.simulate_flight(t_end, np.ascontiguousarray(rr), np.ascontiguousarray(rp), p.to_dict(), int(seed))
    other = "pitch" if axis == "roll" else "roll"
    y, y_other = f[axis], f[other]
    meta = {
        "source": "quadhinf.sim.simulate_flight",
        "seed": int(seed),
        "params": p,
        "other_axis": other,
        "other_reference": f[f"ref_{other}"],
        "other_output": y_other,
        "true_output": f[f"true_{axis}"],
        "true_other_output": f[f"true_{other}"],
        "yaw": f["yaw"],
        "motors": f["motors"],
        "coupling": _coupling_or_nan(f[f"true_{axis}"], f[f"true_{other}"]),
    }
    return Experiment(f["t"], f[f"ref_{axis}"], y, axis=axis, input=f[f"cmd_{axis}"], name=name, meta=meta)


def fly_rate_controller(K, rate_ref, *, axis: str = "roll", disturbance=None, params: Airframe | dict | None = None,
                        seed: int = 0, noise: bool = True) -> dict:
    """Fly an external discrete rate controller on the simulated quadrotor, the built-in inner loop bypassed.

    Parameters
    ----------
    K : control.StateSpace
        Discrete (its ``dt`` is the loop period, a multiple of the airframe's RK4 step), inputs ``[rate setpoint,
        rate]`` (rad/s), one output: the axis command (normalised motor-command difference, as the inner loop's),
        e.g. a firmware's rate loop (``autopilot.FirmwareController.rate.controller()``). It flies both roll and
        pitch; yaw PD, altitude hold, the mixer and the motor limits stay.
    rate_ref : 1-D array
        Rate setpoint of ``axis`` (rad/s), one sample per controller period; the other axis holds zero rate.
    disturbance : 1-D array, optional
        Added to ``axis``'s command each period (an input, torque-command, disturbance).
    params : Airframe or dict, optional
    seed : int
        Sensor-noise stream. noise : False switches the IMU noise off.

    Returns
    -------
    dict of arrays (one sample per period): ``t`` (s), ``rate_ref``, ``rate`` (gyro, rad/s), ``true_rate``,
    ``true_angle`` (rad), ``command`` (the controller's output) and ``motors`` (n x 4, after the limits).
    """
    from quadhinf._lti import as_ss, is_discrete, matrices

    axis = as_axis(axis)
    seed = as_seed(seed)
    if not isinstance(noise, bool):
        raise TypeError(f"noise must be a bool, got {type(noise).__name__}")
    Ks = as_ss("K", K, siso=False)
    if not is_discrete(Ks) or Ks.ninputs != 2 or Ks.noutputs != 1:
        raise ValueError("K must be a discrete controller with inputs [rate setpoint, rate] and one output")
    r = as_1d_finite("rate_ref", rate_ref, min_len=1)
    d = np.zeros(0) if disturbance is None else as_1d_finite("disturbance", disturbance, min_len=1)
    if d.size and d.size != r.size:
        raise ValueError(f"disturbance has {d.size} samples but rate_ref has {r.size}")
    require_memory("rate_ref", r.size, r.size * 12 * 8, f"a {r.size}-period rate flight")
    p = _params(params)
    if not noise:
        p = p.replace(angle_noise=0.0, gyro_noise=0.0)
    A, B, C, D = (np.ascontiguousarray(m) for m in matrices(Ks))
    return _core.fly_rate_controller((A, B, C, D), float(Ks.dt), axis, np.ascontiguousarray(r),
                                     np.ascontiguousarray(d), p.to_dict(), int(seed))


def coupling(on_axis, off_axis) -> float:
    """Cross-axis leakage: RMS of the off-axis angle over RMS of the on-axis angle (means removed)."""
    a = as_1d_finite("on_axis", on_axis, min_len=2)
    b = as_1d_finite("off_axis", off_axis, min_len=2)
    if a.size != b.size:
        raise ValueError(f"on_axis has {a.size} samples but off_axis has {b.size}")
    ra = float(np.sqrt(np.mean((a - a.mean()) ** 2)))
    if ra == 0.0:
        raise ValueError("on_axis has no variation; coupling is undefined")
    return float(np.sqrt(np.mean((b - b.mean()) ** 2)) / ra)


class FlightSim:
    """Steppable simulator (compiled core) for closed loops built in Python, e.g. an outer controller at 1 kHz.

    ``advance(dt, ref_roll, ref_pitch)`` integrates ``dt`` seconds (a multiple of the internal RK4 step, 0.5 ms
    by default) holding the references (rad); the 500 Hz inner loop samples them at its own ticks.
    ``angles()`` is the latest IMU attitude estimate (rad, with noise), ``true_angles()`` the true one,
    ``motor_commands()`` the four normalised commands, ``reset()`` returns to hover at t = 0 with the same seed.
    """

    def __init__(self, params: Airframe | dict | None = None, seed: int = 0):
        seed = as_seed(seed)
        self.params = _params(params)
        self._sim = _core.FlightSim(self.params.to_dict(), int(seed))

    def advance(self, dt: float, ref_roll: float = 0.0, ref_pitch: float = 0.0) -> None:
        self._sim.advance(float(dt), float(ref_roll), float(ref_pitch))

    def advance_commanded(self, dt: float, cmd_roll: float = 0.0, cmd_pitch: float = 0.0) -> None:
        """Integrate ``dt`` seconds under external roll/pitch axis commands (normalised motor-command
        differences) instead of the built-in roll/pitch loop, then sample the IMU: an external rate controller
        calling this every ``dt`` runs at ``1 / dt`` (:func:`fly_rate_controller` does it in the core)."""
        self._sim.advance_commanded(float(dt), float(cmd_roll), float(cmd_pitch))

    def gyro(self) -> tuple[float, float]:
        """Roll and pitch rates (rad/s) of the latest IMU sample, with gyro noise."""
        return self._sim.gyro()

    def angles(self) -> tuple[float, float]:
        return self._sim.angles()

    def true_angles(self) -> tuple[float, float]:
        return self._sim.true_angles()

    def motor_commands(self) -> np.ndarray:
        return np.array(self._sim.motor_commands())

    def axis_commands(self) -> np.ndarray:
        return np.array(self._sim.axis_commands())

    def rotor_speeds(self) -> np.ndarray:
        return np.array(self._sim.rotor_speeds())

    def reset(self) -> None:
        self._sim.reset()

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return self._sim.time

    @property
    def internal_step(self) -> float:
        """RK4 step (s)."""
        return self._sim.internal_step

    @property
    def control_period(self) -> float:
        """Inner-loop period (s)."""
        return self._sim.control_period

    def __repr__(self) -> str:
        return repr(self._sim)


def _coupling_or_nan(on_axis, off_axis) -> float:
    try:
        return coupling(on_axis, off_axis)
    except ValueError:  # no on-axis motion (e.g. hover): leakage undefined
        return float("nan")


def linear_frf(omega, *, axis: str = "pitch", params: Airframe | dict | None = None, amplitude: float = 0.01):
    """Small-signal frequency response (complex) of the simulated inner loop, reference -> angle.

    Measured on the nonlinear, sampled simulator (noise and wind off) by stepped sines of ``amplitude`` (rad)
    at each ``omega`` (rad/s, below the loop's Nyquist frequency).
    """
    axis = as_axis(axis)
    w = as_1d_finite("omega", omega)
    amplitude = as_positive("amplitude", amplitude)
    return _core.linear_frf(axis, w, _params(params).to_dict(), amplitude)
