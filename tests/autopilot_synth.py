"""Synthetic autopilot logs: a known airframe flown by a firmware's controller model, cut the way the log readers
cut them; and a DataFlash file of such a flight (ArduCopter 3.4 layout) for the command line."""

from __future__ import annotations

import control as ct
import numpy as np
from dataflash_synth import DataFlashWriter
from quadhinf import Experiment
from quadhinf.autopilot import replay

AP = {"ATC_RAT_RLL_P": 0.0656, "ATC_RAT_RLL_I": 0.164, "ATC_RAT_RLL_D": 0.0036, "ATC_RAT_RLL_FILT": 20.0,
      "ATC_ANG_RLL_P": 8.34, "SCHED_LOOP_RATE": 400.0, "ATC_RATE_FF_ENAB": 1.0}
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



def _sweep(t: np.ndarray, t_on: float, t_off: float) -> np.ndarray:
    """A chirp from ``t_on`` to ``t_off`` (s) with 0.5 s raised-cosine fades (no step for the feed-forward)."""
    tau = np.clip(t - t_on, 0.0, None)
    fade = np.clip(np.minimum(t - t_on, t_off - t) / 0.5, 0.0, 1.0)
    return np.sin(2 * np.pi * (0.2 + 0.15 * tau) * tau) * 0.5 * (1 - np.cos(np.pi * fade))


def dataflash_log(ctrl, params: dict, G, *, duration: float = 30.0, fs: float = 50.0, seed: int = 0) -> bytes:
    """An ArduCopter 3.4 DataFlash log (PARM, MSG, ATT in deg, RATE in deg/s with ROut) of ``ctrl`` flying ``G``
    on the roll axis: a sweep and, from half way, a second one (two excitation windows)."""
    rng = np.random.default_rng(seed)
    tf = np.arange(0.0, duration, ctrl.dt)
    k = max(1, int(round(1.0 / (fs * ctrl.dt))))
    h = duration / 2
    tau = np.where(tf < h, tf, tf - h)
    asp = 0.12 * _sweep(tau, 1.0, h - 1.0)
    ang, rate, u, rsp = (x[::k] for x in replay.simulate(replay.closed_loop(ctrl, G, angle=True), tf, asp))
    t, asp = tf[::k], asp[::k]
    rate = rate + 0.005 * rng.standard_normal(t.size)
    w = DataFlashWriter()
    w.define(129, "PARM", "QNf", "TimeUS,Name,Value")
    w.define(130, "MSG", "QZ", "TimeUS,Message")
    w.define(131, "ATT", "QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw")
    w.define(132, "RATE", "Qffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut")
    w.write("MSG", 1000, "ArduCopter V3.4.0 (abcdef12)")
    for name, value in params.items():
        w.write("PARM", 2000, name, value)
    deg = np.degrees
    for k in range(t.size):
        us = int(round((t[k] + 1.0) * 1e6))
        w.write("ATT", us, deg(asp[k]), deg(ang[k]), 0, 0, 0, 0, 0, 0)
        w.write("RATE", us, deg(rsp[k]), deg(rate[k]), u[k], 0, 0, 0, 0, 0, 0, 0, 0, 0)
    return w.bytes()
