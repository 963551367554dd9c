"""``quadhinf flights``: write the embedded chirp campaign as CSV files and one figure per axis."""

from __future__ import annotations

import argparse
import pathlib

HELP = "write the embedded simulated chirp campaign (CSV + figures)"
DESCRIPTION = ("Fly the paper's identification campaign on the nonlinear simulator (8 pitch and 9 roll "
               "periodic chirps, 0.05..5 Hz, 5..11 deg) and write each flight as CSV plus a figure per axis of every "
               "flight's reference and response.")
EPILOG = """examples:
  quadhinf flights --out flights                # 8 pitch + 9 roll flights: CSV files and two PNG figures
  quadhinf flights --axis roll --seed 3 --out f3

each CSV holds t [s], reference [rad], output [rad] and the inner-loop command input [1]; read it back with
quadhinf.io.read_csv."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``flights`` options."""
    p.add_argument("--axis", default="both", choices=["roll", "pitch", "both"], help="axis to fly (default both)")
    p.add_argument("--out", default="flights", help="output folder (created; default ./flights)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")


def _envelope(t, y, buckets: int = 2000):
    """Min/max per time bucket, interleaved: looks the same as the full trace at figure resolution."""
    import numpy as np

    k = -(-t.size // buckets)  # samples per bucket, rounded up; the last bucket is padded with its edge
    if k < 4:
        return t, y
    pad = k * buckets - t.size
    tb = np.pad(t, (0, pad), mode="edge").reshape(buckets, k)
    yb = np.pad(y, (0, pad), mode="edge").reshape(buckets, k)
    tt = np.column_stack([tb[:, 0], tb[:, -1]]).ravel()
    yy = np.column_stack([yb.min(axis=1), yb.max(axis=1)]).ravel()
    return tt, yy


def plot_flights(flights, path: pathlib.Path) -> pathlib.Path:
    """One PNG: a panel per flight with the reference and the measured response (deg) against time (s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(flights)
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.9 * n + 0.8), squeeze=False, layout="constrained")
    for ax, e in zip(axes[:, 0], flights, strict=True):
        ax.plot(*_envelope(e.t, np.degrees(e.reference)), color="0.55", lw=0.6, label="reference")
        ax.plot(*_envelope(e.t, np.degrees(e.output)), color="C0", lw=0.6, label="response (measured)")
        v = e.meta.get("variation", {})
        ax.set_title(
            f"{e.name}: {e.meta.get('amplitude_deg', np.degrees(np.abs(e.reference).max())):.2f} deg, "
            f"{v.get('inner_loop', '')} loop, sag {100 * v.get('battery_sag', 0):.1f} %, "
            f"coupling {100 * e.meta.get('coupling', float('nan')):.1f} %",
            fontsize=9, loc="left",
        )
        ax.set_ylabel(f"{e.axis} (deg)")
        ax.set_xlim(e.t[0], e.t[-1])
        ax.grid(alpha=0.3)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside upper right", fontsize=8, ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Simulated {flights[0].axis} chirp flights (reference -> measured angle)", fontsize=11)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(args) -> int:
    from quadhinf.datasets import paper_flights
    from quadhinf.io import write_csv

    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    axes = ["pitch", "roll"] if args.axis == "both" else [args.axis]
    for axis in axes:
        flights = paper_flights(axis, seed=args.seed)
        for e in flights:
            write_csv(e, out / f"{e.name}.csv")
            print(f"{out / (e.name + '.csv')}: {e.duration:.1f} s, {e.meta['amplitude_deg']:.2f} deg, "
                  f"coupling {100 * e.meta['coupling']:.2f} %")
        fig = plot_flights(flights, out / f"flights_{axis}.png")
        print(f"{fig}: {len(flights)} {axis} flights")
    return 0
