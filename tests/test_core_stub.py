"""The type stub python/quadhinf/_core.pyi against the compiled module, in both directions: the same public names,
the same parameters (names, kinds, literal defaults: read from the compiled ``__text_signature__``), the same
methods and properties, and the documented result schemas equal to the keys the core returns."""

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest
from quadhinf import _core
from quadhinf.sim.monte_carlo import _run_settings

STUB = Path(__file__).resolve().parents[1] / "python" / "quadhinf" / "_core.pyi"
TREE = ast.parse(STUB.read_text())
CLASSES = {n.name: n for n in TREE.body if isinstance(n, ast.ClassDef)}
FUNCTIONS = {n.name: n for n in TREE.body if isinstance(n, ast.FunctionDef)}


def _is_schema(cls: ast.ClassDef) -> bool:
    bases = {b.id for b in cls.bases if isinstance(b, ast.Name)}
    return "TypedDict" in bases or any(b in CLASSES and _is_schema(CLASSES[b]) for b in bases)


def _schema_keys(name: str) -> set[str]:
    cls = CLASSES[name]
    keys = {s.target.id for s in cls.body if isinstance(s, ast.AnnAssign)}
    for b in cls.bases:
        if isinstance(b, ast.Name) and b.id in CLASSES:
            keys |= _schema_keys(b.id)
    return keys


def _required_keys(name: str) -> set[str]:
    cls = CLASSES[name]
    total = all(not (k.arg == "total" and isinstance(k.value, ast.Constant) and k.value.value is False)
                for k in cls.keywords)
    keys = {s.target.id for s in cls.body if isinstance(s, ast.AnnAssign)} if total else set()
    for b in cls.bases:
        if isinstance(b, ast.Name) and b.id in CLASSES:
            keys |= _required_keys(b.id)
    return keys


def _stub_public() -> set[str]:
    names = set(FUNCTIONS) | {n for n, c in CLASSES.items() if not _is_schema(c)}
    names |= {n.target.id for n in TREE.body if isinstance(n, ast.AnnAssign)}
    return {n for n in names if not n.startswith("_") or n == "__version__"}


def _stub_params(fn: ast.FunctionDef) -> list[tuple[str, str, object]]:
    """(name, kind, default) per parameter; default ``inspect._empty`` when none, ``...`` when not a literal."""
    a = fn.args
    out = []
    positional = a.posonlyargs + a.args
    defaults = [inspect.Parameter.empty] * (len(positional) - len(a.defaults)) + list(a.defaults)
    for arg, default in zip(positional, defaults, strict=True):
        out.append((arg.arg, "POSITIONAL_OR_KEYWORD", default))
    for arg, default in zip(a.kwonlyargs, a.kw_defaults, strict=True):
        out.append((arg.arg, "KEYWORD_ONLY", inspect.Parameter.empty if default is None else default))

    def literal(d):
        if d is inspect.Parameter.empty:
            return d
        try:
            return ast.literal_eval(d)
        except ValueError:
            return ...

    return [(n, k, literal(d)) for n, k, d in out]


def _compiled_params(obj) -> list[tuple[str, str, object]]:
    sig = inspect.signature(obj)
    return [(p.name, p.kind.name, p.default) for p in sig.parameters.values()]


def _assert_same(stub, compiled, what):
    assert [(n, k) for n, k, _ in stub] == [(n, k) for n, k, _ in compiled], what
    for (n, _, ds), (_, _, dc) in zip(stub, compiled, strict=True):
        if dc is not Ellipsis:  # pyo3 writes `...` for defaults that are not Python literals
            assert ds == dc, f"{what}: default of {n}: stub {ds!r}, compiled {dc!r}"


def test_stub_and_module_have_the_same_public_names():
    compiled = {n for n in dir(_core) if not n.startswith("_")} | {"__version__"}
    stub = _stub_public()
    assert compiled - stub == set(), "in _core but not in _core.pyi"
    assert stub - compiled == set(), "in _core.pyi but not in _core"


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_function_signatures_match(name):
    _assert_same(_stub_params(FUNCTIONS[name]), _compiled_params(getattr(_core, name)), name)


@pytest.mark.parametrize("name", sorted(n for n, c in CLASSES.items() if not _is_schema(c)))
def test_classes_match(name):
    cls, stub = getattr(_core, name), CLASSES[name]
    methods = {f.name: f for f in stub.body if isinstance(f, ast.FunctionDef)}
    props = {n for n, f in methods.items() if any(isinstance(d, ast.Name) and d.id == "property"
                                                  for d in f.decorator_list)}
    new = methods.pop("__new__")
    _assert_same(_stub_params(new)[1:], _compiled_params(cls), f"{name}()")
    compiled_methods = {n for n, v in vars(cls).items() if not n.startswith("_") and inspect.ismethoddescriptor(v)}
    compiled_props = {n for n, v in vars(cls).items() if inspect.isgetsetdescriptor(v)}
    assert compiled_props == props, f"{name} properties"
    assert compiled_methods == set(methods) - props, f"{name} methods"
    for m in compiled_methods:
        _assert_same(_stub_params(methods[m])[1:], _compiled_params(getattr(cls, m))[1:], f"{name}.{m}")


def _check_schema(result: dict, schema: str):
    keys = set(result)
    assert _required_keys(schema) <= keys <= _schema_keys(schema), (schema, keys ^ _schema_keys(schema))


def test_results_follow_the_documented_schemas():
    rng = np.random.default_rng(0)
    dt = 1e-3
    u = rng.standard_normal(4096)
    y = np.convolve(u, np.exp(-np.arange(40) * 0.1) * 0.1)[: u.size]
    frf = _core.ident_estimate_frf(u, y, dt)
    _check_schema(frf, "Frf")
    w, h = frf["omega"], frf["response"]
    fit = _core.ident_fit_frequency_response(w, h.real.copy(), h.imag.copy(), np.ones(w.size), 1, 0)
    _check_schema(fit, "TfFit")
    (rows,) = [_core.ident_fit_batch([(w, h.real.copy(), h.imag.copy(), np.ones(w.size), (u, y, dt), 0.0)], [(1, 0)])]
    _check_schema(rows[0], "FitRow")
    _check_schema(_core.ident_estimate_delay(u, y, dt), "DelayEstimate")

    lag = (np.array([[-10.0]]), np.array([1.0]), np.array([10.0]), 0.0)
    gain = (np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.5)
    pi = (np.array([[1.0]]), np.array([dt]), np.array([2.0]), 0.5)
    _check_schema(_core.mu_loop(dict(G=lag, K=gain, W=gain, Ws=gain, Wu=gain), np.array([1.0, 10.0])), "MuCurves")
    _check_schema(_core.ssv(np.eye(2, dtype=complex)[None], [("real", 1), ("complex", 1)]), "SsvBounds")
    k = _core.RuntimeController(pi, dt, -np.inf, np.inf)
    settings = dict(horizon=0.05, dt=dt, disturbance=0.0, disturbance_time=None, noise=0.0, seed=1, u_limits=None,
                    keep=1)
    mc = _core.monte_carlo_linear(lag, gain, k, settings, n=2, nominal=False)
    _check_schema(settings, "RunSettings")
    _check_schema(_run_settings(horizon=0.05, dt=dt, disturbance=0.0, disturbance_time=None, noise=0.0, seed=1,
                                u_limits=None, u_min=None, u_max=None, keep=1), "RunSettings")
    _check_schema(mc, "McColumns")
    _check_schema(mc["traces"][0], "McTrace")
    _check_schema(_core.simulate_flight(0.01, np.zeros(0), np.zeros(0)), "Flight")
    rate_k = (np.array([[0.5]]), np.zeros((1, 2)), np.ones((1, 1)), np.array([[0.0, -0.01]]))  # inputs [r, rate]
    _check_schema(_core.fly_rate_controller(rate_k, dt, "roll", np.zeros(5), np.zeros(5)), "RateFlight")


def test_models_cross_one_way_and_errors_name_the_argument():
    lag = (np.array([[-10.0]]), np.array([1.0]), np.array([10.0]), 0.0)
    # the same model with B and C as 2-D arrays and D as a matrix gives the same norm
    lag2 = (lag[0], lag[1].reshape(1, 1), lag[2].reshape(1, 1), np.zeros((1, 1)))
    assert _core.hinfnorm(lag)[0] == pytest.approx(_core.hinfnorm(lag2)[0]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sys: A has a non-finite entry"):
        _core.hinfnorm((np.array([[np.nan]]), lag[1], lag[2], 0.0))
    with pytest.raises(ValueError, match="K: B must have 1 rows"):
        _core.RuntimeController((np.array([[0.5]]), np.zeros(2), np.zeros(1), 0.0), 1e-3, -1.0, 1.0)
    with pytest.raises(TypeError, match="argument 'sys'"):
        _core.hinfnorm("not a model")
    with pytest.raises(ValueError, match="hold must be 'zoh' or 'foh'"):
        _core.ident_simulate_tf([1.0], [1.0, 1.0], np.zeros(4), 1e-3, hold="linear")


def test_blackbox_result_follows_its_schema():
    from shared_logs import BENCH as log
    from shared_logs import BIN

    if not log.exists():
        pytest.skip("the shared flight logs are not present")
    data = log.read_bytes()
    starts = _core.blackbox_log_starts(data)
    assert len(starts) == 2
    _check_schema(_core.blackbox_decode(data, 0), "BlackboxLog")
    _check_schema(_core.dataflash_walk(BIN.read_bytes()[:65536]), "DataflashWalk")
