"""The package surface: sub-modules reachable as attributes, loaded lazily, one set of exception types."""

import subprocess
import sys

import pytest
import quadhinf as qh


def test_submodules_are_attributes():
    assert callable(qh.ident.fit_tf)
    assert callable(qh.design.mixsyn)
    assert callable(qh.design.hinfsyn)
    assert qh.design.GeneralizedPlant is qh.design.plant.GeneralizedPlant
    for name in qh.SUBMODULES:
        assert getattr(qh, name).__name__ == f"quadhinf.{name}"
    assert set(qh.SUBMODULES) <= set(dir(qh))


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        qh.nonexistent  # noqa: B018


def test_import_is_lazy():
    # a fresh interpreter: importing quadhinf must not pull in the design or report stacks
    code = "import sys, quadhinf; print(sorted(m for m in sys.modules if m.startswith('quadhinf.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    for heavy in ("quadhinf.design", "quadhinf.report", "quadhinf.ident", "quadhinf.sim"):
        assert f"'{heavy}'" not in out, out


def test_synthesis_error_is_one_type():
    from quadhinf.design import SynthesisError as FromDesign
    from quadhinf.design.hinf import SynthesisError as FromHinf

    assert FromDesign is FromHinf is qh.SynthesisError is qh.errors.SynthesisError
    assert issubclass(qh.SynthesisError, ValueError)


def test_tests_never_skip_on_a_missing_quadhinf_module():
    # a missing or broken module of the package must fail its tests, not turn them into skips or fallbacks
    import ast
    import pathlib

    for path in sorted(pathlib.Path(__file__).parent.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "importorskip" and node.args:
                arg = node.args[0]
                assert not (isinstance(arg, ast.Constant) and str(arg.value).startswith("quadhinf")), \
                    f"{path.name}:{node.lineno} importorskips its own package"
            if isinstance(node, ast.Try):
                caught = {ast.unparse(h.type) for h in node.handlers if h.type is not None}
                imports = [n for n in node.body if isinstance(n, ast.Import | ast.ImportFrom)]
                own = [n for n in imports if (getattr(n, "module", None) or n.names[0].name).startswith("quadhinf")]
                assert not (own and caught & {"ImportError", "ModuleNotFoundError"}), \
                    f"{path.name}:{node.lineno} falls back when a quadhinf module is missing"
