"""Parameter files in each firmware's own format, and reading them back.

- ArduPilot ``.param``: ``NAME,VALUE`` per line, ``#`` comments: what Mission Planner saves; MAVProxy's
  ``param load`` reads it too (it replaces commas by spaces, skips ``#`` lines; mavparm.py ``load``).
- PX4 ``.params``: QGroundControl's tab-separated ``vehicle-id component-id name value type`` lines under a
  ``#`` header; type is the MAVLink ``MAV_PARAM_TYPE`` (6 INT32, 9 REAL32).
- Betaflight: CLI lines ``set NAME = VALUE`` ending in ``save``, pasted into the configurator's CLI tab.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

from quadhinf.autopilot.model import number

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
SUFFIX = {"ardupilot": ".param", "px4": ".params", "betaflight": ".txt"}


def _values(values: Mapping[str, float]) -> dict[str, float]:
    if not isinstance(values, Mapping) or not values:
        raise ValueError("values must be a non-empty mapping of parameter names to numbers")
    out = {}
    for k, v in values.items():
        if not isinstance(k, str) or not k or any(c.isspace() or c in ",#=" for c in k):
            raise ValueError(f"values has an invalid parameter name {k!r}")
        out[k] = number(f"values[{k!r}]", v)
    return out


def _num(v: float) -> str:
    """Shortest text that reads back to the same float32 the firmware stores."""
    return str(int(v)) if float(v).is_integer() else repr(float(f"{v:.7g}"))


def _comments(comment: str | None) -> list[str]:
    return [f"# {line}".rstrip() for line in (comment or "").splitlines()]


def ardupilot_text(values: Mapping[str, float], *, comment: str | None = None) -> str:
    """Mission Planner / MAVProxy ``.param`` text."""
    vals = _values(values)
    lines = _comments(comment) + [f"{k},{_num(v)}" for k, v in sorted(vals.items())]
    return "\n".join(lines) + "\n"


def px4_text(values: Mapping[str, float], *, vehicle_id: int = 1, component_id: int = 1,
             types: Mapping[str, int] | None = None, comment: str | None = None) -> str:
    """QGroundControl ``.params`` text; ``types`` gives MAV_PARAM_TYPE per name (default REAL32)."""
    vals = _values(values)
    for name, v in (("vehicle_id", vehicle_id), ("component_id", component_id)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 < v < 256:
            raise ValueError(f"{name} must be an integer 1..255, got {v!r}")
    types = dict(types or {})
    lines = _comments(comment) + ["#", "# Vehicle-Id Component-Id Name Value Type"]
    for k, v in sorted(vals.items()):
        t = int(types.get(k, MAV_PARAM_TYPE_REAL32))
        if t not in (MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32):
            raise ValueError(f"types[{k!r}] must be {MAV_PARAM_TYPE_INT32} (INT32) or {MAV_PARAM_TYPE_REAL32} "
                             f"(REAL32), got {t}")
        text = str(int(round(v))) if t == MAV_PARAM_TYPE_INT32 else f"{v:.18g}"
        lines.append(f"{vehicle_id}\t{component_id}\t{k}\t{text}\t{t}")
    return "\n".join(lines) + "\n"


def betaflight_text(values: Mapping[str, float], *, comment: str | None = None) -> str:
    """Betaflight CLI ``set`` lines (integers, as the firmware's gains are) and ``save``."""
    vals = _values(values)
    lines = _comments(comment) + [f"set {k} = {int(round(v))}" for k, v in sorted(vals.items())] + ["save"]
    return "\n".join(lines) + "\n"


def write(path, firmware: str, values: Mapping[str, float], **kwargs) -> pathlib.Path:
    """Write ``values`` in ``firmware``'s format ("ardupilot", "px4", "betaflight") to ``path``."""
    text = {"ardupilot": ardupilot_text, "px4": px4_text, "betaflight": betaflight_text}.get(firmware)
    if text is None:
        raise ValueError(f"firmware must be one of {sorted(SUFFIX)}, got {firmware!r}")
    p = pathlib.Path(path)
    p.write_text(text(values, **kwargs))
    return p


def read(path) -> dict[str, float]:
    """Parameters from a ``.param`` (``NAME,VALUE`` or ``NAME VALUE``), QGC ``.params`` or Betaflight CLI file."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    out: dict[str, float] = {}
    for n, raw in enumerate(p.read_text().splitlines(), 1):
        line = raw.split("#")[0].strip()
        if not line or line == "save":
            continue
        if line.startswith("set "):
            parts = [s.strip() for s in line[4:].split("=")]
        else:
            parts = line.replace(",", " ").split()
            if len(parts) == 5:  # QGC: vehicle component name value type
                parts = parts[2:4]
        if len(parts) != 2:
            raise ValueError(f"{p.name} line {n}: cannot read a parameter from {raw!r}")
        try:
            out[parts[0]] = float(parts[1])
        except ValueError:
            raise ValueError(f"{p.name} line {n}: {parts[1]!r} is not a number") from None
    return out
