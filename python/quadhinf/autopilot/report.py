"""The retune's outputs: the parameter file, ``results.json`` and a report page with figures."""

from __future__ import annotations

import html
import json
import math
import pathlib

import numpy as np

from quadhinf.autopilot import paramfile
from quadhinf.autopilot.replay import Replay
from quadhinf.autopilot.tune import TuneResult, step_response


def _num(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, float, np.floating, np.integer)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _num(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_num(x) for x in v]
    return v


def results(replay: Replay, tuned: TuneResult | None, *, log: str, axis: str, written: str | None) -> dict:
    """The ``results.json`` content: ``replay_fit_percent``, ``robust_stability`` (the new gains'), the old and
    new gains (firmware names), the margins, mu peaks and the replay's findings."""
    old = replay.controller
    out = {
        "log": log, "axis": axis, "firmware": old.firmware, "version": old.version,
        "loop_rate_hz": old.loop_rate_hz,
        "replay_fit_percent": replay.fit_percent,
        "replay_validation_fit_percent": replay.validation_fit_percent,
        "replay_angle_fit_percent": replay.angle_fit_percent,
        "replay_controller_correlation": replay.controller_correlation,
        "replay_plant_source": replay.chosen,
        "replay_verdict": replay.verdict(),
        "old_gains": old.tuned_values(),
        "old_gains_si": old.gains,
        "new_gains": None, "new_gains_si": None,
        "robust_stability": False,
        "parameter_file": written,
    }
    if tuned is not None:
        out["robust_stability"] = bool(tuned.accepted and tuned.checks.get("new", {}).get("robust_stability"))
        out["tune_accepted"] = tuned.accepted
        out["tune_reason"] = tuned.reason
        out["tune_method"] = tuned.method
        if tuned.new_params:
            out["new_gains"] = tuned.new.tuned_values()
            out["new_gains_si"] = tuned.new.gains
        for k in ("old", "new"):
            ch = tuned.checks.get(k)
            if ch:
                out[f"{k}_checks"] = {key: ch[key] for key in ("rs_peak", "rp_peak", "performance", "margins",
                                                               "metrics", "monte_carlo", "nonlinear") if key in ch}
        if "angle" in tuned.checks:
            out["angle_checks"] = tuned.checks["angle"]
        out["uncertainty_plants"] = len(tuned.plants)
    return _num(out)


def write_params(path, tuned: TuneResult, *, log: str) -> pathlib.Path:
    """The new gains in the firmware's own format, with a comment naming the log and the checks passed."""
    if not tuned.accepted or not tuned.new_params:
        raise ValueError("refusing to write gains that did not pass robust stability: " + (tuned.reason or "?"))
    ch = tuned.checks["new"]
    worst = min(ch["margins"], key=lambda m: m["gain_margin_db"])
    comment = (f"quadhinf tune of {log} ({tuned.old.axis})\n"
               f"robust stability mu peak {ch['rs_peak']:.3f} < 1; worst disk margins {worst['gain_margin_db']:.1f} "
               f"dB, {worst['phase_margin_deg']:.1f} deg over {len(tuned.plants)} identified airframes")
    return paramfile.write(path, tuned.old.firmware, tuned.new_params, comment=comment)


def figures(replay: Replay, tuned: TuneResult | None, out: pathlib.Path) -> list[pathlib.Path]:
    """replay.png (logged vs predicted rate), steps.png (setpoint and disturbance steps, old vs new)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(replay.t, np.degrees(replay.measured), lw=0.8, label="logged rate")
    ax.plot(replay.t, np.degrees(replay.predicted), lw=0.8, label=f"replayed ({replay.fit_percent:.1f} % fit)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rate (deg/s)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    paths.append(out / "replay.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    if tuned is not None and tuned.new_params:
        G = tuned.plants[0]
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.2))
        for label, c in (("old", tuned.old), ("new", tuned.new)):
            t, y, _ = step_response(c, G, horizon=1.0)
            axs[0].plot(t, y, label=label)
            t, y, _ = step_response(c, G, horizon=1.0, disturbance=True)
            axs[1].plot(t, y, label=label)
        axs[0].set_title("rate setpoint step")
        axs[1].set_title("torque disturbance step")
        for a in axs:
            a.set_xlabel("t (s)")
            a.legend()
        axs[0].set_ylabel("rate per unit setpoint")
        axs[1].set_ylabel("rate (rad/s) per unit command")
        fig.tight_layout()
        paths.append(out / "steps.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def _fmt(v, spec: str) -> str:
    """A number of results.json as text (``-`` where it is missing or was not finite)."""
    return "-" if v is None else format(v, spec)


def report_html(res: dict, figs: list[pathlib.Path]) -> str:
    """A one-page HTML report of ``results`` with the figures."""
    e = html.escape
    rows = ""
    new = res.get("new_gains") or {}
    for k, v in (res.get("old_gains") or {}).items():
        n = new.get(k)
        rows += f"<tr><td>{e(k)}</td><td>{v:.6g}</td><td>{'' if n is None else f'{n:.6g}'}</td></tr>"
    checks = ""
    for k in ("old", "new"):
        ch = res.get(f"{k}_checks")
        if not ch:
            continue
        m = ch.get("metrics", {})
        worst = min(ch.get("margins", []), key=lambda x: x.get("gain_margin_db") or 0.0, default={})
        mc = ch.get("monte_carlo", {}) or {}
        nl = (ch.get("nonlinear") or {}).get("step") or {}
        checks += (f"<tr><td>{k}</td><td>{_fmt(ch.get('rs_peak'), '.3f')}</td>"
                   f"<td>{_fmt(worst.get('gain_margin_db'), '.1f')} dB / {_fmt(worst.get('phase_margin_deg'), '.1f')}"
                   f" deg</td><td>{_fmt(m.get('overshoot'), '.1f')} %</td><td>{_fmt(m.get('settling_time'), '.3f')} s"
                   f"</td><td>{_fmt(m.get('disturbance_peak'), '.3g')}</td>"
                   f"<td>{mc.get('stable_fraction', '')}</td><td>{_fmt(nl.get('overshoot'), '.1f')} % / "
                   f"{_fmt(nl.get('settling_time'), '.3f')} s</td></tr>")
    imgs = "".join(f'<p><img src="{e(p.name)}"></p>' for p in figs)
    verdict = e(res.get("replay_verdict", ""))
    reason = e(res.get("tune_reason") or "")
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>quadhinf tune</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}td,th{{padding:2px 10px;text-align:right}}</style>
</head><body><h1>quadhinf tune: {e(res['firmware'])} {e(res['axis'])}</h1>
<p>log {e(res['log'])}, {e(str(res.get('version')))}, loop {res['loop_rate_hz']:.0f} Hz</p>
<h2>Replay</h2><p>{verdict}</p>
<h2>Gains</h2><table><tr><th>parameter</th><th>old</th><th>new</th></tr>{rows}</table>
<p>robust stability of the new gains: <b>{res['robust_stability']}</b> {reason}</p>
<h2>Checks</h2><table><tr><th></th><th>mu (RS) peak</th><th>worst disk margins</th><th>overshoot</th>
<th>settling</th><th>disturbance peak</th><th>Monte-Carlo stable</th><th>nonlinear sim: overshoot / settling</th>
</tr>{checks}</table>
{imgs}</body></html>"""


def write_outputs(out, replay: Replay, tuned: TuneResult | None, *, log: str, axis: str) -> dict:
    """Write the parameter file (only for accepted gains), results.json, figures and report.html into ``out``."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = None
    if tuned is not None and tuned.accepted and tuned.new_params:
        fw = tuned.old.firmware
        p = write_params(out / f"tuned_{axis}{paramfile.SUFFIX[fw]}", tuned, log=log)
        written = p.name
    res = results(replay, tuned, log=log, axis=axis, written=written)
    (out / "results.json").write_text(json.dumps(res, indent=2))
    figs = figures(replay, tuned, out)
    (out / "report.html").write_text(report_html(res, figs))
    return res
