"""``quadhinf reproduce``: the paper end to end on the embedded flights, with an HTML report."""

from __future__ import annotations

import argparse
import sys
import time

HELP = "run the paper end to end on the embedded flights and write a report"
DESCRIPTION = ("Embedded chirp flights -> identification -> uncertainty -> H-inf design (tune_a, 6th order, "
               "1 kHz) -> PID and mu comparators -> Monte-Carlo -> controllers (JSON, C) and FMUs, with an HTML "
               "report comparing every number with the paper.")
EPILOG = """examples:
  quadhinf reproduce                         # both axes, report in ./quadhinf-report/index.html
  quadhinf reproduce --axis pitch --out rep  # one axis, into ./rep
  quadhinf reproduce --seed 3 --mc-runs 5000 # another campaign draw, a larger Monte-Carlo

writes: index.html (figures embedded), results.json (every number), table.csv (against the paper),
        figures/*.png, controllers/*.json, c/*.{h,c}, fmu/*.fmu
exit status: 0 when every stage ran; 1 when a stage failed (the report is still written and says which)"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``reproduce`` options."""
    p.add_argument("--axis", default="both", help="roll, pitch or both (default: both)")
    p.add_argument("--out", default="quadhinf-report", help="output directory (default: ./quadhinf-report)")
    p.add_argument("--seed", type=int, default=0, help="seed of the embedded campaign and the Monte-Carlo (default 0)")
    p.add_argument("--mc-runs", type=int, default=1000, help="uncertain plants per controller (default 1000)")
    p.add_argument("--nl-flights", type=int, default=20, help="nonlinear Monte-Carlo flights (default 20)")
    p.add_argument("--no-fmu", action="store_true", help="skip the FMU export")
    p.add_argument("--no-musyn", action="store_true", help="skip the mu-synthesis comparator")
    p.add_argument("-j", "--jobs", type=int, default=None,
                   help="processes sharing the work (default 2 when the machine has a CPU to spare: two or more "
                        "CPUs, half of one idle while the command loads; 1 runs everything in this process; the "
                        "results are the same)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def run(args) -> int:
    # validate before the heavy imports, so a typo fails at once
    if args.axis.strip().lower() not in ("roll", "pitch", "both"):
        raise ValueError(f"axis must be 'roll', 'pitch' or 'both', got {args.axis!r}")
    t_imports = time.perf_counter()
    from quadhinf.report import parallel

    machine = parallel.cpu_snapshot()  # how busy the machine is during the imports decides the default --jobs
    from quadhinf.report import figures  # noqa: F401 (loaded before a fork, for the worker too)
    from quadhinf.report.pipeline import make_config

    make_config(args.axis, seed=args.seed, out=args.out, mc_runs=args.mc_runs, nl_flights=args.nl_flights)
    # As the program, imports done and nothing computed yet, the worker can be forked (no start-up of its own);
    # called from Python (main(argv)), the process may already run the Rust core's threads: a fresh interpreter.
    forked = getattr(args, "entry_point", False)
    args.jobs = parallel.check_jobs(args.jobs, since=machine)  # decided once, from the idle CPU during the imports
    parallel.prestart(args.jobs, start="fork" if forked else "spawn")
    try:
        return _report(args, t_imports)
    finally:
        if forked:
            parallel.shutdown()  # a forked worker never outlives the command


def _report(args, t_imports: float) -> int:
    from quadhinf.report import parallel, reproduce, write_report

    t0, c0, w0 = time.perf_counter(), time.process_time(), parallel.cpu_seconds()
    imports = t0 - t_imports
    results = reproduce(args.axis, seed=args.seed, out=args.out, mc_runs=args.mc_runs, nl_flights=args.nl_flights,
                        fmu=not args.no_fmu, musyn=not args.no_musyn, verbose=not args.quiet, jobs=args.jobs)

    def log(message: str) -> None:
        print(f"[{time.perf_counter() - t0:6.1f} s] {message}", file=sys.stderr, flush=True)

    files = write_report(results, args.out, progress=None if args.quiet else log, jobs=args.jobs)
    total = time.perf_counter() - t_imports
    cpu = time.process_time() - c0 + parallel.cpu_seconds() - w0
    statuses = [r.status for r in results.stages]
    print(f"report: {files['html']}  ({statuses.count('ok')}/{len(statuses)} stages ok, "
          f"imports {imports:.1f} s + pipeline {results.seconds:.1f} s + report {results.seconds_report:.1f} s = "
          f"{total:.1f} s wall, {cpu:.1f} s cpu in {results.jobs} process{'es' if results.jobs > 1 else ''})")
    failed = results.failed()
    if failed:
        names = ", ".join(f"{r.axis + ' ' if r.axis else ''}{r.key}" for r in failed)
        print(f"quadhinf reproduce: error: {len(failed)} stage(s) failed ({names}): {failed[0].note}",
              file=sys.stderr)
        return 1
    return 0
