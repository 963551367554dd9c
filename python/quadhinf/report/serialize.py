"""Linear models to and from JSON: the file format the CLI subcommands hand to each other.

A model file holds one object ``{"kind": "tf" | "ss", "dt": 0.0 | seconds, ...}``: a transfer function keeps
``num``/``den`` (descending powers of s or z), a state-space model ``A``/``B``/``C``/``D``. Both forms also carry
``poles``/``zeros`` as ``[re, im]`` pairs for people reading the file; only the defining fields are read back.
Several named models can sit in one file under ``"models"`` (``{"models": {"nominal": {...}, "W": {...}}}``).
"""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import control as ct
import numpy as np

from quadhinf._lti import check_coefficients, checked_delay, io_delay


def _roots(values) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(values)]


def model_to_dict(model, **extra: Any) -> dict:
    """A python-control TransferFunction or StateSpace (SISO) as a JSON-able dict; ``extra`` keys are added."""
    if isinstance(model, ct.TransferFunction):
        if model.ninputs != 1 or model.noutputs != 1:
            raise ValueError(f"model must be SISO, got {model.noutputs}x{model.ninputs}")
        out = {
            "kind": "tf",
            "num": [float(v) for v in np.atleast_1d(model.num[0][0])],
            "den": [float(v) for v in np.atleast_1d(model.den[0][0])],
        }
    elif isinstance(model, ct.StateSpace):
        out = {
            "kind": "ss",
            "A": np.asarray(model.A, dtype=float).tolist(),
            "B": np.asarray(model.B, dtype=float).tolist(),
            "C": np.asarray(model.C, dtype=float).tolist(),
            "D": np.asarray(model.D, dtype=float).tolist(),
        }
    else:
        raise TypeError(f"model must be a control.TransferFunction or control.StateSpace, got {type(model).__name__}")
    dt = model.dt
    out["dt"] = 0.0 if dt in (None, 0, False) else (float("nan") if dt is True else float(dt))
    out["order"] = int(len(ct.poles(model)))
    out["poles"] = _roots(ct.poles(model))
    out["zeros"] = _roots(ct.zeros(model))
    delay = io_delay("model", model)
    if delay > 0:
        # an identified model's input delay (s): its rational part alone is another plant
        out["io_delay"] = delay
    out.update(extra)
    return out


def model_from_dict(d: dict, *, name: str = "model"):
    """Inverse of :func:`model_to_dict`; raises ``ValueError`` naming ``name`` on a malformed entry."""
    if not isinstance(d, dict) or "kind" not in d:
        raise ValueError(f"{name}: expected an object with a 'kind' field ('tf' or 'ss')")
    dt = d.get("dt", 0.0)
    if dt is None or (isinstance(dt, float) and math.isnan(dt)):
        dt = True
    delay = checked_delay(name, d.get("io_delay", 0.0))
    try:
        if d["kind"] == "tf":
            sys = ct.tf(np.asarray(d["num"], dtype=float), np.asarray(d["den"], dtype=float), dt)
            check_coefficients(name, sys)  # JSON's 1e400 reads as inf, on which control.ss never returns
        elif d["kind"] == "ss":
            mats = [np.atleast_2d(np.asarray(d[k], dtype=float)) for k in "ABCD"]
            for k, m in zip("ABCD", mats, strict=True):
                if not np.all(np.isfinite(m)):
                    raise ValueError(f"{name}.{k} has a non-finite entry")
            sys = ct.ss(*mats, dt)
        else:
            sys = None
    except KeyError as exc:
        raise ValueError(f"{name}: missing field {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: malformed model ({exc})") from None
    if sys is None:
        raise ValueError(f"{name}: unknown kind {d['kind']!r} (expected 'tf' or 'ss')")
    if delay:
        sys.io_delay = float(delay)
    return sys


def write_models(path, models: dict, **extra: Any) -> pathlib.Path:
    """Write named models (``{name: model}``) and any ``extra`` JSON-able fields to ``path``."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"models": {k: model_to_dict(m) for k, m in models.items()}}
    doc.update(extra)
    path.write_text(json.dumps(doc, indent=2, default=_json_default))
    return path


def read_models(path) -> dict:
    """Named models of a file written by :func:`write_models` (or one bare model object, named 'model')."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from None
    if isinstance(doc, dict) and "models" in doc:
        if not isinstance(doc["models"], dict) or not doc["models"]:
            raise ValueError(f"{path}: 'models' must be a non-empty object")
        return {k: model_from_dict(v, name=f"{path}:{k}") for k, v in doc["models"].items()}
    return {"model": model_from_dict(doc, name=str(path))}


def _json_default(obj):
    """JSON fallback for numpy scalars/arrays and complex numbers."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    if isinstance(obj, pathlib.Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def clean_for_json(obj):
    """Recursively replace non-finite floats by None so the file is strict JSON (browsers reject NaN)."""
    if isinstance(obj, dict):
        return {str(k): clean_for_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_for_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean_for_json(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return [clean_for_json(obj.real), clean_for_json(obj.imag)]
    if isinstance(obj, pathlib.Path):
        return str(obj)
    return obj


def dumps(obj) -> str:
    """Strict JSON text of ``obj`` (numpy types converted, non-finite floats as null)."""
    return json.dumps(clean_for_json(obj), indent=2, default=_json_default, allow_nan=False)
