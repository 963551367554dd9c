"""Writing an FMU archive: modelDescription.xml, the embedded library, resources/model.txt, documentation."""

from __future__ import annotations

import html
import pathlib
import re
import uuid
import zipfile

import numpy as np

from quadhinf.fmu._library import MANIFEST, manifest_line
from quadhinf.fmu._lti import FmuModel

#: Version of resources/model.txt this package writes (fmu/src/resources.rs reads it).
FORMAT_VERSION = 2
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# Fixed timestamp so the same model always gives the same archive bytes apart from modelDescription's date.
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)


def check_identifier(name) -> str:
    """``name`` as a modelIdentifier: a C identifier, also the library's file name."""
    if not isinstance(name, str):
        raise TypeError(f"name must be a string, got {type(name).__name__}")
    if not _IDENTIFIER.match(name) or len(name) > 200:
        raise ValueError(f"name must be a C identifier (letters, digits, underscore; not starting with a digit), "
                         f"got {name!r}")
    return name


def output_path(path, name: str) -> pathlib.Path:
    """Where to write: ``path`` itself if it ends in .fmu, ``path/<name>.fmu`` if it is a directory."""
    if not isinstance(path, (str, pathlib.PurePath)):
        raise TypeError(f"path must be a str or pathlib.Path, got {type(path).__name__}")
    p = pathlib.Path(path)
    if p.is_dir():
        p = p / f"{name}.fmu"
    elif p.suffix.lower() != ".fmu":
        raise ValueError(f"path must end in .fmu or be an existing directory, got {str(path)!r}")
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _numbers(values) -> str:
    # repr() of a Python float is the shortest string that reads back to the same double (Rust parses it exactly).
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel())


def model_text(kind: str, model: FmuModel, guid: str, *, u_min: float | None = None,
               u_max: float | None = None) -> str:
    timing = (["# x' = a x + b u, y = c x + d u, integrated exactly over each communication step", "time continuous"]
              if model.continuous else
              ["# x+ = a x + b u, y = c x + d u, one tick every dt seconds", "time discrete", f"dt {model.dt!r}"])
    lines = [
        f"# quadhinf FMU model ({kind})",
        f"quadfmu {FORMAT_VERSION}",
        f"kind {kind}",
        f"guid {guid}",
        *timing,
        f"states {model.n}",
        f"inputs {model.b.shape[1]}",
        f"a {_numbers(model.a)}",
        f"b {_numbers(model.b)}",
        f"c {_numbers(model.c)}",
        f"d {_numbers(model.d)}",
    ]
    if u_min is not None:
        lines += [f"u_min {u_min!r}", f"u_max {u_max!r}"]
    return "\n".join(lines) + "\n"


def make_guid(model_identifier: str, body: str) -> str:
    """A GUID determined by the model: the same model exported twice has the same GUID."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"quadhinf-fmu:{model_identifier}:{body}")) + "}"


def documentation(title: str, summary: str, variables, model: FmuModel, extra: dict[str, str]) -> str:
    rows = "".join(
        f"<tr><td>{i}</td><td>{html.escape(v.name)}</td><td>{v.causality}</td><td>{html.escape(v.unit or '')}</td>"
        f"<td>{html.escape(v.description)}</td></tr>"
        for i, v in enumerate(variables)
    )
    facts = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in extra.items())
    poles = np.linalg.eigvals(model.a) if model.n else np.array([])
    pole_text = ", ".join(f"{p.real:.6g}{p.imag:+.6g}j" for p in poles) or "none (static gain)"
    if model.continuous:
        timing = ("<tr><th>time</th><td>continuous, integrated exactly (zero-order hold) over each communication "
                  "step</td></tr>")
        stepping = ("Each <code>fmi2DoStep</code> may have any positive length: the model is integrated exactly over "
                    "it with the inputs held (the discretisation for each step length is computed once and cached).")
    else:
        timing = f"<tr><th>tick</th><td>{model.dt!r} s</td></tr>"
        stepping = ("Each <code>fmi2DoStep</code> may have any positive length: the model ticks whenever its clock "
                    "crosses a tick (inputs sampled there) and holds its output between ticks.")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title></head>
<body>
<h1>{html.escape(title)}</h1>
<p>{html.escape(summary)}</p>
<h2>Variables</h2>
<table border="1"><tr><th>value reference</th><th>name</th><th>causality</th><th>unit</th><th>description</th></tr>
{rows}</table>
<h2>Model</h2>
<table border="1">
{timing}
<tr><th>states</th><td>{model.n}</td></tr>
<tr><th>{"poles" if model.continuous else "discrete poles"}</th><td>{pole_text}</td></tr>
{facts}</table>
<p>Coefficients: <code>resources/model.txt</code>. {stepping} Inputs must be finite. FMU states can be saved,
restored and serialised.</p>
<p>Generated by quadhinf. FMI 2.0 co-simulation.</p>
</body></html>
"""


def write_fmu(path: pathlib.Path, *, model_identifier: str, xml: bytes, model_txt: str, doc_html: str) -> pathlib.Path:
    from quadhinf import _core

    platform, suffix = _core.fmu_platform()
    binary = _core.fmu_binary()
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        def add(name: str, data: bytes, mode: int = 0o644) -> None:
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, data)

        member = f"binaries/{platform}/{model_identifier}{suffix}"
        add("modelDescription.xml", xml)
        add(member, binary, 0o755)
        add("resources/model.txt", model_txt.encode())
        add(MANIFEST, manifest_line(member, binary).encode())
        add("documentation/index.html", doc_html.encode())
    tmp.replace(path)
    return path
