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
# the logged controller output must follow the model's (from the logged setpoint and rate) at least this closely
CONTROLLER_CORRELATION_MIN = 0.5


def controller_output(ctrl: FirmwareController, t, r, y) -> np.ndarray:
    """What the firmware model outputs (normalised) given the logged rate setpoint ``r`` and rate ``y`` (rad/s,
    sampled at ``t``, interpolated onto the loop clock), resampled onto ``t``. No plant is involved: compared with
    the logged controller output it tests whether the logged gains are the controller that ran."""
    K = ctrl.rate.controller()
    t = np.asarray(t, float)
    n = int(math.floor((t[-1] - t[0]) / ctrl.dt)) + 1
    tl = t[0] + ctrl.dt * np.arange(n)
    u = ct.forced_response(K, U=np.vstack([np.interp(tl, t, r), np.interp(tl, t, y)])).outputs
    return np.interp(t, tl, np.ravel(u))


def controller_correlation(ctrl: FirmwareController, actuator: Experiment, scale: float = 1.0) -> float:
    """Correlation of the logged controller output (``actuator.reference`` times ``scale``) with the model's output
    from the logged setpoint (``actuator.input``) and rate, both low-passed (zero phase) at a fifth of the log rate;
    NaN without a logged setpoint. The integrator's unknown starting value only offsets the two, which a
    correlation ignores."""
    if actuator.input is None:
        return float("nan")
    from scipy.signal import butter, filtfilt

    u_hat = controller_output(ctrl, actuator.t, actuator.input, actuator.output)
    u = np.asarray(actuator.reference) * scale
    # compared below a fifth of the log rate: above it, the interpolation between logged samples (which the model
    # differentiates) is not what the firmware saw at its own rate
    b, a = butter(2, 0.4)
    if u.size > 3 * max(len(a), len(b)):
        u, u_hat = filtfilt(b, a, u), filtfilt(b, a, u_hat)
    if np.std(u) == 0 or np.std(u_hat) == 0:
        return float("nan")
    return float(np.corrcoef(u, u_hat)[0, 1])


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


def rate_response(ctrl: FirmwareController, G, t, r, *, delay: float = 0.0) -> np.ndarray | None:
    """The rate (rad/s) the closed rate loop answers to the setpoint ``r`` (rad/s, sampled at ``t``), computed as
    one SISO filter ``T = G Cr / (1 + G Cy)`` in second-order sections at the loop rate (fast and well
    conditioned at 8 kHz); ``None`` when that closed loop is unstable."""
    from scipy.signal import sosfilt, zpk2sos

    dt = ctrl.dt
    Gd = ct.sample_system(ct.tf(G), dt, method="zoh")
    ng, dg = np.atleast_1d(Gd.num[0][0]), np.atleast_1d(Gd.den[0][0])
    k = int(round(max(0.0, float(delay)) / dt))
    dg = np.concatenate([dg, np.zeros(k)])
    (nr, ny), dc = _combine_paths(ctrl)
    num = np.polymul(ng, nr)
    den = np.polyadd(np.polymul(dg, dc), np.polymul(ng, ny))
    poles = np.roots(den)
    if poles.size and np.max(np.abs(poles)) >= 1.0:
        return None
    zeros = np.roots(num) if len(np.trim_zeros(num, "f")) > 1 else np.array([])
    gain = np.trim_zeros(num, "f")[0] / den[0]
    # numerator degree below the denominator's: the response is delayed by the difference (zpk2sos keeps that)
    t, r = np.asarray(t, float), np.asarray(r, float)
    n = int(math.floor((t[-1] - t[0]) / dt)) + 1
    tl = t[0] + dt * np.arange(n)
    rl = np.interp(tl, t, r)
    delay_samples = len(den) - len(np.trim_zeros(num, "f"))
    sos = zpk2sos(zeros, poles, gain)
    yl = sosfilt(sos, rl)
    if delay_samples:
        yl = np.concatenate([np.zeros(delay_samples), yl[:-delay_samples]])
    return np.interp(t, tl, yl)


def _combine_paths(ctrl: FirmwareController):
    from quadhinf.autopilot.model import _combine

    r, y = ctrl.rate._paths()
    return _combine([r, y])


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
        Every plant tried: ``from`` ("direct", "instrument", "closed-loop"), ``n_poles``, ``n_zeros``,
        ``plant_fit_percent`` (its own fit on the actuator record), ``closed_loop_stable``,
        ``train_fit_percent`` (the replay fit on the part of the window used for choosing).
    validation_fit_percent : float or None
        The chosen plant's replay fit on the rest of the window.
    chosen : str
        Where the chosen plant came from.
    controller_correlation : float
        :func:`controller_correlation` of the logged controller output with the model's (NaN when not logged).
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
    validation_fit_percent: float | None = None
    chosen: str = ""
    controller_correlation: float = float("nan")

    def controller_consistent(self) -> bool:
        """Whether the logged controller output follows the model's (True when it was not logged)."""
        c = self.controller_correlation
        return bool(not np.isfinite(c) or c >= CONTROLLER_CORRELATION_MIN)

    def trusted(self, threshold: float = DEFAULT_THRESHOLD) -> bool:
        """Whether the rate-loop replay fit reaches ``threshold`` percent and the logged controller output is the
        model's."""
        return bool(np.isfinite(self.fit_percent) and self.fit_percent >= threshold and self.controller_consistent())

    def verdict(self, threshold: float = DEFAULT_THRESHOLD) -> str:
        """One line saying what the replay found."""
        ang = "" if self.angle_fit_percent is None else f", angle {self.angle_fit_percent:.1f} %"
        if self.validation_fit_percent is not None:
            ang += f" (rate {self.validation_fit_percent:.1f} % on the part not used to identify)"
        head = (f"replay of the logged {self.controller.firmware} gains around the identified airframe "
                f"({self.chosen}): rate {self.fit_percent:.1f} %{ang} fit")
        if not any(c.get("closed_loop_stable", True) for c in self.candidates):
            return (f"replay of the logged {self.controller.firmware} gains: the closed loop around every "
                    f"identified airframe is unstable, yet the aircraft flew: the logged gains' model does not "
                    "describe this flight (a different or adaptive controller?), so it cannot be trusted to retune it")
        cc = self.controller_correlation
        if np.isfinite(cc):
            head += f"; logged controller output vs the model's: correlation {cc:.2f}"
        if self.trusted(threshold):
            return head
        if not self.controller_consistent():
            return (f"{head}, below {CONTROLLER_CORRELATION_MIN}: the logged gains are not the controller that flew "
                    "(adaptive or different firmware?), so the model cannot be trusted to retune it")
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


def _lag_plant(x: np.ndarray) -> ct.TransferFunction:
    """``b / (s (t1 s + 1)(t2 s + 1))`` from ``x = log(b, t1, t2)``: torque -> rate with motor and sensing lags."""
    b, t1, t2 = np.exp(x)
    return ct.tf([b], np.polymul(np.polymul([t1, 1.0], [t2, 1.0]), [1.0, 0.0]))


#: Poles slower than this (rad/s) are an airframe's integrator (torque -> rate), however a fit placed them:
#: motor, filter and sensor lags are all faster.
INTEGRATOR_BELOW = 1.0


def lags(G) -> np.ndarray:
    """The magnitudes (rad/s) of an airframe's lag poles: those at or above :data:`INTEGRATOR_BELOW`."""
    p = np.abs(ct.poles(ct.tf(G)))
    return np.sort(p[p >= INTEGRATOR_BELOW])


def integrating_gain(G) -> float:
    """``|s G|`` between an airframe's integrator (exact, or a slow stable pole of a fit) and its lags: the gain
    ``b`` (rad/s^2 per unit command) of :func:`fit_closed_loop`'s model."""
    p = np.abs(ct.poles(ct.tf(G)))
    slow = p[p < INTEGRATOR_BELOW]
    fast = lags(G)
    top = float(fast[0]) if fast.size else 100.0
    w0 = math.sqrt(float(slow.max()) * top) if slow.size and slow.max() > 1e-3 * top else 1e-3 * top
    return float(abs(ct.evalfr(G, 1j * w0)) * w0)


def fit_closed_loop(ctrl: FirmwareController, rate: Experiment, *, t_end: float | None = None,
                    b0: float | None = None) -> ct.TransferFunction:
    """Closed-loop output-error identification of the airframe ``b / (s (t1 s + 1)(t2 s + 1))``: the firmware
    model closed around it, driven by the logged rate setpoint, fitted (least squares on log-parameters) to the
    logged rate up to ``t_end`` (s, default the whole record). The controller is known exactly, so unlike a
    direct fit of rate over controller output this has no closed-loop bias; judge it on data it was not fitted on.
    """
    from scipy.optimize import least_squares

    t, r, y = np.asarray(rate.t), np.asarray(rate.reference), np.asarray(rate.output)
    sel = t <= (t[-1] if t_end is None else t_end)
    t, r, y = t[sel], r[sel], y[sel]
    scale = float(np.linalg.norm(y - y.mean())) or 1.0

    def residual(x):
        y_hat = rate_response(ctrl, _lag_plant(x), t, r)
        if y_hat is None:
            return np.full(y.size, 10.0 * scale / np.sqrt(y.size))
        return (y_hat - y) / scale

    kp = abs(ctrl.gains.get("kp", 0.0)) or 0.1
    # start from the best of a few crossover guesses (rad/s), then refine that one
    starts = [np.log([b0, 0.02, 0.005])] if b0 else [np.log([w / kp, 0.02, 0.005]) for w in (10.0, 30.0, 100.0)]
    x0 = min(starts, key=lambda x: float(np.sum(residual(x) ** 2)))
    best = least_squares(residual, x0, bounds=(np.log([1e-3, 1e-4, 1e-4]), np.log([1e7, 1.0, 0.2])),
                         max_nfev=60)
    return _lag_plant(best.x)


def replay(ctrl: FirmwareController, actuator: Experiment | None, rate: Experiment, *,
           angle: Experiment | None = None, poles=range(1, 4), zeros=range(0, 2), actuator_scale: float = 1.0,
           max_candidates: int = 4, train: float = 0.6, closed_loop_fit: bool = True) -> Replay:
    """Identify the airframe and replay the logged closed loop(s) with the firmware model ``ctrl``.

    Candidate airframes: ``ident.fit_tf`` on the ``actuator`` record (controller output -> rate) directly and
    with the rate setpoint as instrument (:func:`instrument_frf`), and the closed-loop output-error fit
    (:func:`fit_closed_loop`). Each is judged by what it is for: closed with the firmware model and driven by the
    logged rate setpoint, how well it predicts the logged rate. Candidates are ranked on the first ``train``
    fraction of the window (where the closed-loop fit is fitted) and the chosen one is also scored on the rest,
    which none of them saw (``validation_fit_percent``).

    Parameters
    ----------
    ctrl : FirmwareController
        The firmware model with the gains the log was flown with.
    actuator : Experiment or None
        The log's ``actuator`` experiment of the same window (None: closed-loop fit only).
    rate : Experiment
        The ``rate`` experiment (rate setpoint -> rate, rad/s).
    angle : Experiment, optional
        The ``angle`` experiment (angle setpoint -> angle, rad), replayed too when the model has an angle loop.
    poles, zeros : iterable of int
        Structures ``fit_tf`` tries (strictly proper ones are kept).
    actuator_scale : float
        Logged controller-output unit -> normalised command (Betaflight's PID sum: 1/1000).
    max_candidates : int
        How many of the best ``fit_tf`` models (by their own fit) are replayed.
    train : float
        Fraction of the window used to choose (and fit) the airframe, in (0, 1].
    closed_loop_fit : bool
        Include the closed-loop output-error candidate.

    Returns
    -------
    Replay
    """
    from quadhinf.ident import fit_tf

    if not isinstance(ctrl, FirmwareController):
        raise TypeError(f"ctrl must be a FirmwareController, got {type(ctrl).__name__}")
    for name, e in (("actuator", actuator), ("rate", rate), ("angle", angle)):
        if e is not None and not isinstance(e, Experiment):
            raise TypeError(f"{name} must be an Experiment, got {type(e).__name__}")
    if not isinstance(rate, Experiment):
        raise TypeError("rate must be an Experiment")
    if not (math.isfinite(actuator_scale) and actuator_scale > 0):
        raise ValueError(f"actuator_scale must be a positive number, got {actuator_scale}")
    if not (0.0 < float(train) <= 1.0):
        raise ValueError(f"train must be a fraction in (0, 1], got {train}")
    t, y = np.asarray(rate.t), np.asarray(rate.output)
    t_split = t[0] + float(train) * (t[-1] - t[0])
    fit_part = t <= t_split
    held = ~fit_part

    found: list[tuple[str, int, int, float, ct.TransferFunction, float]] = []
    if actuator is not None:
        act = scaled_actuator(actuator, actuator_scale)
        data: list = [act]
        inst = instrument_frf(act)
        if inst is not None:
            data.append(inst)
        try:
            # frequency-domain fits: each candidate is judged by its closed-loop replay below, and the
            # closed-loop output-error fit already refines in the time domain (ident's ML refinement and delay
            # estimate would cost ~10x more here for a candidate the replay then ranks)
            table = fit_tf(data, poles=poles, zeros=zeros, refine=None)
        except ValueError:
            table = None
        # strictly proper (torque does not reach the rate instantly), minimum phase, at most integrating
        rows = [] if table is None else [
            r for r in table.rows if r.get("model") is not None and not r.get("rhp_zeros")
            and int(r["n_zeros"]) < int(r["n_poles"]) and np.isfinite(r.get("fit_percent", np.nan))
            and _at_most_integrating(r["model"])]
        for src in (0, 1):
            mine = sorted((r for r in rows if int(r["index"]) == src), key=lambda r: -float(r["fit_percent"]))
            for r in mine[:max_candidates]:
                found.append(("direct" if src == 0 else "instrument", int(r["n_poles"]), int(r["n_zeros"]),
                              float(r["fit_percent"]), r["model"], float(r.get("delay", 0.0) or 0.0)))
    if closed_loop_fit:
        G = fit_closed_loop(ctrl, rate, t_end=t_split)
        found.append(("closed-loop", 3, 0, float("nan"), G, 0.0))
    if not found:
        raise ValueError("actuator: no strictly proper, minimum-phase airframe model fits the record, and the "
                         "closed-loop fit is off")

    best = None
    candidates = []
    for src, n_p, n_z, own_fit, G, d in found:
        y_hat = rate_response(ctrl, G, t, rate.reference, delay=d)
        stable = y_hat is not None
        f_fit = fit_percent(y[fit_part], y_hat[fit_part]) if stable else -math.inf
        candidates.append({"from": src, "n_poles": n_p, "n_zeros": n_z, "plant_fit_percent": own_fit,
                           "closed_loop_stable": stable, "train_fit_percent": f_fit})
        if best is None or f_fit > best[0]:
            best = (f_fit, G, d, y_hat, len(candidates) - 1)
    _, G, d, y_hat, i = best
    if y_hat is None:
        fp, vfp, afp = -math.inf, None, None
        y_hat = np.full(t.size, np.nan)
    else:
        fp = fit_percent(y, y_hat)
        vfp = fit_percent(y[held], y_hat[held]) if held.sum() >= 16 else None
        afp = None
        if angle is not None and ctrl.angle is not None:
            afp = fit_percent(angle.output, predict(ctrl, G, angle, delay=d, angle=True))
    cc = controller_correlation(ctrl, actuator, actuator_scale) if actuator is not None else float("nan")
    return Replay(ctrl, G, d, candidates[i]["plant_fit_percent"], fp, afp, t, y, y_hat, candidates,
                  validation_fit_percent=vfp, chosen=candidates[i]["from"], controller_correlation=cc)
