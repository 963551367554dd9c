"""The ``modelDescription.xml`` of the quadhinf FMUs (FMI 2.0 co-simulation, valid against the FMI 2.0 schema)."""

from __future__ import annotations

import datetime as _dt
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from quadhinf import __version__

#: Same names and order as the library's log categories (fmu/src/logging.rs).
LOG_CATEGORIES = (
    ("logStatusError", "Errors: rejected calls and arguments, with the reason"),
    ("logStatusWarning", "Warnings and statuses not provided"),
    ("logCalls", "A trace of every FMI call (debug logging)"),
)


@dataclass(frozen=True)
class Variable:
    name: str
    causality: str  # "input" or "output"
    variability: str  # "discrete" or "continuous"
    unit: str | None
    description: str


def model_description(
    *,
    model_identifier: str,
    model_name: str,
    guid: str,
    description: str,
    variables: list[Variable],
    output_depends_on_inputs: bool,
    dt: float,
    stop_time: float,
) -> bytes:
    """The XML document. Value references follow the variable order (inputs first, then the one output)."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model_name,
            "guid": guid,
            "description": description,
            "generationTool": f"quadhinf {__version__}",
            "generationDateAndTime": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
        },
    )
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": model_identifier,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    units = sorted({v.unit for v in variables if v.unit})
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ET.SubElement(ET.SubElement(ud, "Unit", {"name": u}), "BaseUnit", {u: "1"})
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name, "description": desc})
    ET.SubElement(
        root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(float(stop_time)), "stepSize": repr(dt)}
    )
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(variables):
        sv = ET.SubElement(
            mv,
            "ScalarVariable",
            {
                "name": v.name,
                "valueReference": str(vr),
                "description": v.description,
                "causality": v.causality,
                "variability": v.variability,
                **({"initial": "calculated"} if v.causality == "output" else {}),
            },
        )
        real = {"unit": v.unit} if v.unit else {}
        if v.causality == "input":
            real["start"] = "0.0"
        ET.SubElement(sv, "Real", real)
    inputs = [str(i + 1) for i, v in enumerate(variables) if v.causality == "input"]
    deps = " ".join(inputs) if output_depends_on_inputs else ""
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    inits = ET.SubElement(ms, "InitialUnknowns")
    for i, v in enumerate(variables):
        if v.causality != "output":
            continue
        attrs = {"index": str(i + 1), "dependencies": deps}
        if deps:
            attrs["dependenciesKind"] = " ".join("dependent" for _ in inputs)
        ET.SubElement(outs, "Unknown", attrs)
        ET.SubElement(inits, "Unknown", {"index": str(i + 1), "dependencies": deps})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
