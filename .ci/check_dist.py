"""Checks of the built distributions, run by .ci/run.

    python .ci/check_dist.py wheel WHEEL AUDITWHEEL_SHOW_OUTPUT   # abi3 tag, manylinux_2_28 or older
    python .ci/check_dist.py sdist SDIST                          # the FMU crate and the workspace are in it
    python .ci/check_dist.py installed OUTDIR                     # in the fresh venv: no Rust, FMU binary, smoke

Each check prints what it found and exits non-zero with the reason when it fails.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

#: The oldest glibc the wheel and the FMU binary inside it must run on (manylinux_2_28: RHEL 8, Debian 10+).
MAX_GLIBC = (2, 28)


def fail(message: str) -> None:
    sys.exit(f"check_dist: {message}")


def check_wheel(wheel: Path, auditwheel_show: Path) -> None:
    tag = re.fullmatch(r"quadhinf-[^-]+-cp310-abi3-manylinux_(\d+)_(\d+)_x86_64\.whl", wheel.name)
    if tag is None:
        fail(f"wheel {wheel.name} is not a cp310-abi3 manylinux_x_y_x86_64 wheel")
    if (int(tag[1]), int(tag[2])) > MAX_GLIBC:
        fail(f"wheel {wheel.name} needs glibc {tag[1]}.{tag[2]}, newer than {MAX_GLIBC}")
    text = " ".join(auditwheel_show.read_text().split())
    found = re.search(r'consistent with the following platform tag: "manylinux_(\d+)_(\d+)_x86_64"', text)
    if found is None:
        fail(f"auditwheel show gave no manylinux platform tag:\n{text}")
    if (int(found[1]), int(found[2])) > MAX_GLIBC:
        fail(f"auditwheel: the wheel is only manylinux_{found[1]}_{found[2]}")
    print(f"wheel ok: {wheel.name}; auditwheel: manylinux_{found[1]}_{found[2]}")


def check_sdist(sdist: Path) -> None:
    with tarfile.open(sdist) as tf:
        names = {n.split("/", 1)[1] for n in tf.getnames() if "/" in n}
        root = next(n for n in tf.getnames() if n.endswith("/Cargo.toml") and n.count("/") == 1)
        workspace = tf.extractfile(root).read().decode()
    need = {"fmu/Cargo.toml", "fmu/build.rs", "fmu/src/lib.rs", "crates/quadhinf-py/build.rs",
            "crates/quadcore/Cargo.toml", "Cargo.lock", "pyproject.toml", "python/quadhinf/__init__.py"}
    missing = sorted(need - names)
    if missing:
        fail(f"sdist {sdist.name} lacks {missing}")
    if '"fmu"' not in workspace:
        fail(f"the sdist's workspace manifest does not list the FMU crate:\n{workspace}")
    print(f"sdist ok: {sdist.name} ({len(names)} files, {sum(n.startswith('fmu/') for n in names)} in fmu/)")


def glibc_versions(lib: Path) -> list[tuple[int, ...]]:
    out = subprocess.run(["objdump", "-T", str(lib)], check=True, capture_output=True, text=True).stdout
    return sorted({tuple(int(p) for p in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", out)})


def check_installed(out: Path) -> None:
    """Run in the fresh venv the wheel went into, with a PATH without Rust."""
    if shutil.which("cargo") or shutil.which("rustc"):
        fail(f"a Rust toolchain is on PATH ({shutil.which('cargo') or shutil.which('rustc')}): not a Rust-free venv")
    import quadhinf
    from quadhinf import _core

    if not Path(quadhinf.__file__).is_relative_to(sys.prefix):
        fail(f"quadhinf imported from {quadhinf.__file__}, not from the venv {sys.prefix}")
    out.mkdir(parents=True, exist_ok=True)
    lib = out / "fmu-binary.so"
    lib.write_bytes(_core.fmu_binary())
    versions = glibc_versions(lib)
    if not versions or versions[-1] > MAX_GLIBC:
        fail(f"the FMU binary needs glibc {versions[-1] if versions else '?'}, newer than {MAX_GLIBC}")
    needed = subprocess.run(["readelf", "-d", str(lib)], check=True, capture_output=True, text=True).stdout
    libs = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", needed)
    if any("python" in n for n in libs):
        fail(f"the FMU binary links libpython: {libs}")
    print(f"FMU binary ok: glibc <= {'.'.join(map(str, versions[-1]))}, links {libs}")

    subprocess.run(["quadhinf", "reproduce", "--axis", "pitch", "--out", str(out / "reproduce")], check=True)
    written = {p.name for p in (out / "reproduce").iterdir()}
    if "results.json" not in written or not any(n.endswith(".html") for n in written):
        fail(f"quadhinf reproduce wrote {sorted(written)}: no results.json or HTML report")
    print(f"reproduce ok: {len(written)} files")

    import fmpy
    import numpy as np
    from quadhinf import fmu, paper, runtime
    from quadhinf.design import discretize

    K = discretize(paper.reduced_controller("pitch"), 1e-3, method="tustin")
    path = fmu.export_controller(K, out / "controller.fmu")
    # 1 ms steps and a shortened last one (0.5 ms), as importers make to hit the stop time
    sig = np.array([(0.0, 0.01, 0.0), (0.0105, 0.01, 0.0)],
                   dtype=[("time", float), ("reference", float), ("measurement", float)])
    res = fmpy.simulate_fmu(str(path), stop_time=0.0105, input=sig)
    ctrl = runtime.Controller(K)
    want = np.array([ctrl.step(0.01, 0.0) for _ in range(11)])
    want = np.append(want, want[-1])  # held between the ticks at 10 and 11 ms
    if res["time"].size != 12 or not np.allclose(res["command"], want, rtol=0, atol=1e-12):
        fail(f"FMU simulation gave {res['command']}, the runtime {want}")
    loop = fmu.cosimulate(path, fmu.export_plant(paper.nominal_model("pitch"), out / "plant.fmu"), horizon=0.5)
    if not 0.5 < loop["y"][-1] < 1.5:
        fail(f"closed-loop co-simulation ends at y = {loop['y'][-1]}, not near the unit reference")
    print(f"FMU simulation ok: closed loop at {loop['y'][-1]:.4f} rad after 0.5 s")


if __name__ == "__main__":
    what, *args = sys.argv[1:]
    if what == "wheel":
        check_wheel(Path(args[0]), Path(args[1]))
    elif what == "sdist":
        check_sdist(Path(args[0]))
    elif what == "installed":
        check_installed(Path(args[0]))
    else:
        fail(f"unknown check {what!r}")
