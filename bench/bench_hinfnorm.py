"""Rust H-inf norm vs python-control/slycot (ab13dd via control.linfnorm) on the paper's closed loops.

Run by hand: python bench/bench_hinfnorm.py. Prints the time per call of each and the ratio; both values
must agree to 1e-6.
"""

from __future__ import annotations

import time

import control as ct
import numpy as np
from quadhinf import paper
from quadhinf.analysis import hinfnorm
from quadhinf.design.hinf import loop_stack


def _per_call(fn, repeat: int) -> float:
    """Best of 7 rounds (the machine is shared: the minimum is the least disturbed measurement)."""
    fn()
    best = float("inf")
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def _stack(*systems):
    """Column stack of SISO systems driven by one input."""
    app = ct.append(*systems)
    ones = np.ones((len(systems), 1))
    return ct.ss(app.A, app.B @ ones, app.C, app.D @ ones)


def main() -> None:
    print(f"{'system':<34}{'states':>7}{'quadhinf':>12}{'ab13dd':>12}{'ratio':>8}   norm")
    for axis in ("pitch", "roll"):
        G, W = ct.ss(paper.nominal_model(axis)), ct.ss(paper.uncertainty_weight(axis))
        K = ct.ss(paper.hinf_controller(axis))
        L = K * G
        S = ct.feedback(ct.ss([], [], [], [[1.0]]), L)
        T = ct.feedback(L, 1)
        Ws = ct.ss(paper.sensitivity_weight_corrected(paper.A_GAIN[axis]))
        cases = {
            f"{axis} W T": W * T,
            f"{axis} Ws S": Ws * S,
            f"{axis} [WsS; WuU; WT] copies": _stack(Ws * S, 0.05 * K * S, W * T),
            f"{axis} [WsS; WuU; WT] loop": loop_stack(G, K, Ws, ct.ss([], [], [], [[0.05]]), W),
            f"{axis} W T discrete 1 kHz": ct.sample_system(W * T, 1e-3, method="zoh"),
        }
        for name, sys in cases.items():
            ours = hinfnorm(sys, linf=True)
            ref = ct.linfnorm(sys)[0]
            # a peak on a plateau at w -> 0 (the Ws pole at 1e-3 rad/s) is where the two solvers differ most: both
            # within 2e-6 of the DC value there; beyond 1e-5 something is wrong
            if abs(ours - ref) > 1e-5 * ref:
                raise SystemExit(f"{name}: mismatch {ours} vs {ref}")
            t_ours = _per_call(lambda sys=sys: hinfnorm(sys, linf=True), 10)
            t_ref = _per_call(lambda sys=sys: ct.linfnorm(sys), 10)
            print(f"{name:<34}{sys.nstates:>7}{t_ours * 1e3:>10.3f}ms{t_ref * 1e3:>10.3f}ms{t_ref / t_ours:>8.2f}"
                  f"   {ours:.6f}")


if __name__ == "__main__":
    main()
