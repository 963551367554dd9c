"""Step 6, tuning an autopilot: replay the firmware's own rate controller against its log, retune its gains around
the airframe the log identifies, verify (robust stability by mu, disk margins, Monte-Carlo) and write the new
parameters in the firmware's format.

    python examples/06_tuning.py [--log FLIGHT.BIN] [--axis roll] [--starts 3] [--out DIR]

The default log is the shared ArduCopter flight (``../shared/flightlogs`` beside the repository); the same as
``quadhinf tune LOG --axis roll``. MATLAB: a hand-built model of the firmware loop, then ``systune`` /
``looptune`` on it.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

from quadhinf.autopilot.pipeline import tune_log

SHARED_LOG = pathlib.Path(__file__).resolve().parents[2] / "shared" / "flightlogs" / "ardupilot_erle_brain3.BIN"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=pathlib.Path, default=SHARED_LOG, help="ArduPilot .BIN, PX4 .ulg or Betaflight log")
    ap.add_argument("--axis", default="roll", choices=["roll", "pitch"])
    ap.add_argument("--starts", type=int, default=3, help="hinfstruct starts of the retune (from the logged gains)")
    ap.add_argument("--out", type=pathlib.Path, help="directory for the parameter file and report (default: temp)")
    args = ap.parse_args(argv)
    out = args.out or pathlib.Path(tempfile.mkdtemp(prefix="quadhinf-ex6-"))

    results = tune_log(args.log, args.axis, out=out, n_starts=args.starts, progress=print)
    print(f"replay fit {results['replay_fit_percent']:.1f} %, robustly stable: {results['robust_stability']}")
    for name, old in results["old_gains"].items():
        print(f"  {name}: {old:.4g} -> {results['new_gains'].get(name, old):.4g}")
    print(f"wrote {sorted(p.name for p in out.iterdir())} to {out}")
    return results


if __name__ == "__main__":
    main()
