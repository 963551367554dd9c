"""Benchmark of the controller runtime: Controller.run from Python vs a numpy state-space loop and python-control.

Run: python bench/bench_runtime.py   (native per-step timing: cargo run --release -p quadcore --example
bench_controller). Target: run >= 20 M steps/s from Python.
"""

import warnings

import control as ct
import numpy as np
from quadhinf import paper
from quadhinf.runtime import Controller
from timing import best_of


def main():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Kd = ct.c2d(ct.ss(paper.reduced_controller("pitch")), 1e-3, "tustin")
    k = Controller(Kd)
    n = 10_000_000
    r = np.ones(n)
    y = 0.1 * np.sin(np.arange(n) * 1e-3)
    t_run = best_of(lambda: k.run(r, y))
    rate = n / t_run
    print(f"Controller.run: {rate / 1e6:.1f} M steps/s ({t_run * 1e9 / n:.1f} ns/step)  [target >= 20 M steps/s]")

    # numpy state-space controller stepped in a Python loop (what one would write by hand).
    A, B, C, D = (np.asarray(m) for m in (Kd.A, Kd.B, Kd.C, Kd.D))
    m = 20_000

    def numpy_loop():
        x = np.zeros((A.shape[0], 1))
        for i in range(m):
            e = r[i] - y[i]
            _ = C @ x + D * e
            x = A @ x + B * e

    t_np = best_of(numpy_loop) / m
    t_step = best_of(lambda: [k.step(1.0, 0.1) for _ in range(m)]) / m
    # python-control simulation of the same controller over the error signal.
    mc = 200_000
    tt = np.arange(mc) * 1e-3
    t_ct = best_of(lambda: ct.forced_response(Kd, tt, r[:mc] - y[:mc]), 2) / mc
    print(f"numpy SS loop: {t_np * 1e9:.0f} ns/step -> run is {t_np * rate:.0f}x faster")
    print(f"python-control forced_response: {t_ct * 1e9:.0f} ns/step -> run is {t_ct * rate:.0f}x faster")
    print(f"Controller.step from Python (call overhead included): {t_step * 1e9:.0f} ns/step, "
          f"{t_np / t_step:.1f}x the numpy loop")


if __name__ == "__main__":
    main()
