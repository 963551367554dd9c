"""Synthetic autopilot logs: a known airframe flown by a firmware's controller model, cut the way the log readers
cut them (the linear loop, :func:`synthetic_log`); and flights of quadhinf's nonlinear simulator under each
firmware's rate controller (:func:`sim_flight`) written as the firmware's own log: an ArduCopter 3.4 DataFlash
file (:func:`flight_dataflash`), a Betaflight blackbox (:func:`blackbox_log`), a PX4 ULog (:func:`flight_ulog`),
or the Experiments a log gives (:func:`experiments`)."""

from __future__ import annotations

import control as ct
import numpy as np
from blackbox_synth import write_log
from dataflash_synth import DataFlashWriter
from quadhinf import Experiment
from quadhinf.autopilot import replay
from quadhinf.sim import Airframe, fly_rate_controller
from ulog_synth import ULogWriter

AP = {"ATC_RAT_RLL_P": 0.0656, "ATC_RAT_RLL_I": 0.164, "ATC_RAT_RLL_D": 0.0036, "ATC_RAT_RLL_FILT": 20.0,
      "ATC_ANG_RLL_P": 8.34, "SCHED_LOOP_RATE": 400.0, "ATC_RATE_FF_ENAB": 1.0}
PX4 = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_K": 1.0,
       "MC_ROLLRATE_FF": 0.0, "MC_ROLL_P": 6.5, "IMU_GYRO_CUTOFF": 80.0, "IMU_DGYRO_CUTOFF": 30.0,
       "IMU_GYRO_RATEMAX": 1000.0}
BF = {"rollPID": "45,80,30", "looptime": "125", "pid_process_denom": "8", "feedforward_weight": "0,0,0",
      "d_min": "0,0,0", "dterm_filter_type": "0", "dterm_lowpass_hz": "100", "dterm_lowpass2_hz": "0"}
# torque -> rate of a small quadrotor: b / (s (tau s + 1)), b in rad/s^2 per full-scale command
TRUTH = ct.tf([2000.0], [0.03, 1.0, 0.0])


def synthetic_log(ctrl, G, *, duration=12.0, fs=200.0, seed=0, noise=0.005):
    """The Experiments a log reader would cut (rate, actuator, angle) from the model flying G."""
    rng = np.random.default_rng(seed)
    # flown on the controller's own clock with a smooth setpoint, logged every k-th tick
    tf = np.arange(0.0, duration, ctrl.dt)
    k = max(1, int(round(1.0 / (fs * ctrl.dt))))
    sweep = _sweep(tf, 0.5, duration - 0.5)
    if ctrl.angle is not None:
        asp = 0.15 * sweep
        ang, rate, u, rsp = replay.simulate(replay.closed_loop(ctrl, G, angle=True), tf, asp)
        ang, asp = ang[::k], asp[::k]
    else:
        rsp = 1.0 * sweep
        rate, u = replay.simulate(replay.closed_loop(ctrl, G), tf, rsp)
        ang = asp = None
    t, rate, u, rsp = tf[::k], rate[::k], u[::k], rsp[::k]
    rate_m = rate + noise * rng.standard_normal(t.size)
    out = {"rate": Experiment(t, rsp, rate_m, axis="roll", input=u),
           "actuator": Experiment(t, u, rate_m, axis="roll", input=rsp)}
    if ang is not None:
        out["angle"] = Experiment(t, asp, ang, axis="roll", input=rsp)
    return out



def _sweep(t: np.ndarray, t_on: float, t_off: float, *, f0: float = 0.2, rate: float = 0.15) -> np.ndarray:
    """A chirp from ``f0`` Hz (rising ``2 rate`` Hz/s) from ``t_on`` to ``t_off`` (s) with 0.5 s raised-cosine fades
    (no step for the feed-forward)."""
    tau = np.clip(t - t_on, 0.0, None)
    fade = np.clip(np.minimum(t - t_on, t_off - t) / 0.5, 0.0, 1.0)
    return np.sin(2 * np.pi * (f0 + rate * tau) * tau) * 0.5 * (1 - np.cos(np.pi * fade))


def true_airframe(loop_rate_hz: float) -> Airframe:
    """The simulator's default quadrotor, its RK4 rate a whole multiple of the firmware's loop rate."""
    internal = loop_rate_hz * max(1, int(np.ceil(2000.0 / loop_rate_hz - 1e-9)))
    return Airframe(control_rate=float(loop_rate_hz), internal_rate=float(internal))


def truth(af: Airframe, axis: str = "roll") -> ct.TransferFunction:
    """Axis command -> body rate of ``af`` at hover: ``A / (s (s + T2))`` (``Airframe.linear_model``'s plant)."""
    i, poles = (0, (1, 3)) if axis == "roll" else (1, (0, 2))
    t2 = 0.5 * (af.rotor_pole[poles[0]] + af.rotor_pole[poles[1]])
    a = 4.0 * af.arm_length * af.thrust_factor * af.hover_command * af.omega_max * t2 * af.omega_max / af.inertia[i]
    return ct.tf([a], [1.0, t2, 0.0])


def sim_flight(ctrl, *, duration: float = 10.0, amplitude: float = 0.8, seed: int = 0) -> dict:
    """``ctrl``'s rate loop flying :func:`true_airframe` on quadhinf's nonlinear simulator (gyro noise on) at its
    loop rate: two rate-setpoint sweeps (two excitation windows) of ``amplitude`` rad/s on ``ctrl.axis``.
    Returns the controller-clock records ``t``, ``rsp``, ``rate`` (gyro), ``u`` (the controller's output)."""
    af = true_airframe(ctrl.loop_rate_hz)
    t = np.arange(0.0, duration, ctrl.dt)
    h = duration / 2
    tau = np.where(t < h, t, t - h)
    rsp = amplitude * _sweep(tau, 0.5, h - 0.5, f0=0.6, rate=0.4)
    f = fly_rate_controller(ctrl.rate.controller(), rsp, axis=ctrl.axis, params=af, seed=seed)
    return {"t": f["t"], "rsp": f["rate_ref"], "rate": f["rate"], "u": f["command"], "airframe": af}


def _logged(flight: dict, fs: float) -> tuple:
    """``flight``'s records ``t``, ``rsp``, ``rate``, ``u`` as a logger writing at ``fs`` Hz keeps them (every k-th
    controller tick)."""
    k = max(1, int(round(1.0 / (fs * (flight["t"][1] - flight["t"][0])))))
    return tuple(flight[n][::k] for n in ("t", "rsp", "rate", "u"))


def experiments(flight: dict, axis: str = "roll", *, fs: float = 250.0) -> dict:
    """The ``rate`` and ``actuator`` Experiments a log reader cuts from ``flight``, logged at ``fs`` Hz."""
    t, r, y, u = _logged(flight, fs)
    return {"rate": Experiment(t, r, y, axis=axis, input=u), "actuator": Experiment(t, u, y, axis=axis, input=r)}


def flight_dataflash(flight: dict, params: dict, *, fs: float = 100.0) -> bytes:
    """An ArduCopter 3.4 DataFlash log of ``flight`` (roll): PARM, MSG, RATE (deg/s, ROut normalised)."""
    t, r, y, u = _logged(flight, fs)
    w = DataFlashWriter()
    w.define(129, "PARM", "QNf", "TimeUS,Name,Value")
    w.define(130, "MSG", "QZ", "TimeUS,Message")
    w.define(132, "RATE", "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut")
    w.write("MSG", 1000, "ArduCopter V3.4.0 (abcdef12)")
    for name, value in params.items():
        w.write("PARM", 2000, name, value)
    deg = np.degrees
    for i in range(t.size):
        w.write("RATE", int(round((t[i] + 1.0) * 1e6)), deg(r[i]), deg(y[i]), u[i], 0, 0, 0, 0, 0, 0, 0, 0, 0)
    return w.bytes()


def blackbox_log(flight: dict, params: dict, *, fs: float = 500.0) -> bytes:
    """A Betaflight 4.2 blackbox log of ``flight`` (roll): setpoint (deg/s), gyroADC (0.1 deg/s: ``gyro_scale``)
    and the PID sum (``axisP``, firmware units: 1000 per full-scale command), the PID header fields."""
    t, r, y, u = _logged(flight, fs)
    zero = np.zeros(t.size, dtype=int)
    sp = np.round(np.degrees(r)).astype(int)
    fields = {"axisP[0]": np.round(1000 * u).astype(int), "axisP[1]": zero, "axisI[0]": zero, "axisI[1]": zero,
              "setpoint[0]": sp, "setpoint[1]": zero,
              "setpoint[2]": zero, "gyroADC[0]": np.round(10 * np.degrees(y)).astype(int), "gyroADC[1]": zero}
    header = {"Firmware revision": "Betaflight 4.2.0 (e7a9b4bb7) STM32F7X2", "gyro_scale": "0x3dcccccd",
              **{k_: str(v) for k_, v in params.items()}}
    return write_log((1_000_000 + np.round(t * 1e6)).astype(int), fields, version=2, firmware=header)


def flight_ulog(flight: dict, params: dict, *, fs: float = 250.0) -> bytes:
    """A PX4 ULog of ``flight`` (roll): vehicle_rates_setpoint, vehicle_angular_velocity (rad/s) and
    actuator_controls_0 (normalised), logged at ``fs`` Hz, with ``params`` and the firmware's info keys."""
    t, r, y, u = _logged(flight, fs)
    w = ULogWriter()
    w.info("sys_name", "PX4")
    w.info("ver_sw", "0123456789abcdef")
    for name, value in params.items():
        w.param(name, value)
    w.topic("vehicle_rates_setpoint", ["uint64_t timestamp", "float roll", "float pitch", "float yaw",
                                       "float[3] thrust_body"])
    w.topic("vehicle_angular_velocity", ["uint64_t timestamp", "uint64_t timestamp_sample", "float[3] xyz"])
    w.topic("actuator_controls_0", ["uint64_t timestamp", "uint64_t timestamp_sample", "float[8] control"])
    for i, us in enumerate((1_000_000 + np.round(t * 1e6)).astype(int)):
        w.data("vehicle_rates_setpoint", us, r[i], 0.0, 0.0, 0.0, 0.0, -0.5)
        w.data("vehicle_angular_velocity", us, us, y[i], 0.0, 0.0)
        w.data("actuator_controls_0", us, us, u[i], 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0)
    return w.bytes()
