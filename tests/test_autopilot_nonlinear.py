"""The nonlinear simulator flying a firmware's rate controller (``sim.fly_rate_controller``), the retune's check
on it (``autopilot.nonlinear``), and Ctrl-C during a long simulated flight."""

import _thread
import signal
import threading
import time

import control as ct
import numpy as np
import pytest
from autopilot_synth import AP, BF
from quadhinf.autopilot import ardupilot, betaflight, nonlinear, tune
from quadhinf.sim import FlightSim, fly_rate_controller, simulate_flight

TRUTH = ct.tf([449.0], [2.285e-4, 0.0381, 1.0, 0.0])  # command -> rate: b / (s (t1 s + 1)(t2 s + 1))


@pytest.mark.parametrize("make", [lambda: ardupilot.controller(AP, "roll"),
                                  lambda: betaflight.controller({**BF, "rollPID": "20,40,12"}, "roll")],
                         ids=["ardupilot-400Hz", "betaflight-1kHz"])
def test_matched_airframe_flies_like_the_linear_loop(make):
    c = make()
    af = nonlinear.matched_airframe(TRUTH, c.loop_rate_hz)
    assert af.control_rate == c.loop_rate_hz and af.internal_rate % c.loop_rate_hz == 0
    f = nonlinear.fly(c, af, horizon=0.6)
    assert np.allclose(np.diff(f["t"]), c.dt)
    # small signal: the nonlinear rate step follows the linear closed loop on the identified airframe (the
    # matched airframe has its slower lag only: the first few tens of ms differ)
    t, y, _ = tune.step_response(c, TRUTH, horizon=0.6)
    lin = nonlinear.STEP_RATE * np.interp(f["t"], t, y)
    err = np.abs(f["true_rate"] - lin) / nonlinear.STEP_RATE
    assert np.sqrt(np.mean(err**2)) < 0.06 and err[-1] < 0.03
    res = nonlinear.check(c, TRUTH)
    assert res["ok"], res["reason"]
    assert res["disturbance_peak"] == pytest.approx(tune.loop_metrics(c, TRUTH)["disturbance_peak"], rel=0.15)


def test_check_refuses_gains_that_fail_and_says_why():
    c = ardupilot.controller(AP, "roll")
    bad = c.with_params({"ATC_RAT_RLL_P": 0.6, "ATC_RAT_RLL_D": 0.03})  # far past the stability limit
    res = nonlinear.check(bad, TRUTH)
    assert not res["ok"] and "nonlinear" in res["reason"]


def test_fly_rate_controller_validates():
    c = ardupilot.controller(AP, "roll")
    K = c.rate.controller()
    with pytest.raises(ValueError, match="discrete"):
        fly_rate_controller(ct.ss(ct.tf([1.0], [1.0, 1.0])), np.zeros(10))
    with pytest.raises(ValueError, match="disturbance"):
        fly_rate_controller(K, np.zeros(10), disturbance=np.zeros(3))
    with pytest.raises(ValueError, match="internal step"):
        fly_rate_controller(ct.ss(K.A, K.B, K.C, K.D, 1.0 / 333.0), np.zeros(10))
    f = fly_rate_controller(K, np.full(40, 0.2), axis="pitch", noise=False)
    assert f["motors"].shape == (40, 4) and f["true_rate"][-1] > 0.1
    # the same loop stepped from Python gives the same flight
    sim = FlightSim(nonlinear.matched_airframe(TRUTH, c.loop_rate_hz), seed=0)
    ref = fly_rate_controller(K, np.full(40, 0.2), axis="pitch", params=sim.params, noise=False)
    x = [np.zeros(K.nstates), np.zeros(K.nstates)]
    for k in range(40):
        g = sim.gyro()
        u = []
        for i, r in enumerate((0.0, 0.2)):
            v = np.array([r, g[i]])
            u.append(float((K.C @ x[i] + K.D @ v)[0]))
            x[i] = K.A @ x[i] + K.B @ v
        assert u[1] == pytest.approx(ref["command"][k], rel=1e-9, abs=1e-12)
        sim.advance_commanded(c.dt, u[0], u[1])


def test_simulate_flight_is_interruptible():
    # A shell starts background jobs (CI) with SIGINT ignored, and interrupt_main() then does nothing: install
    # Python's own handler for this test, as an interactive session has it.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.05, _thread.interrupt_main)
    start = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            timer.start()
            simulate_flight(lambda t: 0.0 * t, duration=600.0, seed=1)
            time.sleep(5.0)  # a flight that ended before the interrupt: it still lands inside this block
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - start < 5.0
