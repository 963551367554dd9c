"""``quadhinf simulate``: Monte-Carlo of a controller on uncertain plants (or on nonlinear flights)."""

from __future__ import annotations

import argparse

HELP = "Monte-Carlo of the closed loop on uncertain plants"
DESCRIPTION = ("n unit-step runs of G (1 + W Delta) with random stable Delta, ||Delta|| <= 1, the controller "
               "at its sample time, a step disturbance and uniform sensor noise; prints the distribution of overshoot, "
               "settling time and peak command.")
EPILOG = """examples:
  quadhinf simulate ctrl/controller.json                       # 1000 uncertain plants, disturbance + noise
  quadhinf simulate ctrl/controller.json -n 100000 --seed 2    # a large run
  quadhinf simulate ctrl/controller.json --nominal --noise 0   # the nominal loop only
  quadhinf simulate ctrl/controller.json --nonlinear --axis pitch -n 20

the controller file is what 'quadhinf design' writes: the 'discrete' controller, the plant 'G' and its weight 'W'."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``simulate`` options."""
    p.add_argument("controller", help="controller file (JSON from 'quadhinf design')")
    p.add_argument("-n", "--runs", type=int, default=1000, help="number of runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--horizon", type=float, default=2.0, help="run length (s, default 2)")
    p.add_argument("--disturbance", type=float, default=0.1, help="step disturbance amplitude (default 0.1)")
    p.add_argument("--noise", type=float, default=0.02, help="uniform sensor-noise bound (default 0.02)")
    p.add_argument("--u-limit", type=float, help="symmetric command limit (rad)")
    p.add_argument("--nominal", action="store_true", help="Delta = 0 (the nominal plant only)")
    p.add_argument("--nonlinear", action="store_true", help="fly the nonlinear attitude simulator instead")
    p.add_argument("--axis", help="roll or pitch (with --nonlinear)")
    p.add_argument("--json", help="also write the summary to this JSON file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def run(args) -> int:
    import numpy as np

    from quadhinf.cli._common import Progress
    from quadhinf.report.serialize import dumps, read_models

    prog = Progress(args.quiet)
    if args.runs <= 0:
        raise ValueError(f"--runs must be positive, got {args.runs}")
    models = read_models(args.controller)
    Kd = models.get("discrete")
    if Kd is None:
        raise ValueError(f"{args.controller} has no 'discrete' controller (write it with 'quadhinf design --out')")
    if args.nonlinear:
        from quadhinf._validate import as_axis

        if args.axis is None:
            raise ValueError("--nonlinear needs --axis roll|pitch")
        from quadhinf import sim
        with prog.step(f"{args.runs} nonlinear flights"):
            r = sim.monte_carlo_nonlinear(Kd, axis=as_axis(args.axis), n=args.runs, seed=args.seed)
    else:
        G, W = models.get("G"), models.get("W")
        if G is None or W is None:
            raise ValueError(f"{args.controller} needs the plant 'G' and the weight 'W' beside the controller")
        from quadhinf import sim
        lim = None if args.u_limit is None else abs(args.u_limit)
        with prog.step(f"{args.runs} runs"):
            r = sim.monte_carlo(G, W, Kd, n=args.runs, horizon=args.horizon, dt=float(Kd.dt),
                                disturbance=args.disturbance, noise=args.noise, seed=args.seed,
                                u_min=None if lim is None else -lim, u_max=lim, nominal=args.nominal)
    st = np.asarray(r.stable, bool)
    summary = {"runs": int(st.size), "stable_share": float(st.mean())}
    print(f"stable: {int(st.sum())} of {st.size} runs ({100 * st.mean():.2f} %)")
    for field, unit in (("overshoot", "%"), ("settling_time", "s"), ("iae", "rad s"), ("u_peak", "rad")):
        if not hasattr(r, field):
            continue
        v = np.asarray(getattr(r, field), float)[st]
        v = v[np.isfinite(v)]
        if not v.size:
            continue
        q = np.percentile(v, [5, 50, 95])
        summary[field] = {"p5": q[0], "median": q[1], "p95": q[2], "max": float(v.max())}
        print(f"{field:<14} median {q[1]:.4g} {unit}   5..95 %: {q[0]:.4g} .. {q[2]:.4g}   max {v.max():.4g}")
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(dumps(summary))
    return 0
