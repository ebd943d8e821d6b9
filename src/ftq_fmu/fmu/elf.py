"""The run-time search paths (``DT_RPATH``, ``DT_RUNPATH``) of the ELF libraries an FMU carries.

A CPython built with a shared library (pyenv, a distribution's build) gives ``libpython`` and its
extension modules a ``RUNPATH`` of its install prefix, e.g. ``/root/.pyenv/versions/3.11.7/lib``:
on the user's machine the dynamic loader would search that folder of the build machine first.
``relocate(data, path)`` rewrites such an absolute path, in place and at the same size, to one
relative to the library (``$ORIGIN...``), so the carried copy finds only what the FMU carries;
``search_paths(data)`` reads them (for the tests).  Only 64-bit little-endian ELF (x86_64 Linux,
the platform of the FMUs' Linux binaries) is read; anything else is returned unchanged.
"""

from __future__ import annotations

import struct

DT_NULL, DT_STRTAB, DT_RPATH, DT_RUNPATH = 0, 5, 15, 29
PT_LOAD, PT_DYNAMIC = 1, 2


def _dynamic(data: bytes):
    """(file offset of each (tag, value) entry of the dynamic section, the string table's file
    offset), or None for a file that is not a 64-bit little-endian ELF with one."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return None
    (phoff,) = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    loads, dynamic = [], None
    for i in range(phnum):
        p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = struct.unpack_from("<IIQQQQQQ", data, phoff + i * phentsize)
        if p_type == PT_LOAD:
            loads.append((p_vaddr, p_offset, p_filesz))
        elif p_type == PT_DYNAMIC:
            dynamic = (p_offset, p_filesz)
    if dynamic is None:
        return None
    entries, strtab = [], None
    for at in range(dynamic[0], dynamic[0] + dynamic[1], 16):
        tag, value = struct.unpack_from("<qQ", data, at)
        if tag == DT_NULL:
            break
        entries.append((at, tag, value))
        if tag == DT_STRTAB:
            strtab = next((off + value - vaddr for vaddr, off, size in loads if vaddr <= value < vaddr + size), None)
    return entries, strtab


def search_paths(data: bytes) -> list[str]:
    """The ``DT_RPATH`` and ``DT_RUNPATH`` strings of an ELF library (empty: none, or not ELF)."""
    found = _dynamic(data)
    if found is None or found[1] is None:
        return []
    entries, strtab = found
    out = []
    for _, tag, value in entries:
        if tag in (DT_RPATH, DT_RUNPATH):
            start = strtab + value
            out.append(data[start : data.index(b"\0", start)].decode("utf-8", "replace"))
    return out


def relocate(data: bytes, origin_path: str, label: str = "") -> bytes:
    """``data`` with every absolute entry of its ``DT_RPATH``/``DT_RUNPATH`` replaced by
    ``origin_path`` (e.g. ``$ORIGIN/../..``: where the library's own folder puts the carried
    ``lib/``), in place, padded with NUL bytes; entries already relative to ``$ORIGIN`` stay."""
    found = _dynamic(data)
    if found is None or found[1] is None:
        return data
    entries, strtab = found
    out = bytearray(data)
    for _, tag, value in entries:
        if tag not in (DT_RPATH, DT_RUNPATH):
            continue
        start = strtab + value
        end = data.index(b"\0", start)
        old = data[start:end].decode("utf-8", "replace")
        if all(p.startswith("$ORIGIN") for p in old.split(":") if p):
            continue
        new = origin_path.encode()
        if len(new) > end - start:
            raise ValueError(f"{label or 'library'}: run-time path {old!r} is shorter than {origin_path!r}")
        out[start:end] = new + b"\0" * (end - start - len(new))
    return bytes(out)
