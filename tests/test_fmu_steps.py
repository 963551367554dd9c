"""FMUs take any communication step: fmpy's simulate_fmu (shortened last steps, steps cut at input events, output
intervals of 10 and 1.5 ticks) and hand-driven FMU2Slave step patterns, against the runtime controller ticking
every millisecond and the plant's exact solution."""

from __future__ import annotations

import math

import control as ct
import fmpy
import numpy as np
import pytest
import scipy.linalg
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmu_support import plant
from quadhinf import runtime

DT = 1e-3
U_MAX = 2.0


@pytest.fixture(scope="module")
def fmus(export_pitch_fmus):
    return {k: str(p) for k, p in export_pitch_fmus("Ctrl", "Plant", u_min=-U_MAX, u_max=U_MAX).items()}


def _events(t_event: float):
    """Reference 0.01 rad, measurement stepping to 0.03 rad at ``t_event`` (s): the signals at any time."""

    def r(t):
        return 0.01

    def y(t):
        return 0.03 if t >= t_event - 1e-12 else 0.0

    return r, y


def _controller_signal(t_event: float, stop: float) -> np.ndarray:
    sig = np.zeros(3, dtype=[("time", float), ("reference", float), ("measurement", float)])
    sig["time"] = [0.0, t_event, stop]
    sig["reference"] = 0.01
    sig["measurement"] = [0.0, 0.03, 0.03]  # discrete inputs: fmpy holds each value and stops at the change
    return sig


def runtime_reference(K, times, r, y) -> np.ndarray:
    """``quadhinf.runtime.Controller`` ticking every ms on the inputs held at each tick, read at ``times``: the
    output at t is that of the last tick at or before t."""
    ctrl = runtime.Controller(K, u_min=-U_MAX, u_max=U_MAX)
    ticks = np.floor(np.asarray(times) / DT + 1e-6).astype(int)
    u = np.array([ctrl.step(r(j * DT), y(j * DT)) for j in range(ticks.max() + 1)])
    return u[ticks]


@pytest.mark.parametrize(
    ("stop", "interval", "t_event", "n_points"),
    [
        (0.0105, None, 0.0052, 13),   # the call: default 1 ms steps, a shortened last one, an event
        (0.1, 1e-3, 0.0505, 102),     # an input change between ticks, as in the issue
        (0.1, 10 * DT, 0.0505, 12),   # 10-tick steps, one cut at the event
        (0.03, 1.5 * DT, 0.0205, 22),  # 1.5-tick steps
    ],
)
def test_simulate_fmu_controller_matches_the_runtime(fmus, K, stop, interval, t_event, n_points):
    kw = {} if interval is None else {"output_interval": interval}
    res = fmpy.simulate_fmu(fmus["controller"], stop_time=stop, input=_controller_signal(t_event, stop), **kw)
    t = res["time"]
    assert t.size == n_points and math.isclose(t[-1], stop) and np.any(np.isclose(t, t_event, atol=1e-12))
    r, y = _events(t_event)
    want = runtime_reference(K, t, r, y)
    # events lie between ticks, so fmpy's recording before applying new inputs sees what the FMU holds
    np.testing.assert_allclose(res["command"], want, rtol=0, atol=1e-12)
    assert np.ptp(want) > 0.05 and np.abs(want).max() < U_MAX  # the command moves, unlimited


def exact_plant(G, times, u_of_t) -> np.ndarray:
    """The continuous plant's exact response to a command held piecewise constant from each time to the next."""
    ss = ct.ss(G)
    A, B, C = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C))
    n = A.shape[0]
    x = np.zeros(n)
    out = [float(C[0] @ x)]
    for t0, t1 in zip(times[:-1], times[1:], strict=True):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A, B[:, 0]
        E = scipy.linalg.expm(M * (t1 - t0))
        x = E[:n, :n] @ x + E[:n, n] * u_of_t(t0)
        out.append(float(C[0] @ x))
    return np.array(out)


@pytest.mark.parametrize(
    ("stop", "interval"), [(0.0105, None), (0.3, 10 * DT), (0.3, 1.5 * DT), (0.3, 0.7 * DT)]
)
def test_simulate_fmu_plant_is_exact_over_any_step(fmus, stop, interval):
    t_event = 0.1005 if stop > 0.1 else 0.0052
    sig = np.zeros(4, dtype=[("time", float), ("command", float), ("disturbance", float)])
    # continuous inputs: a repeated time is an event (fmpy steps to it), linear interpolation elsewhere
    sig["time"] = [0.0, t_event, t_event, stop]
    sig["command"] = 1.0
    sig["disturbance"] = [0.0, 0.0, -0.25, -0.25]
    kw = {} if interval is None else {"output_interval": interval}
    res = fmpy.simulate_fmu(fmus["plant"], stop_time=stop, input=sig, **kw)
    t = res["time"]
    assert math.isclose(t[-1], stop) and np.any(np.isclose(t, t_event, atol=1e-12))
    want = exact_plant(plant("pitch"), t, lambda s: 1.0 - (0.25 if s >= t_event - 1e-12 else 0.0))
    np.testing.assert_allclose(res["angle"], want, rtol=1e-9, atol=1e-12)


def _slave(path: str) -> FMU2Slave:
    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f


def _random_points(seed: int, n: int) -> np.ndarray:
    """Communication points with steps of 0.1 to 3 ticks, summed as a master does (rounding included)."""
    h = np.random.default_rng(seed).uniform(0.1 * DT, 3 * DT, n)
    return np.concatenate([[0.0], np.cumsum(h)])


def test_hand_driven_controller_with_new_inputs_at_every_point(fmus, K):
    """Inputs change at every point (most between ticks); read after setting, as a closed-loop master does."""
    t = _random_points(5, 150)
    rng = np.random.default_rng(6)
    r_k, y_k = rng.uniform(-1, 1, t.size), rng.uniform(-0.5, 0.5, t.size)

    def at(values):
        return lambda s: values[np.searchsorted(t, s + 1e-12, side="right") - 1]

    f = _slave(fmus["controller"])
    got = np.empty(t.size)
    for k in range(t.size):
        f.setReal([0, 1], [r_k[k], y_k[k]])
        got[k] = f.getReal([2])[0]
        if k + 1 < t.size:
            f.doStep(currentCommunicationPoint=t[k], communicationStepSize=t[k + 1] - t[k])
    f.terminate()
    f.freeInstance()
    want = runtime_reference(K, t, at(r_k), at(y_k))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.abs(want).max() == U_MAX  # the limits are exercised


def test_hand_driven_plant_with_random_steps(fmus):
    t = _random_points(7, 200)
    u_k = np.random.default_rng(8).uniform(-1, 1, t.size)
    f = _slave(fmus["plant"])
    got = np.empty(t.size)
    for k in range(t.size):
        f.setReal([0, 1], [u_k[k], 0.0])
        got[k] = f.getReal([2])[0]
        if k + 1 < t.size:
            f.doStep(currentCommunicationPoint=t[k], communicationStepSize=t[k + 1] - t[k])
    f.freeInstance()
    want = exact_plant(plant("pitch"), t, lambda s: u_k[np.searchsorted(t, s + 1e-15, side="right") - 1])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_a_second_importer_stepping_by_accumulated_time(fmus, K):
    """fmuloader (its own ctypes binding, unzip and resource URI) driven as ``t += h`` with h = 1.5 ticks for the
    controller and 0.7 ticks for the plant, the last step shortened to the stop time."""
    fmi2 = pytest.importorskip("fmuloader.fmi2")

    def run(path: str, h: float, stop: float, inputs) -> tuple[list[float], list[float]]:
        md = read_model_description(path)
        s = fmi2.Fmi2Slave(path, model_identifier=md.coSimulation.modelIdentifier)
        s.instantiate("second", fmi2.Fmi2Type.CO_SIMULATION, guid=md.guid)
        s.setup_experiment(start_time=0.0, stop_time=stop)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        t, times, out = 0.0, [], []
        while True:
            s.set_real([0, 1], inputs(t))
            times.append(t)
            out.append(s.get_real([2])[0])
            if t >= stop - 1e-12:
                break
            step = min(h, stop - t)
            s.do_step(t, step)
            t += step
        s.terminate()
        s.free_instance()
        return times, out

    r, y = _events(0.0052)
    times, got = run(fmus["controller"], 1.5 * DT, 0.0205, lambda t: [r(t), y(t)])
    assert len(times) == 15 and times[-1] == pytest.approx(0.0205)
    # the inputs are set at the points, so the controller sees y(t) at the last point at or before each tick
    held = np.asarray(times)

    def y_held(s):
        return y(held[np.searchsorted(held, s + 1e-12, side="right") - 1])

    np.testing.assert_allclose(got, runtime_reference(K, times, r, y_held), rtol=0, atol=1e-12)

    times, got = run(fmus["plant"], 0.7 * DT, 0.0105, lambda t: [1.0, -0.25 if t > 0.005 else 0.0])
    want = exact_plant(plant("pitch"), np.asarray(times), lambda s: 1.0 - (0.25 if s > 0.005 else 0.0))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
