"""Generators: rt tables from the DBC and the design, C headers and sources."""

from __future__ import annotations

from pathlib import Path


def write_or_check(out: Path, data: bytes, check: bool) -> int:
    """Write a generated file, or with ``check`` only compare it: 0 up to date / written, 1 stale."""
    if check:
        ok = out.exists() and out.read_bytes() == data
        print(f"{out}: {'up to date' if ok else 'STALE'}")
        return 0 if ok else 1
    out.write_bytes(data)
    print(f"wrote {out}")
    return 0
