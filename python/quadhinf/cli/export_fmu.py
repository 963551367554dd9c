"""``quadhinf export-fmu``: FMI 2.0 co-simulation FMUs of the 1 kHz controller and of the plant."""

from __future__ import annotations

import argparse

HELP = "write FMI 2.0 co-simulation FMUs of the controller and the plant"
DESCRIPTION = ("The 'discrete' controller of a controller file (inputs reference and measurement, output "
               "command) and its plant 'G' (inputs command and disturbance, output angle), as FMI 2.0 co-simulation "
               "FMUs.")
EPILOG = """examples:
  quadhinf export-fmu ctrl/controller.json --out fmu          # fmu/controller.fmu and fmu/plant.fmu
  quadhinf export-fmu ctrl/controller.json --u-limit 0.35 --no-plant

the FMUs run in any FMI 2.0 importer (fmpy, OpenModelica, Simulink, Dymola) on linux64, no Rust needed."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``export-fmu`` options."""
    p.add_argument("controller", help="controller file (JSON from 'quadhinf design')")
    p.add_argument("--out", default=".", help="output directory (default: .)")
    p.add_argument("--name", default="controller", help="base name of the controller FMU (default controller)")
    p.add_argument("--u-limit", type=float, help="symmetric command limit (rad)")
    p.add_argument("--no-plant", action="store_true", help="only the controller FMU")


def run(args) -> int:
    import math

    from quadhinf.cli._common import out_dir
    from quadhinf.report.serialize import read_models

    models = read_models(args.controller)
    Kd = models.get("discrete")
    if Kd is None:
        raise ValueError(f"{args.controller} has no 'discrete' controller (write it with 'quadhinf design --out')")
    from quadhinf import fmu
    out = out_dir(args.out)
    lim = math.inf if args.u_limit is None else abs(args.u_limit)
    path = fmu.export_controller(Kd, out / f"{args.name}.fmu", u_min=-lim, u_max=lim, name=args.name)
    print(f"wrote {path}")
    if not args.no_plant:
        G = models.get("G")
        if G is None:
            raise ValueError(f"{args.controller} has no plant 'G'; use --no-plant")
        path = fmu.export_plant(G, out / "plant.fmu", dt=float(Kd.dt), name="plant")
        print(f"wrote {path}")
    return 0
