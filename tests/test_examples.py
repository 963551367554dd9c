"""Every example in examples/ runs (small sizes) and gives what it says it gives."""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_has_a_test():
    tested = {"01_flight_data", "02_identification", "03_uncertainty", "04_design", "05_runtime_fmu", "06_tuning"}
    assert {p.stem for p in EXAMPLES.glob("*.py")} == tested


def test_flight_data(tmp_path, capsys):
    flights = load("01_flight_data").main(["--out", str(tmp_path)])
    assert len(flights) == 8 and (tmp_path / "doublet.csv").is_file()
    assert "wrote and read back" in capsys.readouterr().out


def test_identification():
    best, i0, G0 = load("02_identification").main(["--flights", "3"])
    assert len(best) == 3 and 0 <= i0 < 3
    # the nominal is best[i0]'s rational part, the design plant (its delay is the cover's)
    assert getattr(G0, "io_delay", 0.0) == 0.0
    np.testing.assert_array_equal(G0.num[0][0], best[i0].num[0][0])
    np.testing.assert_array_equal(G0.den[0][0], best[i0].den[0][0])
    assert np.all(G0.poles().real < 0)


def test_uncertainty(capsys):
    G0, W = load("03_uncertainty").main(["--order", "2"])
    assert len(W.poles()) == 2 and np.all(W.poles().real < 0)
    assert "covers every profile: True" in capsys.readouterr().out


def test_design():
    Kd = load("04_design").main(["--order", "6"])
    assert Kd.dt == pytest.approx(1e-3) and Kd.nstates == 6


def test_runtime_fmu(tmp_path):
    cos = load("05_runtime_fmu").main(["--out", str(tmp_path), "--plot", str(tmp_path / "cosim.png")])
    assert abs(cos["y"][-1] - 1.0) < 0.02  # the unit step has settled after 1 s
    assert {"PitchController.fmu", "PitchPlant.fmu", "attitude_pitch.c", "cosim.png"} <= {
        p.name for p in tmp_path.iterdir()}


def test_tuning(tmp_path):
    from shared_logs import BIN

    example = load("06_tuning")
    if not BIN.is_file():
        pytest.skip(f"shared flight log {BIN} not present")
    results = example.main(["--log", str(BIN), "--starts", "1", "--out", str(tmp_path)])
    assert results["replay_fit_percent"] > 50 and set(results["new_gains"]) == set(results["old_gains"])
    assert results["robust_stability"] is True and results["new_checks"]["rs_peak"] < 1
    assert (tmp_path / "results.json").is_file() and (tmp_path / "report.html").is_file()
