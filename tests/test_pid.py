import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.analysis import hinfnorm, step_metrics
from quadhinf.design import cascade, discretize, mixsyn, pid, reduce
from quadhinf.design.pid import inner_loop


def test_pid_structure():
    C = pid(1.0, 2.0, 0.5, n=100.0)
    for w in (0.1, 10.0, 1e3):
        ref = 1.0 + 2.0 / (1j * w) + 0.5 * 100 * 1j * w / (1j * w + 100)
        assert C(1j * w) == pytest.approx(ref, rel=1e-12)
    assert np.any(np.isclose(C.poles(), 0.0))
    pd = pid(1.0, 0.0, 0.5)
    assert not np.any(np.isclose(pd.poles(), 0.0))
    assert pid(2.0, 0.0, 0.0)(1j) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="n"):
        pid(1, 1, 1, n=0.0)
    with pytest.raises(TypeError, match="kd"):
        pid(1, 1, "x")
    with pytest.raises(ValueError, match="all zero"):
        pid(0, 0, 0)


def test_paper_pid_on_the_nominal_pitch_model():
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    T = ct.feedback(G * pid(*paper.PID_GAINS["pitch"], n=100.0), 1)
    t = np.linspace(0, 4, 4001)
    m = step_metrics(t, ct.step_response(T, t).outputs)
    assert m["overshoot"] == pytest.approx(10.1, abs=1.0)
    assert m["settling_time"] == pytest.approx(0.93, abs=0.1)
    peak, w = hinfnorm(ct.ss(W) * ct.ss(T), return_frequency=True)
    assert peak == pytest.approx(0.747, abs=0.005)
    assert w == pytest.approx(18.9, abs=0.5)


def test_inner_loop_is_the_papers_eq_2_6():
    Gi = inner_loop(100.0, kp=2.0, kd=0.3, ki=0.0)
    # A (kd s + kp) / (s^2 + A (kd s + kp)) without the derivative filter: close below the filter's 100 rad/s
    ref = ct.tf([30.0, 200.0], [1.0, 30.0, 200.0])
    for w in (0.1, 1.0, 5.0):
        assert abs(Gi(1j * w)) == pytest.approx(abs(ref(1j * w)), rel=0.05)
    with pytest.raises(ValueError, match="gain"):
        inner_loop(-1.0, 1.0, 0.1)


def test_cascade_outer_loop_around_a_simulated_inner_loop():
    G = paper.nominal_model("pitch")
    d = mixsyn(G, Ws=paper.sensitivity_weight_corrected(0.88), Wu=0.05, W=paper.uncertainty_weight("pitch"))
    # the H-inf set-point kicks to about 12.7x the step at the first sample: 0.05 rad -> 0.63 rad < 1 rad limit
    outer = cascade(d.controller, dt=1e-3, u_min=-1.0, u_max=1.0)
    # the inner loop simulated step by step (exact ZOH of the nominal model, as a simulator would advance)
    Gd = ct.sample_system(ct.ss(G), 1e-3, method="zoh")
    A, B, C = np.asarray(Gd.A), np.asarray(Gd.B).ravel(), np.asarray(Gd.C).ravel()
    x = np.zeros(A.shape[0])

    def plant_step(setpoint, dt):
        nonlocal x
        x = A @ x + B * setpoint
        return float(C @ x)

    run = outer.run(plant_step, np.full(1500, 0.05))
    m = step_metrics(run["t"], run["y"], reference=0.05)
    assert m["settling_time"] < 0.4 and m["overshoot"] < 3.0
    assert 0.5 < np.max(np.abs(run["u"])) <= 1.0
    # same as the linear discrete loop when the set-point limit is not reached
    lin = ct.forced_response(outer.closed_loop(G), run["t"], run["r"]).outputs
    assert np.max(np.abs(np.asarray(lin).ravel()[:-1] - run["y"][1:])) < 2e-3
    x[:] = 0.0
    tight = cascade(d.controller, dt=1e-3, u_min=-0.2, u_max=0.2)
    assert np.max(np.abs(tight.run(plant_step, np.full(300, 0.05))["u"])) <= 0.2
    with pytest.raises(ValueError, match="sample time"):
        cascade(discretize(d.controller, 2e-3), dt=1e-3)


def test_cascade_flies_the_nonlinear_simulator():
    from quadhinf.sim import flight
    G = paper.nominal_model("pitch")
    d = mixsyn(G, Ws=paper.sensitivity_weight_corrected(0.88), Wu=0.05, W=paper.uncertainty_weight("pitch"))
    outer = cascade(reduce(d, 6), dt=1e-3, u_min=-0.5, u_max=0.5)
    sim = flight.FlightSim(flight.Airframe(), seed=1)
    true = []

    def plant_step(setpoint, dt):
        sim.advance(dt, 0.0, setpoint)  # the outer loop commands the on-board loop's pitch set-point
        true.append(sim.true_angles()[1])
        return sim.angles()[1]  # measured (noisy) pitch is what the controller sees

    run = outer.run(plant_step, np.full(1500, 0.05))
    pitch = np.asarray(true)
    assert np.max(np.abs(run["u"])) <= 0.5
    assert abs(pitch[-300:].mean() - 0.05) < 0.001  # integral action: no offset on the nonlinear airframe
    assert pitch.max() < 0.05 * 1.1  # overshoot below 10 %
    assert step_metrics(run["t"], pitch, reference=0.05)["rise_time"] < 0.3
