"""The quadhinf command line, run as users run it: in a subprocess, checking exit status and messages."""

import json
import re
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from ident_synth import with_delay
from quadhinf.report.serialize import model_from_dict, model_to_dict, read_models, write_models
from quadhinf.report.stages import StageRunner

COMMANDS = ["reproduce", "identify", "design", "simulate", "export-fmu"]


def cli(*args, cwd=None):
    """The command in a subprocess, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "quadhinf.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


@pytest.fixture
def run_main(capsys):
    """The same dispatcher in-process (no interpreter start-up per call): exit status, stdout, stderr."""
    from quadhinf.cli import main

    def call(*args):
        try:
            rc = main(list(args))
        except SystemExit as exc:  # argparse: --help, usage errors
            rc = exc.code
        out = capsys.readouterr()
        return _Result(rc, out.out, out.err)

    return call


@pytest.mark.parametrize("command", COMMANDS)
def test_help_has_examples(command, run_main):
    r = run_main(command, "--help")
    assert r.returncode == 0, r.stderr
    assert "examples:" in r.stdout and f"quadhinf {command}" in r.stdout


def test_top_level_help_lists_commands():
    r = cli("--help")
    assert r.returncode == 0
    for c in COMMANDS:
        assert c in r.stdout


def test_no_command_prints_help_and_fails(run_main):
    r = run_main()
    assert r.returncode == 2
    assert "COMMAND" in r.stdout


def test_reproduce_bad_axis(tmp_path):
    r = cli("reproduce", "--axis", "yaw", "--out", str(tmp_path / "rep"))
    assert r.returncode == 1
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith("quadhinf reproduce: error:") and "axis" in line and "'yaw'" in line
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "rep").exists()


def test_reproduce_out_is_a_file(tmp_path, run_main):
    f = tmp_path / "afile"
    f.write_text("x")
    r = run_main("reproduce", "--axis", "pitch", "--out", str(f))
    assert r.returncode == 1
    assert "out must be a directory" in r.stderr


def test_reproduce_negative_runs(tmp_path, run_main):
    r = run_main("reproduce", "--axis", "roll", "--mc-runs", "-5", "--out", str(tmp_path))
    assert r.returncode == 1 and "mc_runs" in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["identify", "/no/such/flight.ulg", "--axis", "pitch"], "no such file"),
    (["design", "/no/such/model.json"], "not found"),
])
def test_missing_file_in_subprocess(args, needle):
    r = cli(*args)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"quadhinf {args[0]}: error:") and needle in last


@pytest.mark.parametrize("args, needle", [
    (["identify", "--axis", "pitch"], "no flight records"),
    (["identify", "x.ulg", "--axis", "yaw"], "axis"),
    (["identify", "--embedded", "yaw"], "axis"),
    (["design", "--paper", "yaw"], "axis"),
    (["design"], "no plant"),
    (["simulate", "/no/such/controller.json"], "not found"),
    (["export-fmu", "/no/such/controller.json"], "not found"),
])
def test_failures_are_one_line(args, needle, run_main):
    r = run_main(*args)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"quadhinf {args[0]}: error:") and needle in last


def test_identify_unknown_extension(tmp_path, run_main):
    f = tmp_path / "flight.txt"
    f.write_text("nothing")
    r = run_main("identify", str(f), "--axis", "roll")
    assert r.returncode == 1 and "--format" in r.stderr


def test_model_file_without_weight(tmp_path, run_main):
    path = write_models(tmp_path / "m.json", {"nominal": ct.tf([2.0], [1.0, 3.0])})
    r = run_main("design", str(path))
    assert r.returncode == 1 and "uncertainty weight" in r.stderr


def test_malformed_model_file(tmp_path, run_main):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    r = run_main("simulate", str(p))
    assert r.returncode == 1 and "not valid JSON" in r.stderr
    p.write_text(json.dumps({"models": {"discrete": {"kind": "zpk"}}}))
    r = run_main("simulate", str(p))
    assert r.returncode == 1 and "unknown kind" in r.stderr


def test_model_json_round_trip(tmp_path):
    G = ct.tf([1547.4], np.polymul([1, 5.373], [1, 10.12, 390.4]))
    K = ct.c2d(ct.ss(ct.tf([3.0, 1.0], [1.0, 20.0, 0.5])), 1e-3, "tustin")
    path = write_models(tmp_path / "m.json", {"G": G, "K": K}, axis="pitch")
    back = read_models(path)
    w = np.logspace(-1, 2, 50)
    assert np.allclose(ct.frequency_response(back["G"], w).complex, ct.frequency_response(G, w).complex)
    assert back["K"].dt == pytest.approx(1e-3)
    assert np.allclose(back["K"].A, K.A) and np.allclose(back["K"].D, K.D)
    d = model_to_dict(G)
    assert d["order"] == 3 and len(d["poles"]) == 3
    with pytest.raises(ValueError, match="missing field"):
        model_from_dict({"kind": "tf", "num": [1.0]}, name="x")
    with pytest.raises(TypeError, match="model"):
        model_to_dict("not a model")
    # an identified model's input delay survives the round trip (its rational part alone is another plant)
    Gd = with_delay(G, 0.021)
    back = read_models(write_models(tmp_path / "d.json", {"G": Gd, "K": K}))
    assert back["G"].io_delay == 0.021 and not hasattr(back["K"], "io_delay")
    assert "io_delay" not in model_to_dict(G)
    with pytest.raises(ValueError, match="io_delay"):
        model_from_dict({**model_to_dict(Gd), "io_delay": -1.0}, name="x")


def test_stage_runner_statuses():
    run = StageRunner(verbose=False)

    def broken():
        raise ValueError("bad input x")

    assert run.run("a", lambda: 42) == 42
    assert run.run("c", broken) is None
    assert run.run("d", lambda: 1, requires={"thing": None}) is None
    assert [r.status for r in run.records] == ["ok", "failed", "skipped"]
    assert run.records[1].note == "ValueError: bad input x"
    assert "thing" in run.records[2].note


from shared_logs import LOGS  # noqa: E402


@pytest.mark.parametrize("name, axis, t0, t1", [
    ("px4_testflight1.ulg", "roll", 10.0, 50.0),
    ("ardupilot_erle_brain3.BIN", "pitch", 180.0, 220.0),
])
def test_identify_real_log(tmp_path, run_main, name, axis, t0, t1):
    path = LOGS / name
    if not path.is_file():
        pytest.skip(f"{path} not present")
    r = run_main("identify", str(path), "--axis", axis, "--t0", str(t0), "--t1", str(t1), "--out", str(tmp_path), "-q")
    assert r.returncode == 0, r.stderr
    assert "nominal" in r.stdout
    models = read_models(tmp_path / "model.json")
    assert "nominal" in models and "best_1" in models
    assert (tmp_path / "identify.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the selected model tracks the setpoint: positive DC gain near 1 for an attitude loop
    assert 0.3 < float(ct.dcgain(models["nominal"])) < 3.0


def test_design_simulate_export_flow(tmp_path, run_main):
    """design on the printed pitch model -> simulate its controller file -> export FMUs, as a user chains them."""
    out = tmp_path / "ctrl"
    r = run_main("design", "--paper", "pitch", "--a", "0.88", "--out", str(out), "-q")
    assert r.returncode == 0, r.stderr
    gamma_opt = float(re.search(r"gamma_opt = ([0-9.]+)", r.stdout).group(1))
    assert gamma_opt == pytest.approx(0.9926, abs=3e-3)  # REFERENCE.md, recomputed from the printed model
    models = read_models(out / "controller.json")
    assert models["discrete"].dt == pytest.approx(1e-3) and ct.ss(models["reduced"]).nstates == 6
    summary = tmp_path / "mc.json"
    r = run_main("simulate", str(out / "controller.json"), "-n", "200", "--json", str(summary), "-q")
    assert r.returncode == 0, r.stderr
    doc = json.loads(summary.read_text())
    assert doc["runs"] == 200 and 0.9 <= doc["stable_share"] <= 1.0
    r = run_main("export-fmu", str(out / "controller.json"), "--out", str(tmp_path / "fmu"))
    assert r.returncode == 0, r.stderr
    for name in ("controller.fmu", "plant.fmu"):
        assert (tmp_path / "fmu" / name).read_bytes()[:2] == b"PK"  # a zip archive
    r = run_main("simulate", str(out / "controller.json"), "--nonlinear")
    assert r.returncode == 1 and "--axis" in r.stderr
