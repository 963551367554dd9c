"""Retune a firmware's rate loop against the airframe and its uncertainty identified from the log, and verify it.

The feedback path ``C_y`` of the firmware's rate controller decides stability and robustness (sensitivity
``S = 1/(1 + G C_y)``, complementary ``T = 1 - S``); the setpoint path only shapes the reference response. The
retune changes the tunable gain parameters (P, I, D) within the firmware's ranges and at most ``max_change``
times up or down, keeps the filters and the feed-forward, and is verified on the uncertain set
``G (1 + W Delta)``, ``|Delta| <= 1``, with ``W`` covering every airframe identified from the log's windows:

- robust stability: the structured singular value (``analysis.mu``) below 1 at every frequency;
- disk margins (balanced, Seiler-Packard-Gahinet) of the nominal and every identified airframe;
- Monte-Carlo (``sim.monte_carlo``) of random plants of the set with the actuator limits (+-1);
- the nonlinear simulator (``autopilot.nonlinear``): the firmware's loop at its rate on an airframe matched to the
  nominal, rate-setpoint and torque-disturbance steps with the motor limits.

Gains that fail robust stability are never returned as a retune (``TuneResult.accepted`` is False, ``reason``
says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf.autopilot.model import FirmwareController
from quadhinf.autopilot.replay import Replay, fit_closed_loop, integrating_gain

DEFAULT_MAX_CHANGE = 2.0
# fractions of the way (log scale) from the flown gains to the H-inf optimum tried, first to last
BLEND_STEPS = (1.0, 0.75, 0.5, 0.25)
# bisection steps on the performance bandwidth (each a warm-started design.hinfstruct call)
BANDWIDTH_STEPS = 4


@dataclass(frozen=True)
class Specs:
    """What the retune must achieve (None: the default from the current tune).

    Attributes
    ----------
    settling_time : float or None
        Rate-loop settling time (s, 2 % band) the sensitivity weight asks for; default the current tune's.
    overshoot : float
        Overshoot (fraction) the sensitivity weight allows.
    min_gain_margin_db, min_phase_margin_deg : float
        Least disk-based gain (dB) and phase (deg) margins on the nominal and every identified airframe.
    max_change : float
        Largest factor any gain may move by in one retune (> 1).
    bandwidth : float or None
        Least rate-loop bandwidth (rad/s: |S| <= 1/sqrt 2 below it), a hard constraint of the tuning.
    keep_integral : bool
        The integral gains may rise but not fall below the current ones (default): on an integrating airframe
        the sensitivity weight is met by P alone, so the optimum trades I away for margin and the loop recovers
        from a torque disturbance more slowly than the tune that flew. False lets I move down by ``max_change``
        too.
    """

    settling_time: float | None = None
    overshoot: float = 0.05
    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 35.0
    max_change: float = DEFAULT_MAX_CHANGE
    bandwidth: float | None = None
    keep_integral: bool = True

    def __post_init__(self):
        if self.settling_time is not None and not (math.isfinite(self.settling_time) and self.settling_time > 0):
            raise ValueError(f"settling_time must be a positive number of seconds, got {self.settling_time}")
        if not (0.0 <= self.overshoot < 1.0):
            raise ValueError(f"overshoot is a fraction in [0, 1), got {self.overshoot}")
        for name in ("min_gain_margin_db", "min_phase_margin_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v}")
        if self.bandwidth is not None and not (math.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise ValueError(f"bandwidth must be a positive number of rad/s, got {self.bandwidth}")
        if not (math.isfinite(self.max_change) and self.max_change > 1.0):
            raise ValueError(f"max_change must be a factor > 1, got {self.max_change}")


# ------------------------------------------------------------------ the uncertain set


def segment_plants(ctrl: FirmwareController, rates, nominal) -> list[ct.TransferFunction]:
    """One airframe per rate experiment (the log's windows), fitted in closed loop like the nominal, started from
    its integrating gain. A fit the logged gains do not stabilise is dropped: the aircraft flew with them."""
    b0 = integrating_gain(nominal)
    out = []
    for e in rates:
        try:
            G = fit_closed_loop(ctrl, e, b0=b0)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if disk_margin(G, ctrl)["stable"]:
            out.append(G)
    return out


def floor_weight(omega_hi: float, *, low: float = 0.1) -> ct.TransferFunction:
    """The least uncertainty: ``low`` at low frequency, 1 (100 %) at ``omega_hi`` (rad/s, where the log stops
    resolving the airframe), rising beyond: ``(s/omega_hi + low) / (s/(10 omega_hi) + 1)`` scaled so |W| = 1 there."""
    w = float(omega_hi)
    W = ct.tf([1.0 / w, low], [1.0 / (10.0 * w), 1.0])
    return W * (1.0 / abs(ct.evalfr(W, 1j * w)))


def uncertainty_weight(nominal, models, *, omega_hi: float) -> ct.TransferFunction:
    """A stable minimum-phase ``W`` with ``|W| >= |G_i/G_0 - 1|`` for every identified airframe and
    ``|W| >= floor_weight(omega_hi)`` (``uncertainty.cover`` on the models plus the floor as one more model)."""
    from quadhinf.uncertainty import cover

    G0 = ct.tf(nominal)
    floor_model = G0 * (1 + floor_weight(omega_hi))
    omega = np.logspace(-1, math.log10(max(10.0 * omega_hi, 100.0)), 200)
    return cover(list(models) + [floor_model], G0, order=2, omega=omega)


def coverable(nominal, models) -> list:
    """The ``models`` a stable multiplicative uncertainty of ``nominal`` covers (``uncertainty.cover`` accepts;
    not, e.g., an integrator the nominal fitted as a slow stable pole)."""
    from quadhinf.uncertainty import cover

    out = []
    for m in models:
        try:
            cover([m], nominal, order=1)
        except ValueError:
            continue
        out.append(m)
    return out


# ------------------------------------------------------------------ loop analysis


def _discrete(sys, dt: float, method: str):
    return ct.sample_system(ct.ss(sys), dt, method=method)


def _grid(dt: float) -> np.ndarray:
    return np.logspace(-1, math.log10(0.99 * math.pi / dt), 300)


def angle_plant(ctrl: FirmwareController, G) -> ct.StateSpace:
    """Rate setpoint (rad/s) -> angle (rad) at the loop rate: ``ctrl``'s rate loop closed around ``G`` (zero-order
    held), the angle the integral of the rate: the plant the angle loop sees."""
    from quadhinf.autopilot.replay import _plant_ss

    K = ctrl.rate.controller()
    K = ct.ss(K.A, K.B, K.C, K.D, ctrl.dt, inputs=["rsp", "rate"], outputs=["u"])
    Gd = _plant_ss(G, 0.0, ctrl.dt, with_angle=True)
    Gd = ct.ss(Gd.A, Gd.B, Gd.C, Gd.D, ctrl.dt, inputs=["u"], outputs=["rate", "angle"])
    return ct.interconnect([K, Gd], inplist=["rsp"], outlist=["angle"])


def _sampled_plant(ctrl: FirmwareController, G, loop: str):
    """The plant of ``loop`` at the loop rate: ``zoh(G)`` for the rate loop, :func:`angle_plant` for the angle."""
    return ct.sample_system(ct.tf(G), ctrl.dt, method="zoh") if loop == "rate" else angle_plant(ctrl, G)


def _feedback(ctrl: FirmwareController, loop: str) -> ct.TransferFunction:
    """The feedback path ``C_y`` of ``loop`` ("rate" or "angle")."""
    return (ctrl.rate if loop == "rate" else ctrl.angle).feedback_tf()


def _loop(ctrl: FirmwareController, G, loop: str = "rate"):
    """The sampled loop ``L = P C_y`` of ``loop`` (broken at its plant input; S = 1/(1 + L))."""
    return _sampled_plant(ctrl, G, loop) * _feedback(ctrl, loop)


def _loop_response(ctrl: FirmwareController, G, omega=None, loop: str = "rate") -> np.ndarray:
    """``L(e^{j w dt})`` on ``omega`` (rad/s, default the analysis grid)."""
    return ct.frequency_response(_loop(ctrl, G, loop), _grid(ctrl.dt) if omega is None else omega).complex.ravel()


def disk_margin(G, ctrl: FirmwareController, omega=None, *, loop: str = "rate") -> dict:
    """Balanced disk margin of the discrete ``loop`` ("rate": ``L = zoh(G) C_y``; "angle": the angle loop around
    the closed rate loop): ``alpha = 1 / max |S - 1/2|`` and the gain (dB) and phase (deg) variations it
    guarantees together; zeros for an unstable loop."""
    if np.any(np.abs(ct.poles(ct.feedback(_loop(ctrl, G, loop), 1))) >= 1.0):
        return {"alpha": 0.0, "gain_margin_db": 0.0, "phase_margin_deg": 0.0, "stable": False}
    Lw = _loop_response(ctrl, G, omega, loop)
    S = 1.0 / (1.0 + Lw)
    alpha = 1.0 / float(np.max(np.abs(S - 0.5)))
    if alpha >= 2.0:
        gm = math.inf
    else:
        gm = 20.0 * math.log10((2.0 + alpha) / (2.0 - alpha))
    return {"alpha": alpha, "gain_margin_db": gm, "phase_margin_deg": math.degrees(2.0 * math.atan(alpha / 2.0)),
            "stable": True}


def robust_stability(G, W, ctrl: FirmwareController, *, Ws, Wu) -> dict:
    """``analysis.mu`` of the sampled loop (G zero-order-held, the weights Tustin-discretised at the loop rate)."""
    from quadhinf.analysis import mu

    dt = ctrl.dt
    return mu(_discrete(G, dt, "zoh"), _discrete(W, dt, "tustin"), ctrl.rate.feedback_tf(),
              Ws=_discrete(Ws, dt, "tustin"), Wu=Wu, omega=_grid(dt))


def step_response(ctrl: FirmwareController, G, *, horizon: float = 1.0, disturbance: bool = False):
    """Rate-loop step response of the 2-DOF firmware controller around ``G``: setpoint step (rad/s) -> rate, or
    (``disturbance``) a unit step of torque command at the plant input -> rate. Returns ``(t, y, u)``."""
    from quadhinf.autopilot.replay import closed_loop

    dt = ctrl.dt
    n = int(round(horizon / dt)) + 1
    t = dt * np.arange(n)
    if not disturbance:
        loop = closed_loop(ctrl, G)
        out = ct.forced_response(loop, T=t, U=np.ones(n)).outputs
        return t, out[0], out[1]
    Gd = ct.sample_system(ct.tf(G), dt, method="zoh")
    Cy = ctrl.rate.feedback_tf()
    y = ct.forced_response(ct.feedback(Gd, Cy), T=t, U=np.ones(n)).outputs.ravel()
    u = ct.forced_response(-ct.feedback(Gd * Cy, 1), T=t, U=np.ones(n)).outputs.ravel()
    return t, y, u


def bandwidth_met(ctrl: FirmwareController, plants, peak: float, loop: str = "rate") -> float:
    """The widest ``bandwidth`` (rad/s) whose :func:`performance_weight` ``ctrl``'s ``loop`` meets on every one of
    ``plants`` (``|Ws S| <= 1``): the current tune's performance in the weight's terms."""
    w = _grid(ctrl.dt)
    S = np.max([np.abs(1.0 / (1.0 + _loop_response(ctrl, G, loop=loop))) for G in plants], axis=0)
    s = 1j * w

    def worst(wb: float) -> float:
        return float(np.max(np.abs((s / peak + wb) / (s + 1e-3 * wb)) * S))

    lo, hi = 1e-3 * w[0], w[-1]
    for _ in range(50):  # bisection on log wb: |Ws S| grows with wb
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if worst(mid) <= 1.0 else (lo, mid)
    return lo


def bandwidth_for_settling(settling_time: float, overshoot: float) -> float:
    """The sensitivity bandwidth (rad/s) of ``design.ideal_loop`` with ``settling_time`` (s) and ``overshoot``."""
    from quadhinf.design.weights import ideal_loop

    # S_id's bandwidth scales as 1/ts: measure it at ts = 1 s
    T = ideal_loop(ts=1.0, overshoot=max(overshoot, 1e-6))
    w = np.logspace(-2, 3, 2000)
    S = np.abs(1.0 - ct.frequency_response(T, w).complex.ravel())
    return float(w[np.nonzero(S >= 1.0 / math.sqrt(2.0))[0][0]] / settling_time)


def performance_weight(bandwidth: float, peak: float, low: float = 1e-3) -> ct.TransferFunction:
    """``Ws = (s / peak + bandwidth) / (s + low bandwidth)``: ``|Ws S| <= 1`` keeps ``|S|`` below ``w / bandwidth``
    under the bandwidth (rad/s; ``low`` at DC) and below ``peak`` above it (Skogestad and Postlethwaite, 2.105)."""
    return ct.tf([1.0 / peak, bandwidth], [1.0, low * bandwidth])  # keep `low` in step with bandwidth_met


def _sensitivity_allowance(specs: Specs) -> float:
    """The largest ``|S|`` the margin specs allow: the balanced disk of the smaller of the two margins,
    ``|S - 1/2| <= 1/alpha``."""
    g = 10.0 ** (specs.min_gain_margin_db / 20.0)
    alpha = min(2.0 * (g - 1.0) / (g + 1.0), 2.0 * math.tan(math.radians(specs.min_phase_margin_deg) / 2.0))
    return 0.5 + 1.0 / alpha if alpha > 0 else 10.0


def loop_metrics(ctrl: FirmwareController, G) -> dict:
    """Step metrics (``analysis.step_metrics``) of the rate setpoint step and the peak of the torque-disturbance
    response."""
    from quadhinf.analysis import step_metrics

    t, y, u = step_response(ctrl, G, horizon=2.0)
    m = {k: float(v) for k, v in dict(step_metrics(t, y)).items()}
    td, yd, _ = step_response(ctrl, G, horizon=2.0, disturbance=True)
    m["disturbance_peak"] = float(np.max(np.abs(yd)))
    m["u_peak"] = float(np.max(np.abs(u)))
    return m


# ------------------------------------------------------------------ the retune


@dataclass
class TuneResult:
    """A retune and its verification.

    ``old``/``new``: the firmware models; ``new_params``: the changed parameters (firmware names and values);
    ``plants``: nominal first, then the per-window airframes; ``W``, ``Ws``, ``Wu``: the weights; ``checks``:
    per controller ("old", "new") the mu peaks, disk margins per plant, step metrics and Monte-Carlo summary;
    ``accepted``: the new gains pass robust stability and the margins; ``reason``: why not, when not.
    """

    old: FirmwareController
    new: FirmwareController
    new_params: dict
    plants: list
    W: object
    Ws: object
    Wu: float
    method: str
    checks: dict = field(default_factory=dict)
    accepted: bool = False
    reason: str = ""


def firmware_values(ctrl: FirmwareController, values: dict, max_change: float, floor=()) -> dict:
    """Tuned gains as the firmware's parameter values: within its ranges and a factor ``max_change`` of the
    current ones (the parameters named in ``floor`` not below their current values), whole numbers for
    Betaflight, whose boosted D (``d_<axis>``) keeps its ratio to a tuned D-min (``d_min_<axis>``)."""
    out = {}
    for name, v in values.items():
        lo, hi = ctrl.tunable[name] if name in ctrl.tunable else ctrl.angle_tunable[name]
        old = float(ctrl.params[name])
        if old > 0:
            lo, hi = max(lo, old if name in floor else old / max_change), min(hi, old * max_change)
        v = float(min(hi, max(lo, v)))
        if ctrl.firmware == "betaflight":
            v = float(round(v))
        out[name] = v
    if ctrl.firmware == "betaflight":
        from quadhinf.autopilot.betaflight import params_from_gains

        d_name = next((n for n in out if n.startswith("d_min_")), None)
        if d_name is not None:
            out.update(params_from_gains(ctrl, {"kd": ctrl.with_params(out).gains["kd"]}))
    return out


def _evaluate(ctrl, plants, W, Ws, Wu, specs) -> dict:
    margins = [disk_margin(G, ctrl) for G in plants]
    ok_margins = all(m["stable"] and m["gain_margin_db"] >= specs.min_gain_margin_db
                     and m["phase_margin_deg"] >= specs.min_phase_margin_deg for m in margins)
    try:
        m = robust_stability(plants[0], W, ctrl, Ws=Ws, Wu=Wu)
        rs, rp = float(m["rs_peak"]), float(m["rp_peak"])
    except (ValueError, np.linalg.LinAlgError):
        rs, rp = math.inf, math.inf
    return {"margins": margins, "margins_ok": ok_margins, "rs_peak": rs, "rp_peak": rp,
            "performance": performance(ctrl, plants, Ws),
            "robust_stability": bool(rs < 1.0 and all(x["stable"] for x in margins))}


def performance(ctrl: FirmwareController, plants, Ws) -> float:
    """Worst ``|Ws S|`` over ``plants`` of the sampled loop (Ws Tustin-discretised at the loop rate)."""
    w = _grid(ctrl.dt)
    wsw = np.abs(ct.frequency_response(_discrete(Ws, ctrl.dt, "tustin"), w).complex.ravel())
    return max(float(np.max(wsw * np.abs(1.0 / (1.0 + _loop_response(ctrl, G))))) for G in plants)


def loop_constraints(specs: Specs, max_t: float | None = None) -> dict:
    """The specs as ``design.hinfstruct`` hard constraints on every identified airframe's loop: the disk-based
    gain and phase margins, the bandwidth (|S| <= 1/sqrt 2 below it) when asked, and a peak ``|T|`` of at most
    ``max_t`` (the resonance that makes a step overshoot)."""
    out = {} if max_t is None else {"max_complementary": float(max_t)}
    if specs.min_gain_margin_db > 0:
        out["gain_margin_db"] = specs.min_gain_margin_db
    if specs.min_phase_margin_deg > 0:
        out["phase_margin_deg"] = specs.min_phase_margin_deg
    if specs.bandwidth is not None:
        out["bandwidth"] = specs.bandwidth
    return out


def retune(replay: Replay, rates=(), *, specs: Specs | None = None, log_nyquist_hz: float | None = None,
           n_starts: int = 3, max_iter: int = 60, angle: bool = True, progress=None) -> TuneResult:
    """Retune the firmware of ``replay.controller`` around the replayed airframe with ``design.hinfstruct`` on the
    firmware's own structure, and verify the result.

    The block is the firmware's feedback path (:func:`firmware_block`: its filters at its loop rate, its gain
    parameters bounded to the firmware's ranges and ``specs.max_change``), started from the logged gains (they
    flew the aircraft, so they stabilise every airframe that replays the flight). It minimises the worst
    ``||[Ws S; Wu K S; W T]||`` over the nominal and per-window airframes with the margins (and bandwidth) as hard
    constraints; ``Ws`` asks for the settling time (default the current tune's), ``Wu`` lets the control effort
    double, ``W`` covers the airframes' spread. The gains are then verified: mu, disk margins on every airframe,
    the rate step's overshoot (no more than the current tune's or the spec's) and settling time (the spec's, when
    given), Monte-Carlo with the actuator limits.

    Parameters
    ----------
    replay : Replay
        A trusted replay (its plant is the nominal airframe).
    rates : sequence of Experiment
        The log's other rate windows: one airframe each, for the uncertainty cover.
    specs : Specs
    log_nyquist_hz : float, optional
        Half the log's sample rate (Hz): beyond it the log says nothing about the airframe, so the uncertainty
        floor reaches 100 % there. Default half the replayed record's rate.
    n_starts, max_iter : int
        ``design.hinfstruct``'s starts (the logged gains and seeded perturbations of them) and iterations per start.
    angle : bool
        Then retune the angle loop's gain with the new rate loop fixed (:func:`retune_angle`), where the firmware
        has one; kept as it is (``checks["angle"]`` says why) when that fails its checks.

    Returns
    -------
    TuneResult
    """
    from quadhinf._validate import as_int
    from quadhinf.errors import SynthesisError

    specs = specs or Specs()
    n_starts = as_int("n_starts", n_starts, minimum=1)
    max_iter = as_int("max_iter", max_iter, minimum=1)
    say = progress or (lambda msg: None)
    old = replay.controller
    G0 = replay.plant
    models = coverable(G0, segment_plants(old, rates, G0))
    say(f"uncertainty: {len(models)} airframe(s) from the other windows")
    nyq = log_nyquist_hz or 0.5 / float(np.median(np.diff(replay.t)))
    W = uncertainty_weight(G0, models, omega_hi=2 * math.pi * nyq)
    plants = [G0] + models
    cur = loop_metrics(old, G0)
    # the sensitivity bound 1/Ws: |S| <= w/wb below the bandwidth wb, up to the margins' disk above it
    m_s = _sensitivity_allowance(specs)
    # (a current tune already past the margins' peak allowance is measured on its low-frequency part)
    wb_now = bandwidth_met(old, plants, max(m_s, 1.01 * max(_s_peak(old, G) for G in plants)))
    wanted = specs.bandwidth or (bandwidth_for_settling(specs.settling_time, specs.overshoot)
                                 if specs.settling_time is not None else None)
    # control effort: the current tune's peak |K S| may double
    Wu = 0.5 / max(_ks_peak(old, G0), 1e-9)
    Ws = performance_weight(wanted or wb_now, m_s)
    checks = {"old": {**_evaluate(old, plants, W, Ws, Wu, specs), "metrics": cur}}
    max_overshoot = max(cur["overshoot"] if math.isfinite(cur["overshoot"]) else 0.0, 100.0 * specs.overshoot) + 0.5

    def refuse(reason: str) -> TuneResult:
        return TuneResult(old, old, {}, plants, W, Ws, Wu, "hinfstruct", checks, False, reason)

    floor = integral_params(old) if specs.keep_integral else ()
    block = firmware_block(old, max_change=specs.max_change, floor=floor)
    # no more resonance than now (or than the overshoot spec's ideal loop has): the step overshoots no more
    t_peak = max(max(_t_peak(old, G) for G in plants), _t_peak_ideal(specs.overshoot))
    try:
        design, wb = structured(plants, block, Wu=Wu, W=W, constraints=loop_constraints(specs, t_peak), peak=m_s,
                                bandwidth=wanted or wb_now, search=wanted is None, n_starts=n_starts,
                                max_iter=max_iter)
    except (SynthesisError, ValueError) as exc:
        return refuse(f"hinfstruct on the {old.firmware} structure found no gains: {exc}")
    Ws = performance_weight(wb, m_s)
    say(f"hinfstruct: bandwidth {wb:.3g} rad/s (now {wb_now:.3g}), worst stacked norm {design.norm:.3f} over "
        f"{len(plants)} airframe(s)")
    # the H-inf optimum, or the largest step from the flown gains towards it (log scale) that meets the checks
    # the norm does not see (the rate step's overshoot and settling)
    best = None
    for step in BLEND_STEPS:
        gains = {k: float(old.params[k]) ** (1.0 - step) * float(v) ** step if float(old.params[k]) > 0 else v
                 for k, v in design.gains.items()}
        vals = firmware_values(old, gains, specs.max_change, floor)
        new = old.with_params(vals)
        cand = _verify(old, new, vals, plants, W, Ws, Wu, specs, G0, max_overshoot)
        cand.checks["new"].update({"hinfstruct_norm": float(design.norm), "blend": step,
                                   "hinfstruct_constraints": dict(design.constraints)})
        if best is None:
            best = cand
        if not cand.reason:
            best = cand
            break
    if best.reason:
        return _rejected(old, best.new, best.new_params, plants, W, Ws, Wu, {**checks, "new": best.checks["new"]},
                         best.reason)
    if step < 1.0:
        say(f"the H-inf optimum failed its step checks; {step:.0%} of the way from the flown gains to it passes")
    checks["new"] = best.checks["new"]
    checks["new"]["monte_carlo"] = monte_carlo_check(best.new, G0, W)
    checks["old"]["monte_carlo"] = monte_carlo_check(old, G0, W)
    if checks["new"]["monte_carlo"]["stable_fraction"] < 1.0:
        return _rejected(old, best.new, best.new_params, plants, W, Ws, Wu, checks,
                         "Monte-Carlo found unstable plants in the uncertain set")
    # the nonlinear simulator: the firmware's loop at its rate on an airframe matched to the nominal, motor limits
    from quadhinf.autopilot import nonlinear

    checks["new"]["nonlinear"] = nonlinear.check(best.new, G0)
    checks["old"]["nonlinear"] = nonlinear.check(old, G0)
    if not checks["new"]["nonlinear"]["ok"]:
        return _rejected(old, best.new, best.new_params, plants, W, Ws, Wu, checks,
                         checks["new"]["nonlinear"]["reason"])
    result = TuneResult(old, best.new, best.new_params, plants, W, Ws, Wu, "hinfstruct", checks, True, "")
    if angle and best.new.angle_tunable:
        ang = retune_angle(result, specs=specs, n_starts=n_starts, max_iter=max_iter)
        checks["angle"] = {**ang.checks, "accepted": ang.accepted, "reason": ang.reason}
        say(f"angle loop: {ang.new_params}" if ang.accepted else f"angle loop kept: {ang.reason}")
        if ang.accepted:
            result = TuneResult(old, ang.new, {**best.new_params, **ang.new_params}, plants, W, Ws, Wu,
                                "hinfstruct", checks, True, "")
    return result


def angle_metrics(ctrl: FirmwareController, G, *, horizon: float = 2.0) -> dict:
    """``analysis.step_metrics`` of the angle loop's unit setpoint step (rad) around ``G`` (firmware's angle and
    rate loops, feed-forward included)."""
    from quadhinf.analysis import step_metrics
    from quadhinf.autopilot.replay import closed_loop

    n = int(round(horizon / ctrl.dt)) + 1
    t = ctrl.dt * np.arange(n)
    y = ct.forced_response(closed_loop(ctrl, G, angle=True), T=t, U=np.ones(n)).outputs[0]
    return {k: float(v) for k, v in dict(step_metrics(t, y)).items()}


def retune_angle(rate: TuneResult, *, specs: Specs | None = None, n_starts: int = 3,
                 max_iter: int = 60) -> TuneResult:
    """Retune the angle loop's gain (``ATC_ANG_*_P``, ``MC_*_P``) with the rate loop of ``rate.new`` fixed:
    ``design.hinfstruct`` on :func:`firmware_block` ``(loop="angle")`` over every identified airframe's angle plant
    (:func:`angle_plant`), the bandwidth searched from the current angle loop's as for the rate loop, the disk
    margins and ``|T|`` as constraints; verified by the margins on every airframe and the angle step's overshoot
    (no more than the current angle loop's, or the spec's)."""
    from quadhinf.errors import SynthesisError

    specs = specs or Specs()
    old = rate.new
    plants = [angle_plant(old, G) for G in rate.plants]
    m_s = _sensitivity_allowance(specs)
    wb_now = bandwidth_met(old, rate.plants, max(m_s, 1.01 * max(_s_peak(old, G, "angle") for G in rate.plants)),
                           loop="angle")
    Wu = 0.5 / max(_ks_peak(old, rate.plants[0], "angle"), 1e-9)
    t_peak = max(max(_t_peak(old, G, "angle") for G in rate.plants), _t_peak_ideal(specs.overshoot))
    cur = angle_metrics(old, rate.plants[0])
    checks = {"old": {"metrics": cur,
                      "margins": [disk_margin(G, old, loop="angle") for G in rate.plants]}}
    try:
        design, wb = structured(plants, firmware_block(old, loop="angle", max_change=specs.max_change), Wu=Wu,
                                W=None, constraints=loop_constraints(specs, t_peak), peak=m_s, bandwidth=wb_now,
                                search=True, n_starts=n_starts, max_iter=max_iter)
    except (SynthesisError, ValueError) as exc:
        return TuneResult(old, old, {}, rate.plants, None, None, Wu, "hinfstruct", checks, False,
                          f"hinfstruct on the {old.firmware} angle loop found no gain: {exc}")
    vals = firmware_values(old, design.gains, specs.max_change)
    new = old.with_params(vals)
    margins = [disk_margin(G, new, loop="angle") for G in rate.plants]
    met = angle_metrics(new, rate.plants[0])
    checks["new"] = {"metrics": met, "margins": margins, "bandwidth": wb, "hinfstruct_norm": float(design.norm)}
    max_overshoot = max(cur["overshoot"] if math.isfinite(cur["overshoot"]) else 0.0, 100.0 * specs.overshoot) + 0.5
    reason = ""
    if not all(m["stable"] and m["gain_margin_db"] >= specs.min_gain_margin_db
               and m["phase_margin_deg"] >= specs.min_phase_margin_deg for m in margins):
        reason = "the tuned angle gain misses the margins on an identified airframe"
    elif met["overshoot"] > max_overshoot:
        reason = f"the tuned angle step overshoots {met['overshoot']:.1f} %, more than {max_overshoot:.1f} %"
    elif not math.isfinite(met["settling_time"]):
        reason = "the tuned angle step does not settle"
    return TuneResult(old, new if not reason else old, vals if not reason else {}, rate.plants, None,
                      performance_weight(wb, m_s), Wu, "hinfstruct", checks, not reason, reason)


def structured(plants, block, *, Wu, W, constraints: dict, peak: float, bandwidth: float, search: bool,
               n_starts: int, max_iter: int):
    """``design.hinfstruct`` of ``block`` over ``plants`` against ``[Ws S; Wu K S; W T]`` with
    ``Ws = performance_weight(bandwidth, peak)`` and the hard ``constraints``; with ``search``, the widest
    bandwidth (as ``design.tune_a`` does with its performance gain) whose optimum keeps the stacked norm <= 1, by
    bisection on log bandwidth from ``bandwidth``, each step warm-started from the last optimum. Returns
    ``(design, bandwidth)``."""
    import warnings

    from quadhinf.design import hinfstruct

    def solve(wb: float, x0, starts: int):
        if x0 is not None:
            # a warm start from the last optimum: strictly inside the (open) bounds it may have reached
            x0 = {p.name: min(max(float(x0[p.name]), p.lower + 1e-6 * (p.upper - p.lower)),
                              p.upper - 1e-6 * (p.upper - p.lower)) for p in block.params}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # unmet constraints are judged by the caller
            return hinfstruct(plants, block, Ws=performance_weight(wb, peak), Wu=Wu, W=W,
                              constraints=constraints or None, x0=x0, n_starts=starts, max_iter=max_iter)

    design, wb = solve(bandwidth, None, n_starts), bandwidth
    if search:
        lo, hi = (wb, None) if design.norm <= 1.0 else (None, wb)
        for _ in range(BANDWIDTH_STEPS):
            w_try = (lo * 2.0 if hi is None else math.sqrt(lo * hi)) if lo is not None else hi / 2.0
            d = solve(w_try, design.gains, 1)
            if d.norm <= 1.0:
                lo, design, wb = w_try, d, w_try
            elif lo is None:
                hi, design, wb = w_try, d, w_try
            else:
                hi = w_try
    return design, wb


def _verify(old, new, vals, plants, W, Ws, Wu, specs: Specs, G0, max_overshoot: float) -> TuneResult:
    """The linear checks of gains ``vals``: robust stability (mu), disk margins on every airframe, the rate step's
    overshoot and settling time; ``reason`` empty when all pass (no Monte-Carlo here)."""
    ev = _evaluate(new, plants, W, Ws, Wu, specs)
    met = loop_metrics(new, G0)
    reason = ""
    if not ev["robust_stability"]:
        reason = f"the tuned gains are not robustly stable (mu peak {ev['rs_peak']:.3g})"
    elif not ev["margins_ok"]:
        worst = min(ev["margins"], key=lambda m: (m["gain_margin_db"], m["phase_margin_deg"]))
        reason = (f"no gains within the firmware's ranges and a factor {specs.max_change:g} of the current ones "
                  f"keep the required margins (gain {specs.min_gain_margin_db:g} dB, phase "
                  f"{specs.min_phase_margin_deg:g} deg) on every identified airframe: the tuned ones reach "
                  f"{worst['gain_margin_db']:.1f} dB, {worst['phase_margin_deg']:.1f} deg")
    elif met["overshoot"] > max_overshoot:
        reason = f"the tuned rate step overshoots {met['overshoot']:.1f} %, more than {max_overshoot:.1f} %"
    elif specs.settling_time is not None and not met["settling_time"] <= specs.settling_time:
        reason = (f"no robustly stable gains within a factor {specs.max_change:g} settle the rate loop within "
                  f"{specs.settling_time:g} s on the identified airframe (the tuned ones: "
                  f"{met['settling_time']:.3g} s)")
    return TuneResult(old, new, vals, plants, W, Ws, Wu, "hinfstruct", {"new": {**ev, "metrics": met}},
                      not reason, reason)


def _rejected(old, new, vals, plants, W, Ws, Wu, checks, reason: str) -> TuneResult:
    """A retune that failed verification: the tuned gains are kept for the report, never written."""
    return TuneResult(old, new, vals, plants, W, Ws, Wu, "hinfstruct", checks, False, reason)


def _t_peak(ctrl: FirmwareController, G, loop: str = "rate") -> float:
    """Peak ``|T|`` of the sampled loop (T = L / (1 + L))."""
    Lw = _loop_response(ctrl, G, loop=loop)
    return float(np.max(np.abs(Lw / (1.0 + Lw))))


def _s_peak(ctrl: FirmwareController, G, loop: str = "rate") -> float:
    """Peak ``|S|`` of the sampled loop (S = 1 / (1 + L))."""
    return float(np.max(np.abs(1.0 / (1.0 + _loop_response(ctrl, G, loop=loop)))))


def _t_peak_ideal(overshoot: float) -> float:
    """Peak ``|T_id|`` of the ideal second-order loop with ``overshoot`` (fraction)."""
    from quadhinf.design.weights import damping_from_overshoot

    z = damping_from_overshoot(max(overshoot, 1e-6))
    return 1.0 if z >= math.sqrt(0.5) else 1.0 / (2.0 * z * math.sqrt(1.0 - z * z))


def _ks_peak(ctrl: FirmwareController, G, loop: str = "rate") -> float:
    """Peak ``|C_y S|`` of the sampled loop (the control effort per unit of output disturbance)."""
    w = _grid(ctrl.dt)
    Cw = ct.frequency_response(_feedback(ctrl, loop), w).complex.ravel()
    return float(np.max(np.abs(Cw / (1.0 + _loop_response(ctrl, G, w, loop)))))


def monte_carlo_check(ctrl: FirmwareController, G, W, *, n: int = 100, seed: int = 0) -> dict:
    """``sim.monte_carlo`` of the rate loop (feedback path, actuator limits +-1) on ``G (1 + W Delta)``."""
    from quadhinf.sim import monte_carlo

    K = ct.ss(ctrl.rate.feedback_tf())
    res = monte_carlo(G, W, K, n=n, horizon=1.0, dt=ctrl.dt, u_limits=(-1.0, 1.0), seed=seed, noise=0.0)
    s = res.summary()
    return {"n": int(s["n"]), "stable_fraction": float(s["stable_fraction"]),
            "overshoot_p95": float(s["overshoot"]["p95"]), "settling_time_p95": float(s["settling_time"]["p95"])}


# ------------------------------------------------------------------ the firmware's structure as a tunable block


def _factors_ss(factors, dt: float) -> ct.StateSpace:
    """A realisation of the product of ``factors`` (each (num, den) in z)."""
    from quadhinf.autopilot.filters import cascade

    num, den = cascade(*factors) if factors else (np.array([1.0]), np.array([1.0]))
    return ct.ss(ct.tf(num, den, dt))


def _split_common(setpoint, measurement) -> tuple[tuple, tuple, tuple]:
    """(common, setpoint-only, measurement-only) factors of a term's two paths (exact matches)."""
    from quadhinf.autopilot.model import _normalised, _same

    if setpoint is None or measurement is None:
        return (), tuple(setpoint or ()), tuple(measurement or ())
    rest = list(measurement)
    common, own = [], []
    for f in setpoint:
        n, d = _normalised(f)
        hit = next((k for k, g in enumerate(rest) if _same(_normalised(g)[0], n) and _same(_normalised(g)[1], d)),
                   None)
        if hit is None:
            own.append(f)
        else:
            common.append(rest.pop(hit))
    return tuple(common), tuple(own), tuple(rest)


def _term_ss(term, dt: float, inputs: tuple) -> ct.StateSpace:
    """One term's filters, unit gain: ``R r - Y y`` (``inputs`` ("r", "y")) or ``Y e`` (``("e",)``: the feedback
    path alone). The factors the two paths share (the integrator, the error filter) are one set of states after
    the paths' own ones: a separate copy per path would leave the setpoint path's integrator uncontrollable from
    the loop, a closed-loop pole fixed at z = 1 for every gain."""
    if inputs == ("e",):
        return _factors_ss(term.measurement or (), dt) if term.measurement is not None else None
    common, own_r, own_y = _split_common(term.setpoint, term.measurement)
    parts = []
    for col, factors, path, sign in ((0, own_r, term.setpoint, 1.0), (1, own_y, term.measurement, -1.0)):
        if path is None:
            continue
        s = _factors_ss(factors, dt)
        B = np.zeros((s.nstates, 2))
        B[:, col] = np.ravel(s.B)
        D = np.zeros((1, 2))
        D[0, col] = sign * float(np.ravel(s.D)[0])
        parts.append(ct.ss(s.A, B, sign * np.atleast_2d(s.C), D, dt))
    pre = parts[0] if len(parts) == 1 else ct.parallel(*parts)
    return ct.series(pre, _factors_ss(common, dt))


def gain_terms(ctrl: FirmwareController, loop: str = "rate") -> dict[str, tuple[str, float]]:
    """Which term (``"P"``, ``"I"``, ``"D"``) each tunable parameter of ``loop`` scales, and the slope of that
    term's gain in the parameter, probed locally (Betaflight's D-min switches regime at D)."""
    two_dof = (lambda c: c.rate) if loop == "rate" else (lambda c: c.angle)
    tunable = ctrl.tunable if loop == "rate" else ctrl.angle_tunable
    if two_dof(ctrl) is None or not tunable:
        raise ValueError(f"the {ctrl.firmware} model has no tunable {loop} loop")
    units: dict[str, tuple[str, float]] = {}
    for name in tunable:
        p0 = float(ctrl.params[name])
        step = 0.01 * p0 if p0 > 0 else 1e-3
        probe = ctrl.with_params({name: p0 + step})
        for term, t in two_dof(probe).terms.items():
            dg = t.gain - two_dof(ctrl).terms[term].gain
            if term in ("P", "I", "D") and abs(dg) > 0:
                units[name] = (term, dg / step)
    return units


def integral_params(ctrl: FirmwareController) -> tuple[str, ...]:
    """The rate loop's integral-gain parameters (``ATC_RAT_RLL_I``, ``MC_ROLLRATE_I``, ``i_roll``)."""
    return tuple(n for n, (term, _) in gain_terms(ctrl).items() if term == "I")


def firmware_block(ctrl: FirmwareController, *, inputs=("e",), max_change: float | None = None,
                   loop: str = "rate", floor=()):
    """The firmware's rate controller as a ``design.hinfstruct`` tunable block (``TunableSS`` at the loop rate),
    its parameters the firmware's own gain parameters (raw values: ``ATC_RAT_RLL_P``, ``MC_ROLLRATE_D``,
    ``p_roll``...) bounded by the firmware's ranges, narrowed to a factor ``max_change`` of the current values
    when given (the parameters named in ``floor`` not below their current values). The filters and integrators
    are fixed; each gain scales its term's output, so the block's
    C and D entries are affine in the parameters.

    ``inputs=("e",)``: the feedback path ``C_y`` as error feedback ``u = C_y e``; its loop has the firmware loop's
    sensitivity, complementary sensitivity and control sensitivity exactly (they depend on ``C_y`` alone), so
    the mixed-sensitivity stack and its robust-stability channel ``W T`` are the firmware loop's.
    ``inputs=("r", "y")``: the whole two-degree-of-freedom controller ``u = C_r r - C_y y``. ``loop="angle"``: the
    angle loop (angle setpoint and angle -> rate setpoint) and its gain (``ATC_ANG_*_P``, ``MC_*_P``).
    """
    from quadhinf.design import TunableSS, realp

    inputs = tuple(inputs)
    if inputs not in (("e",), ("r", "y")):
        raise ValueError(f"inputs must be ('e',) or ('r', 'y'), got {inputs!r}")
    if loop not in ("rate", "angle"):
        raise ValueError(f"loop must be 'rate' or 'angle', got {loop!r}")
    two_dof = (lambda c: c.rate) if loop == "rate" else (lambda c: c.angle)
    tunable = ctrl.tunable if loop == "rate" else ctrl.angle_tunable
    units = gain_terms(ctrl, loop)
    names = tuple(units)
    init = np.array([float(ctrl.params[nm]) for nm in names])
    lo = np.array([tunable[nm][0] for nm in names], float)
    hi = np.array([tunable[nm][1] for nm in names], float)
    if max_change is not None:
        least = np.array([x if nm in floor else x / max_change for nm, x in zip(names, init, strict=True)])
        lo = np.where(init > 0, np.maximum(lo, least), lo)
        hi = np.where(init > 0, np.minimum(hi, init * max_change), hi)
    span = np.maximum(hi - lo, 1e-12)
    # realp bounds are open; the firmware's closed range (and a current value on its edge) stays inside
    params = {nm: realp(nm, float(x), lower=float(a - 1e-9 * s), upper=float(b + 1e-9 * s))
              for nm, x, a, b, s in zip(names, init, lo, hi, span, strict=True)}
    blocks = []  # (realisation, gain: a number or an expression of one parameter)
    for term, t in two_dof(ctrl).terms.items():
        owner = next((n for n, (tm, _) in units.items() if tm == term), None)
        if owner is None and t.gain == 0.0:
            continue
        s = _term_ss(t, ctrl.dt, inputs)
        if s is None:
            continue
        gain = t.gain
        if owner is not None:
            slope = units[owner][1]
            # the part of the gain not proportional to the parameter stays constant
            if abs(t.gain - slope * float(ctrl.params[owner])) > 1e-12 * max(1.0, abs(t.gain)):
                raise ValueError(f"{owner} does not scale the {term} gain proportionally")
            gain = slope * params[owner]
        blocks.append((s, gain))
    n = sum(s.nstates for s, _ in blocks)
    ny = len(inputs)
    A, B = np.zeros((n, n)), np.zeros((n, ny))
    C: list = [0.0] * n
    D: list = [0.0] * ny
    i = 0
    for s, gain in blocks:
        k = s.nstates
        A[i:i + k, i:i + k] = s.A
        B[i:i + k] = s.B
        for j in range(k):
            C[i + j] = _affine(C[i + j], gain, float(s.C[0, j]))
        for j in range(ny):
            D[j] = _affine(D[j], gain, float(s.D[0, j]))
        i += k
    return TunableSS(A.tolist(), B.tolist(), [C], [D], inputs=inputs, dt=ctrl.dt, name=ctrl.firmware)


def _affine(acc, gain, c: float):
    """``acc + gain c`` keeping plain numbers plain (zero entries stay structural zeros of the block)."""
    if c == 0.0:
        return acc
    return acc + gain * c
