"""The compiled 1 kHz controller runtime against python-control's simulation of the same discrete controller."""

import math
import warnings

import control as ct
import numpy as np
import pytest
from quadhinf import design, paper
from quadhinf.runtime import Controller

DT = 1e-3


def discrete(K, method="tustin"):
    # design.discretize works on the state-space form: c2d of the printed transfer function would go through an
    # ill-conditioned companion realisation (whose own simulation is only good to ~1e-8).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return design.discretize(K, DT, method)


def pid(kp, ki, kd):
    return design.pid(kp, ki, kd)


def error_signal(n, seed=0):
    """A closed-loop-like error: decaying step error plus uniform sensor noise of 0.02."""
    t = np.arange(n) * DT
    rng = np.random.default_rng(seed)
    return np.exp(-3.0 * t) + 0.02 * rng.uniform(-1, 1, n)


CONTROLLERS = {
    "reduced-pitch": lambda: paper.reduced_controller("pitch"),
    "reduced-roll": lambda: paper.reduced_controller("roll"),
    "hinf-pitch": lambda: paper.hinf_controller("pitch"),
    "pid-roll": lambda: pid(*paper.PID_GAINS["roll"]),
}


@pytest.mark.parametrize("name", CONTROLLERS)
def test_matches_python_control(name):
    Kd = discrete(CONTROLLERS[name]())
    k = Controller(Kd)
    assert k.order == Kd.nstates
    e = error_signal(4000)
    u = k.run(e, np.zeros_like(e))
    ref = ct.forced_response(Kd, np.arange(e.size) * DT, e).outputs
    assert np.max(np.abs(u - ref)) <= 1e-12 * np.max(np.abs(ref))
    # The realised cascade is the same transfer function.
    w = np.logspace(-1, math.log10(0.9 * math.pi / DT), 50)
    assert np.allclose(k.to_statespace().frequency_response(w).magnitude,
                       Kd.frequency_response(w).magnitude, rtol=1e-9)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_f32_within_1e4_of_f64_over_10s(axis):
    Kd = discrete(paper.reduced_controller(axis))
    t = np.arange(10_000) * DT
    for e in (error_signal(t.size, seed=1), np.sin(20.0 * t)):
        u64 = Controller(Kd).run(e, np.zeros_like(e))
        u32 = Controller(Kd, precision="f32").run(e, np.zeros_like(e))
        assert np.max(np.abs(u32 - u64)) <= 1e-4 * np.max(np.abs(u64))


def test_error_feedback_step_state_and_reset():
    Kd = discrete(paper.reduced_controller("pitch"))
    k = Controller(Kd)
    r = np.linspace(0, 1, 300)
    y = 0.3 * np.sin(np.arange(300) * 0.05)
    u_run = k.run(r, y)
    k.reset()
    # u = K (r - y): only the difference matters.
    u_err = k.run(r - y, np.zeros_like(y))
    np.testing.assert_allclose(u_run, u_err, rtol=1e-12, atol=1e-12 * np.max(np.abs(u_run)))
    k.reset()
    u_step = np.array([k.step(a, b) for a, b in zip(r[:150], y[:150], strict=True)])
    np.testing.assert_array_equal(u_step, u_run[:150])
    saved = k.state
    rest = k.run(r[150:], y[150:])
    np.testing.assert_array_equal(rest, u_run[150:])
    k.state = saved
    np.testing.assert_array_equal(k.run(r[150:], y[150:]), u_run[150:])
    k.reset()
    assert np.all(k.state == 0)
    # A scalar reference is held.
    np.testing.assert_array_equal(k.run(1.0, y[:10]), Controller(Kd).run(np.ones(10), y[:10]))
    assert "order=6" in repr(k) and "dt=0.001" in repr(k)


def test_limits_and_anti_windup():
    Kd = discrete(pid(*paper.PID_GAINS["pitch"]))
    lim = Controller(Kd, u_min=-0.5, u_max=0.5)
    free = Controller(Kd)
    r = np.r_[np.ones(2000), -np.ones(200)]
    u_lim = lim.run(r, np.zeros_like(r))
    u_free = free.run(r, np.zeros_like(r))
    assert u_lim.max() <= 0.5 and u_lim.min() >= -0.5
    # Without anti-windup the integrator (10.2 * 2 s) keeps the unclipped output positive long after the sign change;
    # the clamped one follows the new error at once.
    assert u_free[2050] > 0.5
    assert u_lim[2001] < 0
    assert lim.limits == (-0.5, 0.5)


def test_bad_input():
    Kc = paper.reduced_controller("pitch")
    with pytest.raises(ValueError, match="dt"):
        Controller(Kc)  # continuous
    with pytest.raises(ValueError, match="dt"):
        Controller(ct.tf([1.0], [1.0, -0.5], True))  # unspecified sample time
    with pytest.raises(TypeError, match="K"):
        Controller([1.0, 2.0])
    Kd = discrete(Kc)
    with pytest.raises(ValueError, match="u_min"):
        Controller(Kd, u_min=1.0, u_max=-1.0)
    with pytest.raises(ValueError, match="u_min"):
        Controller(Kd, u_min=float("nan"))
    with pytest.raises(ValueError, match="precision"):
        Controller(Kd, precision="f16")
    with pytest.raises(ValueError, match="SISO"):
        Controller(ct.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), DT))
    with pytest.raises(ValueError, match="non-finite"):
        Controller(ct.ss([[0.5]], [[1.0]], [[np.nan]], [[0.0]], DT))
    k = Controller(Kd)
    with pytest.raises(ValueError, match="same length"):
        k.run(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match="measurement"):
        k.run(np.ones(3), [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="finite"):
        k.step(1.0, float("inf"))
    with pytest.raises(ValueError, match="state"):
        k.state = np.zeros(3)
