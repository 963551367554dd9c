"""The blackbox decoder: against Betaflight's reference decoder on the real logs (values from blackbox_decode),
and on synthetic logs of both data versions, several logs per file, cut short and corrupted."""

import struct

import numpy as np
import pytest
from blackbox_synth import flight, write_log
from quadhinf import _core
from quadhinf.io import LogWarning, open_log, read_blackbox
from shared_logs import BENCH, BFL

# rows of betaflight/blackbox-tools' blackbox_decode output: frame index -> (time us, gyroADC[0], gyroADC[1],
# motor[0])
REFERENCE = {
    BFL: (0, {0: (452208896, -1, 0, 158), 999: (453222771, 1, 20, 640), 8000: (460327772, 0, 2, 293),
              16773: (469230773, 14, -100, 727)}),
    BENCH: (1, {0: (191882474, -2, 0, 165), 12345: (216669146, 18, 13, 256), 24891: (241860649, -1, -1, 180)}),
}


@pytest.mark.parametrize("path", list(REFERENCE), ids=[p.name for p in REFERENCE])
def test_decoder_matches_reference_decoder(path):
    if not path.is_file():
        pytest.skip(f"{path.name} absent")
    index, rows = REFERENCE[path]
    d = _core.blackbox_decode(path.read_bytes(), index)
    names = d["names"]
    cols = [names.index(n) for n in ("time", "gyroADC[0]", "gyroADC[1]", "motor[0]")]
    by_time = {int(r[0]): r for r in d["values"]}
    for t_us, g0, g1, m0 in rows.values():
        r = by_time[t_us]
        assert [int(r[c]) for c in cols] == [t_us, g0, g1, m0]
    assert d["ended"] and d["corrupt_frames"] == 0
    assert d["values"].shape[0] >= max(rows) + 1


def _bits(x: float) -> str:
    return "0x" + struct.pack(">f", x).hex()


CLEANFLIGHT = {"Firmware type": "Cleanflight", "gyro_scale": _bits(1 / 16.4), "minthrottle": "1150",
               "rollPID": "40,30,23", "looptime": "3500"}
BETAFLIGHT35 = {"Firmware type": "Cleanflight", "Firmware revision": "Betaflight 3.5.7 (b1f5bd8ff) OMNIBUSF4",
                "gyro_scale": _bits(1.0), "rollPID": "46,45,25", "looptime": "125", "pid_process_denom": "2"}


def _files(tmp_path):
    t, sp, gyro, err = flight(n=1500)
    v1 = write_log(t, {"axisP[0]": err, "axisP[1]": -err, "axisI[0]": err // 4, "axisI[1]": 0 * err,
                       "gyroADC[0]": gyro, "gyroADC[1]": -gyro}, version=1, firmware=CLEANFLIGHT)
    v2 = write_log(t, {"axisP[0]": err, "axisP[1]": -err, "axisI[0]": err // 3, "axisI[1]": 0 * err,
                       "setpoint[0]": sp, "setpoint[1]": -sp, "setpoint[2]": 0 * sp,
                       "gyroADC[0]": gyro, "gyroADC[1]": -gyro, "axisD[0]": err // 5}, version=2,
                   firmware=BETAFLIGHT35)
    p = tmp_path / "two.bbl"
    p.write_bytes(v1 + v2)
    return p, (t, sp, gyro, err), v2


def test_synthetic_logs_both_versions_in_one_file(tmp_path):
    p, (t, sp, gyro, err), _ = _files(tmp_path)
    assert len(_core.blackbox_log_starts(p.read_bytes())) == 2
    old = open_log(p, log_index=1)
    assert old.firmware["name"] == "Cleanflight" and old.signals == ("actuator",)  # no setpoint logged then
    e = old.experiment("roll", "actuator")
    # Cleanflight's gyro_scale gives deg/s per count: 1/16.4 here
    assert np.allclose(e.output, np.interp(e.t, (t - t[0]) * 1e-6, np.radians(gyro / 16.4)), atol=1e-6)
    assert np.allclose(e.reference, np.interp(e.t, (t - t[0]) * 1e-6, err + err // 4), atol=1e-9)
    assert old.params["rollPID"] == [40, 30, 23]
    new = open_log(p, log_index=2)
    assert new.firmware["version"] == "3.5.7" and new.firmware["loop_rate_hz"] == 4000
    r = new.experiment("pitch", "rate")
    assert np.allclose(r.reference, np.interp(r.t, (t - t[0]) * 1e-6, np.radians(-sp)), atol=1e-9)
    assert np.allclose(r.output, np.interp(r.t, (t - t[0]) * 1e-6, np.radians(-gyro)), atol=1e-9)
    a = new.experiment("roll", "actuator")
    assert a.meta["reference_field"] == "axisP[0]+axisI[0]+axisD[0]"
    with pytest.warns(LogWarning, match="holds 2 logs.*using #2"):
        open_log(p)


def test_synthetic_log_cut_short_and_corrupted(tmp_path):
    t, sp, gyro, err = flight(n=1200)
    fields = {"axisP[0]": err, "axisP[1]": -err, "axisI[0]": err, "axisI[1]": err, "setpoint[0]": sp,
              "setpoint[1]": sp, "setpoint[2]": sp, "gyroADC[0]": gyro, "gyroADC[1]": gyro}
    cut = tmp_path / "cut.bbl"
    cut.write_bytes(write_log(t, fields, version=2, firmware=BETAFLIGHT35, cut=700))
    with pytest.warns(LogWarning, match=r"cut short \(no end-of-log event\): read 700 frames"):
        e = read_blackbox(cut, "roll")
    assert e.duration == pytest.approx(699 / 500, abs=1e-6)
    whole = write_log(t, fields, version=2, firmware=BETAFLIGHT35)
    mid = len(whole) // 2
    bad = tmp_path / "bad.bbl"
    bad.write_bytes(whole[:mid] + bytes(range(7, 47)) + whole[mid:])
    with pytest.warns(LogWarning, match=r"corrupt or out-of-sequence frame\(s\) skipped"):
        log = open_log(bad)
    # the frames up to the next I-frame after the damage are lost, the rest are exact
    assert 1100 < log.info["frames"] < 1200
    out = log.loop("roll", "rate").out
    k = np.round(out.t * 500).astype(int)
    assert np.allclose(out.values, np.radians(gyro[k]), atol=1e-12)
    with pytest.warns(LogWarning, match=r"gap\(s\) in the data"):
        log.experiment("roll", "rate")


def test_not_a_blackbox_log(tmp_path):
    p = tmp_path / "x.bbl"
    p.write_bytes(b"H Product:Blackbox flight data recorder by Nicholas Sherlock\nH Data version:2\nI\x01\x02")
    with pytest.raises(ValueError, match=r"x\.bbl.*Field I name"):
        open_log(p)
    p.write_bytes(b"H Product:Blackbox flight data recorder by Nicholas Sherlock\nH Data version:7\n"
                  b"H Field I name:loopIteration,time\nH Field I predictor:0,0\nH Field I encoding:1,1\n"
                  b"H Field P predictor:6,2\nH Field P encoding:9,0\n")
    with pytest.raises(ValueError, match="data version 7"):
        open_log(p)
