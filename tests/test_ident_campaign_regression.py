"""The default campaign's rows against a stored baseline (tests/data/ident_campaign_baseline.json, written by
tests/ident_campaign_baseline.py from a trusted commit): a faster output-error fit must reach the same optima,
and every row must fit at least as well as the smaller structures nested in it. Four of the 17 flights (every
flight's rows depend only on that flight), 60 rows: three that cost the most Levenberg-Marquardt iterations when
they were chosen and a short pitch flight; roll-8's (2,1) and (2,2) rows are the downward sweep's (the optimum
one real pole larger, that pole turned into delay), 3.4 fit points above the upward sweep's alone."""

import json

import pytest
from ident_campaign_baseline import BASELINE, campaign_rows, compare

FLIGHTS = [1, 6, 10, 15]  # pitch-2, pitch-7, roll-3, roll-8


@pytest.fixture(scope="module")
def rows():
    return campaign_rows(FLIGHTS)


def test_no_row_is_worse_than_the_baseline(rows):
    base = json.loads(BASELINE.read_text())
    ref = [b for b in base["rows"] if b["flight"] in FLIGHTS]
    assert len(rows) == len(ref) == 60
    assert compare(rows, ref) == []
    # a row that converged in the baseline still converges
    was = {(b["flight"], b["poles"], b["zeros"]) for b in ref if b["converged"]}
    lost = [(r["name"], r["poles"], r["zeros"]) for r in rows
            if (r["flight"], r["poles"], r["zeros"]) in was and not r["converged"]]
    assert lost == []


def test_no_row_is_worse_than_a_nested_smaller_structure(rows):
    # (p, z) contains (p - 1, z) (a pole at infinity) and (p, z - 1) (a zero at infinity): its optimum is at
    # least as good. The output-error fit admits real poles up to 100 x the Nyquist frequency, so the nested
    # model is reproduced to within a sub-sample delay: a few residual variances sse / N where the delay sits at
    # its bound. (The baseline broke this 28 times over the 17 flights, by up to 3e6 variances.)
    by = {(r["flight"], r["poles"], r["zeros"]): r for r in rows}
    bad = []
    for (f, p, z), r in by.items():
        for q in ((f, p - 1, z), (f, p, z - 1)):
            if q in by and r["sse"] > by[q]["sse"] * (1 + 5.0 / r["n"]):
                bad.append(f"{r['name']} ({p},{z}) sse {r['sse']:.6g} > ({q[1]},{q[2]}) {by[q]['sse']:.6g}")
    assert bad == []


def test_the_comparison_catches_a_worse_row():
    base = json.loads(BASELINE.read_text())["rows"][:3]
    worse = [dict(b) for b in base]
    worse[1]["fit_percent"] -= 0.06
    worse[2]["sse"] *= 1 + 2.0 / worse[2]["n"]
    assert len(compare(worse, base)) == 2
    assert compare([dict(b, fit_percent=b["fit_percent"] - 0.04) for b in base], base) == []
