"""Co-simulate the pitch plant FMU and the 1 kHz H-inf controller FMU with fmpy, and run one FMU alone.

    python examples/cosim_fmu.py [--out DIR] [--plot FILE.png]

1. Exports the paper's reduced pitch controller (discretised at 1 kHz, Tustin) and the nominal pitch model
   (exactly discretised, zero-order hold) as FMI 2.0 co-simulation FMUs.
2. Closes the loop with an fmpy ``FMU2Slave`` master (``quadhinf.fmu.cosimulate``: read angle, set the
   controller's inputs, read the command, set the plant's inputs, step both) for a unit step, and compares the
   result with the nominal Monte-Carlo run (``quadhinf.sim.monte_carlo(..., nominal=True)``) when available,
   otherwise with the same loop stepped in numpy.
3. Runs the plant FMU alone with ``fmpy.simulate_fmu`` and an input table (a command step, then a disturbance).
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import control as ct
import fmpy
import numpy as np
from fmpy.validation import validate_fmu
from quadhinf import paper
from quadhinf.fmu import cosimulate, export_controller, export_plant

DT = 1e-3


def discrete_controller() -> ct.StateSpace:
    try:
        from quadhinf.design import discretize
    except ImportError:
        K = paper.reduced_controller("pitch")
        return ct.sample_system(ct.balred(ct.ss(K), K.poles().size), DT, "tustin")
    return discretize(paper.reduced_controller("pitch"), DT, method="tustin")


def reference_loop(K, G, n: int) -> dict[str, np.ndarray]:
    """The nominal unit-step loop without FMUs: Monte-Carlo's nominal run if present, else numpy."""
    from quadhinf import sim

    if hasattr(sim, "monte_carlo"):
        mc = sim.monte_carlo(G, paper.uncertainty_weight("pitch"), K, n=1, horizon=n * DT, dt=DT, disturbance=0.0,
                             noise=0.0, nominal=True, keep=1)
        tr = mc.traces[0]
        return {"source": "sim.monte_carlo (nominal)", **{k: np.asarray(tr[k])[:n] for k in ("t", "y", "u")}}
    Gd = ct.sample_system(ct.ss(G), DT, "zoh")
    A, B, C = (np.asarray(m, dtype=float) for m in (Gd.A, Gd.B, Gd.C))
    Ak, Bk, Ck, Dk = (np.asarray(m, dtype=float) for m in (K.A, K.B, K.C, K.D))
    x, xc = np.zeros(A.shape[0]), np.zeros(Ak.shape[0])
    y, u = np.empty(n), np.empty(n)
    for k in range(n):
        y[k] = C[0] @ x
        e = 1.0 - y[k]
        u[k] = Ck[0] @ xc + Dk[0, 0] * e
        xc = Ak @ xc + Bk[:, 0] * e
        x = A @ x + B[:, 0] * u[k]
    return {"source": "numpy loop", "t": np.arange(n) * DT, "y": y, "u": u}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, help="directory for the FMUs (default: a temporary one)")
    ap.add_argument("--plot", type=pathlib.Path, help="save a figure of the co-simulation")
    args = ap.parse_args()
    out = args.out or pathlib.Path(tempfile.mkdtemp(prefix="quadhinf-fmu-"))
    out.mkdir(parents=True, exist_ok=True)

    K, G = discrete_controller(), paper.nominal_model("pitch")
    ctrl = export_controller(K, out / "PitchController.fmu", name="PitchController")
    plant = export_plant(G, out / "PitchPlant.fmu", dt=DT, name="PitchPlant")
    for p in (ctrl, plant):
        problems = validate_fmu(str(p))
        print(f"{p}: {'valid' if not problems else problems}")

    n = 2000
    cos = cosimulate(ctrl, plant, horizon=n * DT, reference=1.0)
    ref = reference_loop(K, G, n)
    dy, du = np.abs(cos["y"] - ref["y"]).max(), np.abs(cos["u"] - ref["u"]).max()
    print(f"co-simulation vs {ref['source']}: max |dy| = {dy:.2e} rad, max |du| = {du:.2e} rad over {n} steps")
    settled = np.nonzero(np.abs(cos["y"] - 1.0) > 0.02)[0]
    print(f"step: peak {cos['y'].max():.4f}, 2 % settling {(settled[-1] + 1) * DT if settled.size else 0.0:.3f} s")

    # The plant FMU alone, driven by an input table: a unit command at 0, an input disturbance of -0.2 at 1 s.
    t = np.arange(0.0, 2.0 + DT / 2, DT)
    table = np.zeros(t.size, dtype=[("time", float), ("command", float), ("disturbance", float)])
    table["time"], table["command"] = t, 1.0
    table["disturbance"] = np.where(t >= 1.0, -0.2, 0.0)
    res = fmpy.simulate_fmu(str(plant), stop_time=2.0, output_interval=DT, input=table)
    print(f"simulate_fmu (plant alone): angle at 1 s {np.interp(1.0 - DT, res['time'], res['angle']):.4f}, "
          f"at 2 s {res['angle'][-1]:.4f} (DC gain of G: {ct.dcgain(G):.4f})")

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5), constrained_layout=True)
        ax[0].plot(cos["t"], cos["y"], label="co-simulation (FMUs)")
        ax[0].plot(ref["t"], ref["y"], "--", label=ref["source"])
        ax[0].set_ylabel("angle (rad)")
        ax[0].legend()
        ax[1].plot(cos["t"], cos["u"])
        ax[1].set_ylabel("command (rad)")
        ax[1].set_xlabel("t (s)")
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
