"""Helpers shared by the CLI subcommands: reading flight records, timing lines on stderr, output folders."""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from contextlib import contextmanager

FORMATS = ("auto", "ulog", "dataflash", "blackbox", "csv")


def open_record(path: str, *, fmt: str = "auto", log_index: int | None = None):
    """A quadhinf CSV file as an Experiment, or a flight log (PX4 ULog, ArduPilot DataFlash, Betaflight/INAV
    blackbox; told from its first bytes) as an opened ``quadhinf.io.Log``."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    from quadhinf import io
    if fmt == "csv" or (fmt == "auto" and p.suffix.lower() == ".csv"):
        return io.read_csv(p)
    with open(p, "rb") as fh:
        head = fh.read(256)
    from quadhinf.io.log import sniff

    if fmt == "auto" and sniff(head) is None:
        raise ValueError(f"cannot tell the format of {p.name}: it is not a ULog, DataFlash or blackbox log by its "
                         "first bytes, nor a .csv file; pass --format ulog|dataflash|blackbox|csv")
    return io.open_log(p, format=None if fmt == "auto" else fmt, log_index=log_index)


def read_experiment(path: str, axis: str, *, fmt: str = "auto", t0: float | None = None, t1: float | None = None,
                    signal: str = "angle", log_index: int | None = None):
    """One Experiment from a flight log or a quadhinf CSV file."""
    rec = open_record(path, fmt=fmt, log_index=log_index)
    if not hasattr(rec, "experiment"):
        if rec.axis != axis:
            raise ValueError(f"{pathlib.Path(path).name} holds the {rec.axis} axis, not {axis}")
        return rec if t0 is None and t1 is None else rec.segment(t0, t1)
    return rec.experiment(axis, signal, t0=t0, t1=t1)


def subcommand(subparsers, name: str, module) -> argparse.ArgumentParser:
    """The parser of subcommand ``name`` from its module's ``HELP`` (one line), ``DESCRIPTION`` and ``EPILOG``
    (examples, kept as written) and its ``add_arguments(parser)``."""
    p = subparsers.add_parser(name, help=module.HELP, description=module.DESCRIPTION, epilog=module.EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(p)
    return p


class Progress:
    """Lines ``[  1.2 s] message`` on stderr; ``with progress.step("fits"):`` adds the step's own duration."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=sys.stderr, flush=True)

    @contextmanager
    def step(self, name: str):
        t = time.perf_counter()
        yield
        self(f"{name} ({time.perf_counter() - t:.2f} s)")


def out_dir(path) -> pathlib.Path:
    p = pathlib.Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"--out must be a directory, but {p} is a file")
    p.mkdir(parents=True, exist_ok=True)
    return p
