"""``quadhinf tune`` on the shared real logs: the ArduPilot and Betaflight retunes pass robust stability from a
trusted replay; where the log cannot support a retune (PX4's adaptive loop, a bench log) it refuses."""

import json

import pytest
from quadhinf.autopilot import paramfile
from quadhinf.cli import main
from shared_logs import BENCH, BFL, ULG, need


@pytest.mark.parametrize("log", [pytest.param(BFL, marks=need(BFL))], ids=["betaflight"])
def test_real_logs_retune_robustly(log, tmp_path, capsys):
    """(the ArduPilot log: tests/test_examples.py::test_tuning runs the same pipeline on it)"""
    assert main(["tune", str(log), "--axis", "roll", "--out", str(tmp_path), "-q", "--starts", "1"]) == 0, \
        capsys.readouterr().err
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["replay_fit_percent"] >= 50 and res["robust_stability"] is True
    assert res["tune_method"] == "hinfstruct" and res["new_checks"]["rs_peak"] < 1
    new = paramfile.read(tmp_path / res["parameter_file"])
    for name, old in res["old_gains"].items():
        if name in new:
            assert old / 2 - 0.5 <= new[name] <= 2 * old + 0.5  # Betaflight rounds to whole numbers


@pytest.mark.skipif(not BENCH.is_file(), reason="shared bench blackbox log absent")
def test_bench_log_has_no_excitation(tmp_path, capsys):
    assert main(["tune", str(BENCH), "--axis", "roll", "--out", str(tmp_path), "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no excitation" in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not ULG.is_file(), reason="shared PX4 log absent")
def test_px4_log_is_not_trusted(tmp_path, capsys):
    assert main(["tune", str(ULG), "--axis", "roll", "--out", str(tmp_path), "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be trusted" in err[0]
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["firmware"] == "px4" and res["new_gains"] is None and res["robust_stability"] is False
    assert res["replay_controller_correlation"] < 0.5
    assert not list(tmp_path.glob("*.params"))


def test_wrong_autopilot(tmp_path, capsys):
    if not ULG.is_file():
        pytest.skip("shared PX4 log absent")
    assert main(["tune", str(ULG), "--axis", "roll", "--autopilot", "betaflight", "--out", str(tmp_path)]) == 1
    assert "not betaflight" in capsys.readouterr().err
