"""Hostile-input properties over the public API (``hostile_props.py``, hypothesis), each group in one child process
with an address-space limit and a time limit: a crash, abort, hang or runaway allocation fails the group's tests
instead of taking the session down, and any exception other than ValueError/TypeError fails its property."""

from __future__ import annotations

import pathlib

import pytest
from guarded import run_guarded_many

pytest.importorskip("hypothesis")

HERE = pathlib.Path(__file__).resolve().parent
GROUPS = {
    "data": ["prop_experiment", "prop_simulate_flight", "prop_frf_and_delay", "prop_fit_frequency_response",
             "prop_monte_carlo"],
    "models": ["prop_controller", "prop_discretize", "prop_hinfnorm", "prop_uncertainty", "prop_corrupted_logs"],
}
SETUP = f"import sys\nsys.path.insert(0, {str(HERE)!r})\nimport hostile_props\n"


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("hostile")
    out = {}
    for props in GROUPS.values():
        out.update(run_guarded_many({p: f"hostile_props.{p}()" for p in props}, setup=SETUP, timeout=150,
                                    mem_bytes=3 << 30, cwd=str(cwd)))
    return out


@pytest.mark.parametrize("prop", [p for props in GROUPS.values() for p in props])
def test_property_holds_in_a_bounded_child(outcomes, prop):
    out = outcomes[prop]
    assert out.raised is None and not out.timed_out and out.signal is None, out.describe()
