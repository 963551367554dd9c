"""CSV round trip of an :class:`Experiment`, with units in the header.

Format::

    # quadhinf experiment
    # axis: pitch
    # name: "pitch-1"
    # meta: {"amplitude_deg": 6.7}
    t [s],reference [rad],output [rad],input [1]
    0,0.0012,0.0010,0.0004
    ...

``meta`` keeps its JSON-serialisable entries (numbers, strings, lists, dicts such as ``firmware`` and
``params``; arrays are dropped). Columns carry the units of the loop: rad, rad/s or ``1`` (a controller output in
the firmware's own unit). On reading, time units ``s``/``ms``/``us`` and angle
units ``rad``/``deg`` are converted to s and rad; columns without a unit are taken as SI.
"""

from __future__ import annotations

import json
import numbers
import os
import pathlib
import re

import numpy as np

from quadhinf._validate import as_axis
from quadhinf.experiment import Experiment
from quadhinf.io._common import existing_file

_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_ANGLE_UNITS = {"rad": 1.0, "deg": np.pi / 180.0, "rad/s": 1.0, "deg/s": np.pi / 180.0, "1": 1.0}
_COLUMN = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[([^\]]*)\])?\s*$")


def write_csv(experiment: Experiment, path) -> pathlib.Path:
    """Write ``experiment`` to ``path`` (times exact to the last bit, signals to 10 significant digits)."""
    if not isinstance(experiment, Experiment):
        raise TypeError(f"experiment must be an Experiment, got {type(experiment).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or path-like, got {type(path).__name__}")
    p = pathlib.Path(path)
    if not p.parent.is_dir():
        raise FileNotFoundError(f"directory does not exist: {p.parent}")
    meta = {k: _jsonable(v) for k, v in experiment.meta.items() if isinstance(k, str)}
    meta = {k: v for k, v in meta.items() if v is not _DROP}
    cols = [experiment.t, experiment.reference, experiment.output]
    units = {key: _unit(experiment.meta.get(f"{key}_unit"), default)
             for key, default in (("reference", "rad"), ("output", "rad"), ("input", "1"))}
    names = ["t [s]", f"reference [{units['reference']}]", f"output [{units['output']}]"]
    if experiment.input is not None:
        cols.append(experiment.input)
        names.append(f"input [{units['input']}]")
    data = np.column_stack(cols)
    # the name as a JSON string: a newline or a leading quote in it survives the round trip
    header = "\n".join([
        "quadhinf experiment",
        f"axis: {experiment.axis}",
        f"name: {json.dumps(experiment.name)}",
        f"meta: {json.dumps(meta, allow_nan=False, default=str)}",
    ])
    with open(p, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("".join(f"# {line}\n" for line in header.split("\n")))
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt=["%.17g"] + ["%.10g"] * (data.shape[1] - 1))
    return p


_DROP = object()


def _jsonable(v):
    """``v`` as JSON-serialisable data (finite numbers, strings, lists, dicts), or _DROP (arrays, NaN, objects)."""
    if isinstance(v, np.ndarray):
        return _DROP
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v) if np.isfinite(v) else _DROP
    if isinstance(v, (list, tuple)):
        items = [_jsonable(x) for x in v]
        return _DROP if any(x is _DROP for x in items) else items
    if isinstance(v, dict):
        items = {str(k): _jsonable(x) for k, x in v.items()}
        return {k: x for k, x in items.items() if x is not _DROP}
    return _DROP


def _unit(unit, default: str) -> str:
    """A unit the reader converts (rad, rad/s, 1), else the dimensionless '1' for firmware-specific units."""
    if unit is None:
        return default
    return unit if unit in _ANGLE_UNITS else "1"


def _parse_columns(line: str, source: str) -> dict[str, tuple[int, str]]:
    cols = {}
    for i, item in enumerate(line.strip().split(",")):
        m = _COLUMN.match(item)
        if not m:
            raise ValueError(f"{source}: cannot parse column header {item!r} (expected 'name [unit]')")
        cols[m.group(1).lower()] = (i, (m.group(2) or "").strip().lower())
    for need in ("t", "reference", "output"):
        if need not in cols:
            raise ValueError(f"{source}: missing column {need!r} (header has {list(cols)})")
    return cols


def read_csv(path, *, axis: str | None = None, name: str | None = None) -> Experiment:
    """Read an :class:`Experiment` written by :func:`write_csv` (or any CSV with columns
    ``t, reference, output[, input]``, optional ``[unit]`` after each name, ``#`` comment lines).

    ``axis`` is taken from the ``# axis:`` line unless given. Times within 0.1 % of a sample interval of a
    uniform grid (rounded printed times) are snapped onto that grid.
    """
    p = existing_file(path)
    source = str(p)
    info: dict[str, str] = {}
    header = None
    n_comment = 0
    try:
        with open(p, encoding="utf-8") as fh:
            for line in fh:
                n_comment += 1
                if line.startswith("#"):
                    key, sep, value = line[1:].strip().partition(":")
                    if sep:
                        info[key.strip().lower()] = value.strip()
                    continue
                if line.strip():
                    header = line
                    break
    except UnicodeDecodeError:
        raise ValueError(f"{source} is not a text CSV file") from None
    if header is None:
        raise ValueError(f"{source}: no column header line (empty or comment-only file)")
    cols = _parse_columns(header, source)
    try:
        data = np.loadtxt(p, delimiter=",", skiprows=n_comment, ndmin=2, comments="#")
    except ValueError as exc:
        raise ValueError(f"{source}: malformed data rows ({exc})") from None
    if data.shape[1] != len(cols):
        raise ValueError(f"{source}: rows have {data.shape[1]} values but the header names {len(cols)} columns")

    def column(key: str, units: dict[str, float], default: str) -> np.ndarray:
        i, unit = cols[key]
        unit = unit or default
        if unit not in units:
            raise ValueError(f"{source}: unit {unit!r} of column {key!r} is not one of {sorted(units)}")
        return data[:, i] * units[unit]

    t = column("t", _TIME_UNITS, "s")
    reference = column("reference", _ANGLE_UNITS, "rad")
    output = column("output", _ANGLE_UNITS, "rad")
    inp = data[:, cols["input"][0]] if "input" in cols else None
    if t.size >= 2 and np.all(np.isfinite(t)):
        dt = (t[-1] - t[0]) / (t.size - 1)
        grid = t[0] + np.arange(t.size) * dt
        already_uniform = np.max(np.abs(np.diff(t) - dt)) <= 1e-6 * abs(dt) + 1e-12
        if dt > 0 and not already_uniform and np.max(np.abs(t - grid)) <= 1e-3 * dt:
            t = grid
    if axis is None:
        if "axis" not in info:
            raise ValueError(f"{source}: no '# axis:' line; pass axis='roll' or 'pitch'")
        axis = info["axis"]
    axis = as_axis(axis)
    meta = {"path": source}
    if "meta" in info:
        try:
            extra = json.loads(info["meta"])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{source}: the '# meta:' line is not valid JSON ({exc})") from None
        if isinstance(extra, dict):
            meta = {**extra, **meta}
    return Experiment(t, reference, output, axis=axis, input=inp,
                      name=name if name is not None else _name(info.get("name"), p.stem), meta=meta)


def _name(value: str | None, default: str) -> str:
    """The '# name:' value: a JSON string as written by write_csv, or plain text from older files."""
    if value is None:
        return default
    if value.startswith('"'):
        try:
            decoded = json.loads(value)
        except json.JSONDecodeError:
            return value
        return decoded if isinstance(decoded, str) else value
    return value
