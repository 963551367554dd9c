"""Log readers (on the real shared logs, skipped when absent) and the CSV round trip."""

import os

import numpy as np
import pytest
from quadhinf import Experiment
from quadhinf.io import quaternion_to_euler, read_csv, read_dataflash, read_ulog, write_csv
from shared_logs import BIN, ULG

need_ulog = pytest.mark.skipif(not ULG.is_file(), reason="shared PX4 log absent")
need_bin = pytest.mark.skipif(not BIN.is_file(), reason="shared DataFlash log absent")


def _check_tracks(e: Experiment, axis: str):
    assert isinstance(e, Experiment) and e.axis == axis
    assert np.corrcoef(e.reference, e.output)[0, 1] > 0.5
    # radians: tens of degrees of manoeuvre, not tens of "units"
    assert 0.1 < np.max(np.abs(e.output)) < np.pi / 2
    assert 0.1 < np.max(np.abs(e.reference)) < np.pi / 2


@need_ulog
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_read_ulog_both_axes(axis):
    e = read_ulog(ULG, axis)
    _check_tracks(e, axis)
    assert e.fs == pytest.approx(20.0, rel=0.05)
    seg = read_ulog(str(ULG), axis, t0=10.0, t1=50.0)
    assert seg.t[0] >= 10.0 and seg.t[-1] <= 50.0 and seg.duration == pytest.approx(40.0, abs=0.1)


@need_bin
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_read_dataflash_both_axes(axis):
    e = read_dataflash(BIN, axis)
    _check_tracks(e, axis)
    seg = read_dataflash(BIN, axis, t0=180.0, t1=220.0, fs=20.0)
    assert seg.fs == pytest.approx(20.0) and np.corrcoef(seg.reference, seg.output)[0, 1] > 0.9


def test_quaternion_to_euler():
    roll, pitch, yaw = 0.3, -0.2, 1.0
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
         cr * cp * sy - sr * sp * cy)
    assert np.allclose(quaternion_to_euler(*q), (roll, pitch, yaw))


def _exp():
    t = np.arange(300) * 0.002 + 12.0
    r = 0.1 * np.sin(2 * np.pi * t)
    return Experiment(t, r, 0.7 * r + 0.001, axis="roll", input=0.2 * r, name="x", meta={"amp": 5.5, "arr": r})


def test_csv_round_trip(tmp_path):
    e = _exp()
    path = write_csv(e, tmp_path / "e.csv")
    text = path.read_text().splitlines()
    assert "t [s]" in text[4] and "reference [rad]" in text[4]
    back = read_csv(path)
    assert back.axis == "roll" and back.name == "x" and back.meta["amp"] == 5.5
    assert np.array_equal(back.t, e.t)
    assert np.allclose(back.output, e.output, rtol=1e-9, atol=1e-15)
    assert np.allclose(back.input, e.input, rtol=1e-9, atol=1e-15)


def test_csv_units_converted(tmp_path):
    p = tmp_path / "deg.csv"
    t = np.arange(100) * 2.0  # ms
    rows = "\n".join(f"{a:.3f},{b},{c}" for a, b, c in zip(t, np.ones(100), 2 * np.ones(100), strict=True))
    p.write_text("t [ms],reference [deg],output [deg]\n" + rows + "\n")
    e = read_csv(p, axis="pitch")
    assert e.dt == pytest.approx(0.002) and e.reference[0] == pytest.approx(np.radians(1.0))


@pytest.mark.parametrize(
    "content, match",
    [
        ("", "header"),
        ("t [s],reference [rad]\n0,1\n", "output"),
        ("t [fortnights],reference [rad],output [rad]\n" + "0,1,1\n" * 70, "unit"),
        ("t [s],reference [rad],output [rad]\n" + "0,abc,1\n" * 70, "malformed"),
        ("t [s],reference [rad],output [rad]\n" + "".join(f"{i * 0.01},0,1\n" for i in range(70)), "axis"),
        ("# axis: roll\nt [s],reference [rad],output [rad]\n" + "".join(f"{i * 0.01},nan,1\n" for i in range(70)),
         "reference has a non-finite"),
        ("# axis: roll\nt [s],reference [rad],output [rad]\n" + "".join(f"{(i % 35) * 0.01},0,1\n" for i in range(70)),
         "increasing"),
        ("# axis: roll\nt [s],reference [rad],output [rad]\n" + "".join(f"{i * i * 1e-4},0,1\n" for i in range(70)),
         "uniform"),
        ("# axis: yaw\nt [s],reference [rad],output [rad]\n" + "".join(f"{i * 0.01},0,1\n" for i in range(70)),
         "axis"),
    ],
)
def test_csv_bad_input(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(ValueError, match=match):
        read_csv(p)


def test_missing_files(tmp_path):
    for reader in (read_ulog, read_dataflash):
        with pytest.raises(FileNotFoundError, match="not found"):
            reader(tmp_path / "nope.log", "roll")
    with pytest.raises(FileNotFoundError):
        read_csv(tmp_path / "nope.csv")
    with pytest.raises(TypeError, match="path"):
        read_ulog(42, "roll")


def test_garbage_files(tmp_path, capsys):
    g = tmp_path / "garbage.bin"
    g.write_bytes(os.urandom(4096))
    with pytest.raises(ValueError, match="not a readable ULog"):
        read_ulog(g, "roll")
    with pytest.raises(ValueError, match="not a readable DataFlash log"):
        read_dataflash(g, "pitch")
    assert "bad header" not in capsys.readouterr().out


@need_ulog
def test_truncated_ulog_and_bad_segments(tmp_path):
    t = tmp_path / "trunc.ulg"
    t.write_bytes(ULG.read_bytes()[:20000])  # definitions only: the topics never arrive
    with pytest.raises(ValueError, match="vehicle_attitude_setpoint.*missing"):
        read_ulog(t, "roll")
    with pytest.raises(ValueError, match="t0 = 100.0 s is outside"):
        read_ulog(ULG, "roll", t0=100.0)
    with pytest.raises(ValueError, match="t1"):
        read_ulog(ULG, "roll", t0=20.0, t1=10.0)
    with pytest.raises(ValueError, match="at least 64"):
        read_ulog(ULG, "roll", t0=20.0, t1=21.0)
    with pytest.raises(ValueError, match="axis"):
        read_ulog(ULG, "yaw")


@need_bin
def test_truncated_dataflash_and_bad_segments(tmp_path):
    t = tmp_path / "trunc.BIN"
    t.write_bytes(BIN.read_bytes()[:20000])  # format messages only: no ATT yet
    with pytest.raises(ValueError, match="no ATT, RATE or PIDR"):
        read_dataflash(t, "roll")
    with pytest.raises(ValueError, match="t1 = -5.0 s is outside"):
        read_dataflash(BIN, "roll", t1=-5.0)
    with pytest.raises(TypeError, match="t0"):
        read_dataflash(BIN, "roll", t0="start")


@pytest.mark.parametrize("name", ["a\nb", '"quoted" name', "tab\there", "", "# not a comment", "ünïcode"])
def test_csv_name_round_trips(tmp_path, name):
    t = np.arange(100) * 0.01
    e = Experiment(t, np.sin(t), np.cos(t), axis="pitch", name=name)
    back = read_csv(write_csv(e, tmp_path / "n.csv"))
    assert back.name == name and back.axis == "pitch"


def test_csv_keeps_log_meta_and_units(tmp_path):
    from dataflash_synth import copter4_log
    from quadhinf.io import open_log

    p = tmp_path / "c4.bin"
    p.write_bytes(copter4_log(sysid=None)[0])
    e = open_log(p).experiment("roll", "actuator")
    path = write_csv(e, tmp_path / "act.csv")
    header = path.read_text().splitlines()[4]
    assert header == "t [s],reference [1],output [rad/s],input [rad/s]"
    back = read_csv(path)
    assert back.meta["params"]["ATC_RAT_RLL_P"] == 0.135 and back.meta["firmware"]["version"] == "4.3.7"
    assert back.meta["signal"] == "actuator"
    assert np.allclose(back.output, e.output, rtol=1e-9) and np.allclose(back.input, e.input, rtol=1e-9)


def test_csv_old_unquoted_name(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("# axis: roll\n# name: flight 3\nt [s],reference [rad],output [rad]\n"
                 + "".join(f"{i * 0.01},0,1\n" for i in range(70)))
    assert read_csv(p).name == "flight 3"
