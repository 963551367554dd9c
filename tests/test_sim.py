"""The nonlinear attitude simulator: rest, step, limits, coupling, linearised dynamics, validation."""

import control as ct
import numpy as np
import pytest
from quadhinf import Experiment, paper
from quadhinf.sim import Airframe, FlightSim, Wind, coupling, linear_frf, simulate_flight

FS = 500.0


def _chirp(duration=20.0, amp_deg=10.0, f0=0.05, f1=5.0):
    t = np.arange(int(duration * FS)) / FS
    return np.radians(amp_deg) * np.sin(2 * np.pi * (f0 * t + (f1 - f0) / (2 * duration) * t**2))


def test_hover_with_zero_reference_stays_at_rest():
    e = simulate_flight(np.zeros(2500), axis="pitch", noise=False)
    assert np.isnan(e.meta["coupling"])
    assert isinstance(e, Experiment) and e.fs == pytest.approx(FS)
    assert np.max(np.abs(e.output)) < 1e-12
    assert np.max(np.abs(e.meta["other_output"])) < 1e-12
    hover = Airframe().hover_command
    assert np.allclose(e.meta["motors"], hover, atol=1e-12)


def test_small_step_matches_linearised_model():
    for axis in ("pitch", "roll"):
        r = np.full(1500, np.radians(1.0))
        e = simulate_flight(r, axis=axis, noise=False)
        _, y_lin = ct.forced_response(Airframe().linear_model(axis), e.t, e.reference)
        err = np.max(np.abs(e.meta["true_output"] - y_lin)) / np.radians(1.0)
        assert err < 0.05, f"{axis}: step differs from the linearised model by {err:.1%} of the step"
        # and the linearised model is the paper's nominal one
        assert ct.dcgain(Airframe().linear_model(axis)) == pytest.approx(ct.dcgain(paper.nominal_model(axis)), 2e-3)


def test_motor_commands_never_leave_limits():
    p = Airframe()
    t = np.arange(2000) / FS
    violent = np.radians(45) * np.sign(np.sin(2 * np.pi * 2 * t))
    e = simulate_flight(violent, axis="roll", other_reference=-violent, params=p)
    m = e.meta["motors"]
    assert m.shape == (2000, 4)
    assert m.min() >= p.u_min and m.max() <= p.u_max
    assert np.isclose(m.max(), p.u_max), "the reference was meant to saturate the motors"


def test_roll_excitation_leaks_into_pitch_by_a_small_amount():
    e = simulate_flight(_chirp(), axis="roll", noise=False)
    c = e.meta["coupling"]
    assert 0 < c < 0.02
    assert c == pytest.approx(coupling(e.meta["true_output"], e.meta["true_other_output"]))
    assert 0 < simulate_flight(_chirp(), axis="pitch", noise=False).meta["coupling"] < 0.02
    # gusts on both axes add off-axis motion that is not coupling: it shows as a larger ratio
    gusty = simulate_flight(_chirp(), axis="roll", noise=False, wind=Wind(std=0.002), seed=3)
    assert gusty.meta["coupling"] > 10 * c


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_linearised_dynamics_match_printed_models(axis):
    w = np.array([0.1, 0.5, 2.0, 8.0, 15.0, 20.0, 25.0, 35.0, 50.0])
    h = linear_frf(w, axis=axis)
    g = paper.nominal_model(axis)(1j * w)
    rel = np.abs(np.abs(h) / np.abs(g) - 1)
    assert rel.max() < 0.10, f"{axis}: magnitude error {rel.max():.1%} at {w[np.argmax(rel)]} rad/s"


def test_flightsim_steps_at_1khz_and_repeats():
    sim = FlightSim(Airframe(angle_noise=0.0, gyro_noise=0.0), seed=1)
    for _ in range(1000):
        sim.advance(0.001, 0.0, 0.05)
    assert sim.time == pytest.approx(1.0)
    assert sim.true_angles()[1] == pytest.approx(0.05 * 0.7377, rel=0.05)
    sim.reset()
    assert sim.time == 0.0 and sim.true_angles() == (0.0, 0.0)
    with pytest.raises(ValueError, match="multiple"):
        sim.advance(0.0003, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        sim.advance(0.001, float("nan"), 0.0)
    assert sim.motor_commands().shape == (4,) and "FlightSim" in repr(sim)
    with pytest.raises(ValueError, match="seed"):
        FlightSim(seed=-3)


def test_deterministic_per_seed():
    a = simulate_flight(_chirp(4.0), seed=5)
    b = simulate_flight(_chirp(4.0), seed=5)
    c = simulate_flight(_chirp(4.0), seed=6)
    assert np.array_equal(a.output, b.output)
    assert not np.array_equal(a.output, c.output)


def test_callable_reference_and_resampling():
    e = simulate_flight(lambda t: 0.05 * np.sin(2 * np.pi * t), duration=2.0, axis="roll")
    assert len(e) == 1000 and e.axis == "roll"
    e100 = simulate_flight(np.zeros(200), fs=100.0)  # 2 s at 100 Hz, held at the 500 Hz ticks
    assert len(e100) == 1000


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(reference=np.r_[np.zeros(99), np.nan]), ValueError, "reference"),
        (dict(reference=np.zeros((100, 2))), ValueError, "1-D"),
        (dict(axis="yaw"), ValueError, "axis"),
        (dict(params={"inertia": [1e-3, -1e-3, 1e-3]}), ValueError, "inertia"),
        (dict(params={"bogus": 1.0}), TypeError, "bogus"),
        (dict(params={"mass": 2.0}), ValueError, "cannot lift"),
        (dict(wind="strong"), TypeError, "wind"),
        (dict(reference=lambda t: t), ValueError, "duration"),
        (dict(fs=-1.0), ValueError, "fs"),
        (dict(seed=-1), ValueError, "seed"),
        (dict(seed=2**64), ValueError, "seed"),
        (dict(seed=1.5), ValueError, "seed"),
        (dict(reference=np.zeros(10)), ValueError, "64"),
    ],
)
def test_bad_input(kwargs, exc, match):
    args = dict(reference=np.zeros(500))
    args.update(kwargs)
    ref = args.pop("reference")
    with pytest.raises(exc, match=match):
        simulate_flight(ref, **args)


def test_airframe_repr_and_validation():
    a = Airframe()
    assert "hover=0.819" in repr(a) and "500 Hz" in repr(a)
    with pytest.raises(TypeError, match="mass"):
        Airframe(mass="heavy")
    with pytest.raises(ValueError, match="rotor_pole"):
        Airframe(rotor_pole=(10.0, 10.0))
    with pytest.raises(ValueError, match="internal_rate"):
        Airframe(internal_rate=1000.0)


def test_mean_wind_torque_gives_the_linearised_offset():
    p = Airframe()
    tau = 2e-3  # N m about the pitch axis
    e = simulate_flight(np.zeros(2000), axis="pitch", noise=False, wind=Wind(mean_pitch=tau))
    # theta''' + T2 theta'' + A kd theta' + A kp theta = (s + T2) tau / I  ->  offset T2 tau / (I A kp)
    den = p.linear_model("pitch").den[0][0]
    expected = den[1] * tau / (p.inertia[1] * den[3])
    assert e.meta["true_output"][-1] == pytest.approx(expected, rel=0.02)
    assert abs(e.meta["true_other_output"][-1]) < 1e-3 * abs(expected)


def test_imu_noise_level():
    p = Airframe(angle_noise=np.radians(0.2))
    e = simulate_flight(np.zeros(5000), axis="roll", params=p, seed=9)
    err = e.output - e.meta["true_output"]
    assert np.std(err) == pytest.approx(np.radians(0.2), rel=0.05)
    assert abs(np.mean(err)) < 0.1 * np.radians(0.2)
