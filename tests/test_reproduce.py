"""quadhinf reproduce: the pipeline once per session (pitch only, small Monte-Carlo), its report and its table.

The table's rows are recomputed here independently (python-control / slycot and a plain step-metric computation),
not read back from the pipeline's own helpers.
"""

import base64
import io
import json
import os
import re

import control as ct
import numpy as np
import pytest
from quadhinf.report import build_table, reproduce, write_report

AXIS = "pitch"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    # mu-synthesis off: the slowest stage, and no test here reads its rows (the CLI run covers it)
    # two processes whatever the load (the default picks one on a busy machine): the worker's results are tested
    results = reproduce(AXIS, seed=0, out=out, mc_runs=100, nl_flights=2, musyn=False, verbose=False, jobs=2)
    files = write_report(results, out)
    return results, files, out


def _needs(results, key, track=None):
    rec = results.stage(key, AXIS, track)
    assert rec is not None, f"stage {key} did not run"
    assert rec.status == "ok", f"stage {key} {rec.status}: {rec.note}"


def _row(rows, section_part, quantity, track_source=None):
    hits = [r for r in rows if section_part in r.section and r.quantity == quantity and r.axis == AXIS
            and (track_source is None or r.source == track_source)]
    assert hits, f"no row {quantity!r} in a section with {section_part!r}"
    return hits[0]


def test_no_stage_failed(run):
    results, _, _ = run
    failed = [(r.key, r.track, r.note) for r in results.failed()]
    assert not failed


def test_files_written(run):
    _, files, out = run
    for key in ("html", "results_json", "table_csv"):
        assert files[key].is_file() and files[key].stat().st_size > 0
    assert (out / "index.html").read_text().startswith("<!DOCTYPE html>")


def test_html_figures_decode(run):
    from PIL import Image
    from quadhinf.report.figures import FIGURES

    _, files, out = run
    page = files["html"].read_text()
    uris = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    assert len(uris) == len(FIGURES)  # every figure drawn, none referenced from outside the page
    assert "src='http" not in page and 'src="http' not in page
    for b64 in uris:
        png = base64.b64decode(b64)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        img = Image.open(io.BytesIO(png))
        img.verify()
        assert img.size[0] >= 800 and img.size[1] >= 300
    for spec in FIGURES:
        assert (out / "figures" / f"{spec.key}.png").is_file()


def test_json_is_strict_and_has_every_row(run):
    results, files, _ = run
    doc = json.loads(files["results_json"].read_text())  # strict: NaN would not parse in browsers
    rows = build_table(results)
    assert len(doc["table"]) == len(rows) > 50
    assert {s["key"] for s in doc["stages"]} >= {"flights", "fits", "synthesis", "monte_carlo"}
    assert doc["config"]["axes"] == [AXIS]
    # each row has a number or says why not
    for r in rows:
        assert r.ours is not None or r.note, r


def test_missing_numbers_name_their_stage(run):
    results, _, _ = run
    for r in build_table(results):
        if r.ours is None and r.note != "not computed":
            assert r.note.startswith("stage ")


def test_every_row_of_a_stage_that_ran_has_its_number(run):
    # a table key that no stage writes (a typo on either side) shows here as a row "not computed"; rows whose
    # stage was switched off in this run (musyn) say so instead
    results, _, _ = run
    missing = [(r.section, r.quantity) for r in build_table(results) if r.ours is None and r.note == "not computed"]
    assert not missing, missing


def _own_step_metrics(t, y):
    """Overshoot (%) and 2 % settling time (s) of a unit step, computed here from scratch."""
    yf = 1.0
    overshoot = max(0.0, (np.max(y) - yf) / yf * 100)
    outside = np.flatnonzero(np.abs(y - yf) > 0.02 * yf)
    settling = 0.0 if outside.size == 0 else t[min(outside[-1] + 1, t.size - 1)]
    return overshoot, settling


@pytest.mark.filterwarnings("ignore::FutureWarning")
@pytest.mark.parametrize("track", ["identified", "printed"])
def test_gamma_recomputed_with_slycot(run, track):
    results, _, _ = run
    _needs(results, "synthesis", track)
    tr = getattr(results.axes[AXIS], track)
    # independent: python-control's mixsyn (slycot hinfsyn) on the same G, W and the weight at the same a
    _, _, info = ct.mixsyn(tr.G, tr.Ws, ct.tf([0.05], [1.0]), tr.W)
    gamma_ref = info[0]
    rows = build_table(results)
    section = "identified" if track == "identified" else "Printed-model"
    quantity = "gamma_opt at that a" if track == "identified" else "gamma_opt at the paper's a (Ws with gain restored)"
    row = _row(rows, section, quantity)
    assert row.ours == pytest.approx(gamma_ref, rel=5e-3)
    if track == "printed":
        assert row.ours == pytest.approx(0.9926, abs=3e-3)  # REFERENCE.md, recomputed from the printed models


@pytest.mark.parametrize("track, name, label", [
    ("identified", "hinf", "H-inf (8th order)"),
    ("identified", "hinf6", "H-inf reduced (6th)"),
])
def test_step_metrics_recomputed(run, track, name, label):
    results, _, _ = run
    _needs(results, "reduce", track)
    tr = getattr(results.axes[AXIS], track)
    K = {"hinf": tr.K, "hinf6": tr.K6}[name]
    t = np.arange(0.0, 2.0005, 1e-3)
    cl = ct.feedback(ct.series(ct.ss(K), ct.ss(tr.G)), 1)
    y = np.ravel(ct.step_response(cl, T=t).outputs)
    ov, ts = _own_step_metrics(t, y)
    rows = build_table(results)
    r_ov = _row(rows, "identified", f"{label}: nominal step overshoot")
    r_ts = _row(rows, "identified", f"{label}: nominal 2 % settling time")
    assert r_ov.ours == pytest.approx(ov, abs=0.05)
    assert r_ts.ours == pytest.approx(ts, abs=5e-3)


def test_printed_pid_metrics_recomputed(run):
    results, _, _ = run
    _needs(results, "pid", "printed")
    _needs(results, "step", "printed")
    from quadhinf import paper

    kp, ki, kd = paper.PID_GAINS[AXIS]
    s = ct.tf("s")
    C = kp + ki / s + kd * 100 * s / (s + 100)  # derivative filtered at N = 100 rad/s
    t = np.arange(0.0, 2.0005, 1e-3)
    y = np.ravel(ct.step_response(ct.feedback(C * paper.nominal_model(AXIS), 1), T=t).outputs)
    ov, ts = _own_step_metrics(t, y)
    rows = build_table(results)
    assert _row(rows, "published", "PID: overshoot").ours == pytest.approx(ov, abs=0.05)
    assert _row(rows, "published", "PID: 2 % settling time").ours == pytest.approx(ts, abs=5e-3)
    assert ov == pytest.approx(10.1, abs=1.0)  # REFERENCE.md


def test_published_controller_rows(run):
    results, _, _ = run
    _needs(results, "published", "printed")
    rows = build_table(results)
    for q, ref, tol in (("8th order: overshoot", 1.7, 0.2), ("8th order: 2 % settling time", 0.317, 0.01),
                        ("8th order: max |W T|", 0.418, 0.005),
                        ("8th order: ||[WsS; WuU; WT]||inf (paper: its gamma_opt)", 0.9929, 0.001),
                        ("8th order: max |Wu U| (REFERENCE.md labels this value as the stacked norm)", 0.943, 0.005)):
        assert _row(rows, "published", q).ours == pytest.approx(ref, abs=tol), q


def test_monte_carlo_counts(run):
    results, _, _ = run
    _needs(results, "monte_carlo", "identified")
    tr = results.axes[AXIS].identified
    assert tr.numbers["mc_hinf_n"] == 100
    assert 0.0 <= tr.numbers["mc_hinf_stable_share"] <= 1.0


def test_artifacts(run):
    results, _, out = run
    _needs(results, "export_json", "identified")
    from quadhinf.report.serialize import read_models

    models = read_models(out / "controllers" / f"{AXIS}_identified_hinf.json")
    assert models["discrete"].dt == pytest.approx(1e-3)
    assert ct.ss(models["reduced"]).nstates == 6


def test_structured_pid_beats_the_papers_and_the_campaign_pid_the_nominal(run):
    # issue 16's checks, on the pipeline's own numbers: the hinfstruct PID on the paper's printed pitch problem
    # has a lower stacked norm than the paper's PID and meets its step specs; the PID tuned on every flight model
    # at once has a worst case over those models no worse than the one tuned on the nominal model with the cover
    results, _, _ = run
    _needs(results, "hinfstruct", "printed")
    p = results.axes[AXIS].printed.numbers
    assert p["pid_tuned_norm"] < p["pid_paper_norm"]
    assert p["pid_tuned_overshoot"] < 10.1 and p["pid_tuned_settling_time"] < 0.93
    _needs(results, "campaign_pid", "identified")
    n = results.axes[AXIS].identified.numbers
    assert n["pid_campaign_worst"] <= n["pid_nominal_worst"] * (1 + 1e-9)


def _numbers(results) -> dict:
    """results.to_dict() without what a second run changes anyway: timings, the output paths."""
    timing = ("seconds", "runs_per_s", "runtime_step_s")
    d = results.to_dict()

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if not any(t in k for t in timing) and k != "artifacts"}
        return [strip(v) for v in x] if isinstance(x, list) else x

    rows = [r for r in d["table"] if not r["section"].startswith("Speed in this run")]
    return strip({"axes": d["axes"], "table": rows})


def test_one_process_gives_the_same_numbers(run, tmp_path):
    results, _, _ = run
    assert len({r.pid for r in results.stages}) == 2 and results.jobs == 2  # the run above used a worker
    serial = reproduce(AXIS, seed=0, out=tmp_path, mc_runs=100, nl_flights=2, musyn=False, verbose=False, jobs=1)
    assert {r.pid for r in serial.stages} == {os.getpid()}
    assert _numbers(serial) == _numbers(results)


def test_a_figure_drawn_by_a_worker_is_the_same_png(run):
    from quadhinf.report import figures, parallel

    results, _, _ = run
    worker = parallel.workers(1)[0]
    worker.call("quadhinf.report.figures:_keep", results)
    there, _ = worker.call("quadhinf.report.figures:_render_kept", "step")
    worker.call("quadhinf.report.figures:_release")
    here, _ = figures._render("step", results)
    assert isinstance(here, bytes) and there == here


def test_bode_figure_shows_the_frf_bands_the_coherence_and_each_fit_with_its_delay(run):
    from matplotlib.collections import PolyCollection
    from quadhinf.report.figures import fig_bode_fits

    results, _, _ = run
    ar = results.axes[AXIS]
    fig = fig_bode_fits(results)
    col = list(results.axes).index(AXIS)
    grid = np.array([a for a in fig.axes if a.get_subplotspec() is not None]).reshape(3, -1)
    mag, ph, coh = grid[:, col]
    assert coh.get_ylabel() == "coherence"
    c = coh.lines[0].get_ydata()
    assert c.size > 10 and np.all((c >= 0) & (c <= 1 + 1e-12))
    # the 95 % random-error band, where its magnitude is read: lower <= FRF <= upper on the plotted points
    bands = [p for p in mag.collections if isinstance(p, PolyCollection)]
    assert bands and any("95 %" in str(p.get_label()) for p in bands)
    assert [p for p in ph.collections if isinstance(p, PolyCollection)]
    # each best fit's phase is the rational part's with the estimated delay: -w io_delay more
    G = ar.best[0]
    assert getattr(G, "io_delay", 0.0) > 0.0
    fit_line = next(ln for ln in ph.lines if ln.get_xdata().size == 300)
    w = np.asarray(fit_line.get_xdata())
    rational = np.unwrap(np.angle(np.asarray(ct.frequency_response(G, w).complex).ravel()))
    np.testing.assert_allclose(np.unwrap(np.deg2rad(fit_line.get_ydata())) - rational, -w * G.io_delay,
                               atol=1e-6)
