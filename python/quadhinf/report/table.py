"""The comparison table: every number of REFERENCE.md, the paper's value, ours, and the difference.

Rows are computed from a :class:`~quadhinf.report.pipeline.Results`; a row whose number was not computed says
which stage did not run and why. The paper's values are reference data (``quadhinf.paper`` and the recomputed values
of ``REFERENCE.md``); they are only ever displayed and subtracted, never used to produce "ours".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from quadhinf import paper
from quadhinf.report.describe import describe_third_order, fastest_uncancelled_pole

RECOMPUTED, PRINTED, SPEED = paper.RECOMPUTED, paper.PRINTED, paper.SPEED


@dataclass
class Row:
    """One line of the table. ``paper`` and ``ours`` are numbers or short texts; ``note`` says why ours is missing."""

    section: str
    quantity: str
    axis: str
    paper: Any
    ours: Any
    unit: str = ""
    note: str = ""
    source: str = ""
    compare: str = "diff"  # "diff": ours - paper and relative; "ratio": paper / ours (speed); "text": same/differs

    @property
    def difference(self) -> str:
        if self.ours is None or self.paper is None:
            return ""
        claim = _claim(self.paper)
        if claim is not None and not isinstance(self.ours, str):
            op, bound = claim
            ok = {"<": float(self.ours) < bound, "<=": float(self.ours) <= bound, ">": float(self.ours) > bound,
                  ">=": float(self.ours) >= bound}[op]
            return "holds" if ok else "does not hold"
        if isinstance(self.paper, str) != isinstance(self.ours, str):
            return ""  # a description ("negligible") against a number: nothing to subtract
        if self.compare == "text" or isinstance(self.paper, str):
            return "same" if str(self.paper).strip().lower() == str(self.ours).strip().lower() else "differs"
        p, o = self.paper, self.ours
        if isinstance(p, complex) or isinstance(o, complex):
            d = abs(complex(o) - complex(p))
            return f"|d| {_fmt(d)} ({100 * d / abs(complex(p)):.2g} %)" if p else f"|d| {_fmt(d)}"
        p, o = float(p), float(o)
        if not (math.isfinite(p) and math.isfinite(o)):
            return ""
        if self.compare == "ratio":
            if o <= 0:
                return ""
            return f"{p / o:.3g}x faster" if p >= o else f"{o / p:.3g}x slower"
        d = o - p
        r = 100 * d / abs(p) if p != 0 else None
        rel = "" if r is None else (f" ({r:+.0f} %)" if abs(r) >= 100 else f" ({r:+.2g} %)")
        return f"{'+' if d >= 0 else ''}{_fmt(d)}{rel}"

    @property
    def relative(self) -> float | None:
        """(ours - paper) / |paper| for numeric rows, None otherwise."""
        try:
            p, o = complex(self.paper), complex(self.ours)
        except (TypeError, ValueError):
            return None
        if self.compare != "diff" or p == 0:
            return None
        return abs(o - p) / abs(p)

    def as_dict(self) -> dict:
        def enc(v):
            if isinstance(v, complex):
                return [v.real, v.imag]
            return v

        return {"section": self.section, "quantity": self.quantity, "axis": self.axis, "paper": enc(self.paper),
                "ours": enc(self.ours), "unit": self.unit, "difference": self.difference, "note": self.note,
                "source": self.source}


def _claim(paper_value):
    """('<', 1.0) for a paper value written as an inequality such as '< 1' or '>= 0 (negligible)', else None."""
    if not isinstance(paper_value, str):
        return None
    import re

    m = re.match(r"\s*(<=|>=|<|>)\s*([-+0-9.eE]+)", paper_value)
    return (m.group(1), float(m.group(2))) if m else None


def _fmt(v) -> str:
    if isinstance(v, complex):
        return f"{_fmt(v.real)}{'+' if v.imag >= 0 else '-'}{_fmt(abs(v.imag))}j"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return str(v)
        if v == 0:
            return "0"
        a = abs(v)
        if a >= 1e5 or a < 1e-3:
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(v)


def fmt(v) -> str:
    """Display form of a table value (numbers to 4 significant digits, complex as a+bj)."""
    return "" if v is None else _fmt(v)


class _Ctx:
    """Looks values up in the results and explains a missing one by the stage that did not produce it."""

    def __init__(self, results):
        self.r = results

    def axis(self, ax):
        return self.r.axes.get(ax)

    def num(self, ax: str, track: str | None, key: str):
        ar = self.axis(ax)
        if ar is None:
            return None
        tr = None if track is None else {"identified": ar.identified, "printed": ar.printed}[track]
        if track is not None and tr is None:
            return None
        return (ar.numbers if tr is None else tr.numbers).get(key)

    def why(self, ax: str, track: str | None, stages: tuple[str, ...]) -> str:
        for key in stages:
            rec = self.r.stage(key, ax, track) or self.r.stage(key, ax)
            if rec is None:
                return f"stage {key} not run"
            if rec.status != "ok":
                return f"stage {key} {rec.status}: {rec.note}"
        return "not computed"


def _roots_below(sys, limit: float = 5000.0) -> tuple[list[complex], list[complex]]:
    """Poles and zeros with |root| < limit (rad/s), upper-half-plane member of each complex pair."""
    def keep(v):
        v = np.asarray(v, dtype=complex)
        v = v[(np.abs(v) < limit) & (v.imag >= -1e-9)]
        return sorted((complex(x.real, abs(x.imag)) for x in v), key=lambda z: -abs(z))

    return keep(ct.poles(sys)), keep(ct.zeros(sys))


def _match_roots(paper_roots: list[complex], ours: list | None) -> list[complex | None]:
    """Nearest of our roots to each paper root (greedy, each of ours used once)."""
    if not ours:
        return [None] * len(paper_roots)
    pool = [complex(r[0], abs(r[1])) for r in ours]
    out = []
    for p in paper_roots:
        if not pool:
            out.append(None)
            continue
        i = int(np.argmin([abs(q - p) for q in pool]))
        out.append(pool.pop(i))
    return out


def build_table(results) -> list[Row]:
    """All rows for the axes in ``results`` (see the module docstring)."""
    c = _Ctx(results)
    rows: list[Row] = []

    def add(section, quantity, ax, paper_value, track, key, stages, unit="", compare="diff", scale=1.0,
            source=None, transform: Callable | None = None):
        v = c.num(ax, track, key)
        if v is not None and transform is not None:
            v = transform(v)
        elif v is not None and isinstance(v, (int, float)) and not isinstance(v, bool) and scale != 1.0:
            v = v * scale
        note = "" if v is not None else c.why(ax, track, stages)
        if isinstance(v, float) and math.isinf(v) and "settling" in key:
            note = "did not settle within the measurement window"
        rows.append(Row(section, quantity, ax, paper_value, v, unit, note,
                        source or {"identified": "our flights", "printed": "paper's printed model",
                                   None: "our flights"}[track], compare))

    for ax in results.axes:
        S = "Set-up"
        add(S, "flights (chirp data packages)", ax, paper.N_FLIGHTS[ax], None, "n_flights", ("flights",))
        lo, hi = paper.chirp_band_hz()
        add(S, "chirp band, low end (1st percentile of instantaneous frequency)", ax, lo, None, "band_hz_low",
            ("flights",), "Hz")
        add(S, "chirp band, high end (99th percentile of instantaneous frequency)", ax, hi, None, "band_hz_high",
            ("flights",), "Hz")
        alo, ahi = paper.chirp_amplitude_deg()
        add(S, "chirp amplitude, smallest flight", ax, alo, None, "amplitude_deg_min", ("flights",), "deg")
        add(S, "chirp amplitude, largest flight", ax, ahi, None, "amplitude_deg_max", ("flights",), "deg")

        S = "Identification"
        add(S, "input-output delay (largest over flights)", ax, "negligible", None, "delay_s_max", ("checks",), "s")
        add(S, "flights with a significant delay (phase lag >= 0.1 rad in band)", ax, "< 1 (negligible)", None,
            "delay_significant_flights", ("checks",))
        add(S, "cross-axis coupling: RMS other axis / RMS excited axis (largest, noise included)", ax, "negligible",
            None, "coupling_max", ("checks",))
        add(S, "cross-axis coupling: gain |H_cross / H_on| over the band (largest median)", ax,
            "< 0.1 (negligible)", None, "coupling_gain_max", ("checks",))
        add(S, "transfer functions fitted per flight", ax, 15, None, "fits_per_flight", ("fits",))
        add(S, "best structure (most frequent)", ax, "3 poles / 0 zeros", None, "best_structure", ("fits",),
            compare="text")
        add(S, "share of best models with that structure", ax, "> 50 (most)", None, "best_structure_share",
            ("fits",), "%", transform=lambda v: 100 * v)
        add(S, "fit percent of the best models (mean)", ax, None, None, "best_fit_percent_mean", ("fits",), "%")
        add(S, "3-pole fits: real parts in [-7,-3] or [-10,-8]", ax, "> 50 (mostly)" if ax == "pitch" else None, None,
            "poles_3p0z_share_in_paper_bands", ("fits",), "%", transform=lambda v: 100 * v)
        Gp = describe_third_order(paper.nominal_model(ax))
        for key, label, unit in (("dc_gain", "nominal model DC gain", ""), ("real_pole", "nominal real pole", "rad/s"),
                                 ("wn", "nominal complex pair, natural frequency", "rad/s"),
                                 ("zeta", "nominal complex pair, damping", "")):
            add(S, label, ax, Gp[key], None, f"nominal_{key}", ("fits",), unit)
        Wp = paper.uncertainty_weight(ax)
        for key, label, w in (("W_dc", "|W(j0)| uncertainty at DC", 0.0), ("W_at_10", "|W(j10)|", 10.0),
                              ("W_at_100", "|W(j100)|", 100.0)):
            add(S, label, ax, _mag(Wp, w), None, key, ("uncertainty",))
        add(S, "W covers every profile over the excited band (min |W| - profile)", ax, ">= 0", None,
            "W_min_margin", ("uncertainty",))

        S = "Design on our identified model"
        add(S, "performance gain a (tune_a)", ax, paper.A_GAIN[ax], "identified", "a_tuned", ("synthesis",))
        add(S, "gamma_opt at that a", ax, paper.GAMMA_OPT[ax], "identified", "gamma_opt", ("synthesis",))
        add(S, "gamma of the built controller (margin above optimum)", ax, None, "identified", "gamma",
            ("synthesis",))
        add(S, "max |W T|", ax, PRINTED["max_WT"].get(ax), "identified", "hinf_peak_WT", ("synthesis", "step"))
        add(S, "H-inf controller order", ax, PRINTED["K_order"], "identified", "K_order", ("synthesis",))
        add(S, "reduced controller order", ax, PRINTED["K6_order"], "identified", "K6_order", ("reduce",))
        add(S, "controller rate", ax, PRINTED["rate_hz"], "identified", "Kd_dt", ("reduce",), "Hz",
            transform=lambda v: 1.0 / v)
        for name, label in (("hinf", "H-inf (8th order)"), ("hinf6", "H-inf reduced (6th)"),
                            ("hinf_1khz", "H-inf 1 kHz discrete")):
            add(S, f"{label}: nominal step overshoot", ax, None, "identified", f"{name}_overshoot", ("step",), "%")
            add(S, f"{label}: nominal 2 % settling time", ax, None, "identified", f"{name}_settling_time",
                ("step",), "s")

        S = "Simulation test (disturbance 0.1, noise 0.02) on an uncertain identified plant"
        add(S, "H-inf overshoot", ax, PRINTED["hinf_overshoot_sim"][ax], "identified", "dist_hinf_overshoot",
            ("disturbance",), "%")
        add(S, "H-inf settling time", ax, PRINTED["hinf_settling_sim"], "identified", "dist_hinf_settling_time",
            ("disturbance",), "s")
        for name, label in (("pid", "PID"), ("mu", "mu-synthesis")):
            made = ("musyn",) if name == "mu" else ()
            add(S, f"{label} overshoot", ax, PRINTED["comparator_overshoot_sim"], "identified",
                f"dist_{name}_overshoot", (*made, "disturbance"), "%")
            add(S, f"{label} settling time", ax, PRINTED["comparator_settling_sim"], "identified",
                f"dist_{name}_settling_time", (*made, "disturbance"), "s")
        S = "Robust stability and performance (mu) on our identified model"
        for name, label in (("hinf", "H-inf"), ("pid", "PID"), ("mu", "mu-synthesis")):
            made = ("musyn",) if name == "mu" else ()
            add(S, f"{label}: peak RS mu", ax, "< 1", "identified", f"{name}_rs_peak", (*made, "mu"))
            add(S, f"{label}: peak RP mu", ax, "< 1" if name == "mu" else "> 1", "identified", f"{name}_rp_peak",
                (*made, "mu"))
        add(S, "PID: frequency of the RS peak", ax, 20.0, "identified", "pid_rs_peak_omega", ("mu",), "rad/s")

        S = "Monte-Carlo on uncertain identified plants (with disturbance and noise)"
        for name, label in (("hinf", "H-inf"), ("pid", "PID"), ("mu", "mu-synthesis")):
            made = ("musyn", "monte_carlo") if name == "mu" else ("monte_carlo",)
            add(S, f"{label}: stable share", ax, None, "identified", f"mc_{name}_stable_share", made,
                "%", transform=lambda v: 100 * v)
            add(S, f"{label}: median overshoot", ax, None, "identified", f"mc_{name}_overshoot_median", made, "%")
            add(S, f"{label}: 95th percentile overshoot", ax, None, "identified", f"mc_{name}_overshoot_p95", made,
                "%")
            add(S, f"{label}: median settling time", ax, None, "identified", f"mc_{name}_settling_median", made,
                "s")
        add(S, "nonlinear flights: stable share", ax, None, "identified", "nl_stable_share", ("nonlinear",), "%",
            transform=lambda v: 100 * v)
        add(S, "nonlinear flights: median overshoot", ax, None, "identified", "nl_overshoot_median",
            ("nonlinear",), "%")
        add(S, "nonlinear flights: median settling time", ax, None, "identified", "nl_settling_median",
            ("nonlinear",), "s")

        if results.config.printed_track:
            S = "Printed-model design (paper's G and W, recomputed)"
            add(S, "ideal loop: omega_n^2 (T_id numerator)", ax, PRINTED["T_id_wn2"], "printed", "T_id_wn2",
                ("weights",), "rad^2/s^2")
            add(S, "ideal loop: 2 zeta omega_n", ax, PRINTED["T_id_2zeta_wn"], "printed", "T_id_2zeta_wn",
                ("weights",), "rad/s")
            add(S, "ideal loop: zeta", ax, RECOMPUTED["T_id_zeta"], "printed", "T_id_zeta", ("weights",))
            add(S, "ideal loop: omega_n", ax, RECOMPUTED["T_id_wn"], "printed", "T_id_wn", ("weights",), "rad/s")
            add(S, "gamma_opt at the paper's a (Ws with gain restored)", ax, RECOMPUTED["gamma_corrected"][ax],
                "printed", "gamma_opt", ("synthesis",))
            add(S, "gamma_opt as printed in the paper", ax, paper.GAMMA_OPT[ax], "printed", "gamma_opt",
                ("synthesis",))
            add(S, "largest a with gamma <= 1 (tune_a)", ax, paper.A_GAIN[ax], "printed", "a_tuned", ("synthesis",))
            add(S, "Ws exactly as printed: gamma_opt", ax, RECOMPUTED["gamma_printed_ws"][ax], "printed",
                "printed_ws_gamma_opt", ("printed_ws",))
            add(S, "Ws exactly as printed: |W(0) T(0)|", ax, RECOMPUTED["W0T0_printed_ws"].get(ax), "printed",
                "printed_ws_W0T0", ("printed_ws",))
            add(S, "Ws exactly as printed: step error left at t = 2 s (REFERENCE: 'steady-state error')", ax,
                _pct(RECOMPUTED["printed_ws_sse"].get(ax)), "printed", "printed_ws_error_at_2s", ("printed_ws",), "%",
                transform=lambda v: 100 * v)
            add(S, "Ws exactly as printed: 2 % settling time (30 s horizon)", ax,
                RECOMPUTED["printed_ws_settling"].get(ax), "printed", "printed_ws_settling_time", ("printed_ws",), "s")
            _root_rows(rows, c, ax)
            add(S, "fastest controller pole not cancelled by a zero", ax,
                fastest_uncancelled_pole(paper.hinf_controller(ax)), "printed", "K_fastest_pole", ("synthesis",),
                "rad/s")
            add(S, "our H-inf on the printed model: overshoot", ax, RECOMPUTED["published8_overshoot"][ax],
                "printed", "hinf_overshoot", ("step",), "%")
            add(S, "our H-inf on the printed model: settling time", ax, RECOMPUTED["published8_settling"][ax],
                "printed", "hinf_settling_time", ("step",), "s")
            add(S, "our reduced H-inf: overshoot", ax, RECOMPUTED["published6_overshoot"][ax], "printed",
                "hinf6_overshoot", ("step",), "%")
            if results.config.musyn:
                add(S, "largest a for which mu-synthesis reaches RP mu < 1 (paper: none at its a)", ax, None,
                    "printed", "rp_design_a", ("largest_rp_gain",))
                add(S, "RP mu peak of that mu-synthesis design", ax, "< 1", "printed", "rp_design_rp_peak",
                    ("largest_rp_gain",))
            S = "The paper's published controllers on its printed model (recomputed)"
            add(S, "8th order: ||[WsS; WuU; WT]||inf (paper: its gamma_opt)", ax, paper.GAMMA_OPT[ax], "printed",
                "published8_norm", ("published",))
            add(S, "8th order: max |Wu U| (REFERENCE.md labels this value as the stacked norm)", ax,
                RECOMPUTED["published8_norm"][ax], "printed", "published8_max_WuU", ("published",))
            add(S, "8th order: overshoot", ax, RECOMPUTED["published8_overshoot"][ax], "printed",
                "published8_overshoot", ("published",), "%")
            add(S, "8th order: 2 % settling time", ax, RECOMPUTED["published8_settling"][ax], "printed",
                "published8_settling_time", ("published",), "s")
            add(S, "8th order: max |W T|", ax, RECOMPUTED["published8_max_WT"][ax], "printed", "published8_max_WT",
                ("published",))
            add(S, "6th order: overshoot", ax, RECOMPUTED["published6_overshoot"][ax], "printed",
                "published6_overshoot", ("published",), "%")
            add(S, "6th order: 2 % settling time", ax, RECOMPUTED["published6_settling"][ax], "printed",
                "published6_settling_time", ("published",), "s")
            add(S, "PID: overshoot", ax, RECOMPUTED["pid_overshoot"][ax], "printed", "pid_overshoot", ("pid", "step"),
                "%")
            add(S, "PID: 2 % settling time", ax, RECOMPUTED["pid_settling"][ax], "printed", "pid_settling_time",
                ("pid", "step"), "s")
            add(S, "PID: max |W T|", ax, RECOMPUTED["pid_max_WT"].get(ax), "printed", "pid_peak_WT", ("pid", "step"))
            add(S, "PID: frequency of max |W T|", ax, RECOMPUTED["pid_max_WT_omega"].get(ax), "printed",
                "pid_peak_WT_peak_omega", ("pid", "step"), "rad/s")

        S = "Structured H-inf PID (design.hinfstruct): the paper's PID structure tuned on the same stacked norm"
        for track, src in (("printed", "paper's printed model"), ("identified", "our flights")):
            if track == "printed" and not results.config.printed_track:
                continue
            made = ("hinfstruct",)
            add(S, "||[WsS; WuU; WT]||inf, paper's PID gains", ax, None, track, "pid_paper_norm", made,
                source=src)
            add(S, "||[WsS; WuU; WT]||inf, tuned PID (peak |T| <= 1.03)", ax, None, track,
                "pid_tuned_norm", made, source=src)
            for g in ("kp", "ki", "kd"):
                add(S, f"tuned PID {g}", ax, None, track, f"pid_tuned_{g}", made, source=src)
            add(S, "tuned PID: nominal overshoot", ax, PRINTED["comparator_overshoot_sim"], track,
                "pid_tuned_overshoot", (*made, "step"), "%", source=src)
            add(S, "tuned PID: nominal 2 % settling time", ax, RECOMPUTED["pid_settling"][ax], track,
                "pid_tuned_settling_time", (*made, "step"), "s", source=src)
            add(S, "tuned PID: max |W T|", ax, None, track, "pid_tuned_peak_WT", (*made, "step"), source=src)
            add(S, "tuned PID: peak RP mu", ax, None, track, "pid_tuned_rp_peak", (*made, "mu"), source=src)
            if track == "identified" and results.config.mc_runs > 0:
                add(S, "tuned PID: Monte-Carlo stable share", ax, None, track, "mc_pid_tuned_stable_share",
                    (*made, "monte_carlo"), "%", transform=lambda v: 100 * v, source=src)
        add(S, "PID tuned on every flight model at once: worst ||[WsS; WuU]||inf over the flights", ax, None,
            "identified", "pid_campaign_worst", ("campaign_pid",))
        add(S, "PID tuned on the nominal model with the cover: worst ||[WsS; WuU]||inf over the flights", ax,
            None, "identified", "pid_nominal_worst", ("campaign_pid",))

    # speed, measured in this run (first axis that has it)
    S = "Speed in this run vs what a user would pick instead (REFERENCE.md)"
    first = next(iter(results.axes), None)
    if first is not None:
        add(S, "Monte-Carlo closed-loop run, 2 s at 1 kHz (vs python-control forced_response)", first,
            SPEED["forced_response_run_s"], "identified", "mc_hinf_runs_per_s", ("monte_carlo",), "s/run",
            compare="ratio", transform=lambda v: 1.0 / v if v else None)
        add(S, "controller step (vs numpy state-space loop)", first, SPEED["numpy_step_s"], "identified",
            "runtime_step_s", ("runtime_speed",), "s/step", compare="ratio")
        add(S, "transfer-function fit incl. FRF and fit percent (vs scikit-rf VectorFitting)", first,
            SPEED["vectorfitting_fit_s"], None, "fit_seconds_per_fit", ("fits",), "s/fit", compare="ratio")
        add(S, "one H-inf synthesis, mixsyn at a given a (vs slycot hinfsyn)", first, SPEED["hinfsyn_s"], "printed",
            "mixsyn_seconds", ("synthesis",), "s", compare="ratio")
    return rows


def _pct(v):
    return None if v is None else 100 * v


def _mag(sys, w: float) -> float:
    return float(np.abs(ct.dcgain(sys))) if w == 0 else float(np.abs(ct.frequency_response(sys, [w]).complex[0]))


def _root_rows(rows: list[Row], c: _Ctx, ax: str) -> None:
    """The printed 8th-order controller's poles and zeros below 5000 rad/s against ours on the printed model."""
    S = "Printed-model design (paper's G and W, recomputed)"
    pp, pz = _roots_below(paper.hinf_controller(ax))
    for kind, proots, key in (("pole", pp, "K_poles"), ("zero", pz, "K_zeros")):
        ours_all = c.num(ax, "printed", key)
        ours = [r for r in ours_all if abs(complex(*r)) < 5000.0] if ours_all else None
        for p, o in zip(proots, _match_roots(proots, ours), strict=True):
            rows.append(Row(S, f"controller {kind} at s = {_fmt(p)}", ax, p, o, "rad/s",
                            "" if o is not None else c.why(ax, "printed", ("synthesis",)), "paper's printed model"))
