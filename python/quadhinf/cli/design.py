"""``quadhinf design``: weights and an H-inf mixed-sensitivity controller from a model, reduced and at 1 kHz."""

from __future__ import annotations

import argparse

HELP = "H-inf mixed-sensitivity design from a model and an uncertainty weight"
DESCRIPTION = ("Sensitivity weight from the specs (ts, overshoot, gain a; low-frequency gain a/|S_id| kept), "
               "Wu constant, W from the model file; H-inf synthesis (a by tune_a unless --a), balanced reduction, "
               "Tustin discretisation, nominal step metrics and weighted-loop peaks.")
EPILOG = """examples:
  quadhinf design ident/model.json                      # nominal + W from 'quadhinf identify', a by tune_a
  quadhinf design ident/model.json --a 0.8 --out ctrl   # a fixed performance gain
  quadhinf design --paper pitch --a 0.88                # the paper's printed model and weight

the model file needs a 'nominal' (or a single) model and an uncertainty weight 'W' (or --w-num/--w-den).
writes (with --out): controller.json (full, reduced and 1 kHz controllers with G, W, Ws; read by
'quadhinf simulate' and 'quadhinf export-fmu') and, with --c, the 1 kHz controller as C99 source"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``design`` options."""
    p.add_argument("model", nargs="?", help="model file (JSON, as written by 'quadhinf identify')")
    p.add_argument("--paper", metavar="AXIS", help="design on the paper's printed model and weight of AXIS instead")
    p.add_argument("--key", default=None, help="which model of the file is the plant (default: nominal)")
    p.add_argument("--w-num", type=float, nargs="+", help="uncertainty weight numerator (descending powers of s)")
    p.add_argument("--w-den", type=float, nargs="+", help="uncertainty weight denominator")
    p.add_argument("--a", type=float, help="performance gain a of Ws (default: the largest with gamma <= 1)")
    p.add_argument("--ts", type=float, default=0.3, help="settling time of the ideal loop (s, default 0.3)")
    p.add_argument("--overshoot", type=float, default=1e-6, help="overshoot of the ideal loop (fraction, 1e-6)")
    p.add_argument("--wu", type=float, default=0.05, help="control-effort weight (default 0.05)")
    p.add_argument("--order", type=int, default=6, help="reduced controller order (default 6)")
    p.add_argument("--dt", type=float, default=1e-3, help="controller sample time (s, default 1e-3)")
    p.add_argument("--out", help="directory for controller.json")
    p.add_argument("--c", action="store_true", help="also write the 1 kHz controller as C99 (needs --out)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def load_plant(args):
    """(G, W) from the model file or the paper's printed model; ValueError naming what is missing."""
    import control as ct

    from quadhinf import paper
    from quadhinf.report.serialize import read_models

    if args.paper and args.model:
        raise ValueError("give either a model file or --paper AXIS, not both")
    if args.paper:
        from quadhinf._validate import as_axis

        ax = as_axis(args.paper)
        G, W = paper.nominal_model(ax), paper.uncertainty_weight(ax)
    elif args.model:
        models = read_models(args.model)
        key = args.key or ("nominal" if "nominal" in models else ("G" if "G" in models else None))
        if key is None:
            if len(models) != 1:
                raise ValueError(f"{args.model} holds {sorted(models)}; say which is the plant with --key")
            key = next(iter(models))
        if key not in models:
            raise ValueError(f"{args.model} has no model {key!r} (it has {sorted(models)})")
        G, W = models[key], models.get("W")
    else:
        raise ValueError("no plant: give a model file or --paper AXIS")
    if args.w_num or args.w_den:
        if not (args.w_num and args.w_den):
            raise ValueError("--w-num and --w-den go together")
        W = ct.tf(args.w_num, args.w_den)
    if W is None:
        raise ValueError("no uncertainty weight: the model file has no 'W'; pass --w-num/--w-den")
    return G, W


def run(args) -> int:
    import control as ct
    import numpy as np

    from quadhinf._validate import as_positive
    from quadhinf.cli._common import Progress, out_dir
    from quadhinf.report import loops
    from quadhinf.report.serialize import write_models

    prog = Progress(args.quiet)
    as_positive("--dt", args.dt)
    if args.order < 1:
        raise ValueError(f"--order must be >= 1, got {args.order}")
    if args.c and not args.out:
        raise ValueError("--c needs --out")
    G, W = load_plant(args)
    from quadhinf import design
    if args.a is None:
        with prog.step("tune_a (largest a with gamma <= 1)"):
            a, d = design.tune_a(G, W=W, Wu=args.wu, ts=args.ts, overshoot=args.overshoot, gamma_max=1.0)
    else:
        a = float(args.a)
        with prog.step("H-inf synthesis"):
            Ws = design.sensitivity_weight(ts=args.ts, overshoot=args.overshoot, a=a)
            d = design.mixsyn(G, Ws=Ws, Wu=args.wu, W=W)
    Ws = design.sensitivity_weight(ts=args.ts, overshoot=args.overshoot, a=a)
    K = ct.ss(d.controller)
    with prog.step(f"reduce to order {args.order} and discretise at {1 / args.dt:g} Hz"):
        K6 = ct.ss(design.reduce(K, args.order)) if args.order < K.nstates else K
        # with the plant: an unstable discrete loop (dt too coarse for the design) is refused, not written
        Kd = design.discretize(K6, dt=args.dt, plant=G)
    print(f"a = {a:.4g}, gamma_opt = {d.gamma_opt:.4g}, gamma = {d.gamma:.4g}, controller order {K.nstates} -> "
          f"{K6.nstates}, dt = {Kd.dt:g} s")
    omega = np.logspace(-2, 4, 600)
    pk = loops.weighted_peaks(G, K, Ws=Ws, Wu=args.wu, W=W, omega=omega)
    print(f"peaks: |WsS| {pk['WsS']:.3f}, |WuU| {pk['WuU']:.3f}, |WT| {pk['WT']:.3f} (at {pk['WT_peak_omega']:.3g} "
          f"rad/s), stacked {pk['total']:.4f}")
    for name, C in (("full order", K), (f"reduced ({K6.nstates})", K6), ("1 kHz discrete", Kd)):
        m = loops.metrics(loops.step(G, C))
        print(f"{name:<16} step: overshoot {m['overshoot']:.3g} %, settling {m['settling_time']:.3g} s, "
              f"rise {m.get('rise_time', float('nan')):.3g} s, peak command {m['u_peak']:.3g}")
    if args.out:
        out = out_dir(args.out)
        path = write_models(out / "controller.json", {"full": K, "reduced": K6, "discrete": Kd, "G": G, "W": W,
                                                     "Ws": Ws},
                            a=a, gamma=float(d.gamma), gamma_opt=float(d.gamma_opt), wu=args.wu, dt=args.dt,
                            note="u = K (r - y); 'discrete' is the controller to run")
        print(f"wrote {path}")
        if args.c:
            from quadhinf import runtime
            written = runtime.Controller(Kd).to_c(out / "controller", precision="f32")
            names = written if isinstance(written, (list, tuple)) else [written]
            print("wrote " + ", ".join(str(p) for p in names))
    return 0
