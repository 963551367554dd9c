"""End to end on logs made by quadhinf's own nonlinear simulator flying each firmware's rate controller around a
known true airframe, written in the firmware's own log format (ArduPilot DataFlash, Betaflight blackbox, PX4
ULog; the angle loop's retune on the Experiments a log gives): the tune pipeline must replay the flight closely,
and the tuned gains must meet the specs on the TRUE airframe (its hover linearisation and the nonlinear
simulator itself), not only on the model identified from the log."""

import json

import numpy as np
from autopilot_synth import AP, BF, PX4, blackbox_log, experiments, flight_dataflash, flight_ulog, sim_flight, truth
from quadhinf.autopilot import ardupilot, betaflight, nonlinear, paramfile, px4, replay, tune
from quadhinf.autopilot.pipeline import _thirds, tune_log
from quadhinf.cli import main
from quadhinf.sim import fly_rate_controller

SPECS = tune.Specs()
BF_SOFT = {**BF, "rollPID": "20,40,12"}  # a loosely damped tune of the simulator's airframe (3 dB, 20 deg)


def _meets_specs_on_the_truth(old, new, flight):
    af = flight["airframe"]
    G = truth(af)
    m = tune.disk_margin(G, new)
    assert m["stable"] and m["gain_margin_db"] >= SPECS.min_gain_margin_db
    assert m["phase_margin_deg"] >= SPECS.min_phase_margin_deg
    cur, got = tune.loop_metrics(old, G), tune.loop_metrics(new, G)
    assert got["overshoot"] <= max(cur["overshoot"], 100 * SPECS.overshoot) + 2.0
    assert np.isfinite(got["settling_time"])
    # and the true nonlinear airframe (noise, motor limits) flies the new gains: the step settles
    n = int(round(1.5 / new.dt))
    f = fly_rate_controller(new.rate.controller(), np.full(n, nonlinear.STEP_RATE), axis="roll", params=af, seed=3)
    assert abs(np.mean(f["true_rate"][-n // 5:]) - nonlinear.STEP_RATE) < 0.05 * nonlinear.STEP_RATE
    return m, got


def test_ardupilot_dataflash_log(tmp_path, capsys):
    c = ardupilot.controller(AP, "roll")
    flight = sim_flight(c)
    path = tmp_path / "sim.BIN"
    path.write_bytes(flight_dataflash(flight, AP))
    out = tmp_path / "out"
    assert main(["tune", str(path), "--axis", "roll", "--out", str(out), "-q", "--starts", "1"]) == 0, \
        capsys.readouterr().err
    res = json.loads((out / "results.json").read_text())
    assert res["firmware"] == "ardupilot" and res["robust_stability"] is True
    assert res["replay_fit_percent"] > 90
    new = paramfile.read(out / "tuned_roll.param")
    assert {"ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D"} <= set(new) <= {
        "ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D", "ATC_ANG_RLL_P"}
    _meets_specs_on_the_truth(c, c.with_params(new), flight)


def test_betaflight_blackbox_log(tmp_path):
    c = betaflight.controller(BF_SOFT, "roll")
    flight = sim_flight(c, amplitude=1.5)  # setpoints are logged in whole deg/s
    path = tmp_path / "sim.bbl"
    path.write_bytes(blackbox_log(flight, BF_SOFT))
    res = tune_log(path, "roll", out=tmp_path / "out", n_starts=1)
    assert res["firmware"] == "betaflight" and res["robust_stability"] is True
    assert res["replay_fit_percent"] > 85
    new = c.with_params(paramfile.read(tmp_path / "out" / res["parameter_file"]))
    m, got = _meets_specs_on_the_truth(c, new, flight)
    # the loosely damped tune is fixed on the truth
    assert m["gain_margin_db"] > tune.disk_margin(truth(flight["airframe"]), c)["gain_margin_db"] + 3


def test_px4_ulog_log(tmp_path):
    c = px4.controller(PX4, "roll")
    flight = sim_flight(c)
    path = tmp_path / "sim.ulg"
    path.write_bytes(flight_ulog(flight, PX4))
    res = tune_log(path, "roll", out=tmp_path / "out", n_starts=1)
    assert res["firmware"] == "px4" and res["robust_stability"] is True
    assert res["replay_fit_percent"] > 90
    new = paramfile.read(tmp_path / "out" / res["parameter_file"])
    assert {"MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D"} <= set(new)
    _meets_specs_on_the_truth(c, c.with_params(new), flight)


def test_px4_flight():
    c = px4.controller(PX4, "roll")
    flight = sim_flight(c)
    e = experiments(flight)
    rep = replay.replay(c, e["actuator"], e["rate"])
    assert rep.trusted() and rep.fit_percent > 90
    res = tune.retune(rep, _thirds(e["rate"]), specs=SPECS, n_starts=1)
    assert res.accepted, res.reason
    for name, v in res.new_params.items():
        assert c.params[name] / 2 - 1e-9 <= v <= 2 * c.params[name] + 1e-9
    assert res.checks["new"]["nonlinear"]["ok"]
    _meets_specs_on_the_truth(c, res.new, flight)
    # the angle loop retuned with the new rate loop fixed: MC_ROLL_P, within x2, margins on the truth
    assert res.checks["angle"]["accepted"], res.checks["angle"]["reason"]
    assert c.params["MC_ROLL_P"] / 2 <= res.new_params["MC_ROLL_P"] <= 2 * c.params["MC_ROLL_P"]
    m = tune.disk_margin(truth(flight["airframe"]), res.new, loop="angle")
    assert m["gain_margin_db"] >= SPECS.min_gain_margin_db and m["phase_margin_deg"] >= SPECS.min_phase_margin_deg
    assert np.isfinite(tune.angle_metrics(res.new, truth(flight["airframe"]))["settling_time"])
