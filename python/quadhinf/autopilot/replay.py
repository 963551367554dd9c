"""Replay before trust: does the firmware model, closed around the airframe identified from the log, fly the log?

The airframe is identified from the log's ``actuator`` experiment (the rate controller's output -> body rate, the
bare airframe measured inside the closed loop). The firmware's controller model, built from the logged gains,
is closed around it at the firmware's loop rate and driven by the logged rate setpoint (and angle setpoint where
logged); the predicted rate (angle) is compared with the logged one by the fit percent (NRMSE, as MATLAB's
``compare``). A model that does not reproduce the flight is not one to retune the flight from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf.autopilot.model import FirmwareController
from quadhinf.experiment import Experiment

DEFAULT_THRESHOLD = 50.0  # percent; below it the replay is not trusted


def fit_percent(y, y_hat) -> float:
    """``100 (1 - |y - y_hat| / |y - mean(y)|)`` (percent; 100 is perfect, can be negative)."""
    y, y_hat = np.asarray(y, float), np.asarray(y_hat, float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return float("nan")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den)


def _plant_ss(G, delay: float, dt: float, *, with_angle: bool) -> ct.StateSpace:
    """``G`` (continuous, actuator -> rate) exactly discretised (zoh) at ``dt`` with ``delay`` (s) rounded to whole
    samples; outputs ``[rate]`` or ``[rate, angle]`` (the angle the integral of the rate)."""
    Gs = ct.ss(G)
    if with_angle:
        n = Gs.nstates
        A = np.block([[Gs.A, np.zeros((n, 1))], [Gs.C, np.zeros((1, 1))]])
        B = np.vstack([Gs.B, Gs.D])
        C = np.block([[Gs.C, np.zeros((1, 1))], [np.zeros((1, n)), np.ones((1, 1))]])
        Gs = ct.ss(A, B, C, np.vstack([Gs.D, [[0.0]]]))
    Gd = ct.sample_system(Gs, dt, method="zoh")
    k = int(round(max(0.0, float(delay)) / dt))
    if k:
        lag = ct.ss(ct.tf([1.0], [1.0] + [0.0] * k, dt))
        Gd = ct.series(lag, Gd)
    return Gd


def closed_loop(ctrl: FirmwareController, G, *, delay: float = 0.0, angle: bool = False) -> ct.StateSpace:
    """The discrete closed loop of the firmware model around the continuous plant ``G`` (normalised actuator ->
    rate in rad/s) at the firmware's loop rate.

    ``angle=False``: input the rate setpoint, outputs ``[rate, u]``; ``angle=True`` (needs ``ctrl.angle``): input
    the angle setpoint (rad), outputs ``[angle, rate, u, rsp]`` (rsp: the rate setpoint).
    """
    dt = ctrl.dt
    K = ctrl.rate.controller()
    K = ct.ss(K.A, K.B, K.C, K.D, dt, inputs=["rsp", "rate"], outputs=["u"])
    Gd = _plant_ss(G, delay, dt, with_angle=angle)
    if not angle:
        Gd = ct.ss(Gd.A, Gd.B, Gd.C, Gd.D, dt, inputs=["u"], outputs=["rate"])
        return ct.interconnect([K, Gd], inplist=["rsp"], outlist=["rate", "u"], name="rate_loop")
    if ctrl.angle is None:
        raise ValueError(f"the {ctrl.firmware} model has no angle loop (rate mode): replay the rate loop")
    Gd = ct.ss(Gd.A, Gd.B, Gd.C, Gd.D, dt, inputs=["u"], outputs=["rate", "angle"])
    Ka = ctrl.angle.controller()
    Ka = ct.ss(Ka.A, Ka.B, Ka.C, Ka.D, dt, inputs=["asp", "angle"], outputs=["rsp"])
    return ct.interconnect([Ka, K, Gd], inplist=["asp"], outlist=["angle", "rate", "u", "rsp"], name="angle_loop")


def simulate(loop: ct.StateSpace, t, r) -> np.ndarray:
    """Run the discrete ``loop`` on the setpoint ``r`` sampled at ``t`` (linear interpolation onto the loop's clock,
    zero initial state); every output resampled back onto ``t``, shape (n_outputs, len(t))."""
    t, r = np.asarray(t, float), np.asarray(r, float)
    dt = float(loop.dt)
    n = int(math.floor((t[-1] - t[0]) / dt)) + 1
    tl = t[0] + dt * np.arange(n)
    rl = np.interp(tl, t, r)
    y = np.atleast_2d(ct.forced_response(loop, U=rl).outputs)
    return np.vstack([np.interp(t, tl, row) for row in y])


def predict(ctrl: FirmwareController, G, experiment: Experiment, *, delay: float = 0.0,
            angle: bool = False) -> np.ndarray:
    """The logged response of ``experiment`` (a ``rate`` experiment, or ``angle=True``: an ``angle`` one) as the
    model closed around ``G`` predicts it from the experiment's setpoint."""
    loop = closed_loop(ctrl, G, delay=delay, angle=angle)
    return simulate(loop, experiment.t, experiment.reference)[0]


@dataclass(frozen=True)
class Replay:
    """What the replay found.

    Attributes
    ----------
    plant : control.TransferFunction
        Normalised actuator -> body rate (rad/s), continuous (rational part; ``delay`` s on top).
    plant_fit_percent : float
        The plant's own fit on the actuator experiment.
    fit_percent : float
        Rate setpoint -> rate, the firmware model's closed loop against the log.
    angle_fit_percent : float or None
        Angle setpoint -> angle where the log has the angle loop.
    t, measured, predicted : ndarray
        The rate experiment's clock (s), logged and predicted rate (rad/s).
    candidates : list of dict
        Every plant tried: ``n_poles``, ``n_zeros``, ``plant_fit_percent``, ``fit_percent``.
    """

    controller: FirmwareController
    plant: ct.TransferFunction
    delay: float
    plant_fit_percent: float
    fit_percent: float
    angle_fit_percent: float | None
    t: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    predicted: np.ndarray = field(repr=False)
    candidates: list = field(default_factory=list, repr=False)

    def trusted(self, threshold: float = DEFAULT_THRESHOLD) -> bool:
        """Whether the rate-loop replay fit reaches ``threshold`` percent."""
        return bool(np.isfinite(self.fit_percent) and self.fit_percent >= threshold)

    def verdict(self, threshold: float = DEFAULT_THRESHOLD) -> str:
        """One line saying what the replay found."""
        ang = "" if self.angle_fit_percent is None else f", angle {self.angle_fit_percent:.1f} %"
        head = (f"replay of the logged {self.controller.firmware} gains around the identified airframe: rate "
                f"{self.fit_percent:.1f} %{ang} fit")
        if self.trusted(threshold):
            return head
        return (f"{head}, below {threshold:g} %: the model does not reproduce this flight, so it cannot be "
                "trusted to retune it")


def _at_most_integrating(G, tol: float = 1e-6) -> bool:
    """Poles in the closed left half-plane: stable, or an integrator (torque -> rate is one, near enough)."""
    p = ct.poles(G)
    return bool(np.all(p.real <= tol * np.maximum(1.0, np.abs(p))))


def scaled_actuator(experiment: Experiment, scale: float) -> Experiment:
    """``experiment`` with its reference (the logged controller output) times ``scale`` (to the normalised
    command the firmware model outputs)."""
    if scale == 1.0:
        return experiment
    return Experiment(experiment.t, np.asarray(experiment.reference) * scale, experiment.output,
                      axis=experiment.axis, input=experiment.input, name=experiment.name, meta=experiment.meta)


def instrument_frf(actuator: Experiment):
    """The airframe's frequency response with the rate setpoint as instrument: ``T_yr / T_ur``, the ratio of the
    closed-loop responses setpoint -> rate and setpoint -> controller output, free of the bias a direct fit of
    rate over output has where disturbances and noise drive the loop. ``None`` when the experiment has no rate
    setpoint (``input``) or no coherent band."""
    from quadhinf.ident import estimate_frf
    from quadhinf.ident.frf import FRF

    if actuator.input is None:
        return None
    try:
        t_yr = estimate_frf(Experiment(actuator.t, actuator.input, actuator.output, axis=actuator.axis))
        lo, hi = t_yr.band_hz
        t_ur = estimate_frf(Experiment(actuator.t, actuator.input, actuator.reference, axis=actuator.axis),
                            fmin_hz=lo, fmax_hz=hi)
    except ValueError:
        return None
    w, ia, ib = np.intersect1d(t_yr.omega, t_ur.omega, return_indices=True)
    keep = np.abs(t_ur.response[ib]) > 0
    if keep.sum() < 8:
        return None
    w, ia, ib = w[keep], ia[keep], ib[keep]
    coh = np.minimum(t_yr.coherence[ia], t_ur.coherence[ib])
    return FRF(w, t_yr.response[ia] / t_ur.response[ib], coh, averaging="given", experiment=actuator)


def replay(ctrl: FirmwareController, actuator: Experiment, rate: Experiment, *, angle: Experiment | None = None,
           poles=range(1, 4), zeros=range(0, 2), actuator_scale: float = 1.0, max_candidates: int = 6) -> Replay:
    """Identify the airframe from ``actuator`` and replay the logged closed loop(s) with ``ctrl``.

    Parameters
    ----------
    ctrl : FirmwareController
        The firmware model with the gains the log was flown with.
    actuator, rate : Experiment
        The log's ``actuator`` (controller output -> rate) and ``rate`` (rate setpoint -> rate) experiments of
        the same window and axis.
    angle : Experiment, optional
        The ``angle`` experiment (angle setpoint -> angle), replayed too when given and the model has an angle loop.
    poles, zeros : iterable of int
        Plant structures tried (``ident.fit_tf``).
    actuator_scale : float
        Logged controller-output unit -> normalised command (Betaflight: 1/1000).
    max_candidates : int
        How many of the best-fitting minimum-phase plants (stable, or with an integrator) are replayed; the one whose closed loop
        reproduces the rate log best is kept (the plant is judged by what it is used for).

    Returns
    -------
    Replay
    """
    from quadhinf.ident import fit_tf

    if not isinstance(ctrl, FirmwareController):
        raise TypeError(f"ctrl must be a FirmwareController, got {type(ctrl).__name__}")
    for name, e in (("actuator", actuator), ("rate", rate)) + ((("angle", angle),) if angle is not None else ()):
        if not isinstance(e, Experiment):
            raise TypeError(f"{name} must be an Experiment, got {type(e).__name__}")
    if not (math.isfinite(actuator_scale) and actuator_scale > 0):
        raise ValueError(f"actuator_scale must be a positive number, got {actuator_scale}")
    act = scaled_actuator(actuator, actuator_scale)
    data: list = [act]
    inst = instrument_frf(act)
    if inst is not None:
        data.append(inst)
    table = fit_tf(data, poles=poles, zeros=zeros)
    rows = [r for r in table.rows if r.get("model") is not None and not r.get("rhp_zeros")
            and np.isfinite(r.get("fit_percent", np.nan)) and _at_most_integrating(r["model"])]
    if not rows:
        raise ValueError("actuator: no stable (or integrating), minimum-phase airframe model fits the actuator -> "
                         "rate record")
    rows.sort(key=lambda r: -float(r["fit_percent"]))
    best = None
    candidates = []
    for r in rows[:max_candidates]:
        G, d = r["model"], float(r.get("delay", 0.0) or 0.0)
        try:
            y_hat = predict(ctrl, G, rate, delay=d)
        except (ValueError, np.linalg.LinAlgError):
            continue
        fp = fit_percent(rate.output, y_hat)
        candidates.append({"from": "direct" if int(r["index"]) == 0 else "instrument",
                           "n_poles": int(r["n_poles"]), "n_zeros": int(r["n_zeros"]),
                           "plant_fit_percent": float(r["fit_percent"]), "fit_percent": fp})
        if np.isfinite(fp) and (best is None or fp > best[0]):
            best = (fp, r, y_hat)
    if best is None:
        raise ValueError("rate: no identified airframe model could be closed with the firmware model")
    fp, r, y_hat = best
    G, d = r["model"], float(r.get("delay", 0.0) or 0.0)
    afp = None
    if angle is not None and ctrl.angle is not None:
        afp = fit_percent(angle.output, predict(ctrl, G, angle, delay=d, angle=True))
    return Replay(ctrl, G, d, float(r["fit_percent"]), fp, afp, np.asarray(rate.t), np.asarray(rate.output),
                  y_hat, candidates)
