"""The ``quadhinf reproduce`` report: the paper's pipeline (:func:`reproduce`), its figures, table and HTML page.

Typical use::

    from quadhinf.report import reproduce, write_report
    results = reproduce("pitch", seed=0, out="report")
    write_report(results, "report")        # report/index.html, report/results.json, report/figures/*.png
"""

from __future__ import annotations

import importlib
import pathlib
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from quadhinf.report.pipeline import Config, Results, reproduce
    from quadhinf.report.table import Row, build_table

# The pipeline (python-control, scipy, matplotlib: about 2 s) loads on first use, so that light modules of this
# package (``quadhinf.report.parallel``, which starts worker processes) can be imported before it.
_LAZY = {"Config": "pipeline", "Results": "pipeline", "reproduce": "pipeline", "Row": "table",
         "build_table": "table"}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f"quadhinf.report.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'quadhinf.report' has no attribute {name!r}")


def write_report(results: Results, out, *, progress=None, jobs: int | None = None) -> dict[str, pathlib.Path]:
    """Draw every figure and write ``index.html``, ``results.json``, ``table.csv`` and ``figures/*.png`` to ``out``.

    Returns the paths written, by name. ``progress`` (a callable taking one line) gets a line per figure.
    ``jobs`` processes draw the figures (default: :func:`quadhinf.report.parallel.default_jobs`; the PNGs are the
    same either way).
    """
    import csv

    from quadhinf.report import html
    from quadhinf.report.figures import draw_all
    from quadhinf.report.table import build_table

    out = pathlib.Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    figs = draw_all(results, progress=progress, jobs=jobs, seconds=results.figure_seconds)
    files: dict[str, pathlib.Path] = {}
    for key, png in figs.items():
        if isinstance(png, bytes):
            p = out / "figures" / f"{key}.png"
            p.write_bytes(png)
            files[f"figure_{key}"] = p
    for ar in results.axes.values():
        files.update({f"{ar.axis}_{k}": pathlib.Path(v) for k, v in ar.artifacts.items()})
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["section", "quantity", "axis", "paper", "ours", "unit", "difference", "note"])
        for r in build_table(results):
            d = r.as_dict()
            w.writerow([d["section"], d["quantity"], d["axis"], d["paper"], d["ours"], d["unit"], d["difference"],
                        d["note"]])
    files["table_csv"] = out / "table.csv"
    files["results_json"] = out / "results.json"
    files["html"] = out / "index.html"
    results.files = dict(files)
    html.write(results, figs, files["html"], files={k: v for k, v in files.items() if not k.startswith("figure_")})
    results.seconds_report = time.perf_counter() - t0
    results.write_json(files["results_json"])
    return files


__all__ = ["Config", "Results", "Row", "build_table", "reproduce", "write_report"]
