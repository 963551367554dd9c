"""``export_controller`` and ``export_plant``: the public FMU writers."""

from __future__ import annotations

import math
import pathlib

from quadhinf._validate import as_real
from quadhinf.fmu._lti import controller_model, plant_model
from quadhinf.fmu._model_description import Variable, model_description
from quadhinf.fmu._package import (
    check_identifier,
    documentation,
    make_guid,
    model_text,
    output_path,
    write_fmu,
)


def export_controller(
    K,
    path,
    *,
    u_min: float = -math.inf,
    u_max: float = math.inf,
    name: str | None = None,
    stop_time: float = 2.0,
) -> pathlib.Path:
    """Write an FMI 2.0 co-simulation FMU of the discrete controller ``K``.

    The FMU has inputs ``reference`` and ``measurement`` (rad) and output ``command`` = K (reference -
    measurement), clamped to [u_min, u_max], exactly as ``quadhinf.runtime.Controller``. It ticks at K's sample
    time (1 ms for the 1 kHz controllers) whenever ``fmi2DoStep`` crosses a tick, sampling the inputs held there,
    and holds its output between ticks, so any positive communication step works (shorter or longer than a tick,
    or not a multiple of it).

    Parameters
    ----------
    K : control.StateSpace or control.TransferFunction
        SISO discrete controller (``K.dt`` > 0, in s).
    path : str or pathlib.Path
        Target ``.fmu`` file, or an existing directory to write ``<name>.fmu`` into.
    u_min, u_max : float
        Command limits (rad).
    name : str, optional
        modelIdentifier (a C identifier); default ``"QuadhinfController"``.
    stop_time : float
        stopTime of the FMU's default experiment (s).

    Returns
    -------
    pathlib.Path
        The written controller FMU.
    """
    model = controller_model(K)
    u_min, u_max = as_real("u_min", u_min), as_real("u_max", u_max)
    if u_min > u_max:
        raise ValueError(f"u_min ({u_min}) must not exceed u_max ({u_max})")
    ident = check_identifier("QuadhinfController" if name is None else name)
    stop_time = _stop_time(stop_time)
    _check_instantiates(model, u_min, u_max)
    out = output_path(path, ident)
    body = model_text("controller", model, "{}", u_min=u_min, u_max=u_max)
    guid = make_guid(ident, body)
    variables = [
        Variable("reference", "input", "discrete", "rad", "Reference angle r"),
        Variable("measurement", "input", "discrete", "rad", "Measured angle y"),
        Variable("command", "output", "discrete", "rad", "Command u = K (r - y), limited to [u_min, u_max]"),
    ]
    summary = (f"Discrete H-infinity attitude controller of order {model.n} ticking every {model.dt!r} s; "
               f"u = K (r - y) limited to [{u_min}, {u_max}].")
    xml = model_description(
        model_identifier=ident, model_name=ident, guid=guid, description=summary, variables=variables,
        output_depends_on_inputs=bool(model.d[0] != 0.0),
        dt=model.dt, stop_time=stop_time,
    )
    doc = documentation(f"{ident}: discrete controller FMU", summary, variables, model,
                        {"command limits": f"[{u_min}, {u_max}] rad", "direct feedthrough D": repr(float(model.d[0]))})
    return write_fmu(out, model_identifier=ident, xml=xml,
                     model_txt=model_text("controller", model, guid, u_min=u_min, u_max=u_max), doc_html=doc)


def _check_instantiates(model, u_min: float, u_max: float) -> None:
    """Build the runtime controller the FMU builds at instantiation (same core code, same coefficients), so a
    controller it would reject (order beyond the runtime's, coefficients it cannot realise) is an error here,
    not an FMU that fails in the importing tool."""
    from quadhinf import _core

    try:
        _core.RuntimeController((model.a, model.b.reshape(-1).copy(), model.c.copy(), float(model.d[0])),
                                model.dt, u_min, u_max)
    except ValueError as exc:
        raise ValueError(f"K cannot be exported: the FMU's runtime would reject it ({exc})") from None


def export_plant(
    G,
    path,
    *,
    dt: float = 1e-3,
    name: str | None = None,
    disturbance: str = "input",
    stop_time: float = 2.0,
) -> pathlib.Path:
    """Write an FMI 2.0 co-simulation FMU of the plant ``G``.

    Inputs ``command`` and ``disturbance`` (rad), output ``angle`` (rad). With ``disturbance="input"`` (default)
    the disturbance adds to the command at the plant input, with ``"output"`` to the angle. A continuous ``G`` is
    integrated exactly over each communication step of any length with the inputs held (the zero-order-hold
    discretisation for that step length, computed once per length); a discrete ``G`` ticks every ``dt`` like the
    controller FMU.

    Parameters
    ----------
    G : control.StateSpace or control.TransferFunction
        SISO plant, continuous or discrete with sample time ``dt``.
    dt : float
        The default communication step (s) of the FMU's DefaultExperiment; for a discrete ``G`` also its tick.
    disturbance : {"input", "output"}
        Where the disturbance input adds: to the command at the plant input, or to the angle.
    path, name, stop_time
        As for :func:`export_controller`; ``name`` defaults to ``"QuadhinfPlant"``.

    Returns
    -------
    pathlib.Path
        The written plant FMU.
    """
    model = plant_model(G, dt, disturbance)
    ident = check_identifier("QuadhinfPlant" if name is None else name)
    stop_time = _stop_time(stop_time)
    out = output_path(path, ident)
    guid = make_guid(ident, model_text("plant", model, "{}"))
    variables = [
        Variable("command", "input", "continuous", "rad", "Command u (the inner loop's reference angle)"),
        Variable("disturbance", "input", "continuous", "rad", f"Disturbance added at the plant {disturbance}"),
        Variable("angle", "output", "continuous", "rad", "Attitude angle y"),
    ]
    timing = ("integrated exactly (zero-order hold) over each communication step" if model.continuous
              else f"discrete, ticking every {model.dt!r} s")
    summary = f"Linear attitude plant of order {model.n}, {timing}; disturbance at the plant {disturbance}."
    xml = model_description(
        model_identifier=ident, model_name=ident, guid=guid, description=summary, variables=variables,
        output_depends_on_inputs=bool((model.d != 0.0).any()), dt=model.dt, stop_time=stop_time,
    )
    doc = documentation(f"{ident}: plant FMU", summary, variables, model, {"disturbance entry": disturbance})
    return write_fmu(out, model_identifier=ident, xml=xml, model_txt=model_text("plant", model, guid), doc_html=doc)


def _stop_time(value) -> float:
    v = as_real("stop_time", value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"stop_time must be positive and finite (s), got {v}")
    return v
