"""Replay before trust, on logs synthesised from a known airframe flown by each firmware's controller model."""

import control as ct
import numpy as np
import pytest
from autopilot_synth import AP, BF, TRUTH, synthetic_log
from quadhinf import Experiment
from quadhinf.autopilot import ardupilot, betaflight, replay


def _close(G1, G2, w):
    a, b = (np.abs(ct.frequency_response(G, w).complex) for G in (G1, G2))
    return np.max(np.abs(a / b - 1.0))


def test_replay_recovers_the_airframe_ardupilot():
    c = ardupilot.controller(AP, "roll")
    log = synthetic_log(c, TRUTH)
    r = replay.replay(c, log["actuator"], log["rate"], angle=log["angle"])
    assert r.trusted()
    assert r.fit_percent > 90 and r.validation_fit_percent > 85
    assert r.angle_fit_percent > 90
    assert r.controller_correlation > 0.6  # the model's own output, but the log's noise was added after the flight
    # the airframe closes the loop the way the truth does around the crossover (10..60 rad/s)
    assert _close(r.plant, TRUTH, np.array([10.0, 30.0, 60.0])) < 0.25
    assert "replay of the logged ardupilot gains" in r.verdict()


def test_replay_betaflight_rate_mode():
    c = betaflight.controller(BF, "roll")
    assert c.dt == pytest.approx(1e-3)  # 8 kHz gyro, PID every 8th sample
    log = synthetic_log(c, TRUTH, fs=500.0)
    r = replay.replay(c, log["actuator"], log["rate"], actuator_scale=1.0)
    assert r.trusted() and r.fit_percent > 90
    assert r.angle_fit_percent is None


def test_replay_refuses_a_log_the_model_does_not_fly():
    c = ardupilot.controller(AP, "roll")
    log = synthetic_log(c, TRUTH)
    # the log was flown with other gains than the ones it claims: P x3, I off
    other = c.with_params({"ATC_RAT_RLL_P": 3 * 0.0656, "ATC_RAT_RLL_I": 0.0, "ATC_RAT_RLL_D": 0.0})
    r = replay.replay(other, log["actuator"], log["rate"], closed_loop_fit=False)
    assert r.controller_correlation < 0.99
    noise = Experiment(log["rate"].t, log["rate"].reference,
                       np.random.default_rng(1).standard_normal(len(log["rate"].t)), axis="roll")
    bad = replay.replay(c, None, noise)
    assert not bad.trusted()
    assert "cannot be trusted" in bad.verdict()


def test_controller_output_and_bad_input():
    c = ardupilot.controller(AP, "roll")
    # noise-free: the synthetic log's noise is added after the flight, so the controller never saw it
    log = synthetic_log(c, TRUTH, duration=4.0, noise=0.0)
    a = log["actuator"]
    assert replay.controller_correlation(c, a) > 0.95
    assert replay.fit_percent([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == 100.0
    with pytest.raises(TypeError, match="ctrl"):
        replay.replay("px4", a, log["rate"])
    with pytest.raises(ValueError, match="actuator_scale"):
        replay.replay(c, a, log["rate"], actuator_scale=0.0)
    with pytest.raises(ValueError, match="train"):
        replay.replay(c, a, log["rate"], train=1.5)
    with pytest.raises(ValueError, match="no angle loop"):
        replay.closed_loop(betaflight.controller(BF, "roll"), TRUTH, angle=True)
