"""Co-simulation of the plant FMU and the controller FMU (fmpy FMU2Slave master) against the same loop computed
without FMUs."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from fmu_support import plant
from quadhinf.fmu import cosimulate, export_controller, export_plant

DT = 1e-3


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    return export_plant(plant("pitch"), tmp_path_factory.mktemp("cosim") / "plant.fmu", dt=DT)


def closed_loop(K, r, d, step):
    """y_k = C x_k, u_k = step(r_k, y_k), x_{k+1} = A x_k + B (u_k + d_k): the plant discretised exactly."""
    Gd = ct.sample_system(ct.ss(plant("pitch")), DT, "zoh")
    A, B, C = (np.asarray(m, dtype=float) for m in (Gd.A, Gd.B, Gd.C))
    x = np.zeros(A.shape[0])
    y, u = np.empty(r.size), np.empty(r.size)
    for k in range(r.size):
        y[k] = C[0] @ x
        u[k] = step(r[k], y[k])
        x = A @ x + B[:, 0] * (u[k] + d[k])
    return y, u


def ss_stepper(K):
    A, B, C, D = (np.asarray(m, dtype=float) for m in (K.A, K.B, K.C, K.D))
    xc = np.zeros(A.shape[0])

    def step(r, y):
        nonlocal xc
        e = r - y
        u = C[0] @ xc + D[0, 0] * e
        xc = A @ xc + B[:, 0] * e
        return u

    return step


def test_cosimulation_equals_the_discrete_closed_loop(tmp_path, K, plant_fmu):
    ctrl = export_controller(K, tmp_path / "ctrl.fmu")
    n = 1500
    d = np.where(np.arange(n) >= 800, 0.1, 0.0)  # an input disturbance step at 0.8 s
    res = cosimulate(ctrl, plant_fmu, horizon=n * DT, reference=1.0, disturbance=d)
    y, u = closed_loop(K, np.ones(n), d, ss_stepper(K))
    np.testing.assert_allclose(res["t"], np.arange(n) * DT, atol=1e-15)
    np.testing.assert_allclose(res["y"], y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["u"], u, rtol=0, atol=1e-9)
    assert abs(res["y"][799] - 1.0) < 0.05  # the loop tracks the step before the disturbance


def test_cosimulation_equals_runtime_controller_loop_with_limits(tmp_path, K, plant_fmu):
    from quadhinf import runtime

    ctrl = export_controller(K, tmp_path / "ctrl_lim.fmu", u_min=-3.0, u_max=3.0)
    n = 1000
    r = np.where(np.arange(n) >= 300, -0.5, 1.0)
    res = cosimulate(ctrl, plant_fmu, horizon=n * DT, reference=r)
    rc = runtime.Controller(K, u_min=-3.0, u_max=3.0)
    y, u = closed_loop(K, r, np.zeros(n), rc.step)
    assert np.abs(u).max() == 3.0  # the limit and its anti-windup are exercised
    np.testing.assert_allclose(res["y"], y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["u"], u, rtol=0, atol=1e-9)


def test_cosimulation_equals_the_nominal_monte_carlo_run(tmp_path, K, plant_fmu):
    from quadhinf import paper, sim

    horizon = 1.0
    mc = sim.monte_carlo(plant("pitch"), paper.uncertainty_weight("pitch"), K, n=1, horizon=horizon, dt=DT,
                         disturbance=0.0, noise=0.0, nominal=True, keep=1)
    tr = mc.traces[0]
    res = cosimulate(export_controller(K, tmp_path / "ctrl_mc.fmu"), plant_fmu, horizon=horizon,
                     reference=np.asarray(tr["r"])[: int(round(horizon / DT))])
    assert res["t"].size == np.asarray(tr["t"]).size == int(round(horizon / DT))
    np.testing.assert_allclose(np.asarray(tr["t"]), res["t"], atol=1e-12)
    np.testing.assert_allclose(np.asarray(tr["y"]), res["y"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tr["u"]), res["u"], rtol=0, atol=1e-9)
    assert res["y"].max() > 0.9  # a real step response, not two zero traces


def test_cosimulate_checks_its_arguments(tmp_path, K, plant_fmu):
    ctrl = export_controller(K, tmp_path / "c.fmu")
    with pytest.raises(ValueError, match="reference"):
        cosimulate(ctrl, plant_fmu, horizon=0.01, reference=np.ones(3))
    with pytest.raises(ValueError, match="disturbance"):
        cosimulate(ctrl, plant_fmu, horizon=0.01, disturbance=np.nan)
    with pytest.raises(ValueError, match="plant_fmu"):
        cosimulate(ctrl, tmp_path / "missing.fmu")
    with pytest.raises(ValueError, match="lacks variable"):
        cosimulate(plant_fmu, ctrl, horizon=0.01)  # swapped
    with pytest.raises(ValueError, match="horizon"):
        cosimulate(ctrl, plant_fmu, horizon=0.0)
