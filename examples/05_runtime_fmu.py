"""Step 5, runtime and FMUs: the 1 kHz controller, its C99 code, and FMI 2.0 co-simulation of controller and plant.

    python examples/05_runtime_fmu.py [--out DIR] [--plot FILE.png]

1. Discretises the paper's reduced pitch controller at 1 kHz (Tustin) and runs it as ``runtime.Controller``
   (the compiled second-order-section cascade), writes it as C99.
2. Exports controller and plant as FMUs, closes the loop with ``fmu.cosimulate`` (an fmpy master) and compares the
   result with the nominal Monte-Carlo run of the same loop (``sim.monte_carlo(..., nominal=True)``).
3. Runs the plant FMU alone with ``fmpy.simulate_fmu``: a shortened last step and an input event between ticks,
   which the FMUs take like any other step.

MATLAB: Embedded Coder for the C, Simulink's FMU export and co-simulation.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import control as ct
import fmpy
import numpy as np
from fmpy.validation import validate_fmu
from quadhinf import design, fmu, paper, runtime, sim

DT = 1e-3


def main(argv: list[str] | None = None) -> dict[str, np.ndarray]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, help="directory for the C code and FMUs (default: a temp dir)")
    ap.add_argument("--plot", type=pathlib.Path, help="save a figure of the co-simulation")
    args = ap.parse_args(argv)
    out = args.out or pathlib.Path(tempfile.mkdtemp(prefix="quadhinf-ex5-"))
    out.mkdir(parents=True, exist_ok=True)

    K = design.discretize(paper.reduced_controller("pitch"), DT, method="tustin")
    G = paper.nominal_model("pitch")

    # 1. The runtime controller: u = K (r - y), limited, anti-windup; and its C99 code.
    ctrl = runtime.Controller(K, u_min=-0.35, u_max=0.35)
    u = ctrl.run(np.ones(5), np.zeros(5))
    print(f"runtime: first commands {np.round(u, 4)}")
    header, source = ctrl.to_c(out / "attitude_pitch", precision="f32")
    print(f"C99: {header.name}, {source.name}")

    # 2. FMUs in closed loop, against the nominal Monte-Carlo run.
    c_fmu = fmu.export_controller(K, out / "PitchController.fmu", name="PitchController")
    p_fmu = fmu.export_plant(G, out / "PitchPlant.fmu", dt=DT, name="PitchPlant")
    for p in (c_fmu, p_fmu):
        problems = validate_fmu(str(p))
        print(f"{p.name}: {'valid' if not problems else problems}")
    n = 1000
    cos = fmu.cosimulate(c_fmu, p_fmu, horizon=n * DT, reference=1.0)
    mc = sim.monte_carlo(G, paper.uncertainty_weight("pitch"), K, n=1, horizon=n * DT, dt=DT, disturbance=0.0,
                         noise=0.0, nominal=True, keep=1)
    ref = mc.traces[0]
    dy = np.abs(cos["y"] - np.asarray(ref["y"])[:n]).max()
    print(f"co-simulation vs nominal Monte-Carlo run: max |dy| = {dy:.2e} rad over {n} steps")

    # 3. The plant FMU alone: stop at 0.6105 s (a shortened last step), disturbance from 0.3005 s (between ticks).
    table = np.array([(0.0, 1.0, 0.0), (0.3005, 1.0, 0.0), (0.3005, 1.0, -0.2), (0.6105, 1.0, -0.2)],
                     dtype=[("time", float), ("command", float), ("disturbance", float)])
    res = fmpy.simulate_fmu(str(p_fmu), stop_time=0.6105, output_interval=DT, input=table)
    print(f"simulate_fmu: {res['time'].size} points, last step {res['time'][-1] - res['time'][-2]:.4f} s, "
          f"angle at the end {res['angle'][-1]:.4f} rad (DC gain of G {ct.dcgain(G):.4f})")

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5), constrained_layout=True)
        ax[0].plot(cos["t"], cos["y"], label="co-simulation (FMUs)")
        ax[0].plot(np.asarray(ref["t"])[:n], np.asarray(ref["y"])[:n], "--", label="sim.monte_carlo (nominal)")
        ax[0].set_ylabel("angle (rad)")
        ax[0].legend()
        ax[1].plot(cos["t"], cos["u"])
        ax[1].set_ylabel("command (rad)")
        ax[1].set_xlabel("t (s)")
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return cos


if __name__ == "__main__":
    main()
