"""Regression tests of issue 13: every hostile call that crashed, hung or silently returned a wrong number now ends
in a clear error naming the argument (or a correct result), within seconds and bounded memory.

Calls that used to abort, hang or allocate without bound run in a child process (``guarded.run_guarded``) with an
address-space limit and a timeout, so a regression fails the test instead of killing the session.
"""

from __future__ import annotations

import json
import zipfile

import control as ct
import numpy as np
import pytest
import quadhinf as qh
from guarded import assert_clean_error, run_guarded_many
from quadhinf import datasets, design, fmu, ident, runtime, sim, uncertainty

GIB = 1 << 30

# The loop of the Monte-Carlo snippets: a second-order plant, a static weight, a PI controller at 1 kHz.
LOOP = """
import numpy as np, control as ct
from quadhinf import sim, runtime
G = ct.tf([100.0], [1.0, 10.0, 100.0])
W = ct.tf([0.2], [1.0])
Kd = ct.sample_system(ct.tf([2.0, 20.0], [1.0, 0.0]), 1e-3, "tustin")
"""


def _loop():
    G = ct.tf([100.0], [1.0, 10.0, 100.0])
    W = ct.tf([0.2], [1.0])
    Kd = ct.sample_system(ct.tf([2.0, 20.0], [1.0, 0.0]), 1e-3, "tustin")
    return G, W, Kd


# ------------------------------------------------------------------------------------------- bounded resources

# case -> (snippet, words the ValueError must contain); all in one child limited to 2 GiB of address space.
MEMORY_CASES = {
    "mc_n_1e12": ("sim.monte_carlo(G, W, Kd, n=10**12, horizon=0.002)", ("n=", "bytes")),
    "mc_n_2e62": ("sim.monte_carlo(G, W, Kd, n=2**62, horizon=0.002)", ("n=", "bytes")),
    "mc_keep": ("sim.monte_carlo(G, W, Kd, n=1, keep=1, horizon=1e5)", ("keep=", "bytes")),
    "mc_nonlinear_n": ("sim.monte_carlo_nonlinear(Kd, n=2**62, horizon=0.01)", ("n=",)),
    # past the Python check, the binding itself turns the allocation failure into a ValueError (no panic)
    "core_alloc": ("""
from quadhinf import _core
from quadhinf.sim.monte_carlo import _controller_arrays, _continuous
(a, b, c, d, dt), _ = _controller_arrays(Kd, None)
k = _core.RuntimeController((a, b, c, d), dt, -np.inf, np.inf)
settings = dict(horizon=0.002, dt=1e-3, disturbance=0.0, disturbance_time=None, noise=0.0, seed=0, u_limits=None,
                keep=0)
_core.monte_carlo_linear(_continuous("G", G), _continuous("W", W), k, settings, n=2**62, nominal=False)
""", ("cannot be allocated",)),
    "flight_fs": ("sim.simulate_flight(np.zeros(100), fs=1e-3)", ("fs=", "bytes")),
    "flight_duration": ("sim.simulate_flight(lambda t: 0 * t, duration=1e9)", ("duration=",)),
}


@pytest.fixture(scope="module")
def memory_outcomes(tmp_path_factory):
    from quadhinf.report.serialize import write_models

    G, W, Kd = _loop()
    js = write_models(tmp_path_factory.mktemp("mem") / "controller.json", {"discrete": Kd, "G": G, "W": W})
    cases = {k: v[0] for k, v in MEMORY_CASES.items()}
    # quadhinf simulate -n 1e11: exit code 1 and one line naming the runs, no abort
    cases["cli_simulate_runs"] = f"""
import contextlib, io
from quadhinf.cli import main
err = io.StringIO()
with contextlib.redirect_stderr(err):
    rc = main(["simulate", {str(js)!r}, "--runs", "100000000000", "-q"])
lines = err.getvalue().strip().splitlines()
assert rc == 1 and len(lines) == 1 and "n=" in lines[0] and "bytes" in lines[0], (rc, lines)
"""
    return run_guarded_many(cases, setup=LOOP, timeout=120, mem_bytes=2 * GIB)


def test_cli_simulate_with_more_runs_than_memory_fails_with_one_line(memory_outcomes):
    out = memory_outcomes["cli_simulate_runs"]
    assert out.raised is None and out.returncode == 0, out.describe()


@pytest.mark.parametrize("case", sorted(MEMORY_CASES))
def test_sizes_beyond_memory_are_a_value_error_naming_the_argument(memory_outcomes, case):
    assert_clean_error(memory_outcomes[case], *MEMORY_CASES[case][1], kinds=("ValueError",))


def test_cosimulate_horizon_beyond_memory_names_horizon(tmp_path):
    G, _, Kd = _loop()
    c = fmu.export_controller(Kd, tmp_path / "c.fmu")
    p = fmu.export_plant(G, tmp_path / "p.fmu", dt=1e-3)
    with pytest.raises(ValueError, match="horizon="):
        fmu.cosimulate(c, p, horizon=1e15)


# ------------------------------------------------------------------------------------------------- hang-proof

# Each call hung inside control.ss / slycot on the NaN (or overflowing) coefficients: case -> (call, name).
COEFF_CASES = {
    "controller": ("runtime.Controller(K)", "K"),
    "mc_controller": ("sim.monte_carlo(G, W, K, n=1, dt=0.01)", "K"),
    "mc_plant": ("sim.monte_carlo(ct.tf([np.inf], [1, 1]), W, Kd, n=1)", "G"),
    "mc_weight": ("sim.monte_carlo(G, ct.tf([1], [1, np.nan]), Kd, n=1)", "W"),
    "fmu_controller": ("fmu.export_controller(K, 'k.fmu')", "K"),
    "fmu_plant": ("fmu.export_plant(ct.tf([np.nan], [1, 1]), 'g.fmu')", "G"),
    "musyn": ("design.musyn(G, Ws=ct.tf([np.nan], [1, 1]), Wu=0.05, W=W)", "Ws"),
    "mixsyn": ("design.mixsyn(G, Ws=ct.tf([1], [1, 1]), Wu=0.05, W=ct.tf([np.inf, 1], [1, 1]))", "W"),
    "hinfnorm": ("analysis.hinfnorm(ct.tf([1], [1, np.nan]))", "sys"),
    "overflow": ("runtime.Controller(ct.tf([1e300], [1e-300, 1], 0.01))", "K"),
}


# Calls that hung in the Rust balancing once squared norms overflowed: now a correct, scale-free result.
RESULT_CASES = {
    "hinfnorm_1e78": "assert abs(analysis.hinfnorm(ct.ss([[-1e78]], [[1]], [[1e78]], [[0]])) - 1.0) < 1e-9",
    "hinfnorm_wn_1e80": "wn = 1e80\nn = analysis.hinfnorm(ct.tf([wn**2], [1, 0.2 * wn, wn**2]))\n"
                        "assert abs(n - 1 / (0.2 * (1 - 0.01) ** 0.5)) < 1e-6 * n",
    "hinfnorm_wn_1e150": "wn = 1e150\nn = analysis.hinfnorm(ct.ss([[0, 1], [-wn * wn, -0.2 * wn]], [[0], [wn * wn]], "
                         "[[1, 0]], [[0]]))\nassert abs(n - 1 / (0.2 * (1 - 0.01) ** 0.5)) < 1e-6 * n",
}


def _hostile_files(where):
    """A controller JSON whose plant holds 1e400 (inf once read), and an FMU pair whose plant library is truncated."""
    from quadhinf.report.serialize import write_models

    G, W, Kd = _loop()
    path = write_models(where / "controller.json", {"discrete": Kd, "G": G, "W": W})
    doc = json.loads(path.read_text())
    doc["models"]["G"]["num"] = ["__BIG__"]
    path.write_text(json.dumps(doc).replace('"__BIG__"', "1e400"))
    c = fmu.export_controller(Kd, where / "c.fmu")
    p = fmu.export_plant(G, where / "p.fmu", dt=1e-3)
    return path, c, _truncated_fmu(p, where / "bad.fmu", 0.6)


@pytest.fixture(scope="module")
def coefficient_outcomes(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("coeff")
    js, c, bad = _hostile_files(cwd)
    cases = {k: v[0] for k, v in COEFF_CASES.items()} | RESULT_CASES
    # the CLI on a JSON holding 1e400: exit code 1 and one line naming the model (no hang, no traceback)
    cases["cli_simulate_1e400"] = f"""
import contextlib, io
from quadhinf.cli import main
err = io.StringIO()
with contextlib.redirect_stderr(err):
    rc = main(["simulate", {str(js)!r}, "--runs", "2"])
lines = err.getvalue().strip().splitlines()
assert rc == 1 and len(lines) == 1 and "non-finite" in lines[0] and "G" in lines[0], (rc, lines)
"""
    # a truncated FMU library: refused before the loader maps it (SIGBUS before)
    cases["cosimulate_truncated"] = f"fmu.cosimulate({str(c)!r}, {str(bad)!r}, horizon=0.01)"
    return run_guarded_many(cases, timeout=150, cwd=str(cwd),
                            setup=LOOP + "from quadhinf import fmu, design, analysis\n"
                                         "K = ct.tf([np.nan], [1, -0.5], 0.01)\n")


@pytest.mark.parametrize("case", sorted(COEFF_CASES))
def test_non_finite_coefficients_are_refused_before_python_control_converts(coefficient_outcomes, case):
    assert_clean_error(coefficient_outcomes[case], COEFF_CASES[case][1])


def test_cli_simulate_refuses_a_json_holding_1e400(coefficient_outcomes):
    out = coefficient_outcomes["cli_simulate_1e400"]
    assert out.raised is None and out.returncode == 0, out.describe()


def test_cosimulate_refuses_a_truncated_library_before_loading_it(coefficient_outcomes):
    assert_clean_error(coefficient_outcomes["cosimulate_truncated"], "plant_fmu", "damaged", kinds=("ValueError",))


def test_tiny_feedthrough_norm():
    # found by test_hostile: with B = C = 0 the Hamiltonian's gamma^2 ~ D'D underflowed below ~1e-150
    from quadhinf import analysis

    for d in (1e-300, 1e-200, 1e-151, 1e200):
        assert analysis.hinfnorm(ct.ss([[-1.0]], [[0.0]], [[0.0]], [[d]])) == pytest.approx(d, rel=1e-12)


@pytest.mark.parametrize("case", sorted(RESULT_CASES))
def test_extreme_magnitudes_give_the_norm_without_hanging(coefficient_outcomes, case):
    out = coefficient_outcomes[case]
    assert out.raised is None and out.returncode == 0, out.describe()


def test_estimate_delay_refuses_a_max_delay_beyond_the_record_quickly():
    e = datasets.paper_flights("pitch", seed=0)[0]
    frf = ident.estimate_frf(e)
    for md in (1e4, 100.0):
        with pytest.raises(ValueError, match="max_delay"):
            ident.estimate_delay(frf, max_delay=md)
    with pytest.raises(ValueError, match="max_delay"):
        ident.estimate_delay(e, max_delay=e.duration)


# ------------------------------------------------------------------------------------------ no silent wrong

def test_monte_carlo_honours_a_controllers_limits():
    G, W, Kd = _loop()
    k = runtime.Controller(Kd, u_min=-0.35, u_max=0.35)
    r = sim.monte_carlo(G, W, k, n=8, horizon=0.5, seed=1)
    free = sim.monte_carlo(G, W, Kd, n=8, horizon=0.5, seed=1)
    assert np.nanmax(free.u_peak) > 0.35
    assert np.nanmax(r.u_peak) <= 0.35 + 1e-12
    same = sim.monte_carlo(G, W, Kd, n=8, horizon=0.5, seed=1, u_limits=(-0.35, 0.35))
    np.testing.assert_array_equal(r.u_peak, same.u_peak)
    with pytest.raises(ValueError, match="u_limits"):
        sim.monte_carlo(G, W, k, n=8, horizon=0.5, u_limits=(-1.0, 1.0))


def test_monte_carlo_refuses_an_f32_controller_rather_than_running_it_in_f64():
    G, W, Kd = _loop()
    with pytest.raises(ValueError, match="precision"):
        sim.monte_carlo(G, W, runtime.Controller(Kd, precision="f32"), n=2, horizon=0.1)


def test_f32_controller_with_coefficients_beyond_float_range_is_refused():
    K = ct.tf([1e39, -0.5e39], [1, -0.5], 1e-3)
    runtime.Controller(K)  # representable in f64
    with pytest.raises(ValueError, match="float"):
        runtime.Controller(K, precision="f32")
    with pytest.raises(ValueError, match="float"):
        runtime.Controller(K).to_c("/nonexistent/never_written", precision="f32")


def test_unstable_controller_diverging_is_an_error_not_nan():
    k = runtime.Controller(ct.tf([1.0], [1.0, -2.0], 1e-3))
    with pytest.raises(ValueError, match="non-finite"):
        k.run(np.ones(5000), np.zeros(5000))
    k.reset()
    with pytest.raises(ValueError, match="non-finite"):
        for _ in range(5000):
            k.step(1.0, 0.0)


def test_select_nominal_refuses_a_nan_model():
    models = [ct.tf([1.0], [1.0, 1.0]), ct.tf([np.nan], [1.0, 1.0]), ct.tf([1.1], [1.0, 1.0])]
    with pytest.raises(ValueError, match=r"models\[1\]"):
        ident.select_nominal(models)


def test_select_nominal_refuses_a_model_with_a_pole_on_the_grid():
    models = [ct.tf([1.0], [1.0, 1.0]), ct.tf([1.0], [1.0, 0.0, 1.0]), ct.tf([1.1], [1.0, 1.0])]
    with pytest.raises(ValueError, match=r"models\[1\]"):
        ident.select_nominal(models, omega=np.array([0.5, 1.0, 2.0]))


def test_cover_refuses_an_unstable_model():
    G0 = ct.tf([10.0], [1.0, 10.0])
    with pytest.raises(ValueError, match=r"models\[1\].*unstable"):
        uncertainty.cover([G0, ct.tf([10.0], [1.0, -1.0])], G0)


@pytest.mark.parametrize(("dt", "what"), [("0", "--dt"), ("0.5", "unstable")])
def test_cli_design_refuses_dt_zero_and_an_unstable_discrete_loop(capsys, dt, what):
    from quadhinf.cli import main

    rc = main(["design", "--paper", "pitch", "--a", "0.8", "--dt", dt, "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert len(err) == 1 and what in err[0], err


def test_experiment_copies_its_inputs_and_rejects_complex():
    t = np.arange(100) * 0.01
    r = np.sin(t)
    y = 0.5 * np.sin(t)
    e = qh.Experiment(t, r, y, axis="pitch")
    assert r.flags.writeable and t.flags.writeable
    r[0] = 42.0
    assert e.reference[0] == 0.0
    assert not e.reference.flags.writeable
    assert not np.shares_memory(e.output, y)
    with pytest.raises(TypeError, match="output.*complex"):
        qh.Experiment(t, r, y + 1j * y, axis="pitch")


def test_discretize_matched_maps_poles_and_keeps_the_low_frequency_gain():
    K = ct.tf([10.0, 50.0], [1.0, 30.0, 0.0])  # PI-like: integrator, a zero at -5, a pole at -30
    dt = 1e-3
    Kd = design.discretize(K, dt=dt, method="matched")
    assert Kd.dt == dt
    np.testing.assert_allclose(np.sort(np.abs(Kd.poles())), np.sort(np.abs(np.exp(np.array([0.0, -30.0]) * dt))),
                               rtol=1e-9)
    assert np.any(np.isclose(Kd.zeros(), np.exp(-5.0 * dt), rtol=1e-9))
    for w in (0.01, 0.1, 1.0):
        kc = complex(K(1j * w))
        kd = complex(Kd(np.exp(1j * w * dt)))
        assert abs(kd / kc - 1) < 2e-3, (w, kc, kd)
    # a lag without integrator: DC gain equal
    L = ct.tf([2.0], [0.1, 1.0])
    Ld = design.discretize(L, dt=dt, method="matched")
    assert abs(complex(Ld(1.0)) - 2.0) < 1e-9


def _truncated_fmu(src, dst, keep: float):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.startswith("binaries/"):
                data = data[: int(len(data) * keep)]
            zout.writestr(info, data)
    return dst


def test_library_check_sees_truncation_without_a_manifest(tmp_path):
    from quadhinf import _core
    from quadhinf.fmu._library import _elf_problem

    lib = _core.fmu_binary()
    assert _elf_problem(lib) is None
    assert "truncated" in _elf_problem(lib[: len(lib) // 2])
    assert _elf_problem(b"not a library" * 10) is not None


def test_cosimulate_reports_the_failing_step_not_terminate(tmp_path):
    # A plant that diverges past float range: the step that fails is what the error must say.
    c = fmu.export_controller(ct.tf([0.0], [1.0], 1e-3), tmp_path / "c.fmu")
    p = fmu.export_plant(ct.tf([1.0], [1.0, -800.0]), tmp_path / "p.fmu", dt=1e-3)
    with pytest.raises(Exception) as exc:
        fmu.cosimulate(c, p, horizon=2.0, disturbance=1.0)
    assert "fmi2Terminate" not in str(exc.value)


def test_export_controller_refuses_an_order_the_fmu_cannot_instantiate(tmp_path):
    poles = np.linspace(0.1, 0.9, 65)
    K = ct.tf([1.0], np.poly(poles), 1e-3)
    with pytest.raises(ValueError, match="order"):
        fmu.export_controller(K, tmp_path / "k.fmu")
    assert not (tmp_path / "k.fmu").exists()


# ------------------------------------------------------------------------------------ arguments named, minor

@pytest.mark.parametrize(("call", "name"), [
    (lambda e: ident.fit_frequency_response([1.0, 2.0, 3.0], [1, 1, 1], n_poles=-1), "n_poles"),
    (lambda e: ident.fit_frequency_response(np.arange(1.0, 20.0), np.ones(19), n_poles=1.9), "n_poles"),
    (lambda e: ident.estimate_frf(e, fmax_hz="x"), "fmax_hz"),
    (lambda e: ident.estimate_frf(e, segment_s=1e9), "segment_s"),
    (lambda e: ident.fit_tf(e, poles=range(1, 10**12)), "poles"),
    (lambda e: ident.fit_tf(e, poles=[2], zeros=[10**9]), "zeros"),
    (lambda e: ident.estimate_delay(e, fmax_hz="x"), "fmax_hz"),
    (lambda e: design.sensitivity_weight(ts=1e-300, overshoot=1e-6), "ts"),
    (lambda e: sim.simulate_flight(np.zeros(1000), seed=2**64), "seed"),
])
def test_minor_cases_name_the_argument(call, name):
    e = datasets.paper_flights("pitch", seed=0)[0]
    with pytest.raises((ValueError, TypeError), match=name):
        call(e)


@pytest.mark.parametrize(("kw", "name"), [({"seed": 2**64}, "seed"), ({"corner": (1,)}, "corner"),
                                          ({"corner": (10.0, 1.0)}, "corner"), ({"seed": -1}, "seed")])
def test_monte_carlo_minor_cases_name_the_argument(kw, name):
    G, W, Kd = _loop()
    with pytest.raises((ValueError, TypeError), match=name):
        sim.monte_carlo(G, W, Kd, n=1, horizon=0.1, **kw)
