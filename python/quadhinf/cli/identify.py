"""``quadhinf identify``: fit the paper's 15 candidate transfer functions to flight records, pick the best."""

from __future__ import annotations

import argparse

HELP = "fit transfer functions to flight logs or CSV files"
DESCRIPTION = ("Frequency response and 15 continuous-time fits (poles 2..5, zeros 0..3) per flight record; the "
               "best stable, minimum-phase model per flight by simulated fit percent; the nominal model over several "
               "flights and, with two or more, a 2nd-order multiplicative uncertainty cover.")
EPILOG = """examples:
  quadhinf identify flight.ulg --axis roll --t0 10 --t1 50        # PX4 ULog, one segment
  quadhinf identify log.BIN --axis pitch                          # ArduPilot DataFlash, excitation found
  quadhinf identify LOG00037.BFL --axis roll --signal rate        # Betaflight blackbox, rate loop
  quadhinf identify log.BIN --axis roll --signal actuator         # controller output -> body rate
  quadhinf identify a.csv b.csv c.csv --axis pitch --out ident    # several flights: nominal + uncertainty cover
  quadhinf identify --embedded pitch --out ident                  # the embedded chirp campaign

writes (with --out): model.json (best model per flight, the nominal and, with >= 2 flights, the uncertainty
weight W; read by 'quadhinf design'), fits.csv (every fit), identify.png (Bode and fit-vs-data figure)"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``identify`` options."""
    p.add_argument("files", nargs="*", help="flight records: PX4 ULog, ArduPilot DataFlash, Betaflight/INAV "
                   "blackbox (told from the content) or quadhinf .csv")
    p.add_argument("--axis", help="roll or pitch (required with files)")
    p.add_argument("--embedded", metavar="AXIS", help="use the embedded chirp campaign of AXIS instead of files")
    p.add_argument("--seed", type=int, default=0, help="seed of the embedded campaign (default 0)")
    p.add_argument("--format", default="auto", choices=["auto", "ulog", "dataflash", "blackbox", "csv"],
                   help="file format (default: from the first bytes; .csv by extension)")
    p.add_argument("--signal", default=None, choices=["angle", "rate", "actuator"],
                   help="loop: angle setpoint -> angle, rate setpoint -> body rate, or controller output -> body "
                   "rate (default angle; rate for blackbox logs, which hold no angle loop)")
    p.add_argument("--log-index", type=int, help="blackbox files with several logs: which one (1-based)")
    p.add_argument("--t0", type=float, help="segment start (s, log time); default: the excitation found")
    p.add_argument("--t1", type=float, help="segment end (s, log time)")
    p.add_argument("--out", help="directory for model.json, fits.csv and identify.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")


def run(args) -> int:
    import numpy as np

    from quadhinf._validate import as_axis
    from quadhinf.cli._common import Progress, out_dir
    from quadhinf.report.pipeline import best_of

    prog = Progress(args.quiet)
    if args.embedded and args.files:
        raise ValueError("give either files or --embedded AXIS, not both")
    if not args.embedded and not args.files:
        raise ValueError("no flight records: give one or more files (with --axis) or --embedded AXIS")
    if args.embedded:
        axis = as_axis(args.embedded)
        from quadhinf import datasets
        with prog.step(f"embedded {axis} campaign"):
            flights = list(datasets.paper_flights(axis, seed=args.seed))
    else:
        if args.axis is None:
            raise ValueError("--axis roll|pitch is required with files")
        axis = as_axis(args.axis)
        flights = []
        for name in args.files:
            with prog.step(f"read {name}"):
                flights += _records(name, axis, args)
    from quadhinf import ident
    with prog.step(f"frequency responses of {len(flights)} record(s)"):
        frfs = [ident.estimate_frf(e) for e in flights]
    with prog.step(f"fits ({len(flights)} x 15 structures)"):
        table = ident.fit_tf(flights)
    rows, best = best_of(table)
    print(f"{'record':<44} {'poles':>5} {'zeros':>5} {'fit %':>7}  model")
    for e, r in zip(flights, rows, strict=True):
        print(f"{(e.name or '-')[:44]:<44} {r['n_poles']:>5} {r['n_zeros']:>5} {r['fit_percent']:7.2f}  "
              f"{_tf_str(r['model'])}")
    idx, nominal = ident.select_nominal(best)
    print(f"nominal (record {idx + 1}): {_tf_str(nominal)}")
    models = {f"best_{i + 1}": m for i, m in enumerate(best)}
    models["nominal"] = nominal
    W = None
    if len(best) >= 2:
        from quadhinf import uncertainty as unc
        with prog.step("uncertainty cover"):
            W = unc.cover(best, nominal, order=2, omega=np.logspace(-1, 3, 300))
        models["W"] = W
        print(f"uncertainty weight W: {_tf_str(W)}")
    if args.out:
        from quadhinf.report.figures import fig_identification, render_png
        from quadhinf.report.serialize import write_models

        out = out_dir(args.out)
        write_models(out / "model.json", models, axis=axis, nominal_index=int(idx),
                     records=[e.name for e in flights])
        _write_fits_csv(out / "fits.csv", table, flights)
        with prog.step("figure"):
            (out / "identify.png").write_bytes(render_png(fig_identification(flights, best, frfs, nominal=nominal)))
        print(f"wrote {out / 'model.json'}, {out / 'fits.csv'}, {out / 'identify.png'}")
    return 0


def _records(name: str, axis: str, args) -> list:
    """The Experiments of one file: the --t0/--t1 window, or every excitation window found in a log. The
    readers' warnings (gaps bridged, a file cut short) are printed as one 'warning:' line each."""
    import sys
    import warnings

    from quadhinf.io import LogWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        try:
            return _records_of(name, axis, args)
        finally:
            for w in caught:
                if issubclass(w.category, LogWarning):
                    print(f"warning: {w.message}", file=sys.stderr)
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _records_of(name: str, axis: str, args) -> list:
    import pathlib

    from quadhinf.cli._common import open_record

    rec = open_record(name, fmt=args.format, log_index=args.log_index)
    if not hasattr(rec, "experiment"):  # a CSV record
        if rec.axis != axis:
            raise ValueError(f"{pathlib.Path(name).name} holds the {rec.axis} axis, not {axis}")
        return [rec if args.t0 is None and args.t1 is None else rec.segment(args.t0, args.t1)]
    signal = args.signal or ("angle" if "angle" in rec.signals else "rate")
    if args.t0 is not None or args.t1 is not None:
        return [rec.experiment(axis, signal, t0=args.t0, t1=args.t1)]
    from quadhinf.io import find_excitation

    windows = find_excitation(rec, axis, signal=signal)
    if not windows:
        raise ValueError(f"no excitation found in {pathlib.Path(name).name} for {axis} ({signal} loop): no "
                         "system-identification markers and no setpoint activity above the noise; give --t0/--t1")
    how = "SystemID markers" if rec.markers else "setpoint activity"
    print(f"{pathlib.Path(name).name}: {signal} loop, {axis}, excitation windows ({how}): "
          + ", ".join(f"{a:.1f}..{b:.1f} s" for a, b in windows))
    out = []
    for a, b in windows:
        e = rec.experiment(axis, signal, t0=a, t1=b)
        out.append(e)
    return out


def _tf_str(G) -> str:
    import numpy as np

    num, den = np.atleast_1d(G.num[0][0]), np.atleast_1d(G.den[0][0])
    lead = den[0]

    def poly(c):
        n = len(c) - 1
        terms = []
        for k, v in enumerate(c):
            p = n - k
            if abs(v) < 1e-14:
                continue
            s = "" if p == 0 else ("s" if p == 1 else f"s^{p}")
            terms.append(f"{v / lead:.4g}{' ' + s if s else ''}")
        return " + ".join(terms) or "0"

    return f"({poly(num)}) / ({poly(den)})"


def _write_fits_csv(path, table, flights) -> None:
    import csv

    import control as ct


    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["record", "n_poles", "n_zeros", "fit_percent", "frf_error", "stable", "rhp_zeros", "status",
                    "poles"])
        for r in table.rows:
            i = int(r["index"])
            m = r["model"]
            w.writerow([flights[i].name or f"record {i + 1}", r["n_poles"], r["n_zeros"],
                        f"{r['fit_percent']:.3f}", f"{r['frf_error']:.4g}", r["stable"],
                        r["rhp_zeros"], r["status"],
                        "" if m is None else " ".join(f"{p:.4g}" for p in ct.poles(m))])
