"""Benchmark of the linear Monte-Carlo: runs/s of 2 s runs at 1 kHz with the paper's reduced 6th-order H-inf
controller on the uncertain pitch plant, against python-control forced_response looping over the same plants,
and the peak memory of n = 1,000,000 runs (in a fresh subprocess).

Run: python bench/bench_monte_carlo.py [--n 200000] [--memory-n 1000000] [--ct-runs 20]
Targets: >= 40,000 runs/s on 2 cores; >= 300x python-control; n = 1e6 within 200 MB.
"""

import argparse
import os
import subprocess
import sys
import time
import warnings

import control as ct
import numpy as np
from quadhinf import paper
from quadhinf.sim import monte_carlo

MEMORY_CODE = """
import resource, sys, warnings
import control as ct
from quadhinf import paper
from quadhinf.sim import monte_carlo
warnings.simplefilter("ignore")
n, horizon = int(sys.argv[1]), float(sys.argv[2])
K = ct.c2d(ct.ss(paper.reduced_controller("pitch")), 1e-3, "tustin")
G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
monte_carlo(G, W, K, n=64)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
res = monte_carlo(G, W, K, n=n, horizon=horizon, seed=1)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(before / 1024, after / 1024, int(res.stable.sum()))
"""


def delta_tf(kind, gain, corner):
    s = ct.tf("s")
    if kind == 0:
        return ct.tf([gain], [1])
    if kind == 1:
        return gain * (corner - s) / (corner + s)
    return gain * corner / (s + corner)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--ct-runs", type=int, default=20)
    ap.add_argument("--memory-n", type=int, default=1_000_000)
    ap.add_argument("--memory-horizon", type=float, default=2.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    K = ct.c2d(ct.ss(paper.reduced_controller("pitch")), 1e-3, "tustin")
    G, W = paper.nominal_model("pitch"), paper.uncertainty_weight("pitch")
    print(f"cores visible: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}")

    monte_carlo(G, W, K, n=256)  # warm-up
    t0 = time.perf_counter()
    res = monte_carlo(G, W, K, n=args.n, seed=1)
    t_q = time.perf_counter() - t0
    rate_q = args.n / t_q
    print(f"quadhinf monte_carlo: {args.n} runs of 2 s at 1 kHz in {t_q:.2f} s -> {rate_q:,.0f} runs/s "
          f"(target >= 40,000 on 2 cores); stable {int(res.stable.sum())}/{res.n}")
    t0 = time.perf_counter()
    monte_carlo(G, W, K, n=args.n, seed=1, check_poles=False)
    t_np = time.perf_counter() - t0
    print(f"  without the closed-loop stability check (check_poles=False): {args.n / t_np:,.0f} runs/s")
    t0 = time.perf_counter()
    lim = monte_carlo(G, W, K, n=args.n, seed=1, u_min=-5.0, u_max=5.0)
    t_lim = time.perf_counter() - t0
    print(f"  with actuator limits |u| <= 5 (clamping anti-windup active on {np.mean(lim.u_peak >= 5.0):.0%} of runs): "
          f"{args.n / t_lim:,.0f} runs/s")

    # python-control: the same plants (the same Delta draws), exact ZOH, closed loop, forced_response.
    t = np.arange(2000) * 1e-3
    r = np.ones_like(t)
    t0 = time.perf_counter()
    for i in range(args.ct_runs):
        P = G * (1 + W * delta_tf(int(res.delta_kind[i]), float(res.delta_gain[i]), float(res.delta_corner[i])))
        Pd = ct.c2d(ct.ss(P), 1e-3, "zoh")
        ct.forced_response(ct.feedback(Pd * K, 1), t, r)
    t_ct = (time.perf_counter() - t0) / args.ct_runs
    print(f"python-control loop: {t_ct * 1e3:.1f} ms/run -> {1 / t_ct:,.0f} runs/s; "
          f"quadhinf is {rate_q * t_ct:,.0f}x faster (target >= 300x)")

    out = subprocess.run([sys.executable, "-c", MEMORY_CODE, str(args.memory_n), str(args.memory_horizon)],
                         capture_output=True, text=True, check=True).stdout.split()
    before, after, stable = float(out[0]), float(out[1]), int(out[2])
    print(f"n = {args.memory_n:,} (horizon {args.memory_horizon} s): peak RSS {after:.0f} MB "
          f"({after - before:.0f} MB for the runs, {before:.0f} MB for Python + numpy + control); "
          f"stable {stable} (target within 200 MB)")


if __name__ == "__main__":
    main()
