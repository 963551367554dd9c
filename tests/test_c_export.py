"""The generated C99 controller, compiled with the system C compiler, against the Rust runtime."""

import shutil
import subprocess
import warnings

import control as ct
import numpy as np
import pytest
from quadhinf import paper
from quadhinf.runtime import Controller

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")

MAIN = """
#include <stdio.h>
#include "{name}.h"
int main(void)
{{
    {name}_state s;
    double r, y;
    {name}_reset(&s);
    while (scanf("%lf %lf", &r, &y) == 2) {{
        printf("%.17g\\n", (double){name}_step(&s, ({t})r, ({t})y));
    }}
    return 0;
}}
"""


def build(k: Controller, tmp_path, precision: str):
    name = f"ctl_{precision}"
    h, c = k.to_c(tmp_path / name, precision=precision)
    assert h.exists() and c.exists()
    t = "float" if precision == "f32" else "double"
    main = tmp_path / f"main_{precision}.c"
    main.write_text(MAIN.format(name=name, t=t))
    exe = tmp_path / f"run_{precision}"
    subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(main),
                    str(c), "-lm"], check=True, capture_output=True)
    return exe


def run_c(exe, r, y):
    text = "\n".join(f"{a:.17g} {b:.17g}" for a, b in zip(r, y, strict=True)) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    return np.array([float(v) for v in out.split()])


@pytest.mark.parametrize("limits", [(-np.inf, np.inf), (-2.0, 2.0)])
def test_generated_c_matches_runtime(tmp_path, limits):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Kd = ct.c2d(ct.ss(paper.reduced_controller("pitch")), 1e-3, "tustin")
    n = 3000
    rng = np.random.default_rng(3)
    r = np.r_[np.zeros(10), np.ones(n // 2 - 10), -np.ones(n - n // 2)]
    y = 0.5 * np.sin(np.arange(n) * 0.01) + 0.02 * rng.uniform(-1, 1, n)
    for precision, tol in (("f64", 1e-12), ("f32", 1e-6)):
        k = Controller(Kd, u_min=limits[0], u_max=limits[1], precision=precision)
        u_rust = k.run(r, y)
        # The C program reads doubles and rounds them to float for f32, as the runtime does.
        u_c = run_c(build(k, tmp_path, precision), r, y)
        assert u_c.shape == u_rust.shape
        assert np.max(np.abs(u_c - u_rust)) <= tol * np.max(np.abs(u_rust))
        if np.isfinite(limits[1]):
            assert np.max(u_c) <= limits[1] and np.min(u_c) >= limits[0]


def test_to_c_bad_input(tmp_path):
    k = Controller(ct.tf([1.0, -0.5], [1.0, -0.9], 1e-3))
    with pytest.raises(ValueError, match="precision"):
        k.to_c(tmp_path / "x", precision="f16")
    with pytest.raises(ValueError, match="name"):
        k.to_c(tmp_path / "x", name="1bad")
