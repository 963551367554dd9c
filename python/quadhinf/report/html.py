"""One self-contained HTML page: a short narrative, the table against the paper, the figures (base64 PNG), stage log.

Nothing is fetched when the page is opened: styles are inline and figures are ``data:image/png;base64`` URIs.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import pathlib

from quadhinf.report.table import Row, build_table, fmt

_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0 auto; max-width: 1180px;
       padding: 1em 2em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
h3 { margin-bottom: 0.3em; }
.meta { color: #666; font-size: 0.9em; }
table { border-collapse: collapse; width: 100%; font-size: 0.86em; margin: 0.5em 0 1em 0; }
th, td { border: 1px solid #ddd; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f0f3f7; } td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.sec td { background: #e8eef6; font-weight: bold; }
td.note { color: #a33; font-size: 0.92em; } .ok { color: #1a7f37; } .warn { color: #b35900; } .bad { color: #c00; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; } .missing { padding: 1em; background: #fff6e5; border: 1px solid #f0c36d; }
code { background: #f4f4f4; padding: 0 3px; }
"""


def _e(x) -> str:
    return html.escape(str(x))


def _status_class(status: str) -> str:
    return {"ok": "ok", "skipped": "warn"}.get(status, "bad")


def _g(d: dict, key: str, fmt: str = ".3g") -> str:
    v = d.get(key)
    return "n/a" if v is None else format(v, fmt)


def _narrative(results, rows: list[Row]) -> str:
    """A few paragraphs stating what was computed, built from the numbers (nothing here is pre-written)."""
    parts = []
    n_ok = sum(r.status == "ok" for r in results.stages)
    parts.append(
        f"<p>This page re-runs the paper <i>System Identification and H-inf-based Control of Quadrotor Attitude</i> "
        f"end to end on quadhinf's embedded chirp campaign (flights of the nonlinear simulator, seed "
        f"{results.config.seed}): delay and coupling checks, 15 fits per flight, the nominal model and a 2nd-order "
        f"multiplicative uncertainty cover, the H-inf mixed-sensitivity design with the paper's weights and "
        f"<code>tune_a</code>, reduction to 6th order and 1 kHz discretisation, the PID and mu-synthesis comparators, "
        f"and Monte-Carlo runs on uncertain plants and on nonlinear flights. Beside it the same design code runs on "
        f"the paper's <b>printed</b> model and weight, so each printed number is checked directly. "
        f"{n_ok} of {len(results.stages)} stages ran, in {results.seconds:.1f} s "
        f"({results.cpu_seconds:.1f} s of CPU time).</p>")
    for ax, ar in results.axes.items():
        p = ar.printed
        if p is not None and p.numbers.get("gamma_opt") is not None:
            roots = [r.relative for r in rows if r.axis == ax and r.quantity.startswith("controller ")
                     and r.relative is not None]
            worst = f"; its poles and zeros below 5000 rad/s are within {100 * max(roots):.2g} % of the printed " \
                    "controller's" if roots else ""
            parts.append(
                f"<p><b>{ax.capitalize()}, printed model:</b> at the paper's a = {_paper_a(ax)} our gamma_opt is "
                f"{_g(p.numbers, 'gamma_opt', '.4f')} (paper {results_paper_gamma(ax)}){worst}. Our controller gives "
                f"{_g(p.numbers, 'hinf_overshoot', '.2f')} % overshoot and {_g(p.numbers, 'hinf_settling_time')} s "
                f"settling (the published one {_g(p.numbers, 'published8_overshoot', '.2f')} % and "
                f"{_g(p.numbers, 'published8_settling_time')} s); the paper's PID gives "
                f"{_g(p.numbers, 'pid_overshoot', '.3g')} % and {_g(p.numbers, 'pid_settling_time')} s.</p>")
        tr, n = ar.identified, ar.numbers
        if tr is None or ar.nominal is None:
            continue
        bits = [f"the nominal model has DC gain {_g(n, 'nominal_dc_gain')}, a real pole at "
                f"-{_g(n, 'nominal_real_pole')} and a complex pair at {_g(n, 'nominal_wn')} rad/s "
                f"(damping {_g(n, 'nominal_zeta', '.2f')}); {_g(n, 'best_structure', 's')} fits best in "
                f"{100 * n.get('best_structure_share', float('nan')):.0f} % of the flights"]
        if tr.W is not None:
            bits.append(f"the uncertainty cover has |W(j10)| = {_g(n, 'W_at_10')} against the paper's "
                        f"{_paper_w10(ax):.3g}")
        if tr.a is not None:
            bits.append(f"tune_a gives a = {tr.a:.3g} (paper {_paper_a(ax)}), gamma_opt = "
                        f"{_g(tr.numbers, 'gamma_opt', '.4f')}, max |WT| = {_g(tr.numbers, 'hinf_peak_WT')}")
        m = tr.loops.get("hinf_1khz", {}).get("metrics")
        if m:
            bits.append(f"the 1 kHz 6th-order controller gives {m.get('overshoot', float('nan')):.2g} % overshoot and "
                        f"{m.get('settling_time', float('nan')):.3g} s settling on the nominal model")
        if tr.numbers.get("mc_hinf_stable_share") is not None:
            bits.append(f"{100 * tr.numbers['mc_hinf_stable_share']:.1f} % of {tr.numbers.get('mc_hinf_n')} "
                        f"uncertain plants stay stable (median overshoot {_g(tr.numbers, 'mc_hinf_overshoot_median')} "
                        f"% against the PID's {_g(tr.numbers, 'mc_pid_overshoot_median')} %)")
        if tr.numbers.get("nl_stable_share") is not None:
            bits.append(f"{100 * tr.numbers['nl_stable_share']:.0f} % of {tr.numbers.get('nl_n')} nonlinear flights "
                        "stay stable")
        parts.append(f"<p><b>{ax.capitalize()}, our flights:</b> " + "; ".join(bits) + ".</p>")
    pr = [ar.printed for ar in results.axes.values() if ar.printed is not None]
    if any(p.numbers.get("printed_ws_gamma_opt") is not None for p in pr):
        parts.append(
            "<p><b>A correction to the paper:</b> eq. 3.18 as printed divides the low-frequency gain of a/S_id by "
            "1000 (the inserted pole at 1000 rad/s). With it, gamma_opt drops to "
            + ", ".join(f"{p.numbers['printed_ws_gamma_opt']:.4g} ({p.axis}, step error "
                        f"{100 * p.numbers.get('printed_ws_error_at_2s', float('nan')):.0f} % left at 2 s)"
                        for p in pr if p.numbers.get("printed_ws_gamma_opt") is not None)
            + ": the controller is useless. Our weight keeps |Ws| = a/|S_id| at low frequency, which reproduces "
              "the paper's gamma and controller roots.</p>")
    failing = [r for r in rows if r.difference == "does not hold"]
    if failing:
        parts.append("<p><b>Where our results do not bear out a claim of the paper:</b> "
                     + "; ".join(f"{_e(r.quantity)} ({r.axis}): {_e(fmt(r.ours))} {_e(r.unit)}, paper "
                                 f"{_e(fmt(r.paper))}" for r in failing) + ".</p>")
    missing = [r for r in results.stages if r.status != "ok"]
    if missing:
        parts.append(f"<p class='warn'><b>{len(missing)} stage(s) did not produce results</b> (see the stage log at "
                     "the end); their rows and figures say so instead of showing numbers.</p>")
    return "\n".join(parts)


def results_paper_gamma(ax: str) -> str:
    from quadhinf import paper

    return f"{paper.GAMMA_OPT[ax]:.4f}"


def _paper_w10(ax: str) -> float:
    import control as ct
    import numpy as np

    from quadhinf import paper

    return float(np.abs(ct.frequency_response(paper.uncertainty_weight(ax), [10.0]).complex[0]))


def _paper_a(ax: str) -> str:
    from quadhinf import paper

    return f"{paper.A_GAIN[ax]:.2f}"


def _table_html(rows: list[Row]) -> str:
    out = ["<table><tr><th>quantity</th><th>axis</th><th>paper</th><th>ours</th><th>unit</th><th>difference</th>"
           "<th>source / note</th></tr>"]
    section = None
    for r in rows:
        if r.section != section:
            section = r.section
            out.append(f"<tr class='sec'><td colspan='7'>{_e(section)}</td></tr>")
        note = f"<td class='note'>{_e(r.note)}</td>" if r.note else f"<td>{_e(r.source)}</td>"
        out.append(f"<tr><td>{_e(r.quantity)}</td><td>{_e(r.axis)}</td><td class='num'>{_e(fmt(r.paper))}</td>"
                   f"<td class='num'>{_e(fmt(r.ours))}</td><td>{_e(r.unit)}</td>"
                   f"<td class='num'>{_e(r.difference)}</td>{note}</tr>")
    out.append("</table>")
    return "\n".join(out)


def _stages_html(results) -> str:
    out = ["<table><tr><th>axis</th><th>track</th><th>stage</th><th>status</th><th>wall s</th><th>cpu s</th>"
           "<th>note</th></tr>"]
    for r in results.stages:
        out.append(f"<tr><td>{_e(r.axis or '')}</td><td>{_e(r.track or '')}</td><td>{_e(r.key)}</td>"
                   f"<td class='{_status_class(r.status)}'>{_e(r.status)}</td><td class='num'>{r.seconds:.2f}</td>"
                   f"<td class='num'>{r.cpu_seconds:.2f}</td><td>{_e(r.note)}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def figure_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def render(results, figures: dict, *, files: dict | None = None) -> str:
    """The report page as a string; ``figures`` maps FIGURES keys to PNG bytes (or the exception that stopped one)."""
    from quadhinf.report.figures import FIGURES

    rows = build_table(results)
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    env = results.to_dict()["environment"]
    load = env.get("load_average")
    body = ["<h1>quadhinf reproduce: H-inf control of quadrotor attitude, end to end</h1>",
            f"<p class='meta'>{_e(now)} · axes {_e(', '.join(results.axes))} · seed {results.config.seed} · "
            f"{results.config.mc_runs} Monte-Carlo runs per controller · run time {results.seconds:.1f} s · quadhinf "
            f"{_e(env['quadhinf'])}, python-control {_e(env['control'])}"
            + (f" · machine load average {load:.1f} on {env.get('cpus')} CPUs" if load is not None else "")
            + "</p>",
            "<h2>Summary</h2>", _narrative(results, rows),
            "<h2>Figures</h2>"]
    for spec in FIGURES:
        item = figures.get(spec.key)
        body.append(f"<h3 id='fig-{spec.key}'>{_e(spec.title)} <span class='meta'>({_e(spec.paper_ref)})</span></h3>")
        if isinstance(item, bytes):
            body.append(f"<figure><img alt='{_e(spec.title)}' src='{figure_uri(item)}'>"
                        f"<figcaption>{_e(spec.caption)}</figcaption></figure>")
        else:
            body.append(f"<div class='missing'>figure not drawn: {_e(item)}</div>")
    body += ["<h2>Against the paper</h2>",
             "<p>Every number of the reference list: the paper's printed value (or the value recomputed from its "
             "printed models), ours, and the difference (ours minus paper; for speed, how many times faster we are). "
             "'Our flights' rows come from the identified model; 'paper's printed model' rows from the same code "
             "run on the printed G and W.</p>",
             _table_html(rows)]
    if files:
        body.append("<h2>Files written</h2><ul>")
        body += [f"<li>{_e(k)}: <code>{_e(v)}</code></li>" for k, v in files.items()]
        body.append("</ul>")
    body += ["<h2>Stage log</h2>", _stages_html(results)]
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<title>quadhinf reproduce</title>"
            f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def write(results, figures: dict, path, *, files: dict | None = None) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(results, figures, files=files), encoding="utf-8")
    return path
