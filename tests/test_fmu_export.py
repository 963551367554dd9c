"""Exported FMUs: layout, schema validity, fmpy simulation, and the numbers they produce."""

from __future__ import annotations

import math
import zipfile

import control as ct
import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from fmu_support import plant, ss_loop
from quadhinf.fmu import export_controller, export_plant


@pytest.fixture(scope="module")
def fmus(export_pitch_fmus):
    return export_pitch_fmus("PitchController", "PitchPlant")


@pytest.mark.parametrize("kind", ["controller", "plant"])
def test_fmus_validate_against_the_fmi2_schema(fmus, kind):
    assert validate_fmu(str(fmus[kind])) == []


@pytest.mark.parametrize(("kind", "ident"), [("controller", "PitchController"), ("plant", "PitchPlant")])
def test_archive_layout_and_guid(fmus, kind, ident):
    with zipfile.ZipFile(fmus[kind]) as zf:
        names = set(zf.namelist())
        model_txt = zf.read("resources/model.txt").decode()
        so = zf.getinfo(f"binaries/linux64/{ident}.so")
    assert {"modelDescription.xml", "resources/model.txt", "documentation/index.html"} <= names
    assert so.file_size > 10_000 and (so.external_attr >> 16) & 0o111
    md = fmpy.read_model_description(str(fmus[kind]))
    assert md.coSimulation.modelIdentifier == ident and md.modelExchange is None
    assert f"guid {md.guid}\n" in model_txt and f"kind {kind}\n" in model_txt
    assert [v.name for v in md.modelVariables] == (
        ["reference", "measurement", "command"] if kind == "controller" else ["command", "disturbance", "angle"]
    )


def test_same_model_same_guid_different_model_different_guid(tmp_path, K):
    g1 = fmpy.read_model_description(str(export_controller(K, tmp_path / "a.fmu"))).guid
    g2 = fmpy.read_model_description(str(export_controller(K, tmp_path / "b.fmu"))).guid
    g3 = fmpy.read_model_description(str(export_controller(K, tmp_path / "c.fmu", u_max=1.0))).guid
    assert g1 == g2 != g3


def test_controller_simulate_fmu_matches_the_discrete_controller(fmus, K):
    t = np.arange(0.0, 0.5, 1e-3)
    sig = np.zeros(t.size, dtype=[("time", float), ("reference", float), ("measurement", float)])
    sig["time"], sig["reference"] = t, 1.0
    sig["measurement"] = np.where(t >= 0.2, 0.5, 0.0)  # a step in the measurement at 0.2 s
    res = fmpy.simulate_fmu(str(fmus["controller"]), stop_time=t[-1], output_interval=1e-3, input=sig)
    assert res["time"].size == t.size
    np.testing.assert_allclose(res["time"], t, atol=1e-12)
    e = sig["reference"] - sig["measurement"]
    want = ss_loop(K, e)
    # fmpy records a communication point's outputs before applying that point's new input values, so where the
    # input jumps the recorded command still has the previous error in its feedthrough term.
    held = np.concatenate([e[:1], e[:-1]])
    want_recorded = want - float(K.D[0, 0]) * (e - held)
    assert np.abs(want_recorded - want).max() > 1.0
    # numpy steps (A, B, C, D); the FMU the runtime's section cascade: equal up to rounding
    np.testing.assert_allclose(res["command"], want_recorded, rtol=1e-10, atol=1e-10)


def test_plant_simulate_fmu_is_the_exact_zoh_discretisation(fmus):
    t = np.arange(0.0, 0.6, 1e-3)
    sig = np.zeros(t.size, dtype=[("time", float), ("command", float), ("disturbance", float)])
    sig["time"], sig["command"] = t, 1.0
    sig["disturbance"] = np.where(t >= 0.3, -0.25, 0.0)
    res = fmpy.simulate_fmu(str(fmus["plant"]), stop_time=t[-1], output_interval=1e-3, input=sig)
    Gd = ct.sample_system(ct.ss(plant("pitch")), 1e-3, "zoh")
    want = ct.forced_response(Gd, t, sig["command"] + sig["disturbance"]).outputs
    np.testing.assert_allclose(res["angle"], want, rtol=1e-10, atol=1e-12)
    # and it is the continuous plant's step response at the sample points before the disturbance
    y_ct = ct.step_response(plant("pitch"), T=t[t < 0.3]).outputs
    np.testing.assert_allclose(res["angle"][t < 0.3], y_ct, atol=1e-6)


def test_controller_output_equals_runtime_controller(fmus, K):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from quadhinf import runtime

    rng = np.random.default_rng(3)
    r = np.repeat(rng.uniform(-0.3, 0.3, 20), 25)
    y = 0.1 * np.sin(np.arange(r.size) * 0.05) + 0.01 * rng.standard_normal(r.size)
    ctrl = runtime.Controller(K, u_min=-5.0, u_max=5.0)
    want = np.array([ctrl.step(ri, yi) for ri, yi in zip(r, y, strict=True)])

    path = export_controller(K, fmus["controller"].with_name("limited.fmu"), u_min=-5.0, u_max=5.0)
    md = read_model_description(str(path))
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    got = np.empty(r.size)
    for k in range(r.size):
        fmu.setReal([0, 1], [r[k], y[k]])
        got[k] = fmu.getReal([2])[0]
        fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
    fmu.terminate()
    fmu.freeInstance()
    assert np.abs(want).max() == 5.0  # the limits are exercised
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_export_into_a_directory_uses_the_name(tmp_path, K):
    p = export_controller(K, tmp_path, name="RollCtl")
    assert p == tmp_path / "RollCtl.fmu" and p.is_file()


@pytest.mark.parametrize(
    ("call", "exc", "word"),
    [
        (lambda K, d: export_controller(ct.tf([1], [1, 1]), d / "x.fmu"), ValueError, "K must be a discrete"),
        (lambda K, d: export_controller(ct.tf([1], [1, 1], True), d / "x.fmu"), ValueError, "dt=True"),
        (lambda K, d: export_controller("K", d / "x.fmu"), TypeError, "K must be"),
        (lambda K, d: export_controller(ct.rss(2, 2, 1, dt=1e-3), d / "x.fmu"), ValueError, "SISO"),
        (lambda K, d: export_controller(K, d / "x.fmu", u_min=1.0, u_max=-1.0), ValueError, "u_min"),
        (lambda K, d: export_controller(K, d / "x.fmu", u_max=math.nan), ValueError, "u_max"),
        (lambda K, d: export_controller(K, d / "x.fmu", name="1bad"), ValueError, "name"),
        (lambda K, d: export_controller(K, d / "x.zip"), ValueError, "path"),
        (lambda K, d: export_controller(K, 3), TypeError, "path"),
        (lambda K, d: export_plant(plant(), d / "x.fmu", dt=0.0), ValueError, "dt"),
        (lambda K, d: export_plant(plant(), d / "x.fmu", dt="1"), TypeError, "dt"),
        (lambda K, d: export_plant(ct.tf([1], [1, 0.5], 0.01), d / "x.fmu"), ValueError, "G is discrete"),
        (lambda K, d: export_plant(plant(), d / "x.fmu", disturbance="side"), ValueError, "disturbance"),
        (lambda K, d: export_plant(plant(), d / "x.fmu", stop_time=-1), ValueError, "stop_time"),
    ],
)
def test_bad_arguments_name_the_argument(tmp_path, K, call, exc, word):
    with pytest.raises(exc, match=word):
        call(K, tmp_path)
    assert not list(tmp_path.glob("*.fmu"))
