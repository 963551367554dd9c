"""Parameter files in each firmware's own format: exact text, and read back."""

import pytest
from quadhinf.autopilot import paramfile


def test_ardupilot_param_text(tmp_path):
    text = paramfile.ardupilot_text({"ATC_RAT_RLL_P": 0.0725, "ATC_RAT_RLL_I": 0.1, "SCHED_LOOP_RATE": 400.0},
                                    comment="quadhinf tune\nroll")
    assert text == "# quadhinf tune\n# roll\nATC_RAT_RLL_I,0.1\nATC_RAT_RLL_P,0.0725\nSCHED_LOOP_RATE,400\n"
    p = paramfile.write(tmp_path / "t.param", "ardupilot", {"ATC_RAT_RLL_P": 0.0725})
    assert paramfile.read(p) == {"ATC_RAT_RLL_P": 0.0725}
    # MAVProxy's own save format ("NAME value", space separated) reads back too
    (tmp_path / "m.parm").write_text("ATC_RAT_RLL_P    0.072500\n")
    assert paramfile.read(tmp_path / "m.parm") == {"ATC_RAT_RLL_P": 0.0725}


def test_px4_params_text(tmp_path):
    text = paramfile.px4_text({"MC_ROLLRATE_P": 0.15, "IMU_GYRO_RATEMAX": 400}, types={"IMU_GYRO_RATEMAX": 6})
    lines = text.splitlines()
    assert lines[-2:] == ["1\t1\tIMU_GYRO_RATEMAX\t400\t6", "1\t1\tMC_ROLLRATE_P\t0.149999999999999994\t9"]
    assert "# Vehicle-Id Component-Id Name Value Type" in lines
    p = paramfile.write(tmp_path / "t.params", "px4", {"MC_ROLLRATE_P": 0.15}, vehicle_id=2)
    assert p.read_text().splitlines()[-1].startswith("2\t1\tMC_ROLLRATE_P\t")
    assert paramfile.read(p) == pytest.approx({"MC_ROLLRATE_P": 0.15})
    with pytest.raises(ValueError, match="vehicle_id"):
        paramfile.px4_text({"A": 1.0}, vehicle_id=0)
    with pytest.raises(ValueError, match="types"):
        paramfile.px4_text({"A": 1.0}, types={"A": 4})


def test_betaflight_cli_text(tmp_path):
    text = paramfile.betaflight_text({"p_roll": 80.4, "d_min_roll": 55})
    assert text == "set d_min_roll = 55\nset p_roll = 80\nsave\n"
    p = paramfile.write(tmp_path / "t.txt", "betaflight", {"p_roll": 80})
    assert paramfile.read(p) == {"p_roll": 80.0}


def test_bad_values():
    with pytest.raises(ValueError, match="non-empty"):
        paramfile.ardupilot_text({})
    with pytest.raises(ValueError, match="finite"):
        paramfile.ardupilot_text({"A": float("inf")})
    with pytest.raises(ValueError, match="invalid parameter name"):
        paramfile.ardupilot_text({"A B": 1.0})
    with pytest.raises(ValueError, match="firmware must be one of"):
        paramfile.write("x", "inav", {"A": 1.0})
    with pytest.raises(FileNotFoundError):
        paramfile.read("/nonexistent/file.param")
