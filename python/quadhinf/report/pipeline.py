"""The paper end to end, as one function: :func:`reproduce` returns a :class:`Results` object.

Per axis: embedded chirp flights -> delay and coupling check -> FRFs -> 15 fits per flight -> best model per flight
-> nominal model -> multiplicative uncertainty cover W -> weights Ws, Wu -> ``tune_a`` and H-inf synthesis ->
reduction to 6th order -> 1 kHz discretisation -> PID and mu-synthesis comparators (mu curves, disturbance and
noise test) -> Monte-Carlo on uncertain plants and on nonlinear flights -> controllers as JSON and C, and FMUs.

Beside this "identified" track, a "printed" track runs the same design on the paper's printed nominal model and
uncertainty weight, and evaluates the paper's published controllers, so every number of ``REFERENCE.md`` has a
counterpart computed here. Stages whose module is not in this build are reported as not available (see
:mod:`quadhinf.report.stages`); no stage ever substitutes a made-up result.
"""

from __future__ import annotations

import pathlib
import platform
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from quadhinf import analysis, datasets, design, fmu, ident, paper, runtime, sim
from quadhinf import uncertainty as unc
from quadhinf._lti import rational_part
from quadhinf.design.hinf import loop_stack
from quadhinf.report import loops
from quadhinf.report.describe import describe_third_order, fastest_uncancelled_pole
from quadhinf.report.serialize import dumps, model_to_dict, write_models
from quadhinf.report.stages import StageRecord, StageRunner
from quadhinf.report.table import build_table

#: Design specification of the paper (inputs of the method): settling time (s), overshoot (fraction), effort weight.
TS = 0.3
OVERSHOOT = 1e-6
WU = 0.05
#: Controller sample time (s): the paper's 1 kHz loop.
DT = 1e-3
#: Order the H-inf controller is reduced to (the paper: 8 -> 6).
REDUCED_ORDER = 6
#: Simulation test of the paper's section 4.2: step disturbance amplitude and uniform sensor-noise bound (rad).
DISTURBANCE = 0.1
NOISE = 0.02

AXES = ("pitch", "roll")


@dataclass
class Config:
    """What to run. ``mc_runs`` uncertain linear plants per controller, ``nl_flights`` nonlinear flights."""

    axes: tuple[str, ...] = AXES
    seed: int = 0
    out: pathlib.Path | None = None
    mc_runs: int = 1000
    nl_flights: int = 20
    horizon: float = 2.0
    uncertain_samples: int = 20
    omega: np.ndarray = field(default_factory=lambda: np.logspace(-1, 3, 300))
    fmu: bool = True
    printed_track: bool = True
    musyn: bool = True

    def as_dict(self) -> dict:
        return {
            "axes": list(self.axes), "seed": self.seed, "out": str(self.out) if self.out else None,
            "mc_runs": self.mc_runs, "nl_flights": self.nl_flights, "horizon_s": self.horizon,
            "uncertain_samples": self.uncertain_samples,
            "omega_rad_s": [float(self.omega[0]), float(self.omega[-1]), int(self.omega.size)],
            "fmu": self.fmu, "printed_track": self.printed_track, "musyn": self.musyn,
            "spec": {"ts_s": TS, "overshoot": OVERSHOOT, "Wu": WU, "dt_s": DT, "reduced_order": REDUCED_ORDER,
                     "disturbance": DISTURBANCE, "noise": NOISE},
        }


class Numbers(dict):
    """The scalars of a track or axis, by name. A name is written once: two stages writing the same name (a key
    collision between string-built names) is a bug, raised here instead of silently keeping the last value."""

    def __setitem__(self, key: str, value) -> None:
        if key in self:
            raise KeyError(f"report number {key!r} written twice (was {self[key]!r}, now {value!r})")
        super().__setitem__(key, value)

    def update(self, other=(), **kw) -> None:
        for k, v in dict(other, **kw).items():
            self[k] = v


@dataclass
class Track:
    """One design track of one axis: a plant ``G`` with its uncertainty weight ``W``, and everything designed on it.

    ``name`` is "identified" (from our flights) or "printed" (the paper's printed G and W). Controllers are
    python-control objects: ``K`` full order, ``K6`` reduced, ``Kd`` discrete at 1 kHz; ``loops`` holds nominal
    step responses by controller name (arrays t, y, u and their ``metrics``); ``numbers`` the scalars for the table.
    """

    name: str
    axis: str
    G: Any = None
    W: Any = None
    Ws: Any = None
    Ws_unit: Any = None
    a: float | None = None
    design: Any = None
    K: Any = None
    K6: Any = None
    Kd: Any = None
    pid: Any = None
    pid_d: Any = None
    pid_tuned: Any = None
    pid_tuned_d: Any = None
    mu_design: Any = None
    Kmu: Any = None
    Kmu_d: Any = None
    loops: dict = field(default_factory=dict)
    uncertain: list = field(default_factory=list)
    mu_curves: dict = field(default_factory=dict)
    disturbance: dict = field(default_factory=dict)
    mc: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    numbers: Numbers = field(default_factory=Numbers)
    #: Nominal step responses already simulated, by controller (see :func:`_loop_step`).
    step_cache: dict = field(default_factory=dict, repr=False)


def _loop_step(tr: Track, K, horizon: float = 2.0, dt: float = 1e-3) -> dict:
    """``loops.step(tr.G, K)``, simulated once per controller of the track (the reduction's choice and the step
    stage both need the full and reduced controllers' responses); a new dict each call, sharing the arrays."""
    key = (id(K), horizon, dt)
    hit = tr.step_cache.get(key)
    if hit is None or hit[0] is not K:  # the controller is kept in the entry, so its id cannot be reused
        hit = tr.step_cache[key] = (K, loops.step(tr.G, K, horizon=horizon, dt=dt))
    return dict(hit[1])


@dataclass
class AxisResult:
    """Identification results of one axis and its two design tracks."""

    axis: str
    flights: list | None = None
    checks: dict | None = None
    frfs: list | None = None
    fits: Any = None
    best: list | None = None
    best_rows: list | None = None
    nominal_index: int | None = None
    nominal: Any = None
    omega: np.ndarray | None = None
    profiles: np.ndarray | None = None
    identified: Track | None = None
    printed: Track | None = None
    nonlinear: Any = None
    artifacts: dict = field(default_factory=dict)
    numbers: Numbers = field(default_factory=Numbers)


@dataclass
class Results:
    """Everything :func:`reproduce` computed: per-axis results, the stage log, the run time (s)."""

    config: Config
    axes: dict[str, AxisResult]
    stages: list[StageRecord]
    seconds: float = 0.0
    files: dict = field(default_factory=dict)
    seconds_report: float = 0.0
    #: Drawing time (s) of each figure, by key (write_report fills it).
    figure_seconds: dict = field(default_factory=dict)
    #: Processes the pipeline ran in (``jobs``).
    jobs: int = 1
    cpu_seconds: float = 0.0

    def stage(self, key: str, axis: str | None = None, track: str | None = None) -> StageRecord | None:
        for r in self.stages:
            if r.key == key and (axis is None or r.axis == axis) and (track is None or r.track == track):
                return r
        return None

    def failed(self) -> list[StageRecord]:
        return [r for r in self.stages if r.status == "failed"]

    def to_dict(self) -> dict:
        """Every number as plain JSON-able data (no arrays of time series; those are in the figures)."""
        axes = {}
        for name, ar in self.axes.items():
            axes[name] = {
                "identification": ar.numbers,
                "tracks": {t.name: t.numbers for t in (ar.identified, ar.printed) if t is not None},
                "models": _models_dict(ar),
                "artifacts": {k: str(v) for k, v in ar.artifacts.items()},
            }
        return {
            "config": self.config.as_dict(),
            "seconds": round(self.seconds, 3),
            "seconds_report": round(self.seconds_report, 3),
            "figure_seconds": {k: round(v, 4) for k, v in self.figure_seconds.items()},
            "jobs": self.jobs,
            "cpu_seconds": round(self.cpu_seconds, 3),
            "environment": _environment(),
            "stages": [r.as_dict() for r in self.stages],
            "axes": axes,
            "table": [row.as_dict() for row in build_table(self)],
            "files": {k: str(v) for k, v in self.files.items()},
        }

    def write_json(self, path) -> pathlib.Path:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(dumps(self.to_dict()))
        return path


def _environment() -> dict:
    import os

    import quadhinf

    try:
        load = os.getloadavg()[0]  # other work on the machine inflates the wall times shown
    except (AttributeError, OSError):
        load = None
    return {"quadhinf": quadhinf.__version__, "python": platform.python_version(), "control": ct.__version__,
            "numpy": np.__version__, "machine": platform.machine(), "cpus": os.cpu_count(), "load_average": load}


def _models_dict(ar: AxisResult) -> dict:
    out: dict = {}
    if ar.nominal is not None:
        out["nominal"] = model_to_dict(ar.nominal, flight_index=ar.nominal_index)
    for tr in (ar.identified, ar.printed):
        if tr is None:
            continue
        d = {}
        for key in ("G", "W", "Ws", "K", "K6", "Kd", "pid", "Kmu"):
            m = getattr(tr, key)
            if m is not None:
                d[key] = model_to_dict(m)
        out[tr.name] = d
    return out


# --------------------------------------------------------------------------------------------------------------
# identification stages


def _flights(axis: str, seed: int) -> list:
    flights = datasets.paper_flights(axis, seed=seed)
    if not flights:
        raise RuntimeError(f"paper_flights({axis!r}) returned no flights")
    return list(flights)


def best_of(table) -> tuple[list, list]:
    """(rows, models) of the selected fit of every data item, by the paper's rule (the best fit percent per
    package, REFERENCE.md), which the reproduction follows; ``FitTable.best_rows()``'s default is the evidence
    rule."""
    rows = list(table.best_rows(criterion="fit"))
    return rows, [r["model"] for r in rows]


def _checks(flights: list, frfs: list | None) -> dict:
    """Input-output delay (phase excess over minimum-phase models) and cross-axis coupling per flight (the paper's
    checks before identification).

    The coupling needs the other axis' angle recorded during the flight (``meta["other_output"]``); the band
    of each flight's FRF, when known, saves the checks from estimating it again.
    """
    out: dict = {"delay_s": [], "delay_significant": [], "coupling": [], "coupling_gain": []}
    for k, e in enumerate(flights):
        band = frfs[k].band_hz if frfs else None
        d = ident.estimate_delay(e, fmax_hz=band[1]) if band else ident.estimate_delay(e)
        out["delay_s"].append(float(d.delay))
        out["delay_significant"].append(bool(d.significant))
        cross = (e.meta or {}).get("other_output")
        if cross is not None:
            kw = {"fmin_hz": band[0], "fmax_hz": band[1]} if band else {}
            c = ident.coupling_ratio(e, cross, **kw)
            out["coupling"].append(float(c.rms_ratio))
            if c.gain_ratio is not None:
                out["coupling_gain"].append(float(c.gain_ratio))
    if not out["coupling"]:
        out["coupling_note"] = "the flights carry no record of the other axis"
    return out


def _frfs(flights: list) -> list:
    return [ident.estimate_frf(e) for e in flights]


def _fits(ar: AxisResult):
    t0 = time.perf_counter()
    table = ident.fit_tf(ar.flights)
    ar.numbers["fit_seconds_per_fit"] = (time.perf_counter() - t0) / max(len(table.rows), 1)
    best_rows, best = best_of(table)
    if not best:
        raise RuntimeError("no acceptable (stable, minimum-phase) model among the fits")
    idx, nominal = ident.select_nominal(best)
    return table, best, best_rows, int(idx), nominal


def _identification_numbers(ar: AxisResult) -> dict:
    n: dict = {}
    if ar.flights is not None:
        n["n_flights"] = len(ar.flights)
        amp = [float(np.max(np.abs(e.reference)) * 180 / np.pi) for e in ar.flights]
        n["amplitude_deg_min"], n["amplitude_deg_max"] = min(amp), max(amp)
        band = [_reference_band_hz(e) for e in ar.flights]
        n["band_hz_low"] = float(np.median([b[0] for b in band]))
        n["band_hz_high"] = float(np.median([b[1] for b in band]))
    if ar.checks:
        n["delay_s_max"] = float(np.max(np.abs(ar.checks["delay_s"])))
        n["delay_significant_flights"] = int(sum(ar.checks["delay_significant"]))
        if ar.checks["coupling"]:
            n["coupling_max"] = float(np.max(ar.checks["coupling"]))
            n["coupling_median"] = float(np.median(ar.checks["coupling"]))
        if ar.checks["coupling_gain"]:
            n["coupling_gain_max"] = float(np.max(ar.checks["coupling_gain"]))
    if ar.fits is not None:
        rows = list(ar.fits.rows)
        per = Counter(int(r["index"]) for r in rows)
        n["fits_per_flight"] = int(max(per.values()))
        n["fits_total"] = len(rows)
        n["fits_failed"] = int(sum(1 for r in rows if r["model"] is None))
        n["fits_rhp_zero"] = int(sum(1 for r in rows if r["rhp_zeros"]))
        n["fits_unstable"] = int(sum(1 for r in rows if r["model"] is not None
                                     and not r["stable"]))
        structures = Counter((int(r["n_poles"]), int(r["n_zeros"]))
                             for r in ar.best_rows or [] if r is not None)
        if structures:
            (p, z), count = structures.most_common(1)[0]
            n["best_structure"] = f"{p} poles / {z} zeros"
            n["best_structure_share"] = count / sum(structures.values())
            n["best_structures"] = {f"{p}p{z}z": c for (p, z), c in sorted(structures.items())}
        fitp = [float(r["fit_percent"]) for r in ar.best_rows or [] if r is not None]
        if fitp:
            n["best_fit_percent_mean"], n["best_fit_percent_min"] = float(np.mean(fitp)), float(np.min(fitp))
        re = pole_real_parts(ar.fits)
        if re.size:
            in_bands = ((re >= -7) & (re <= -3)) | ((re >= -10) & (re <= -8))
            n["poles_3p0z_share_in_paper_bands"] = float(np.mean(in_bands))
            n["poles_3p0z_real_min"], n["poles_3p0z_real_max"] = float(re.min()), float(re.max())
    if ar.nominal is not None:
        n.update(describe_third_order(ar.nominal, prefix="nominal_"))
        n["nominal_index"] = ar.nominal_index
    return n


def _reference_band_hz(e) -> tuple[float, float]:
    """1st and 99th percentiles (Hz) of the reference's instantaneous frequency (phase of the analytic signal):
    for a chirp, the band it sweeps."""
    from scipy.signal import hilbert

    r = np.asarray(e.reference) - np.mean(e.reference)
    phase = np.unwrap(np.angle(hilbert(r)))
    f = np.gradient(phase, e.dt) / (2 * np.pi)
    edge = max(1, int(0.01 * f.size))  # the analytic signal is unreliable at the record's ends
    lo, hi = np.percentile(f[edge:-edge], [1, 99])
    return float(lo), float(hi)


def pole_real_parts(fits, n_poles: int = 3, n_zeros: int = 0) -> np.ndarray:
    """Real parts (rad/s) of the poles of every stable fit with the given structure (the paper's Fig. 2.6)."""
    out = []
    for r in fits.rows:
        m = r["model"]
        if (m is not None and int(r["n_poles"]) == n_poles and int(r["n_zeros"]) == n_zeros
                and r["stable"]):
            out.extend(np.real(ct.poles(m)).tolist())
    return np.asarray(out, dtype=float)


def _cover_grid(frfs: list | None, omega: np.ndarray) -> np.ndarray:
    """Grid (rad/s) for the cover: the band the chirps excited (union of the FRF bands), where the fitted
    models are measurements rather than extrapolations; ``omega`` when no FRF carries a band."""
    bands = [f.band for f in (frfs or [])]
    if not bands:
        return omega
    lo, hi = min(b[0] for b in bands), max(b[1] for b in bands)
    return np.logspace(np.log10(lo), np.log10(hi), 300)


def _uncertainty(ar: AxisResult, omega: np.ndarray):
    """Profiles on the report grid ``omega`` (figure), and W covering them over the excited band, with the
    cover's numbers computed on that band.

    The flight models are compared with their estimated delays and the nominal (``select_nominal``'s: a rational
    part, the plant the design takes): the cover then holds every flight's delay (the nominal's own included)."""
    prof = np.asarray(unc.profiles(ar.best, ar.nominal, omega), dtype=float)
    band = _cover_grid(ar.frfs, omega)
    W = unc.cover(ar.best, ar.nominal, order=2, omega=band)
    numbers = weight_numbers(W, band, np.asarray(unc.profiles(ar.best, ar.nominal, band), dtype=float))
    numbers["W_band_lo"], numbers["W_band_hi"] = float(band[0]), float(band[-1])
    return prof, W, numbers


def weight_numbers(W, omega: np.ndarray, profiles: np.ndarray | None = None, *, prefix: str = "W_") -> dict:
    mag = loops.magnitude(W, omega)
    out = {f"{prefix}dc": float(np.abs(ct.dcgain(W))), f"{prefix}at_10": float(loops.magnitude(W, [10.0])[0]),
           f"{prefix}at_100": float(loops.magnitude(W, [100.0])[0])}
    out[f"{prefix}crossover"] = _crossing(omega, mag, 1.0)
    if profiles is not None and profiles.size:
        env = profiles.max(axis=0)
        out[f"{prefix}min_margin"] = float(np.min(mag - env))  # >= 0 when W covers every profile
        out[f"{prefix}tightness_db"] = float(np.median(20 * np.log10(mag / np.maximum(env, 1e-300))))
    return out


def _crossing(omega, mag, level) -> float | None:
    above = mag >= level
    idx = np.flatnonzero(above[1:] != above[:-1])
    return float(omega[idx[0] + 1]) if idx.size else None


# --------------------------------------------------------------------------------------------------------------
# design stages (shared by both tracks)


def _weights(tr: Track) -> None:
    tr.Ws_unit = design.sensitivity_weight(ts=TS, overshoot=OVERSHOOT, a=1.0)
    z = ct.zeros(tr.Ws_unit)
    z = z[np.argsort(np.abs(z))][:2]  # the ideal loop's pair, s^2 + 2 zeta wn s + wn^2
    wn2, two_zeta_wn = float(np.real(np.prod(z))), float(-np.real(np.sum(z)))
    tr.numbers.update({"T_id_wn2": wn2, "T_id_2zeta_wn": two_zeta_wn, "T_id_wn": np.sqrt(wn2),
                       "T_id_zeta": two_zeta_wn / (2 * np.sqrt(wn2)),
                       "Ws_unit_dc": float(np.abs(ct.dcgain(tr.Ws_unit)))})


def _design_numbers(tr: Track, d, prefix: str = "") -> None:
    tr.numbers[f"{prefix}gamma"] = float(d.gamma)
    tr.numbers[f"{prefix}gamma_opt"] = None if d.gamma_opt is None else float(d.gamma_opt)
    tr.numbers[f"{prefix}K_order"] = int(ct.ss(d.controller).nstates)
    tr.numbers[f"{prefix}gamma_margin"] = float(d.gamma_margin)
    for k, v in d.peaks.items():
        tr.numbers[f"{prefix}peak_{k}"] = float(v)


def _synthesis(tr: Track) -> None:
    a, d = design.tune_a(tr.G, W=tr.W, Wu=WU, ts=TS, overshoot=OVERSHOOT, gamma_max=1.0)
    tr.numbers["a_tuned"] = float(a)
    _design_numbers(tr, d, prefix="tuned_")
    if tr.name == "printed":
        # the paper's own choice of a, to compare gamma and the controller's roots with the printed ones
        a = paper.A_GAIN[tr.axis]
        Ws = design.sensitivity_weight(ts=TS, overshoot=OVERSHOOT, a=a)
        t0 = time.perf_counter()
        d = design.mixsyn(tr.G, Ws=Ws, Wu=WU, W=tr.W)
        tr.numbers["mixsyn_seconds"] = time.perf_counter() - t0
    tr.a = float(a)
    tr.Ws = design.sensitivity_weight(ts=TS, overshoot=OVERSHOOT, a=tr.a)
    tr.design = d
    tr.K = ct.ss(d.controller)
    tr.numbers["a"] = tr.a
    _design_numbers(tr, d)
    tr.numbers["K_poles"] = [[float(p.real), float(p.imag)] for p in ct.poles(tr.K)]
    tr.numbers["K_zeros"] = [[float(p.real), float(p.imag)] for p in ct.zeros(tr.K)]
    tr.numbers["K_fastest_pole"] = fastest_uncancelled_pole(tr.K)
    tr.numbers["closed_loop_stable"] = loops.stable(tr.G, tr.K)


def _printed_ws(tr: Track) -> None:
    """Eq. 3.18 exactly as printed (low-frequency gain lost): its gamma and what the controller does."""
    Ws = paper.sensitivity_weight_printed(paper.A_GAIN[tr.axis])
    d = design.mixsyn(tr.G, Ws=Ws, Wu=WU, W=tr.W)
    tr.extra["printed_ws_design"] = d
    tr.numbers["printed_ws_gamma_opt"] = float(d.gamma_opt)
    tr.numbers["printed_ws_W0T0"] = float(np.abs(ct.dcgain(tr.W)) * np.abs(ct.dcgain(loops.closed_loop(
        tr.G, ct.ss(d.controller))[0])))
    # the loop creeps towards 1 through a pole near the weight's 0.001 rad/s: error at the paper's 2 s horizon,
    # settling on a horizon long enough to see it
    resp = loops.step(tr.G, ct.ss(d.controller), horizon=30.0, dt=5e-3)
    m = loops.metrics(resp)
    tr.numbers["printed_ws_error_at_2s"] = float(abs(1 - np.interp(2.0, resp["t"], resp["y"])))
    tr.numbers["printed_ws_settling_time"] = m.get("settling_time")


def _published(tr: Track, omega: np.ndarray) -> None:
    """The paper's published 8th- and 6th-order controllers and its PID on the printed nominal model."""
    Ws = paper.sensitivity_weight_corrected(paper.A_GAIN[tr.axis])
    for key, K in (("published8", paper.hinf_controller(tr.axis)), ("published6", paper.reduced_controller(tr.axis))):
        K = ct.ss(K)
        resp = loops.step(tr.G, K)
        m = resp["metrics"] = loops.metrics(resp)
        tr.extra[f"{key}_loop"] = resp
        pk = loops.weighted_peaks(tr.G, K, Ws=Ws, Wu=WU, W=tr.W, omega=omega)
        for mk, mv in m.items():
            tr.numbers[f"{key}_{mk}"] = mv
        tr.numbers[f"{key}_norm"] = pk["total"]
        tr.numbers[f"{key}_max_WT"] = pk["WT"]
        tr.numbers[f"{key}_max_WsS"] = pk["WsS"]
        tr.numbers[f"{key}_max_WuU"] = pk["WuU"]


def _reduce(tr: Track) -> None:
    if tr.name == "printed":  # plain balanced truncation: it reproduces the paper's printed reduced controller
        tr.K6 = ct.ss(design.reduce(tr.K, REDUCED_ORDER))
        tr.numbers["K6_method"] = "balanced truncation"
    else:
        # Plain truncation can lose the slow end of the loop (it doubled the settling on our roll model); keep
        # whichever of plain and DC-matched truncation holds the nominal settling time nearest the full order.
        full = loops.metrics(_loop_step(tr, tr.K))["settling_time"]
        cands = {m: ct.ss(design.reduce(tr.K, REDUCED_ORDER, match_dc=m == "DC-matched balanced truncation"))
                 for m in ("balanced truncation", "DC-matched balanced truncation")}
        gap = {m: abs(loops.metrics(_loop_step(tr, k))["settling_time"] - full) for m, k in cands.items()}
        tr.numbers["K6_method"] = min(gap, key=gap.get)
        tr.K6 = cands[tr.numbers["K6_method"]]
    tr.Kd = design.discretize(tr.K6, dt=DT)
    tr.numbers["K6_order"] = int(tr.K6.nstates)
    tr.numbers["Kd_dt"] = float(tr.Kd.dt)
    tr.numbers["K6_poles"] = [[float(p.real), float(p.imag)] for p in ct.poles(tr.K6)]
    tr.numbers["K6_zeros"] = [[float(p.real), float(p.imag)] for p in ct.zeros(tr.K6)]
    tr.numbers["Kd_stable_loop"] = loops.stable(tr.G, tr.Kd)


def _runtime_speed(tr: Track, n: int = 200_000) -> None:
    """Time of one step of the compiled 1 kHz controller, from a whole-array ``run`` (s per step)."""
    ctrl = runtime.Controller(tr.Kd)
    r = np.ones(n)
    y = np.zeros(n)
    ctrl.run(r[:1000], y[:1000])  # warm-up
    ctrl.reset()
    t0 = time.perf_counter()
    ctrl.run(r, y)
    tr.numbers["runtime_step_s"] = (time.perf_counter() - t0) / n


def _pid(tr: Track) -> None:
    kp, ki, kd = paper.PID_GAINS[tr.axis]  # the paper's comparison PID (section 4.2): an input of the comparison
    tr.pid = design.pid(kp, ki, kd, n=100.0)
    tr.pid_d = design.discretize(tr.pid, dt=DT)


#: Peak |T| bound of the structured PID: the stacked norm alone trades overshoot for a lower norm (12.9 % on the
#: paper's pitch problem), so the tuned PID is held to the paper's overshoot class by bounding |T|.
PID_MAX_T = 1.03


def _structured_pid(tr: Track) -> None:
    """The paper's PID structure tuned by design.hinfstruct against the same stacked norm as the H-inf design
    (||[Ws S; Wu K S; W T]||inf), from the paper's gains, with peak |T| <= PID_MAX_T."""
    kp, ki, kd = paper.PID_GAINS[tr.axis]
    d = design.hinfstruct(tr.G, "pid", Ws=tr.Ws, Wu=WU, W=tr.W, x0={"kp": kp, "ki": ki, "kd": kd}, n_starts=4,
                          seed=0, constraints={"max_complementary": PID_MAX_T})
    tr.extra["pid_tuned_design"] = d
    tr.pid_tuned = ct.ss(d.controller)
    tr.pid_tuned_d = design.discretize(tr.pid_tuned, dt=DT)
    tr.numbers["pid_tuned_norm"] = float(d.norm)
    for name, value in d.gains.items():
        tr.numbers[f"pid_tuned_{name}"] = float(value)
    tr.numbers["pid_paper_norm"] = float(loops.weighted_peaks(tr.G, tr.pid, Ws=tr.Ws, Wu=WU, W=tr.W,
                                                              omega=np.logspace(-1, 3, 50))["total"])


def _worst_nominal_performance(models: list, K, Ws) -> float:
    """max over models of ||[Ws S; Wu K S]||inf (no uncertainty term: the models are the spread)."""
    return max(float(loops.hinf(loop_stack(G, K, Ws, WU, 0.0)[0:2, 0])) for G in models)


def _campaign_pid(ar: AxisResult, tr: Track) -> None:
    """A PID tuned on every flight's model at once (the spread itself as the uncertainty) against one tuned on the
    nominal model with the cover W, both judged by the worst performance over the flight models."""
    kp, ki, kd = paper.PID_GAINS[tr.axis]
    nominal = design.hinfstruct(tr.G, "pid", Ws=tr.Ws, Wu=WU, W=tr.W, x0={"kp": kp, "ki": ki, "kd": kd},
                                n_starts=4, seed=0)
    # the nominal design's gains start the campaign search, so it can only do better on the campaign's objective
    # the flight models' rational parts: their delays (about 1 ms on the embedded campaign, 0.02 rad of phase at
    # the loops' crossover) are what the nominal design's cover W holds
    flights = [rational_part(g) for g in ar.best]
    campaign = design.hinfstruct(flights, "pid", Ws=tr.Ws, Wu=WU, x0=dict(nominal.gains), n_starts=4, seed=0)
    tr.extra["pid_campaign_design"] = campaign
    tr.numbers["pid_campaign_worst"] = _worst_nominal_performance(flights, ct.ss(campaign.controller), tr.Ws)
    tr.numbers["pid_nominal_worst"] = _worst_nominal_performance(flights, ct.ss(nominal.controller), tr.Ws)
    tr.numbers["pid_campaign_models"] = len(ar.best)


def _step_responses(tr: Track, horizon: float, omega: np.ndarray) -> None:
    """Nominal step responses and weighted-loop peaks of every controller that exists on this track."""
    candidates = {"hinf": tr.K, "hinf6": tr.K6, "hinf_1khz": tr.Kd, "pid": tr.pid, "pid_tuned": tr.pid_tuned,
                  "mu": tr.Kmu}
    for name, K in candidates.items():
        if K is None:
            continue
        resp = _loop_step(tr, K, horizon=horizon)
        resp["metrics"] = loops.metrics(resp)
        tr.loops[name] = resp
        for mk, mv in resp["metrics"].items():
            tr.numbers[f"{name}_{mk}"] = mv
        if not loops.is_discrete(K) and tr.Ws is not None:
            pk = loops.weighted_peaks(tr.G, K, Ws=tr.Ws, Wu=WU, W=tr.W, omega=omega)
            for pkk, pkv in pk.items():
                tr.numbers[f"{name}_peak_{pkk}"] = pkv


def _musyn(tr: Track) -> None:
    d = design.musyn(tr.G, Ws=tr.Ws, Wu=WU, W=tr.W)
    tr.mu_design = d
    tr.Kmu = ct.ss(d.controller)
    tr.Kmu_d = design.discretize(tr.Kmu, dt=DT)
    tr.numbers["mu_K_order"] = int(tr.Kmu.nstates)
    tr.numbers["mu_iterations"] = len(d.history)


def _largest_rp_gain(tr: Track) -> None:
    """The paper's section 4.2 question turned around: with its weights no controller reaches RP mu < 1, so the
    largest performance gain ``a`` for which D-K iteration does (bisection on a, design.largest_rp_gain)."""
    a, d = design.largest_rp_gain(tr.G, W=tr.W, Wu=WU, ts=TS, overshoot=OVERSHOOT, a_hi=tr.a, tol=0.02,
                                  max_iter=3, omega=np.logspace(-3, 4, 200))
    tr.extra["mu_rp_design"] = d
    tr.numbers["rp_design_a"] = float(a)
    tr.numbers["rp_design_rp_peak"] = float(d.mu["rp_peak"])


def _mu_curves(tr: Track, omega: np.ndarray) -> None:
    for name, K in (("hinf", tr.K), ("pid", tr.pid), ("pid_tuned", tr.pid_tuned), ("mu", tr.Kmu)):
        if K is None:
            continue
        r = analysis.mu(tr.G, tr.W, K, Ws=tr.Ws, Wu=WU, omega=omega)
        rs, rp = np.asarray(r["robust_stability"], float), np.asarray(r["robust_performance"], float)
        tr.mu_curves[name] = {"omega": omega, "rs": rs, "rp": rp}
        tr.numbers[f"{name}_rs_peak"] = float(rs.max())
        tr.numbers[f"{name}_rs_peak_omega"] = float(omega[int(np.argmax(rs))])
        tr.numbers[f"{name}_rp_peak"] = float(rp.max())


def _discrete_controllers(tr: Track) -> dict:
    return {k: v for k, v in (("hinf", tr.Kd), ("pid", tr.pid_d), ("pid_tuned", tr.pid_tuned_d), ("mu", tr.Kmu_d))
            if v is not None}


def _disturbance_test(tr: Track, seed: int, horizon: float) -> None:
    """Fig. 4.2: one uncertain plant (same Delta for every controller), step disturbance and sensor noise."""
    for name, Kd in _discrete_controllers(tr).items():
        r = sim.monte_carlo(tr.G, tr.W, Kd, n=1, horizon=horizon, dt=DT, disturbance=DISTURBANCE, noise=NOISE,
                            seed=seed, keep=1)
        trace = dict(r.traces[0])
        tr.disturbance[name] = trace
        tr.numbers[f"dist_{name}_overshoot"] = float(np.asarray(r.overshoot)[0])
        tr.numbers[f"dist_{name}_settling_time"] = float(np.asarray(r.settling_time)[0])


def _uncertain_samples(tr: Track, n: int, seed: int, horizon: float) -> None:
    """Figs. 3.3/3.5: step responses and control effort of uncertain plants, no disturbance or noise."""
    r = sim.monte_carlo(tr.G, tr.W, tr.Kd, n=n, horizon=horizon, dt=DT, disturbance=0.0, noise=0.0, seed=seed,
                        keep=n)
    tr.uncertain = [dict(x) for x in r.traces]
    tr.numbers["uncertain_samples_all_stable"] = bool(np.all(np.asarray(r.stable)))


def _monte_carlo(tr: Track, n: int, seed: int, horizon: float) -> None:
    for name, Kd in _discrete_controllers(tr).items():
        t0 = time.perf_counter()
        r = sim.monte_carlo(tr.G, tr.W, Kd, n=n, horizon=horizon, dt=DT, disturbance=DISTURBANCE, noise=NOISE,
                            seed=seed)
        secs = time.perf_counter() - t0
        tr.mc[name] = r
        tr.numbers.update(mc_numbers(r, f"mc_{name}_"))
        tr.numbers[f"mc_{name}_runs_per_s"] = n / secs if secs > 0 else None


def mc_numbers(r, prefix: str) -> dict:
    """Stable share and overshoot / settling distributions of a MonteCarloResult (stable runs; a run that did not
    settle in its window counts in ``settled_share`` and is left out of the settling percentiles)."""
    st = np.asarray(r.stable, dtype=bool)
    out = {f"{prefix}n": int(st.size), f"{prefix}stable_share": float(st.mean())}
    ov, ts = np.asarray(r.overshoot, float)[st], np.asarray(r.settling_time, float)[st]
    ov, fin = ov[np.isfinite(ov)], ts[np.isfinite(ts)]
    if ov.size:
        out[f"{prefix}overshoot_median"] = float(np.median(ov))
        out[f"{prefix}overshoot_p95"] = float(np.percentile(ov, 95))
    if st.any():
        out[f"{prefix}settled_share"] = float(fin.size / st.sum())
    if fin.size:
        out[f"{prefix}settling_median"] = float(np.median(fin))
        out[f"{prefix}settling_p95"] = float(np.percentile(fin, 95))
    dp = np.asarray(r.disturbance_peak, float)[st]
    dp = dp[np.isfinite(dp)]
    if dp.size:
        out[f"{prefix}disturbance_peak_median"] = float(np.median(dp))
    return out


def _nonlinear(tr: Track, n: int, seed: int) -> Any:
    """The 1 kHz controller in cascade with the nonlinear attitude simulator (inner PD loop inside), randomised
    airframes; the simulator's own scenario (a 0.1 rad step, scaled disturbance and noise), metrics per step."""
    r = sim.monte_carlo_nonlinear(tr.Kd, axis=tr.axis, n=n, seed=seed, keep=min(n, 20))
    tr.numbers.update(mc_numbers(r, "nl_"))
    return r


# --------------------------------------------------------------------------------------------------------------
# artifacts


def _export_controllers(ar: AxisResult, tr: Track, out: pathlib.Path) -> dict:
    files = {}
    models = {k: v for k, v in (("full", tr.K), ("reduced", tr.K6), ("discrete", tr.Kd), ("G", tr.G), ("W", tr.W),
                                ("Ws", tr.Ws), ("pid", tr.pid), ("mu", tr.Kmu)) if v is not None}
    path = out / "controllers" / f"{ar.axis}_{tr.name}_hinf.json"
    write_models(path, models, axis=ar.axis, track=tr.name, a=tr.a, gamma=tr.numbers.get("gamma"),
                 gamma_opt=tr.numbers.get("gamma_opt"), wu=WU, dt=DT,
                 note="u = K (r - y); 'discrete' is the 1 kHz controller; G, W are the plant and its uncertainty")
    files[f"{tr.name}_controller_json"] = path
    return files


def _export_c(ar: AxisResult, tr: Track, out: pathlib.Path) -> dict:
    ctrl = runtime.Controller(tr.Kd)
    base = out / "c" / f"{ar.axis}_{tr.name}_hinf"
    base.parent.mkdir(parents=True, exist_ok=True)
    written = ctrl.to_c(base, precision="f32")
    if isinstance(written, (list, tuple)):
        return {f"{tr.name}_c_{i}": pathlib.Path(p) for i, p in enumerate(written)}
    return {f"{tr.name}_c": pathlib.Path(written) if written is not None else base}


def _export_fmus(ar: AxisResult, tr: Track, out: pathlib.Path) -> dict:
    d = out / "fmu"
    d.mkdir(parents=True, exist_ok=True)
    kc = fmu.export_controller(tr.Kd, d / f"{ar.axis}_hinf_controller.fmu", name=f"{ar.axis}_hinf")
    gp = fmu.export_plant(tr.G, d / f"{ar.axis}_plant.fmu", dt=DT, name=f"{ar.axis}_plant")
    return {"controller_fmu": pathlib.Path(kc), "plant_fmu": pathlib.Path(gp)}


# --------------------------------------------------------------------------------------------------------------


def _run_track(run: StageRunner, ar: AxisResult, tr: Track, cfg: Config) -> None:
    ax, nm = ar.axis, tr.name
    kw = {"axis": ax, "track": nm}
    om = cfg.omega
    run.run("weights", lambda: _weights(tr), **kw)
    run.run("synthesis", lambda: _synthesis(tr), requires={"plant": tr.G, "uncertainty weight": tr.W}, **kw)
    if nm == "printed":
        run.run("printed_ws", lambda: _printed_ws(tr), **kw)
        run.run("published", lambda: _published(tr, om), **kw)
    run.run("reduce", lambda: _reduce(tr), requires={"H-inf controller": tr.K}, **kw)
    if nm == "identified":
        run.run("runtime_speed", lambda: _runtime_speed(tr), requires={"1 kHz controller": tr.Kd}, **kw)
    run.run("pid", lambda: _pid(tr), **kw)
    run.run("hinfstruct", lambda: _structured_pid(tr), requires={"plant": tr.G, "Ws": tr.Ws, "W": tr.W}, **kw)
    if nm == "identified":
        run.run("campaign_pid", lambda: _campaign_pid(ar, tr), requires={"flight models": ar.best, "Ws": tr.Ws},
                **kw)
    if cfg.musyn:
        run.run("musyn", lambda: _musyn(tr), requires={"plant": tr.G, "W": tr.W, "Ws": tr.Ws}, **kw)
        if nm == "printed":
            run.run("largest_rp_gain", lambda: _largest_rp_gain(tr), requires={"a": tr.a}, **kw)
    run.run("step", lambda: _step_responses(tr, cfg.horizon, om), requires={"plant": tr.G}, **kw)
    run.run("mu", lambda: _mu_curves(tr, om), requires={"H-inf controller": tr.K, "Ws": tr.Ws}, **kw)
    run.run("disturbance", lambda: _disturbance_test(tr, cfg.seed, cfg.horizon),
            requires={"1 kHz controller": tr.Kd}, **kw)
    run.run("uncertain", lambda: _uncertain_samples(tr, cfg.uncertain_samples, cfg.seed, cfg.horizon),
            requires={"1 kHz controller": tr.Kd}, **kw)
    if cfg.mc_runs > 0:
        run.run("monte_carlo", lambda: _monte_carlo(tr, cfg.mc_runs, cfg.seed, cfg.horizon),
                requires={"1 kHz controller": tr.Kd}, **kw)


def _identified_part(run: StageRunner, cfg: Config, ax: str) -> AxisResult:
    """Identification of axis ``ax`` and the design track on the identified model."""
    ar = AxisResult(axis=ax, omega=cfg.omega)
    kw = {"axis": ax, "track": "identified"}
    ar.flights = run.run("flights", lambda: _flights(ax, cfg.seed), axis=ax)
    ar.frfs = run.run("frf", lambda: _frfs(ar.flights), axis=ax, requires={"flights": ar.flights})
    ar.checks = run.run("checks", lambda: _checks(ar.flights, ar.frfs), axis=ax, requires={"flights": ar.flights})
    fit = run.run("fits", lambda: _fits(ar), axis=ax, requires={"flights": ar.flights})
    if fit is not None:
        ar.fits, ar.best, ar.best_rows, ar.nominal_index, ar.nominal = fit
    unc = run.run("uncertainty", lambda: _uncertainty(ar, cfg.omega), axis=ax, requires={"nominal model": ar.nominal})
    ar.identified = Track("identified", ax, G=ar.nominal)
    if unc is not None:
        ar.profiles, ar.identified.W, w_numbers = unc
        ar.numbers.update(w_numbers)
    ar.numbers.update(_identification_numbers(ar))
    _run_track(run, ar, ar.identified, cfg)
    tr = ar.identified
    if cfg.nl_flights > 0:
        ar.nonlinear = run.run("nonlinear", lambda: _nonlinear(tr, cfg.nl_flights, cfg.seed),
                               requires={"1 kHz controller": tr.Kd}, **kw)
    return ar


def _printed_part(run: StageRunner, cfg: Config, ax: str) -> Track:
    """The design track on the paper's printed model and weight of axis ``ax`` (needs no identification)."""
    tr = Track("printed", ax, G=paper.nominal_model(ax), W=paper.uncertainty_weight(ax))
    tr.numbers.update(describe_third_order(tr.G, prefix="nominal_"))
    tr.numbers.update(weight_numbers(tr.W, cfg.omega))
    _run_track(run, AxisResult(axis=ax, omega=cfg.omega), tr, cfg)
    return tr


#: The independent parts of one axis.
PARTS = {"identified": _identified_part, "printed": _printed_part}


def run_part(cfg: Config, axis: str, part: str, *, verbose: bool = True, stream=None, elapsed: float = 0.0):
    """One independent part of the pipeline (``part`` "identified" or "printed" of ``axis``), in this process or
    a worker's: ``(AxisResult or Track, stage records)``. Progress lines are timed from ``elapsed`` seconds before
    now (the caller's start)."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {sorted(PARTS)}, got {part!r}")
    run = StageRunner(verbose=verbose, stream=stream, t_start=time.perf_counter() - elapsed)
    return PARTS[part](run, cfg, axis), run.records


def _exports(run: StageRunner, cfg: Config, ar: AxisResult) -> None:
    ax = ar.axis
    for t in (ar.identified, ar.printed):
        if t is None:
            continue
        files = run.run("export_json", lambda t=t: _export_controllers(ar, t, cfg.out), axis=ax, track=t.name,
                        requires={"H-inf controller": t.K})
        ar.artifacts.update(files or {})
    files = run.run("export_c", lambda: _export_c(ar, ar.identified, cfg.out), axis=ax, track="identified",
                    requires={"1 kHz controller": ar.identified.Kd})
    ar.artifacts.update(files or {})
    if cfg.fmu:
        files = run.run("export_fmu", lambda: _export_fmus(ar, ar.identified, cfg.out), axis=ax, track="identified",
                        requires={"1 kHz controller": ar.identified.Kd})
        ar.artifacts.update(files or {})


def reproduce(
    axis: str = "both",
    *,
    seed: int = 0,
    out=None,
    mc_runs: int = 1000,
    nl_flights: int = 20,
    fmu: bool = True,
    printed_track: bool = True,
    musyn: bool = True,
    verbose: bool = True,
    stream=None,
    jobs: int | None = None,
) -> Results:
    """Run the paper's pipeline on the embedded flights of ``axis`` ("roll", "pitch" or "both").

    ``out`` (a directory) receives the controllers (JSON, C) and FMUs; without it nothing is written.
    ``mc_runs`` uncertain plants per controller in the linear Monte-Carlo, ``nl_flights`` nonlinear flights.
    Progress lines with timings go to ``stream`` (stderr) when ``verbose``. ``jobs`` processes share the
    independent parts (each axis' identified and printed tracks; default 2 when the machine has a CPU to spare,
    :func:`quadhinf.report.parallel.default_jobs`); the results are the same for any ``jobs``.
    """
    from quadhinf.report import parallel

    cfg = make_config(axis, seed=seed, out=out, mc_runs=mc_runs, nl_flights=nl_flights, fmu=fmu,
                      printed_track=printed_track, musyn=musyn)
    n_jobs = parallel.check_jobs(jobs)
    run = StageRunner(verbose=verbose, stream=stream)
    results = Results(config=cfg, axes={}, stages=run.records)
    # one axis' parts before the next axis': its two tracks then run side by side, and the identification fits
    # (which already use every core) of the two axes do not meet
    parts = [(ax, p) for ax in cfg.axes for p in ("identified", "printed") if p == "identified" or cfg.printed_track]
    pool = parallel.workers(min(n_jobs, len(parts)) - 1)
    results.jobs = 1 + len(pool)
    cpu_before = [w.cpu_seconds if w.ready else 0.0 for w in pool]  # a fresh worker's start-up counts too

    def forward(line: str) -> None:
        print(line, file=run.stream or sys.stderr, flush=True)

    def here(item):
        return run_part(cfg, *item, verbose=verbose, stream=stream, elapsed=run.total_seconds())

    def there(worker, item):
        return worker.call("quadhinf.report.pipeline:run_part", cfg, *item, verbose=verbose,
                           elapsed=run.total_seconds(), on_log=forward if verbose else None)

    def worker_failed(item, exc) -> None:
        run.log(f"{' '.join(item)}: the worker process could not run it ({str(exc).splitlines()[0]}); "
                "running it here")

    done = parallel.run_queue(parts, here, there, pool, on_worker_error=worker_failed)
    for ax in cfg.axes:
        ar, records = done[(ax, "identified")]
        run.records.extend(records)
        if cfg.printed_track:
            ar.printed, records = done[(ax, "printed")]
            run.records.extend(records)
        results.axes[ax] = ar
        if cfg.out is not None:
            _exports(run, cfg, ar)
    results.seconds = run.total_seconds()
    workers_cpu = sum(w.cpu_seconds - c for w, c in zip(pool, cpu_before, strict=True))
    results.cpu_seconds = run.total_cpu_seconds() + workers_cpu
    return results


def make_config(axis: str = "both", **kw) -> Config:
    """Validate the user-facing options into a :class:`Config` (``ValueError``/``TypeError`` naming the option)."""
    if not isinstance(axis, str):
        raise TypeError(f"axis must be 'roll', 'pitch' or 'both', got {type(axis).__name__}")
    a = axis.strip().lower()
    if a not in ("roll", "pitch", "both"):
        raise ValueError(f"axis must be 'roll', 'pitch' or 'both', got {axis!r}")
    axes = AXES if a == "both" else (a,)
    seed = kw.pop("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    for name in ("mc_runs", "nl_flights"):
        v = kw.get(name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
            raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
    out = kw.pop("out", None)
    if out is not None:
        out = pathlib.Path(out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"out must be a directory, but {out} is a file")
    return Config(axes=axes, seed=int(seed), out=out, **kw)
