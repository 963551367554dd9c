"""Retune a firmware's rate loop against the airframe and its uncertainty identified from the log, and verify it.

The feedback path ``C_y`` of the firmware's rate controller decides stability and robustness (sensitivity
``S = 1/(1 + G C_y)``, complementary ``T = 1 - S``); the setpoint path only shapes the reference response. The
retune changes the tunable gain parameters (P, I, D) within the firmware's ranges and at most ``max_change``
times up or down, keeps the filters and the feed-forward, and is verified on the uncertain set
``G (1 + W Delta)``, ``|Delta| <= 1``, with ``W`` covering every airframe identified from the log's windows:

- robust stability: the structured singular value (``analysis.mu``) below 1 at every frequency;
- disk margins (balanced, Seiler-Packard-Gahinet) of the nominal and every identified airframe;
- Monte-Carlo (``sim.monte_carlo``) of random plants of the set with the actuator limits (+-1).

Gains that fail robust stability are never returned as a retune (``TuneResult.accepted`` is False, ``reason``
says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf.autopilot.model import FirmwareController
from quadhinf.autopilot.replay import Replay, fit_closed_loop

DEFAULT_MAX_CHANGE = 2.0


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
    """

    settling_time: float | None = None
    overshoot: float = 0.05
    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 35.0
    max_change: float = DEFAULT_MAX_CHANGE

    def __post_init__(self):
        if self.settling_time is not None and not (math.isfinite(self.settling_time) and self.settling_time > 0):
            raise ValueError(f"settling_time must be a positive number of seconds, got {self.settling_time}")
        if not (0.0 <= self.overshoot < 1.0):
            raise ValueError(f"overshoot is a fraction in [0, 1), got {self.overshoot}")
        for name in ("min_gain_margin_db", "min_phase_margin_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v}")
        if not (math.isfinite(self.max_change) and self.max_change > 1.0):
            raise ValueError(f"max_change must be a factor > 1, got {self.max_change}")


# ------------------------------------------------------------------ the uncertain set


def segment_plants(ctrl: FirmwareController, rates, nominal) -> list[ct.TransferFunction]:
    """One airframe per rate experiment (the log's windows), fitted in closed loop like the nominal."""
    b0 = float(np.ravel(ct.tf(nominal).num[0][0])[-1])
    out = []
    for e in rates:
        try:
            out.append(fit_closed_loop(ctrl, e, b0=b0))
        except (ValueError, np.linalg.LinAlgError):
            continue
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


# ------------------------------------------------------------------ loop analysis


def _discrete(sys, dt: float, method: str):
    return ct.sample_system(ct.ss(sys), dt, method=method)


def _grid(dt: float) -> np.ndarray:
    return np.logspace(-1, math.log10(0.99 * math.pi / dt), 300)


def disk_margin(G, ctrl: FirmwareController, omega=None) -> dict:
    """Balanced disk margin of the discrete loop ``L = zoh(G) C_y``: ``alpha = 1 / max |S - 1/2|`` and the gain
    (dB) and phase (deg) variations it guarantees together; zeros for an unstable loop."""
    Gd = ct.sample_system(ct.tf(G), ctrl.dt, method="zoh")
    L = Gd * ctrl.rate.feedback_tf()
    cl = ct.feedback(L, 1)
    if np.any(np.abs(ct.poles(cl)) >= 1.0):
        return {"alpha": 0.0, "gain_margin_db": 0.0, "phase_margin_deg": 0.0, "stable": False}
    w = _grid(ctrl.dt) if omega is None else omega
    Lw = ct.frequency_response(L, w).complex.ravel()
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


def _clip_params(ctrl: FirmwareController, values: dict, max_change: float) -> dict:
    out = {}
    for name, v in values.items():
        lo, hi = ctrl.tunable[name]
        old = float(ctrl.params[name])
        if old > 0:
            lo, hi = max(lo, old / max_change), min(hi, old * max_change)
        v = float(min(hi, max(lo, v)))
        if ctrl.firmware == "betaflight":
            v = float(round(v))
        out[name] = v
    return out


def _scaled(ctrl: FirmwareController, k: float, max_change: float, ki: float | None = None
            ) -> tuple[dict, FirmwareController]:
    """P and D times ``k``, I times ``ki`` (default ``k``), within the ranges and ``max_change``."""
    ki = k if ki is None else ki
    vals = _clip_params(ctrl, {n: float(ctrl.params[n]) * (ki if _is_i(ctrl, n) else k) for n in ctrl.tunable},
                        max_change)
    if ctrl.firmware == "betaflight":
        from quadhinf.autopilot.betaflight import params_from_gains

        # D-min and the boosted D move together (params_from_gains keeps their ratio)
        d_name = next((n for n in ctrl.tunable if n.startswith("d_min_")), None)
        if d_name is not None:
            probe = ctrl.with_params(vals)
            vals.update(params_from_gains(ctrl, {"kd": probe.gains["kd"]}))
    return vals, ctrl.with_params(vals)


def _is_i(ctrl: FirmwareController, name: str) -> bool:
    """Whether tunable parameter ``name`` is the integral gain (``*_I``, ``MC_*RATE_I``, ``i_<axis>``)."""
    return name.endswith("_I") or name.startswith("i_")


def _screen(ctrl, plants, specs) -> bool:
    """The cheap tests first: every identified airframe closed-loop stable with the margins."""
    for G in plants:
        m = disk_margin(G, ctrl)
        if not (m["stable"] and m["gain_margin_db"] >= specs.min_gain_margin_db
                and m["phase_margin_deg"] >= specs.min_phase_margin_deg):
            return False
    return True


def _evaluate(ctrl, plants, W, Ws, Wu, specs) -> dict:
    margins = [disk_margin(G, ctrl) for G in plants]
    ok_margins = all(m["stable"] and m["gain_margin_db"] >= specs.min_gain_margin_db
                     and m["phase_margin_deg"] >= specs.min_phase_margin_deg for m in margins)
    try:
        m = robust_stability(plants[0], W, ctrl, Ws=Ws, Wu=Wu)
        rs, rp = float(m["rs_peak"]), float(m["rp_peak"])
    except (ValueError, np.linalg.LinAlgError):
        rs, rp = math.inf, math.inf
    w = _grid(ctrl.dt)
    wsw = np.abs(ct.frequency_response(_discrete(Ws, ctrl.dt, "tustin"), w).complex.ravel())
    perf = 0.0
    for G in plants:
        L = ct.sample_system(ct.tf(G), ctrl.dt, method="zoh") * ctrl.rate.feedback_tf()
        S = 1.0 / (1.0 + ct.frequency_response(L, w).complex.ravel())
        perf = max(perf, float(np.max(wsw * np.abs(S))))
    return {"margins": margins, "margins_ok": ok_margins, "rs_peak": rs, "rp_peak": rp, "performance": perf,
            "robust_stability": bool(rs < 1.0 and all(x["stable"] for x in margins))}


def retune(replay: Replay, rates=(), *, specs: Specs | None = None, log_nyquist_hz: float | None = None,
           n_grid: int = 7, structured: bool = False, progress=None) -> TuneResult:
    """Retune the firmware of ``replay.controller`` around the replayed airframe.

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
    n_grid : int
        Candidate factors per axis of the grid (P and D together, I) within ``max_change``.
    structured : bool
        Also tune the firmware's structure with ``design.hinfstruct`` (:func:`structured_gains`) and let that
        candidate compete under the same checks (off by default: on the logs tried so far the tuner finds no
        stabilising start from the firmware's discrete two-degree-of-freedom block, and says so).

    Returns
    -------
    TuneResult
    """
    from quadhinf.design import sensitivity_weight

    specs = specs or Specs()
    if isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 2:
        raise ValueError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    say = progress or (lambda msg: None)
    old = replay.controller
    G0 = replay.plant
    models = segment_plants(old, rates, G0)
    say(f"uncertainty: {len(models)} airframe(s) from the other windows")
    nyq = log_nyquist_hz or 0.5 / float(np.median(np.diff(replay.t)))
    W = uncertainty_weight(G0, models, omega_hi=2 * math.pi * nyq)
    plants = [G0] + models
    cur = loop_metrics(old, G0)
    ts = specs.settling_time or (cur["settling_time"] if math.isfinite(cur["settling_time"]) else 0.3)
    Ws = sensitivity_weight(ts=ts, overshoot=max(specs.overshoot, 1e-6))
    # control effort: the current tune's peak |K S| may double
    Wu = 0.5 / max(_ks_peak(old, G0), 1e-9)
    base = _evaluate(old, plants, W, Ws, Wu, specs)
    checks = {"old": {**base, "metrics": cur}}

    # candidates: P and D scaled together by k (bandwidth), I by ki (integral action), each within max_change.
    # Kept: robustly stable with the margins and no more overshoot than the current tune or the spec allows.
    max_overshoot = max(cur["overshoot"] if math.isfinite(cur["overshoot"]) else 0.0, 100.0 * specs.overshoot) + 0.5
    feasible = []
    factors = np.geomspace(1.0 / specs.max_change, specs.max_change, n_grid)
    for k in factors:
        for ki in factors:
            vals, cand = _scaled(old, float(k), specs.max_change, float(ki))
            if not _screen(cand, plants, specs):
                continue
            met = loop_metrics(cand, G0)
            if met["overshoot"] > max_overshoot:
                continue
            ev = _evaluate(cand, plants, W, Ws, Wu, specs)
            if ev["robust_stability"] and ev["margins_ok"]:
                feasible.append((float(k), vals, cand, ev, met))
    say(f"retune: {len(feasible)} of {n_grid * n_grid} candidate gain sets robustly stable within the specs")
    method = "grid"
    if structured:
        vals = structured_gains(old, plants, W, Ws, Wu, specs, progress=say)
        if vals is not None:
            cand = old.with_params(vals)
            if _screen(cand, plants, specs):
                met = loop_metrics(cand, G0)
                ev = _evaluate(cand, plants, W, Ws, Wu, specs)
                if met["overshoot"] <= max_overshoot and ev["robust_stability"] and ev["margins_ok"]:
                    feasible.append((max(vals[n] / float(old.params[n]) for n in vals if float(old.params[n]) > 0),
                                     vals, cand, ev, met))
                    method = "grid+hinfstruct"
    best = None
    if feasible and specs.settling_time is not None:
        meets = [f for f in feasible if f[4]["settling_time"] <= specs.settling_time]
        best = min(meets, key=lambda f: abs(math.log(f[0])), default=None)
        if best is None:
            reason = (f"no robustly stable gains within a factor {specs.max_change:g} settle the rate loop within "
                      f"{specs.settling_time:g} s on the identified airframe")
            return TuneResult(old, old, {}, plants, W, Ws, Wu, "grid", checks, False, reason)
    elif feasible:
        # the best rejection of a torque disturbance (its peak rate), the wider bandwidth on ties
        best = min(feasible, key=lambda f: (round(f[4]["disturbance_peak"], 6), -f[0]))
    if best is None:
        reason = ("no gains within the firmware's ranges and a factor "
                  f"{specs.max_change:g} of the current ones are robustly stable with the required margins "
                  f"(gain {specs.min_gain_margin_db:g} dB, phase {specs.min_phase_margin_deg:g} deg) and an "
                  f"overshoot within {max_overshoot:.1f} % on the identified uncertainty")
        return TuneResult(old, old, {}, plants, W, Ws, Wu, "grid", checks, False, reason)
    _, vals, new, ev, _ = best
    if method == "grid+hinfstruct" and best is feasible[-1]:
        method = "hinfstruct"
    checks["new"] = {**ev, "metrics": loop_metrics(new, G0)}
    checks["new"]["monte_carlo"] = monte_carlo_check(new, G0, W)
    checks["old"]["monte_carlo"] = monte_carlo_check(old, G0, W)
    mc_ok = checks["new"]["monte_carlo"]["stable_fraction"] == 1.0
    accepted = bool(ev["robust_stability"] and ev["margins_ok"] and mc_ok)
    reason = "" if accepted else "Monte-Carlo found unstable plants in the uncertain set"
    return TuneResult(old, new, vals, plants, W, Ws, Wu, method, checks, accepted, reason)


def _ks_peak(ctrl: FirmwareController, G) -> float:
    Gd = ct.sample_system(ct.tf(G), ctrl.dt, method="zoh")
    Cy = ctrl.rate.feedback_tf()
    KS = ct.feedback(Cy, Gd)
    return float(np.max(np.abs(ct.frequency_response(KS, _grid(ctrl.dt)).complex)))


def monte_carlo_check(ctrl: FirmwareController, G, W, *, n: int = 100, seed: int = 0) -> dict:
    """``sim.monte_carlo`` of the rate loop (feedback path, actuator limits +-1) on ``G (1 + W Delta)``."""
    from quadhinf.sim import monte_carlo

    K = ct.ss(ctrl.rate.feedback_tf())
    res = monte_carlo(G, W, K, n=n, horizon=1.0, dt=ctrl.dt, u_limits=(-1.0, 1.0), seed=seed, noise=0.0)
    s = res.summary()
    return {"n": int(s["n"]), "stable_fraction": float(s["stable_fraction"]),
            "overshoot_p95": float(s["overshoot"]["p95"]), "settling_time_p95": float(s["settling_time"]["p95"])}


# ------------------------------------------------------------------ the firmware's structure as a tunable block


@dataclass(frozen=True)
class LinearBlock:
    """The firmware's rate controller as a state-space model linear in its tunable gain parameters:
    ``x+ = A x + B [r; y]``, ``u = (C0 + sum_i p_i C_i) x + (D0 + sum_i p_i D_i) [r; y]``, ``p`` the firmware
    parameters ``names`` (raw values, e.g. ``ATC_RAT_RLL_P`` or Betaflight's ``p_roll``) with their ranges.

    The filters and integrators are fixed (A, B); the gains only scale outputs. This is the user-defined tunable
    block a fixed-structure H-inf tuner (``design.hinfstruct``) takes: entries of C and D are affine in ``p``.
    """

    dt: float
    A: np.ndarray
    B: np.ndarray
    C0: np.ndarray
    D0: np.ndarray
    C: tuple
    D: tuple
    names: tuple
    init: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def controller(self, p=None) -> ct.StateSpace:
        """The controller (inputs ``[r, y]``) at parameters ``p`` (default ``init``)."""
        p = self.init if p is None else np.asarray(p, float)
        C = self.C0 + sum(pi * Ci for pi, Ci in zip(p, self.C, strict=True))
        D = self.D0 + sum(pi * Di for pi, Di in zip(p, self.D, strict=True))
        return ct.ss(self.A, self.B, C, D, self.dt)


def _factors_ss(factors, dt: float):
    """A realisation of the product of ``factors`` (each (num, den) in z)."""
    from quadhinf.autopilot.filters import cascade

    num, den = cascade(*factors) if factors else (np.array([1.0]), np.array([1.0]))
    return ct.ss(ct.tf(num, den, dt))


def linear_block(ctrl: FirmwareController, max_change: float | None = None) -> LinearBlock:
    """:class:`LinearBlock` of ``ctrl``'s rate loop; bounds are the firmware ranges, narrowed to a factor
    ``max_change`` of the current values when given."""
    roles = {"P": "P", "I": "I", "D": "D"}
    units: dict[str, tuple[str, float]] = {}
    for name in ctrl.tunable:
        # the slope of the term's gain in the parameter, probed locally (Betaflight's D-min switches regime at D)
        p0 = float(ctrl.params[name])
        step = 0.01 * p0 if p0 > 0 else 1e-3
        probe = ctrl.with_params({name: p0 + step})
        for term, t in probe.rate.terms.items():
            dg = t.gain - ctrl.rate.terms[term].gain
            if term in roles and abs(dg) > 0:
                units[name] = (term, dg / step)
    blocks = []  # (A, B (n x 2), C (1 x n), D (1 x 2), owner param or None)
    for term, t in ctrl.rate.terms.items():
        owner = next((n for n, (tm, _) in units.items() if tm == term), None)
        scale = units[owner][1] if owner else t.gain
        if owner is not None:
            # the part of the gain not proportional to the parameter stays constant
            offset = t.gain - scale * float(ctrl.params[owner])
            if abs(offset) > 1e-12 * max(1.0, abs(t.gain)):
                raise ValueError(f"{owner} does not scale the {term} gain proportionally")
        for col, factors, sign in ((0, t.setpoint, 1.0), (1, t.measurement, -1.0)):
            if factors is None or scale == 0.0:
                continue
            s = _factors_ss(factors, ctrl.dt)
            B = np.zeros((s.nstates, 2))
            B[:, col] = np.ravel(s.B)
            D = np.zeros((1, 2))
            D[0, col] = float(np.ravel(s.D)[0])
            blocks.append((s.A, B, sign * scale * np.atleast_2d(s.C), sign * scale * D, owner))
    n = sum(b[0].shape[0] for b in blocks)
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    names = tuple(units)
    C0, D0 = np.zeros((1, n)), np.zeros((1, 2))
    C = [np.zeros((1, n)) for _ in names]
    Dp = [np.zeros((1, 2)) for _ in names]
    i = 0
    for a, b, c, d, owner in blocks:
        k = a.shape[0]
        A[i:i + k, i:i + k] = a
        B[i:i + k] = b
        if owner is None:
            C0[:, i:i + k] += c
            D0 += d
        else:
            j = names.index(owner)
            C[j][:, i:i + k] += c
            Dp[j] += d
        i += k
    init = np.array([float(ctrl.params[nm]) for nm in names])
    lo = np.array([ctrl.tunable[nm][0] for nm in names])
    hi = np.array([ctrl.tunable[nm][1] for nm in names])
    if max_change is not None:
        lo = np.where(init > 0, np.maximum(lo, init / max_change), lo)
        hi = np.where(init > 0, np.minimum(hi, init * max_change), hi)
    return LinearBlock(ctrl.dt, A, B, C0, D0, tuple(C), tuple(Dp), names, init, lo, hi)


def structured_gains(ctrl: FirmwareController, plants, W, Ws, Wu, specs: Specs, *, n_starts: int = 3,
                     max_iter: int = 80, progress=None) -> dict | None:
    """The firmware's tunable gains minimising the worst ``||[Ws S; Wu K S; W T]||`` over ``plants`` with
    ``design.hinfstruct`` on :func:`linear_block` (the firmware's own filters, at its loop rate), bounded to the
    ranges and ``max_change``; None (with a progress line) when the tuner cannot run on this loop."""
    from quadhinf.design import TunableSS, hinfstruct, realp

    say = progress or (lambda msg: None)
    blk = linear_block(ctrl, max_change=specs.max_change)
    params = []
    for name, x0, lo, hi in zip(blk.names, blk.init, blk.lower, blk.upper, strict=True):
        span = max(hi - lo, 1e-12)
        lo_open, hi_open = lo - 1e-9 * span, hi + 1e-9 * span  # realp bounds are open
        params.append(realp(name, float(x0), lower=float(lo_open), upper=float(hi_open)))

    def entry(c0, ci):
        e = float(c0)
        terms = [(p, float(c)) for p, c in zip(params, ci, strict=True) if c != 0.0]
        if not terms:
            return e
        out = e
        for p, c in terms:
            out = out + c * p
        return out

    C = [[entry(blk.C0[0, j], [Ci[0, j] for Ci in blk.C]) for j in range(blk.A.shape[0])]]
    D = [[entry(blk.D0[0, j], [Di[0, j] for Di in blk.D]) for j in range(2)]]
    try:
        block = TunableSS(blk.A.tolist(), blk.B.tolist(), C, D, inputs=("r", "y"), dt=ctrl.dt, name=ctrl.firmware)
        design = hinfstruct(list(plants), block, Ws=Ws, Wu=Wu, W=W, n_starts=n_starts, max_iter=max_iter,
                            dt=ctrl.dt)
    except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        say(f"hinfstruct on the {ctrl.firmware} structure did not run: {exc}")
        return None
    say(f"hinfstruct: worst stacked norm {design.norm:.3f} over {len(plants)} airframe(s)")
    return _clip_params(ctrl, {k: float(v) for k, v in design.gains.items() if k in ctrl.tunable},
                        specs.max_change)
