"""The FMU's shared library checked before it is loaded: a truncated or altered ``.so`` mapped by the dynamic loader
kills the process with SIGBUS on first touch, so it must be refused while it is still just bytes on disk."""

from __future__ import annotations

import hashlib
import pathlib
import struct

#: Manifest in the FMU of each binary's size and SHA-256 (written by ``write_fmu``).
MANIFEST = "resources/binaries.sha256"


def manifest_line(member: str, data: bytes) -> str:
    """``<sha256> <size> <member>``: one binary of the archive."""
    return f"{hashlib.sha256(data).hexdigest()} {len(data)} {member}\n"


def _elf_problem(data: bytes) -> str | None:
    """Why ``data`` is not a complete ELF file (header, program headers and every segment and section table
    inside the file), or None."""
    if len(data) < 64 or data[:4] != b"\x7fELF":
        return "it is not an ELF file"
    cls, endian = data[4], data[5]
    if cls not in (1, 2) or endian not in (1, 2):
        return "its ELF header is corrupt"
    e = "<" if endian == 1 else ">"
    if cls == 2:
        phoff, shoff = struct.unpack_from(e + "QQ", data, 0x20)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(e + "HHHH", data, 0x36)
    else:
        phoff, shoff = struct.unpack_from(e + "II", data, 0x1C)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(e + "HHHH", data, 0x2A)
    size = len(data)
    if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
        return f"its header tables lie beyond its {size} bytes (truncated)"
    for i in range(phnum):
        off = phoff + i * phentsize
        if cls == 2:
            p_offset, _, _, p_filesz = struct.unpack_from(e + "QQQQ", data, off + 8)
        else:
            p_offset, _, _, p_filesz = struct.unpack_from(e + "IIII", data, off + 4)
        if p_offset + p_filesz > size:
            return f"segment {i} ends at byte {p_offset + p_filesz}, beyond its {size} bytes (truncated)"
    return None


def check_library(unzipped: pathlib.Path, model_identifier: str, role: str) -> None:
    """Raise a ValueError naming ``role`` unless the extracted FMU at ``unzipped`` has a complete library for this
    platform, matching the size and SHA-256 its manifest records (when it has one, as quadhinf FMUs do)."""
    from quadhinf import _core

    platform, suffix = _core.fmu_platform()
    member = f"binaries/{platform}/{model_identifier}{suffix}"
    lib = unzipped / member
    if not lib.is_file():
        raise ValueError(f"{role}_fmu has no library {member} for this platform")
    data = lib.read_bytes()
    manifest = unzipped / MANIFEST
    if manifest.is_file():
        for line in manifest.read_text(errors="replace").splitlines():
            parts = line.split(maxsplit=2)
            if len(parts) == 3 and parts[2] == member:
                digest, size = parts[0], parts[1]
                if str(len(data)) != size or hashlib.sha256(data).hexdigest() != digest:
                    raise ValueError(f"{role}_fmu's library {member} is damaged: {len(data)} bytes whose SHA-256 "
                                     f"does not match the {size} bytes the FMU was written with")
    if suffix == ".so":
        problem = _elf_problem(data)
        if problem:
            raise ValueError(f"{role}_fmu's library {member} cannot be loaded: {problem}")
