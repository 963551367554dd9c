"""The retune's pieces: the firmware's structure as hinfstruct's block, refusals, specs (end to end on simulated
logs: test_autopilot_end_to_end.py)."""


import control as ct
import numpy as np
import pytest
from autopilot_synth import AP, BF, synthetic_log
from quadhinf.autopilot import ardupilot, betaflight, replay, report, tune
from quadhinf.sim import Airframe


def _truth(axis="roll") -> ct.TransferFunction:
    """Axis command -> body rate of the simulator's airframe at hover: A / (s (s + T2)) (Airframe.linear_model)."""
    af = Airframe()
    t2 = 0.5 * (af.rotor_pole[1] + af.rotor_pole[3])
    a = 4.0 * af.arm_length * af.thrust_factor * af.hover_command * af.omega_max * t2 * af.omega_max / af.inertia[0]
    return ct.tf([a], [1.0, t2, 0.0])


def test_refuses_unverified_gains(tmp_path):
    c = ardupilot.controller(AP, "roll")
    log = synthetic_log(c, _truth(), duration=6.0)
    rep = replay.replay(c, log["actuator"], log["rate"])
    # margins no PID can give: nothing accepted, nothing written
    res = tune.retune(rep, [], specs=tune.Specs(min_gain_margin_db=40.0), n_starts=1)
    assert not res.accepted and "margins" in res.reason
    with pytest.raises(ValueError, match="refusing to write"):
        report.write_params(tmp_path / "x.param", res, log="synthetic")
    out = report.write_outputs(tmp_path, rep, res, log="synthetic", axis="roll")
    assert out["robust_stability"] is False and out["parameter_file"] is None
    assert not list(tmp_path.glob("*.param"))


def test_specs_validation():
    with pytest.raises(ValueError, match="max_change"):
        tune.Specs(max_change=1.0)
    with pytest.raises(ValueError, match="overshoot"):
        tune.Specs(overshoot=5.0)
    with pytest.raises(ValueError, match="settling_time"):
        tune.Specs(settling_time=-1.0)


@pytest.mark.parametrize("make", [
    lambda: ardupilot.controller(AP, "roll"),
    lambda: ardupilot.controller({k.replace("FILT", "FLTD"): v for k, v in AP.items()}
                                 | {"ATC_RAT_RLL_FLTT": 20.0, "ATC_RAT_RLL_FLTE": 10.0, "ATC_RAT_RLL_FF": 0.02},
                                 "roll"),
    lambda: betaflight.controller({**BF, "feedforward_weight": "100,0,0", "d_min": "20,0,0"}, "roll"),
])
def test_firmware_block_is_the_controller(make):
    c = make()
    w = np.logspace(-1, np.log10(0.9 * np.pi / c.dt), 40)
    for inputs, model in ((("r", "y"), c.rate.controller), (("e",), c.rate.feedback_tf)):
        blk = tune.firmware_block(c, inputs=inputs, max_change=2.0)
        assert blk.inputs == inputs and blk.dt == c.dt
        np.testing.assert_allclose(ct.frequency_response(blk.value(blk.init), w).complex,
                                   ct.frequency_response(model(), w).complex, rtol=1e-7, atol=1e-10)
        # and at other gains it is the model rebuilt with those parameters
        p = blk.init * 1.5
        other = c.with_params(dict(zip(blk.names, p, strict=True)))
        want = other.rate.controller() if inputs == ("r", "y") else other.rate.feedback_tf()
        np.testing.assert_allclose(ct.frequency_response(blk.value(p), w).complex,
                                   ct.frequency_response(want, w).complex, rtol=1e-7, atol=1e-10)
        assert np.all(blk.lower < blk.init) and np.all(blk.init < blk.upper)
        # within a factor 2
        np.testing.assert_allclose(blk.upper, 2 * blk.init, rtol=1e-6)


def test_angle_block_is_the_angle_controller():
    c = ardupilot.controller(AP, "roll")
    blk = tune.firmware_block(c, loop="angle", max_change=2.0)
    assert blk.names == ("ATC_ANG_RLL_P",) and blk.nk == 0
    np.testing.assert_allclose(blk.value(blk.init).D, [[AP["ATC_ANG_RLL_P"]]])
    with pytest.raises(ValueError, match="no tunable angle loop"):
        tune.firmware_block(betaflight.controller(BF, "roll"), loop="angle")


def test_firmware_block_stabilises_at_the_flown_gains():
    """The flown gains stabilise the airframe they flew: hinfstruct must see that. A realisation with one integrator
    per path left the setpoint path's integrator uncontrollable from the loop (a closed-loop pole at z = 1 for
    every gain: "no stabilising start")."""
    from quadhinf.design import hinfstruct

    c = ardupilot.controller(AP, "roll")
    blk = tune.firmware_block(c, inputs=("r", "y"))
    K = blk.value(blk.init)
    # one integrator, shared by the setpoint and measurement paths
    assert np.sum(np.isclose(np.linalg.eigvals(K.A), 1.0)) == 1
    d = hinfstruct(_truth(), blk, Ws=tune.performance_weight(10.0, 2.0), Wu=1.0, n_starts=1, max_iter=1)
    assert np.isfinite(d.norm)


def test_integral_gain_kept_unless_asked():
    c = ardupilot.controller(AP, "roll")
    assert tune.integral_params(c) == ("ATC_RAT_RLL_I",)
    assert tune.integral_params(betaflight.controller(BF, "roll")) == ("i_roll",)
    # the block's and the written values' bounds: I may rise, not fall (unless asked), P and D move by x2
    kept = tune.firmware_block(c, max_change=2.0, floor=tune.integral_params(c))
    free = tune.firmware_block(c, max_change=2.0)
    i0 = AP["ATC_RAT_RLL_I"]

    def lower(block, name):
        return block.lower[block.names.index(name)]

    assert lower(kept, "ATC_RAT_RLL_I") == pytest.approx(i0, rel=1e-6)
    assert lower(free, "ATC_RAT_RLL_I") == pytest.approx(i0 / 2, rel=1e-6)
    assert lower(kept, "ATC_RAT_RLL_P") == pytest.approx(AP["ATC_RAT_RLL_P"] / 2, rel=1e-6)
    low = {"ATC_RAT_RLL_P": 0.01, "ATC_RAT_RLL_I": 0.01, "ATC_RAT_RLL_D": 0.0036}
    v = tune.firmware_values(c, low, 2.0, floor=("ATC_RAT_RLL_I",))
    assert v["ATC_RAT_RLL_I"] == i0 and v["ATC_RAT_RLL_P"] == AP["ATC_RAT_RLL_P"] / 2
    assert tune.firmware_values(c, low, 2.0)["ATC_RAT_RLL_I"] == i0 / 2
    # end to end on a simulated log: the retune's I is not below the flown one
    log = synthetic_log(c, _truth(), duration=6.0)
    res = tune.retune(replay.replay(c, log["actuator"], log["rate"]), [], n_starts=1)
    assert res.accepted, res.reason
    assert res.new_params["ATC_RAT_RLL_I"] >= i0
