"""ArduPilot DataFlash (.BIN) reader: ATT desired angle -> angle for one axis."""

from __future__ import annotations

import contextlib
import functools
import io
import pathlib

import numpy as np

from quadhinf._validate import as_axis
from quadhinf.experiment import Experiment
from quadhinf.io._common import existing_file, to_experiment

_FIELDS = {"roll": ("DesRoll", "Roll"), "pitch": ("DesPitch", "Pitch")}


@functools.lru_cache(maxsize=4)
def _att_table(path: str, mtime_ns: int, size: int) -> np.ndarray:
    """All ATT rows (TimeUS, DesRoll, Roll, DesPitch, Pitch) of a log; cached per file version because
    pymavlink parses the whole file for every read."""
    from pymavlink import DFReader

    with open(path, "rb") as fh:
        magic = fh.read(2)
    if magic != b"\xa3\x95":
        raise ValueError(f"{path} is not a DataFlash log (it does not start with the 0xA3 0x95 message header)")
    try:
        # pymavlink prints a line per unparseable byte of a damaged log; keep that out of the user's terminal
        with contextlib.redirect_stdout(io.StringIO()):
            reader = DFReader.DFReader_binary(path, zero_time_base=False)
            rows = []
            while True:
                m = reader.recv_match(type=["ATT"])
                if m is None:
                    break
                rows.append((m.TimeUS, m.DesRoll, m.Roll, m.DesPitch, m.Pitch))
    except AttributeError as exc:
        raise ValueError(f"{path}: ATT messages lack the fields DesRoll/Roll/DesPitch/Pitch ({exc})") from None
    except Exception as exc:  # pymavlink raises assorted errors on garbage
        raise ValueError(f"{path} is not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
    if not rows:
        raise ValueError(f"{path}: no ATT messages in the DataFlash log (truncated, garbage or not logged)")
    return np.asarray(rows, dtype=float)


def read_dataflash(path, axis: str, *, t0: float | None = None, t1: float | None = None,
                   fs: float | None = None) -> Experiment:
    """Read one axis of an ArduPilot DataFlash log into an :class:`Experiment`.

    Reference ``ATT.DesRoll``/``DesPitch``, output ``ATT.Roll``/``Pitch``, converted from degrees to radians and
    resampled by linear interpolation onto a uniform grid at ``fs`` (Hz; default the median ATT rate). Times
    are seconds since the first ATT message; ``t0``/``t1`` (s) select a segment.
    """
    axis = as_axis(axis)
    p = existing_file(path)
    st = p.stat()
    table = _att_table(str(pathlib.Path(p).resolve()), st.st_mtime_ns, st.st_size)
    t = (table[:, 0] - table[0, 0]) * 1e-6
    col = 1 if axis == "roll" else 3
    des, act = _FIELDS[axis]
    return to_experiment(
        t, np.radians(table[:, col]), t, np.radians(table[:, col + 1]), axis=axis, t0=t0, t1=t1, fs=fs,
        source=f"DataFlash {p.name}", name=f"{p.stem}-{axis}",
        meta={"path": str(p), "reference_field": f"ATT.{des}", "output_field": f"ATT.{act}",
              "time_origin_us": float(table[0, 0])},
    )
