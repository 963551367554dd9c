"""The default campaign's rows against a stored baseline (tests/data/ident_campaign_baseline.json, written by
tests/ident_campaign_baseline.py from a trusted commit): a faster output-error fit must reach the same optima.
Four of the 17 flights (every flight's rows depend only on that flight): the three that cost the most
Levenberg-Marquardt iterations and a short pitch flight, 60 rows."""

import json

from ident_campaign_baseline import BASELINE, campaign_rows, compare

FLIGHTS = [1, 6, 10, 15]  # pitch-2, pitch-7, roll-3, roll-8


def test_no_row_is_worse_than_the_baseline():
    base = json.loads(BASELINE.read_text())
    ref = [b for b in base["rows"] if b["flight"] in FLIGHTS]
    rows = campaign_rows(FLIGHTS)
    assert len(rows) == len(ref) == 60
    assert compare(rows, ref) == []
    # a row that converged in the baseline still converges
    was = {(b["flight"], b["poles"], b["zeros"]) for b in ref if b["converged"]}
    lost = [(r["name"], r["poles"], r["zeros"]) for r in rows
            if (r["flight"], r["poles"], r["zeros"]) in was and not r["converged"]]
    assert lost == []


def test_the_comparison_catches_a_worse_row():
    base = json.loads(BASELINE.read_text())["rows"][:3]
    worse = [dict(b) for b in base]
    worse[1]["fit_percent"] -= 0.06
    worse[2]["sse"] *= 1 + 2.0 / worse[2]["n"]
    assert len(compare(worse, base)) == 2
    assert compare([dict(b, fit_percent=b["fit_percent"] - 0.04) for b in base], base) == []
