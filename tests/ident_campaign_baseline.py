"""Writes (or checks against) the regression baseline of the default identification campaign.

    python tests/ident_campaign_baseline.py           # compare the current build with the stored baseline
    python tests/ident_campaign_baseline.py --write   # regenerate tests/data/ident_campaign_baseline.json

The campaign is ``fit_tf`` with its defaults (maximum likelihood, delay estimated) on the 17 flights of
``quadhinf.datasets.paper_flights("pitch") + paper_flights("roll")``. Every flight's rows depend only on that
flight, so test_ident_campaign_regression.py checks a subset of the flights against the same table. A
baseline is regenerated only from a commit whose rows are trusted (the commit is stored with it); a speed-up
must leave every row's fit percent and residual sum of squares no worse than the baseline's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / "tests" / "data" / "ident_campaign_baseline.json"


def campaign_rows(flight_indices: list[int] | None = None) -> list[dict]:
    """The default campaign's rows (flight index, structure, fit percent, sse, delay) for the given flights."""
    from quadhinf.datasets import paper_flights
    from quadhinf.ident import fit_tf

    flights = paper_flights("pitch") + paper_flights("roll")
    idx = list(range(len(flights))) if flight_indices is None else list(flight_indices)
    table = fit_tf([flights[i] for i in idx])
    return [{"flight": idx[r["index"]], "name": flights[idx[r["index"]]].name, "poles": r["n_poles"],
             "zeros": r["n_zeros"], "fit_percent": float(r["fit_percent"]), "sse": float(r["sse"]),
             "delay": float(r["delay"]), "n": int(r["n_residuals"]),
             "converged": bool(r["converged"]), "iterations": int(r["iterations"])}
            for r in table.rows]


def compare(rows: list[dict], baseline: list[dict], fit_tol: float = 0.05, sse_var: float = 1.0) -> list[str]:
    """Rows worse than the baseline: fit percent lower by more than ``fit_tol`` points, or the residual sum of
    squares higher by more than ``sse_var`` residual variances sse / N (the resolution of the fits' own
    convergence criteria: a converged fit's cost is within a fraction of one variance of its optimum)."""
    ref = {(b["flight"], b["poles"], b["zeros"]): b for b in baseline}
    bad = []
    for r in rows:
        b = ref[(r["flight"], r["poles"], r["zeros"])]
        if r["fit_percent"] < b["fit_percent"] - fit_tol or r["sse"] > b["sse"] * (1 + sse_var / b["n"]):
            bad.append(f"{r['name']} ({r['poles']},{r['zeros']}): fit {b['fit_percent']:.3f} -> "
                       f"{r['fit_percent']:.3f} %, sse {b['sse']:.6g} -> {r['sse']:.6g}")
    return bad


def main() -> None:
    if "--write" in sys.argv:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "crates"], cwd=ROOT, capture_output=True,
                               text=True).stdout.strip()
        rows = campaign_rows()
        lines = ",\n  ".join(json.dumps(r) for r in rows)
        BASELINE.write_text(f'{{"commit": "{commit}", "crates_modified": {json.dumps(bool(dirty))}, "rows": [\n'
                            f"  {lines}\n]}}\n")
        print(f"wrote {len(rows)} rows from {commit} to {BASELINE}")
        return
    base = json.loads(BASELINE.read_text())
    rows = campaign_rows()
    bad = compare(rows, base["rows"])
    gain = [(r["fit_percent"] - b["fit_percent"]) for r, b in zip(rows, base["rows"], strict=True)]
    its = sum(r["iterations"] for r in rows), sum(b["iterations"] for b in base["rows"])
    print(f"{len(rows)} rows vs baseline {base['commit'][:10]}: {len(bad)} worse; fit percent change "
          f"min {min(gain):+.4f} max {max(gain):+.4f}; LM iterations {its[0]} (baseline {its[1]})")
    for b in bad:
        print("  WORSE", b)


if __name__ == "__main__":
    main()
