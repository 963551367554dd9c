"""``quadhinf tune``: a flight log in, a robustly verified parameter file in the firmware's own format out."""

from __future__ import annotations

import argparse

HELP = "retune an autopilot's rate loop from its own flight log, robustly verified"
DESCRIPTION = ("From a log of your own aircraft to the firmware's parameter file: ArduPilot (.param), "
               "PX4 (.params) or Betaflight (CLI set lines).")
EPILOG = """examples:
  quadhinf tune flight.BIN --axis roll --out tune        # ArduPilot: tune/tuned_roll.param
  quadhinf tune LOG00037.BFL --axis roll --out tune      # Betaflight: tune/tuned_roll.txt (CLI 'set' lines)
  quadhinf tune flight.ulg --axis pitch --max-change 1.5 # PX4: tuned_pitch.params (QGroundControl)

finds the excitation, identifies the airframe, replays the logged loop with the firmware's own controller model
(refuses below --threshold % fit), retunes P/I/D with hinfstruct on the firmware's own structure against the
uncertainty from the log's windows, verifies robust stability (mu), disk margins and Monte-Carlo, and writes
the parameter file only for gains that pass.
writes (with --out): the parameter file, results.json, report.html, replay.png, steps.png"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``tune`` options."""
    p.add_argument("log", help="DataFlash .bin (ArduPilot), ULog .ulg (PX4) or blackbox .bbl/.bfl (Betaflight)")
    p.add_argument("--axis", required=True, choices=["roll", "pitch"])
    p.add_argument("--autopilot", default="auto", choices=["auto", "ardupilot", "px4", "betaflight"])
    p.add_argument("--out", default="tune", help="output directory (default ./tune)")
    p.add_argument("--t0", type=float, help="window start (s, log time) instead of the excitation found")
    p.add_argument("--t1", type=float, help="window end (s)")
    p.add_argument("--settling-time", type=float, help="rate-loop settling time to meet (s; default: best "
                   "disturbance rejection with no more overshoot than now)")
    p.add_argument("--overshoot", type=float, default=5.0, help="allowed overshoot (percent, default 5, or the "
                   "current tune's if larger)")
    p.add_argument("--min-gain-margin", type=float, default=6.0, help="least disk gain margin (dB, default 6)")
    p.add_argument("--min-phase-margin", type=float, default=35.0, help="least disk phase margin (deg, default 35)")
    p.add_argument("--max-change", type=float, default=2.0, help="largest factor a gain may change by (default 2)")
    p.add_argument("--lower-integral", action="store_true", help="let the integral gains fall (by up to "
                   "--max-change); default: they may rise but not fall, keeping the disturbance rejection that flew")
    p.add_argument("--bandwidth", type=float, help="least rate-loop bandwidth (rad/s; default: the current one's "
                   "is the yardstick)")
    p.add_argument("--starts", type=int, default=3, help="hinfstruct starts: the logged gains and seeded "
                   "perturbations of them (default 3)")
    p.add_argument("--threshold", type=float, default=50.0, help="least replay fit to trust the log (percent)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def run(args) -> int:
    import sys

    from quadhinf._validate import as_axis
    from quadhinf.autopilot.pipeline import CannotTune, tune_log
    from quadhinf.autopilot.tune import Specs
    from quadhinf.cli._common import Progress, out_dir

    prog = Progress(args.quiet)
    specs = Specs(settling_time=args.settling_time, overshoot=args.overshoot / 100.0,
                  min_gain_margin_db=args.min_gain_margin, min_phase_margin_deg=args.min_phase_margin,
                  max_change=args.max_change, bandwidth=args.bandwidth,
                  keep_integral=not args.lower_integral)
    out = out_dir(args.out)
    try:
        res = tune_log(args.log, as_axis(args.axis), autopilot=args.autopilot, out=out, specs=specs,
                       threshold=args.threshold, t0=args.t0, t1=args.t1, n_starts=args.starts,
                       progress=prog)
    except CannotTune as exc:
        print(f"quadhinf tune: {exc}", file=sys.stderr)
        return 1
    old, new = res["old_gains"], res["new_gains"] or {}
    for k in old:
        print(f"{k:<18} {old[k]:>12.6g} -> {new.get(k, old[k]):<12.6g}")
    ch = res.get("new_checks", {})
    print(f"replay fit {res['replay_fit_percent']:.1f} %, robust stability {res['robust_stability']} "
          f"(mu peak {ch.get('rs_peak', float('nan')):.3f})")
    print(f"wrote {out / res['parameter_file']}, {out / 'results.json'}, {out / 'report.html'}")
    return 0
