"""open_log and the readers on every signal: the four real logs (skipped when absent) and synthetic logs of the
older formats written here; corrupt, cut-short and rewritten files."""

import os
import pathlib
import warnings

import numpy as np
import pytest
from dataflash_synth import copter4_log, copter32_log
from quadhinf import Experiment
from quadhinf.io import LogWarning, open_log, read_blackbox, read_dataflash, read_ulog
from shared_logs import BENCH, BFL, BIN, ULG, need


def quiet_log(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogWarning)
        return open_log(path, **kw)


def quiet_cut(log, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogWarning)
        return log.experiment(*args, **kw)


def _write(p, data):
    """``data`` written to the file ``p``; returns ``p``."""
    p.write_bytes(data)
    return p


REAL = [
    (ULG, ("angle", "rate", "actuator"), "PX4", "MC_ROLLRATE_P"),
    (BIN, ("angle", "rate", "actuator"), "ArduPilot", "ATC_RAT_RLL_P"),
    (BFL, ("rate", "actuator"), "Betaflight", "rollPID"),
    (BENCH, ("rate", "actuator"), "Betaflight", "rollPID"),
]


@pytest.mark.parametrize("path,signals,firmware,param", REAL, ids=[r[0].name for r in REAL])
def test_real_logs_every_signal(path, signals, firmware, param):
    if not path.is_file():
        pytest.skip(f"{path.name} absent")
    log = quiet_log(path)
    assert log.signals == signals
    assert log.firmware["name"] == firmware and log.firmware["version"][0].isdigit()
    assert param in log.params
    for signal in signals:
        for axis in ("roll", "pitch"):
            e = quiet_cut(log, axis, signal)
            assert isinstance(e, Experiment) and e.axis == axis and e.meta["signal"] == signal
            assert e.meta["firmware"]["name"] == firmware and param in e.meta["params"]
            assert e.input is not None and np.all(np.isfinite(e.input))
            if signal in ("angle", "rate"):
                assert e.meta["output_unit"] == ("rad" if signal == "angle" else "rad/s")
            # measured rates of a multirotor: below 20 rad/s (1150 deg/s), not degrees
            if signal != "angle":
                assert np.max(np.abs(e.output)) < 20


@need(ULG)
def test_ulog_loops_track():
    log = quiet_log(ULG)
    assert log.firmware["version"].startswith("1.11")
    rate = log.experiment("roll", "rate", t0=10, t1=50)
    assert np.corrcoef(rate.reference, rate.output)[0, 1] > 0.8
    assert rate.fs == pytest.approx(50, rel=0.05)
    act = log.experiment("pitch", "actuator")
    assert act.meta["reference_field"] == "actuator_controls_0.control[1]"
    assert act.meta["input_field"] == "vehicle_rates_setpoint.pitch"


@need(BIN)
def test_dataflash_loops_and_params():
    log = quiet_log(BIN)
    assert log.firmware["version"] == "3.4-rc2" and log.firmware["loop_rate_hz"] == 400
    assert log.params["ATC_ANG_RLL_P"] == pytest.approx(8.3386, abs=1e-3)
    rate = quiet_cut(log, "roll", "rate", t0=180, t1=220)
    assert rate.meta["reference_field"] == "RATE.RDes" and np.corrcoef(rate.reference, rate.output)[0, 1] > 0.8
    angle = quiet_cut(log, "pitch", t0=180, t1=220)
    assert angle.meta["input_field"] == "RATE.PDes"
    # the log has real logging gaps; they are named, not silently bridged
    with pytest.warns(LogWarning, match=r"gap\(s\).*24\.9"):
        log.experiment("roll", "angle", t1=60)


@need(BFL)
def test_blackbox_rate_mode_flight():
    e = quiet_cut(quiet_log(BFL), "roll", "rate")
    assert e.fs == pytest.approx(1000, rel=0.01) and e.duration == pytest.approx(17, abs=0.5)
    assert np.corrcoef(e.reference, e.output)[0, 1] > 0.9
    assert np.degrees(np.max(np.abs(e.reference))) == pytest.approx(31, abs=2)
    assert e.meta["params"]["rollPID"] == [77, 119, 83] and e.meta["firmware"]["loop_rate_hz"] == 8000
    with pytest.raises(ValueError, match="signal='angle'.*carries: rate, actuator"):
        read_blackbox(BFL, "roll", signal="angle")


@need(BENCH)
def test_blackbox_two_logs_in_one_file():
    with pytest.warns(LogWarning, match="holds 2 logs.*using #2"):
        log = open_log(BENCH)
    assert log.info["log_count"] == 2 and log.info["log_index"] == 2
    first = quiet_log(BENCH, log_index=1)
    assert first.info["frames"] < 200
    e = read_blackbox(BENCH, "pitch", log_index=2)
    assert e.duration == pytest.approx(50, abs=1) and e.fs == pytest.approx(500, rel=0.01)
    assert np.all(e.reference == 0)  # a bench log: no stick input
    with pytest.raises(ValueError, match="log_index must be in 1..2"):
        read_blackbox(BENCH, "roll", log_index=3)
    with pytest.raises(TypeError, match="log_index"):
        open_log(BENCH, log_index="2")


def test_dataflash_timems_era(tmp_path):
    data, t, sp = copter32_log()
    p = _write(tmp_path / "copter32.bin", data)
    log = open_log(p)
    assert log.info["time_field"] == "TimeMS" and log.firmware["version"] == "3.2.1"
    assert log.params == {"RATE_RLL_P": 0.15, "STB_RLL_P": 4.5, "RATE_PIT_P": 0.14, "STB_PIT_P": 4.4}
    assert log.firmware["loop_rate_hz"] == 400
    e = read_dataflash(p, "roll")
    assert e.fs == pytest.approx(25) and e.t[0] == 0
    assert np.allclose(e.reference, np.interp(e.t, t, sp), atol=1e-4)  # centidegrees -> rad
    assert read_dataflash(p, "pitch").reference == pytest.approx(-e.reference, abs=1e-12)
    with pytest.raises(ValueError, match="signal='rate'.*carries: angle"):
        read_dataflash(p, "roll", signal="rate")
    with pytest.raises(ValueError, match="signal must be one of"):
        read_dataflash(p, "roll", signal="torque")


def test_dataflash_4x_era_rate_actuator_instances_sysid(tmp_path):
    data, t, sp = copter4_log()
    p = _write(tmp_path / "copter4.bin", data)
    log = open_log(p)
    assert log.info["time_field"] == "TimeUS" and log.firmware["version"] == "4.3.7"
    assert log.params["ATC_RAT_RLL_P"] == 0.135 and log.firmware["loop_rate_hz"] == 400
    assert log.markers == [(pytest.approx(20.0), pytest.approx(35.0), "roll")]
    rate = log.experiment("roll", "rate")
    act = log.experiment("roll", "actuator")
    assert rate.meta["reference_field"] == "RATE.RDes" and act.meta["reference_field"] == "RATE.ROut"
    assert np.allclose(act.reference, 0.01 * np.degrees(act.input), atol=1e-6)
    from quadhinf.io.dataflash import DataFlashFile

    df = DataFlashFile(data, "copter4")
    assert df.instance_column("IMU") == "I"
    assert np.allclose(df.instance("IMU", 1)["GyrX"] - df.instance("IMU", 0)["GyrX"], 1.0, atol=1e-6)


def test_dataflash_pidr_when_rate_missing(tmp_path):
    data, _, _ = copter4_log(sysid=None)
    p = _write(tmp_path / "norate.bin", data.replace(b"RATE", b"RATX"))  # the RATE message renamed away
    e = read_dataflash(p, "roll", signal="rate")
    assert e.meta["reference_field"] == "PIDR.Tar" and e.meta["output_field"] == "PIDR.Act"


def test_dataflash_zeroed_block_and_cut_short(tmp_path):
    data, _, _ = copter4_log(sysid=None)
    a, b = len(data) // 3, len(data) // 2
    p = _write(tmp_path / "zeroed.bin", data[:a] + bytes(b - a) + data[b:])
    with pytest.warns(LogWarning, match=r"skipped \d+ bytes"):
        log = open_log(p)
    with pytest.warns(LogWarning, match=r"gap\(s\) in the data"):
        log.experiment("roll")
    cut = _write(tmp_path / "cut.bin", data[:-5])
    with pytest.warns(LogWarning, match=r"cut short.*read \d+ of \d+ bytes"):
        e = read_dataflash(cut, "roll")
    assert e.duration > 35
    # a window that lies inside the lost block is an error, not a straight line
    t_gap = [g for g in quiet_cut(log, "roll").meta["gaps"] if g[1] - g[0] > 3][0]
    with pytest.raises(ValueError, match="falls in a gap"):
        quiet_cut(log, "roll", t0=t_gap[0] + 0.5, t1=t_gap[1] - 0.5)


def test_cache_keyed_on_content(tmp_path):
    data, _, _ = copter4_log(sysid=None)
    p = _write(tmp_path / "same.bin", data)
    st = p.stat()
    first = read_dataflash(p, "roll")
    # the same size and mtime, different bytes: a flipped sign of every DesRoll
    flipped = copter4_log(sysid=None)[0]
    assert len(flipped) == len(data)
    w = bytearray(data)
    i = w.find(b"\xa3\x95\x83")  # first ATT message: scale its DesRoll float by -1
    while i >= 0:
        v = np.frombuffer(bytes(w[i + 11:i + 15]), "<f4")[0]
        w[i + 11:i + 15] = np.float32(-v).tobytes()
        i = w.find(b"\xa3\x95\x83", i + 3)
    p.write_bytes(bytes(w))
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert p.stat().st_mtime_ns == st.st_mtime_ns and p.stat().st_size == st.st_size
    second = read_dataflash(p, "roll")
    assert np.allclose(second.reference, -first.reference)


@need(ULG)
def test_ulog_followed_by_zeros_and_cut_short(tmp_path):
    raw = ULG.read_bytes()
    z = _write(tmp_path / "zeros.ulg", raw + bytes(30 << 20))
    with pytest.warns(LogWarning, match=r"skipped 31457280 bytes of zeros"):
        e = read_ulog(z, "roll")
    assert e.duration == pytest.approx(58.4, abs=0.2)
    cut = _write(tmp_path / "cut.ulg", raw[: len(raw) // 2 + 7])
    with pytest.warns(LogWarning, match=r"cut short.*read \d+ of \d+ bytes"):
        half = read_ulog(cut, "roll")
    assert 10 < half.duration < 50


def test_permission_error_is_reported_as_such(tmp_path, monkeypatch):
    p = _write(tmp_path / "locked.ulg", b"ULog\x01\x12\x35" + bytes(100))

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(pathlib.Path, "read_bytes", denied)
    with pytest.raises(PermissionError, match="permission denied"):
        read_ulog(p, "roll")


@need(ULG)
def test_fs_checked_against_memory():
    with pytest.raises(ValueError, match=r"fs gives \d+ samples, about .* GiB"):
        read_ulog(ULG, "roll", fs=1e7)
    with pytest.raises(ValueError, match="fs must be positive"):
        read_ulog(ULG, "roll", fs=-1)


def test_format_sniffed_not_from_extension(tmp_path):
    data, _, _ = copter32_log()
    p = _write(tmp_path / "flight.ulg", data)  # a DataFlash log with the wrong extension
    assert open_log(p).format == "dataflash"
    with pytest.raises(ValueError, match="is a dataflash log, not ulog"):
        read_ulog(p, "roll")
    e = _write(tmp_path / "empty.bin", b"")
    with pytest.raises(ValueError, match="empty"):
        read_dataflash(e, "roll")


@need(ULG)
@pytest.mark.parametrize("layout,fields", [
    ("px4_18_layout", {"rate": "vehicle_attitude.rollspeed", "actuator": "actuator_controls_0.control[0]"}),
    ("px4_114_layout", {"angle": "vehicle_attitude_setpoint.q_d", "actuator": "vehicle_torque_setpoint.xyz[0]",
                        "rate": "vehicle_rates_setpoint.roll"}),
])
def test_ulog_older_and_newer_topic_layouts(tmp_path, layout, fields):
    import ulog_synth

    p = tmp_path / f"{layout}.ulg"
    getattr(ulog_synth, layout)(ULG, p)
    ref, log = open_log(ULG), open_log(p)
    assert log.signals == ("angle", "rate", "actuator")
    for signal in ("angle", "rate", "actuator"):
        e, r = log.experiment("roll", signal), ref.experiment("roll", signal)
        assert fields.get(signal, e.meta["reference_field"]) in (e.meta["reference_field"], e.meta["output_field"])
        # the same flight whichever layout carried it (instance 0 of the doubled angular velocity, not the spare)
        assert np.corrcoef(np.interp(r.t, e.t, e.output), r.output)[0, 1] > 0.97
        assert np.max(np.abs(e.output)) < 20


def test_corrupt_timestamp_dropped_with_warning(tmp_path):
    data, _, _ = copter4_log(sysid=None)
    w = bytearray(data)
    i = w.find(b"\xa3\x95\x83", len(w) // 2)  # an ATT message half way: its TimeUS set 3 hours ahead
    us = int.from_bytes(w[i + 3:i + 11], "little") + 3 * 3600 * 10**6
    w[i + 3:i + 11] = us.to_bytes(8, "little")
    p = _write(tmp_path / "stamp.bin", bytes(w))
    with pytest.warns(LogWarning, match=r"ATT.DesRoll: 1 sample\(s\) with timestamps out of sequence dropped"):
        log = open_log(p)
    assert log.experiment("roll").duration == pytest.approx(40, abs=0.1)


def _flipped_reads(data: bytes, suffix: str, tmp_path, n: int, signal: str):
    """Open ``data`` with one bit flipped at n seeded positions: (duration or None, warned, error text)."""
    from quadhinf.io.log import _CACHE

    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        b = bytearray(data)
        pos = int(rng.integers(len(b)))
        b[pos] ^= 1 << int(rng.integers(8))
        p = _write(tmp_path / f"flip{k}{suffix}", bytes(b))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                e = open_log(p).experiment("roll", signal)
                out.append((e.duration, any(issubclass(w.category, LogWarning) for w in caught), ""))
            except ValueError as exc:
                assert p.name in str(exc) or "signal" in str(exc)
                out.append((None, True, str(exc)))
        _CACHE.clear()
    return out


@pytest.mark.parametrize("kind", ["dataflash", "blackbox"])
def test_flipped_bits_never_lose_data_silently(tmp_path, kind):
    if kind == "dataflash":
        data, signal, suffix = copter4_log(sysid=None)[0], "angle", ".bin"
    else:
        from blackbox_synth import flight, write_log

        t, sp, gyro, err = flight(n=1000)
        data = write_log(t, {"axisP[0]": err, "axisP[1]": err, "axisI[0]": err, "axisI[1]": err,
                             "setpoint[0]": sp, "setpoint[1]": sp, "setpoint[2]": sp, "gyroADC[0]": gyro,
                             "gyroADC[1]": gyro}, version=2, firmware={"Firmware revision": "Betaflight 4.3.0"})
        signal, suffix = "rate", ".bbl"
    full = quiet_cut(open_log(_write(tmp_path / f"full{suffix}", data)), "roll", signal).duration
    for duration, warned, _ in _flipped_reads(data, suffix, tmp_path, 25, signal):
        if duration is not None and not warned:
            assert duration > 0.95 * full


@need(ULG)
def test_ulog_zeroed_block_named_not_bridged_silently(tmp_path):
    raw = ULG.read_bytes()
    a = len(raw) // 3
    p = _write(tmp_path / "zeroed.ulg", raw[:a] + bytes(600_000) + raw[a + 600_000:])
    with pytest.warns(LogWarning, match="skipped 600008 bytes of zeros"):
        log = open_log(p)
    with pytest.warns(LogWarning, match=r"gap\(s\) in the data.*19\.0\d*\.\.33\.2\d* s"):
        e = log.experiment("roll")
    assert any(b - a > 10 for a, b in e.meta["gaps"])
    with pytest.raises(ValueError, match="falls in a gap"):
        quiet_cut(log, "roll", t0=22, t1=30)
