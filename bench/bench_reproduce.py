"""Benchmark: ``quadhinf reproduce`` end to end (the README quick start), against its 20 s target.

Runs the command's own code (``quadhinf.cli.main()`` on ``reproduce ...``) in this process, from before its imports
to the last file written, then prints the wall time, the CPU time of this process and its workers, the load, the
time of every stage (summed over the axes and tracks) and every figure, and the ratio against the target.
Run: ``python bench/bench_reproduce.py [--jobs N] [--axis both]``; ``--jobs 1`` runs everything in one process.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from collections import defaultdict

TARGET_S = 20.0


def _cpu() -> tuple[float, float]:
    """User + system CPU time (s) of this process, and of its finished children (the workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None, help="processes (default: the command's default)")
    ap.add_argument("--axis", default="both")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_reproduce_") as out:
        argv = ["reproduce", "--axis", args.axis, "--out", out, "-q"]
        if args.jobs is not None:
            argv += ["--jobs", str(args.jobs)]
        t0, c0 = time.perf_counter(), _cpu()
        from quadhinf.cli import main as cli_main
        from quadhinf.report import parallel

        sys.argv = ["quadhinf", *argv]  # main() without arguments: the command as the program, as users run it
        status = cli_main()
        wall = time.perf_counter() - t0
        parallel.shutdown()  # the workers' CPU time is counted once they have exited
        c1 = _cpu()
        cpu_self, cpu_workers = c1[0] - c0[0], c1[1] - c0[1]
        res = json.loads(open(os.path.join(out, "results.json")).read())
    load1 = os.getloadavg()[0]
    stages: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for r in res["stages"]:
        stages[r["key"]][0] += r["seconds"]
        stages[r["key"]][1] += r["cpu_seconds"]
    print(f"quadhinf reproduce --axis {args.axis} (jobs {args.jobs or 'default'}), exit status {status}; "
          f"load average {load0:.1f} before, {load1:.1f} after, {os.cpu_count()} CPUs")
    print(f"{'stage (all axes, tracks)':<28} {'wall s':>8} {'cpu s':>8}")
    for key, (w, c) in sorted(stages.items(), key=lambda kv: -kv[1][0]):
        if w >= 0.05:
            print(f"{key:<28} {w:8.2f} {c:8.2f}")
    figs = res.get("figure_seconds", {})
    print(f"{'figures (' + str(len(figs)) + ')':<28} {sum(figs.values()):8.2f}   "
          + ", ".join(f"{k} {v:.2f}" for k, v in sorted(figs.items(), key=lambda kv: -kv[1])[:4]))
    print(f"pipeline {res['seconds']:.2f} s wall ({res['cpu_seconds']:.2f} s cpu), "
          f"report {res['seconds_report']:.2f} s")
    print(f"end to end: {wall:.2f} s wall, {cpu_self + cpu_workers:.2f} s cpu ({cpu_self:.2f} s this process, "
          f"{cpu_workers:.2f} s its workers)")
    verdict = "met" if wall <= TARGET_S else "missed"
    print(f"ratio against the {TARGET_S:.0f} s target: {wall / TARGET_S:.2f} ({verdict})")
    return int(status)


if __name__ == "__main__":
    sys.exit(main())
