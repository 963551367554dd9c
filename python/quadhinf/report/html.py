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
    return {"ok": "ok", "unavailable": "warn", "skipped": "warn"}.get(status, "bad")


def _narrative(results) -> str:
    parts = []
    n_ok = sum(r.status == "ok" for r in results.stages)
    parts.append(
        f"<p>This page re-runs the paper <i>System Identification and H-inf-based Control of Quadrotor Attitude</i> "
        f"end to end on quadhinf's embedded chirp campaign (simulated flights, seed {results.config.seed}): "
        f"identification of every flight, the nominal model and a multiplicative uncertainty cover, the H-inf "
        f"mixed-sensitivity design with the paper's weights, reduction to 6th order and 1 kHz discretisation, the "
        f"PID and mu-synthesis comparators, and Monte-Carlo checks. Beside it, the same design runs on the paper's "
        f"<b>printed</b> model and weight, so each printed number can be checked directly. "
        f"{n_ok} of {len(results.stages)} stages ran, in {results.seconds:.1f} s "
        f"({results.cpu_seconds:.1f} s of CPU time).</p>")
    for ax, ar in results.axes.items():
        tr = ar.identified
        bits = []
        if tr is not None and tr.a is not None:
            bits.append(f"tune_a gives a = {tr.a:.3g} (paper {_paper_a(ax)}) with gamma_opt = "
                        f"{tr.numbers.get('gamma_opt', float('nan')):.4g}")
        m = tr.loops.get("hinf_1khz", {}).get("metrics") if tr is not None else None
        if m:
            bits.append(f"the 1 kHz reduced controller gives {m.get('overshoot', float('nan')):.2g} % overshoot and "
                        f"{m.get('settling_time', float('nan')):.3g} s settling on the nominal model")
        if tr is not None and tr.numbers.get("mc_hinf_stable_share") is not None:
            bits.append(f"{100 * tr.numbers['mc_hinf_stable_share']:.1f} % of "
                        f"{tr.numbers.get('mc_hinf_n')} uncertain plants stay stable")
        if bits:
            parts.append(f"<p><b>{ax.capitalize()}:</b> " + "; ".join(bits) + ".</p>")
    pr = [ar.printed for ar in results.axes.values() if ar.printed is not None]
    if any(p.numbers.get("printed_ws_gamma_opt") is not None for p in pr):
        parts.append(
            "<p><b>A correction to the paper:</b> eq. 3.18 as printed divides the low-frequency gain of a/S_id by "
            "1000 (the inserted pole at 1000 rad/s). With it, gamma_opt drops to "
            + ", ".join(f"{p.numbers['printed_ws_gamma_opt']:.4g} ({p.axis})" for p in pr
                        if p.numbers.get("printed_ws_gamma_opt") is not None)
            + " and the controller is useless (large steady-state error). Our weight keeps |Ws| = a/|S_id| at low "
              "frequency, which reproduces the paper's gamma and controller roots (rows below).</p>")
    missing = [r for r in results.stages if r.status != "ok"]
    if missing:
        parts.append(f"<p class='warn'><b>{len(missing)} stage(s) did not produce results</b> (see the stage log at "
                     "the end); their rows and figures say so instead of showing numbers.</p>")
    return "\n".join(parts)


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
    body = ["<h1>quadhinf reproduce: H-inf control of quadrotor attitude, end to end</h1>",
            f"<p class='meta'>{_e(now)} · axes {_e(', '.join(results.axes))} · seed {results.config.seed} · "
            f"{results.config.mc_runs} Monte-Carlo runs per controller · run time {results.seconds:.1f} s · quadhinf "
            f"{_e(env['quadhinf'])}, python-control {_e(env['control'])}</p>",
            "<h2>Summary</h2>", _narrative(results),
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
