"""find_excitation on the real logs and on synthetic ones; `quadhinf identify` without a window; identification on
the rate and actuator loops of every real log."""

import re
import warnings

import numpy as np
import pytest
from dataflash_synth import copter4_log, copter32_log
from quadhinf.io import LogWarning, find_excitation, open_log
from shared_logs import BENCH, BFL, BIN, ULG, need


def quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogWarning)
        return fn(*a, **kw)


def covered(windows, lo, hi):
    """Fraction of [lo, hi] inside the union of windows."""
    t = np.linspace(lo, hi, 1001)
    return float(np.mean([any(a <= x <= b for a, b in windows) for x in t]))


@need(BIN)
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_ardupilot_stick_manoeuvres_found(axis):
    log = quiet(open_log, BIN)
    w = find_excitation(log, axis)
    assert w, "no window found"
    span = (185.0, 220.0) if axis == "roll" else (197.0, 208.0)
    assert covered(w, *span) > 0.8
    # nothing on the ground or in the quiet cruise before 100 s
    assert all(a > 100 for a, _ in w)
    assert find_excitation(str(BIN), axis) == w  # a path works the same (cached parse)


@need(ULG)
def test_px4_mission_manoeuvres_found():
    w = quiet(find_excitation, ULG, "roll")
    assert len(w) == 1 and covered(w, 10, 50) > 0.95 and w[0][0] > 5


@need(BENCH)
@pytest.mark.parametrize("log_index", [1, 2])
@pytest.mark.parametrize("signal", ["rate", "actuator"])
def test_bench_log_has_no_excitation(log_index, signal):
    log = quiet(open_log, BENCH, log_index=log_index)
    assert find_excitation(log, "roll", signal=signal) == []
    assert find_excitation(log, "pitch", signal=signal) == []


@need(BFL)
def test_betaflight_flight_excited():
    w = quiet(find_excitation, BFL, "roll", signal="rate")
    assert covered(w, 1, 16) > 0.9


def test_sysid_markers_win(tmp_path):
    data, _, _ = copter4_log(sysid=(22.0, 33.0))
    p = tmp_path / "sysid.bin"
    p.write_bytes(data)
    assert find_excitation(p, "roll") == [(pytest.approx(22.0), pytest.approx(33.0))]
    # no marker for pitch, whose setpoint never moves: nothing
    assert find_excitation(p, "pitch") == []


def test_detection_without_markers(tmp_path):
    data, _, _ = copter32_log(duration=60.0)
    p = tmp_path / "sweep.bin"
    p.write_bytes(data)
    w = find_excitation(p, "roll")
    assert len(w) == 1 and w[0][0] == pytest.approx(20.0, abs=2.5) and w[0][1] > 55
    with pytest.raises(ValueError, match="signal='rate'"):
        find_excitation(p, "roll", signal="rate")
    with pytest.raises(TypeError, match="path_or_log"):
        find_excitation(3.5, "roll")


@pytest.fixture
def run_main(capsys):
    from quadhinf.cli import main

    def call(*args):
        try:
            rc = main(list(args))
        except SystemExit as exc:
            rc = exc.code
        out = capsys.readouterr()
        return rc, out.out, out.err

    return call


def test_identify_uses_found_windows(tmp_path, run_main):
    data, _, _ = copter32_log(duration=60.0)
    p = tmp_path / "sweep.bin"
    p.write_bytes(data)
    rc, out, err = run_main("identify", str(p), "--axis", "roll", "-q")
    assert rc == 0, err
    assert re.search(r"excitation windows \(setpoint activity\): 2\d\.\d\.\.60\.0 s", out) and "nominal" in out


@need(BENCH)
def test_identify_bench_log_fails_in_one_line(run_main):
    rc, out, err = run_main("identify", str(BENCH), "--axis", "roll", "-q")
    assert rc == 1
    last = err.strip().splitlines()[-1]
    assert last.startswith("quadhinf identify: error: no excitation found") and "Traceback" not in err


def test_identify_unknown_content(tmp_path, run_main):
    f = tmp_path / "flight.bbl"
    f.write_bytes(b"nothing of a log")
    rc, _, err = run_main("identify", str(f), "--axis", "roll")
    assert rc == 1 and "--format" in err


REAL = [(ULG, ("rate", "actuator"), None), (BIN, ("rate", "actuator"), None),
        (BFL, ("rate", "actuator"), 200.0)]


@pytest.mark.parametrize("path,signals,fs", REAL, ids=[r[0].name for r in REAL])
def test_identification_runs_on_rate_and_actuator(path, signals, fs):
    if not path.is_file():
        pytest.skip(f"{path.name} absent")
    from quadhinf.ident import fit_tf

    log = quiet(open_log, path)
    for signal in signals:
        (t0, t1), *_ = find_excitation(log, "roll", signal=signal)
        e = quiet(log.experiment, "roll", signal, t0=t0, t1=t1, fs=fs)
        table = fit_tf(e, poles=[2], zeros=[0, 1])
        fits = [r["fit_percent"] for r in table.rows]
        assert len(fits) == 2 and all(np.isfinite(fits))
        if signal == "rate":  # the closed rate loop follows its setpoint: a useful linear model
            assert max(fits) > 40, (signal, fits)
