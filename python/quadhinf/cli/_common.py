"""Helpers shared by the CLI subcommands: reading flight records, timing lines on stderr, output folders."""

from __future__ import annotations

import pathlib
import sys
import time
from contextlib import contextmanager

from quadhinf.report.stages import need

READERS = {".ulg": "ulog", ".bin": "dataflash", ".csv": "csv"}


def read_experiment(path: str, axis: str, *, fmt: str = "auto", t0: float | None = None, t1: float | None = None):
    """One Experiment from a PX4 ULog (.ulg), ArduPilot DataFlash (.bin) or quadhinf CSV file."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    kind = READERS.get(p.suffix.lower()) if fmt == "auto" else fmt
    if kind is None:
        raise ValueError(f"cannot tell the format of {p.name} from its extension; pass --format ulog|dataflash|csv")
    io = need("io", f"read_{kind}")
    if kind == "csv":
        e = io.read_csv(p)
        if e.axis != axis:
            raise ValueError(f"{p.name} holds the {e.axis} axis, not {axis}")
        return _segment(e, t0, t1)
    return getattr(io, f"read_{kind}")(p, axis, t0=t0, t1=t1)


def _segment(e, t0, t1):
    """The part of ``e`` between t0 and t1 (s), for readers without their own segment selection."""
    if t0 is None and t1 is None:
        return e
    import numpy as np

    from quadhinf import Experiment

    lo = -np.inf if t0 is None else t0
    hi = np.inf if t1 is None else t1
    sel = (e.t >= lo) & (e.t <= hi)
    if sel.sum() < 64:
        raise ValueError(f"the segment t0={t0}, t1={t1} keeps {int(sel.sum())} samples (need at least 64)")
    return Experiment(e.t[sel], e.reference[sel], e.output[sel], axis=e.axis,
                      input=None if e.input is None else e.input[sel], name=e.name, meta=e.meta)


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
