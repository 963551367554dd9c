"""Firmware controller models: scalings pinned against numbers worked out by hand from each firmware's source,
and each model checked sample by sample against a transcription of the firmware's own loop."""

import math

import control as ct
import numpy as np
import pytest
from quadhinf import autopilot as ap
from quadhinf.autopilot import ardupilot, betaflight, filters, px4

RNG = np.random.default_rng(3)
N = 400


def _run(ss: ct.StateSpace, r: np.ndarray, y: np.ndarray) -> np.ndarray:
    return ct.forced_response(ss, U=np.vstack([r, y])).outputs.ravel()


def _signals():
    return RNG.standard_normal(N), RNG.standard_normal(N)


AP34 = {"ATC_RAT_RLL_P": 0.0656, "ATC_RAT_RLL_I": 0.164, "ATC_RAT_RLL_D": 0.0036, "ATC_RAT_RLL_FILT": 20.0,
        "ATC_RAT_RLL_IMAX": 0.222, "ATC_ANG_RLL_P": 8.34, "SCHED_LOOP_RATE": 400.0, "ATC_RATE_FF_ENAB": 1.0}
AP4 = {"ATC_RAT_PIT_P": 0.135, "ATC_RAT_PIT_I": 0.135, "ATC_RAT_PIT_D": 0.0036, "ATC_RAT_PIT_FF": 0.02,
       "ATC_RAT_PIT_FLTT": 20.0, "ATC_RAT_PIT_FLTE": 10.0, "ATC_RAT_PIT_FLTD": 20.0, "ATC_ANG_PIT_P": 4.5,
       "SCHED_LOOP_RATE": 400.0}
AP33 = {"RATE_RLL_P": 0.15, "RATE_RLL_I": 0.1, "RATE_RLL_D": 0.004, "RATE_RLL_FILT": 20.0, "STB_RLL_P": 4.5,
        "FRAME": 1.0}
PX4 = {"MC_ROLLRATE_P": 0.14, "MC_ROLLRATE_I": 0.3, "MC_ROLLRATE_D": 0.004, "MC_ROLLRATE_K": 1.0,
       "MC_ROLLRATE_FF": 0.0, "MC_ROLL_P": 6.5, "IMU_GYRO_CUTOFF": 60.0, "IMU_DGYRO_CUTOFF": 30.0,
       "IMU_GYRO_RATEMAX": 0}
BF = {"rollPID": "77,119,83", "pitchPID": "84,126,90", "looptime": "125", "pid_process_denom": "1",
      "feedforward_weight": "139,147,139", "d_min": "55,59,0", "dterm_filter_type": "0",
      "dterm_lowpass_hz": "150", "dterm_lowpass_dyn_hz": "84,204", "dterm_filter2_type": "0",
      "dterm_lowpass2_hz": "180"}


# ---------------------------------------------------------------- scalings pinned by hand


def test_lowpass_alpha_by_hand():
    # calc_lowpass_alpha_dt (AP_Math.cpp) / pt1FilterGain (filter.c): rc = 1/(2 pi 20) = 7.957747e-3 s,
    # alpha = 0.0025 / (0.0025 + 7.957747e-3) = 0.2390572
    assert filters.lowpass_alpha(0.0025, 20.0) == pytest.approx(0.2390572, rel=1e-6)
    assert filters.lowpass_alpha(0.0025, 0.0) == 1.0


def test_px4_biquad_by_hand():
    # LowPassFilter2p, fs = 1000, fc = 30: ohm = tan(pi 0.03) = 0.0945278, c = 1 + sqrt2 ohm + ohm^2 = 1.1426147,
    # b0 = ohm^2 / c = 0.0078202, a1 = 2 (ohm^2 - 1)/c = -1.7347257, a2 = (1 - sqrt2 ohm + ohm^2)/c = 0.7660066
    b, a = filters.biquad_px4(1e-3, 30.0)
    np.testing.assert_allclose(b, [0.0078202, 0.0156404, 0.0078202], rtol=2e-5)
    np.testing.assert_allclose(a, [1.0, -1.7347257, 0.7660066], rtol=2e-6)


@pytest.mark.parametrize("design", [filters.biquad_px4, filters.biquad_betaflight])
def test_biquads_are_butterworth(design):
    # unit DC gain and -3 dB at the cutoff (PX4: prewarped bilinear; Betaflight: RBJ cookbook with Q = 1/sqrt2)
    dt, fc = 1 / 8000, 150.0
    b, a = design(dt, fc)
    h = ct.tf(b, a, dt)
    assert abs(ct.evalfr(h, 1.0)) == pytest.approx(1.0, abs=1e-12)
    assert abs(ct.evalfr(h, np.exp(2j * math.pi * fc * dt))) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert design(dt, 0.0) == filters.IDENTITY


def test_ardupilot_3_3_scaling_by_hand():
    # 3.3: error in centideg/s (DEGX100 = 5729.57795), output on +-4500, X mixer factor cos45:
    # 0.15 * 5729.57795 / 4500 * 0.7071068 = 0.1350474; ArduCopter 3.4 converted with the rounded 0.9 (0.135)
    c = ardupilot.controller(AP33, "roll")
    assert c.gains["kp"] == pytest.approx(0.1350474, rel=1e-6)
    assert c.gains["kp"] == pytest.approx(0.15 * ardupilot.CONVERSION_X, rel=1e-3)
    assert c.gains["ki"] == pytest.approx(0.1 * 1.2732395 * 0.7071068, rel=1e-6)
    plus = ardupilot.controller({**AP33, "FRAME": 0.0}, "roll")
    assert plus.gains["kp"] == pytest.approx(0.15 * 1.2732395, rel=1e-6)  # 4/pi; ArduPilot rounds to 1.27
    assert plus.gains["kp"] == pytest.approx(0.15 * ardupilot.CONVERSION_PLUS, rel=3e-3)
    assert c.gains["angle_p"] == 4.5  # STB_RLL_P -> ATC_ANG_RLL_P unscaled (rad/s per rad = cd/s per cd)
    back = ardupilot.params_from_gains(c, c.gains)
    assert back == pytest.approx({"RATE_RLL_P": 0.15, "RATE_RLL_I": 0.1, "RATE_RLL_D": 0.004, "STB_RLL_P": 4.5})


def test_ardupilot_eras_and_names():
    assert ardupilot.era(AP34, "roll") == "3.4"
    assert ardupilot.era(AP4, "pitch") == "4.x"
    assert ardupilot.era(AP33, "roll") == "3.3"
    assert ardupilot.controller(AP34, "roll").dt == 1 / 400
    assert set(ardupilot.controller(AP4, "pitch").tunable) == {"ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D"}
    with pytest.raises(ValueError, match="ATC_RAT_PIT_P or RATE_PIT_P"):
        ardupilot.controller(AP34, "pitch")


def test_px4_rate_k_scales_pid_not_ff():
    c = px4.controller({**PX4, "MC_ROLLRATE_K": 2.0, "MC_ROLLRATE_FF": 0.05}, "roll")
    assert c.gains == pytest.approx({"kp": 0.28, "ki": 0.6, "kd": 0.008, "kff": 0.05, "angle_p": 6.5})
    assert px4.params_from_gains(c, {"kp": 0.28, "kd": 0.01}) == pytest.approx({"MC_ROLLRATE_P": 0.14,
                                                                              "MC_ROLLRATE_D": 0.005})
    assert c.dt == 1e-3  # IMU_GYRO_RATEMAX 0: full gyro rate, 1 kHz default
    assert px4.controller({**PX4, "IMU_GYRO_RATEMAX": 400}, "roll").dt == 1 / 400


def test_betaflight_scaling_by_hand():
    # pid.h: P 77 -> Kp = 0.032029 * 77 = 2.466233 per deg/s of pidSum; per rad/s and per full mixer (1000):
    # 2.466233 * 57.29578 / 1000 = 0.1413047.  I 119 -> 0.244381 * 119 = 29.08134 -> 1.666238;
    # D-min 55 (D-min on) -> 0.000529 * 55 = 0.029095 -> 1.667021e-3;
    # F 139 -> 0.013754 * 1.39 = 0.01911806 -> 1.095384e-3
    c = betaflight.controller(BF, "roll")
    assert c.gains["kp"] == pytest.approx(0.1413047, rel=1e-6)
    assert c.gains["ki"] == pytest.approx(1.666238, rel=1e-6)
    assert c.gains["kd"] == pytest.approx(1.667021e-3, rel=1e-6)
    assert c.gains["kff"] == pytest.approx(1.095384e-3, rel=1e-6)
    assert betaflight.controller(BF, "roll", d_gain="max").gains["kd"] == pytest.approx(0.000529 * 83 * 0.05729578)
    assert c.dt == pytest.approx(125e-6)
    assert c.angle is None
    assert betaflight.params_from_gains(c, c.gains) == {"p_roll": 77, "i_roll": 119, "d_min_roll": 55,
                                                        "d_roll": 83, "f_roll": 139}
    assert betaflight.controller(BF, "pitch").gains["kp"] == pytest.approx(0.032029 * 84 * 0.05729578)


# ---------------------------------------------------------------- models against the firmwares' loops


def _lp(alpha, x):
    out, s = np.empty_like(x), 0.0
    for k, v in enumerate(x):
        s += alpha * (v - s)
        out[k] = s
    return out


def test_ardupilot_3_4_against_set_input_filter_d():
    c = ardupilot.controller(AP34, "roll")
    r, y = _signals()
    dt, a = c.dt, filters.lowpass_alpha(c.dt, 20.0)
    kp, ki, kd = 0.0656, 0.164, 0.0036
    u, inp, deriv, integ = np.empty(N), 0.0, 0.0, 0.0
    for k in range(N):  # AC_PID::set_input_filter_d, get_p/get_i/get_d (3.4), IMAX not reached
        e = r[k] - y[k]
        deriv += a * ((e - inp) / dt - deriv)
        inp = e
        integ += e * ki * dt
        u[k] = kp * inp + integ + kd * deriv
    np.testing.assert_allclose(_run(c.rate.controller(), r, y), u, atol=1e-9)


def test_ardupilot_4_against_update_all():
    c = ardupilot.controller(AP4, "pitch")
    r, y = _signals()
    dt = c.dt
    at, ae, ad = (filters.lowpass_alpha(dt, f) for f in (20.0, 10.0, 20.0))
    tgt = err = der = integ = 0.0
    u = np.empty(N)
    for k in range(N):  # AC_PID::update_all + get_ff (rate_controller_run adds FF), from a zero state
        last = err
        tgt += at * (r[k] - tgt)
        err += ae * ((tgt - y[k]) - err)
        der += ad * ((err - last) / dt - der)
        integ += err * 0.135 * dt
        u[k] = err * 0.135 + integ + der * 0.0036 + tgt * 0.02
    np.testing.assert_allclose(_run(c.rate.controller(), r, y), u, atol=1e-9)


def test_px4_against_rate_control_update():
    c = px4.controller(PX4, "roll")
    dt = c.dt
    w_raw = np.cumsum(RNG.standard_normal(N)) * 0.05  # the gyro before the filters
    r = RNG.standard_normal(N)
    bg, ag = filters.biquad_px4(dt, 60.0)
    bd, adg = filters.biquad_px4(dt, 30.0)
    from scipy.signal import lfilter

    y = lfilter(bg, ag, w_raw)  # vehicle_angular_velocity (logged)
    accel = lfilter(bd, adg, np.diff(w_raw, prepend=0.0) / dt)  # angular acceleration
    u, integ = np.empty(N), 0.0
    for k in range(N):  # RateControl::update: output with the old integral, then updateIntegral
        e = r[k] - y[k]
        u[k] = 0.14 * e + integ - 0.004 * accel[k]
        integ += 0.3 * e * dt
    np.testing.assert_allclose(_run(c.rate.controller(), r, y), u, atol=1e-8)


def test_betaflight_against_pid_controller():
    c = betaflight.controller(BF, "roll")
    dt = c.dt
    r_deg, y_deg = np.cumsum(RNG.standard_normal((2, N)), axis=1)
    k1, k2 = filters.lowpass_alpha(dt, 84.0), filters.lowpass_alpha(dt, 180.0)
    d_f = _lp(k2, _lp(k1, y_deg))  # gyroRateDterm: dterm_lowpass (dyn min 84 Hz) then dterm_lowpass2, PT1
    kp, ki, kd, kf = 0.032029 * 77, 0.244381 * 119, 0.000529 * 55, 0.013754 * 1.39
    pid_sum, integ = np.empty(N), 0.0
    for k in range(N):
        e = r_deg[k] - y_deg[k]
        integ = integ + ki * dt * e
        d = -(d_f[k] - (d_f[k - 1] if k else 0.0)) / dt
        f = kf * (r_deg[k] - (r_deg[k - 1] if k else 0.0)) / dt
        pid_sum[k] = kp * e + integ + kd * d + f
    u = _run(c.rate.controller(), np.radians(r_deg), np.radians(y_deg))
    np.testing.assert_allclose(u, pid_sum / 1000.0, rtol=1e-9, atol=1e-9)


def test_angle_loops():
    c = ardupilot.controller(AP34, "roll")
    ca = c.angle.controller()
    r, y = _signals()
    u = _run(ca, r, y)
    # sqrt_controller linear part + the target's rate fed forward (ATC_RATE_FF_ENAB 1)
    np.testing.assert_allclose(u, 8.34 * (r - y) + np.diff(r, prepend=0.0) / c.dt, atol=1e-9)
    off = ardupilot.controller({**AP34, "ATC_RATE_FF_ENAB": 0.0}, "roll")
    np.testing.assert_allclose(_run(off.angle.controller(), r, y), 8.34 * (r - y), atol=1e-12)
    np.testing.assert_allclose(_run(px4.controller(PX4, "roll").angle.controller(), r, y), 6.5 * (r - y))


def test_detect_and_dispatch():
    assert ap.detect(AP34) == "ardupilot" and ap.detect(PX4) == "px4" and ap.detect(BF) == "betaflight"
    assert ap.controller(PX4, "roll").firmware == "px4"
    assert ap.firmware_module("ArduCopter").NAME == "ardupilot"
    with pytest.raises(ValueError, match="cannot tell the firmware"):
        ap.detect({"FOO": 1})
    with pytest.raises(ValueError, match="firmware must be one of"):
        ap.controller(PX4, "roll", firmware="paparazzi")


def test_with_params_and_bad_input():
    c = px4.controller(PX4, "roll")
    assert c.with_params({"MC_ROLLRATE_P": 0.2}).gains["kp"] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="does not use"):
        c.with_params({"NOPE": 1.0})
    with pytest.raises(ValueError, match="MC_ROLLRATE_P"):
        px4.controller({**PX4, "MC_ROLLRATE_P": float("nan")}, "roll")
    with pytest.raises(TypeError, match="params must be a mapping"):
        px4.controller([1, 2], "roll")
    with pytest.raises(ValueError, match="looptime"):
        betaflight.controller({**BF, "looptime": "0"}, "roll")
    with pytest.raises(ValueError, match="axis"):
        px4.controller(PX4, "yaw")
