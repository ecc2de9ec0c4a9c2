"""Output folders of the command line: created up front, with a one-line error when that fails."""

from __future__ import annotations

from pathlib import Path

from sim.errors import InputError


def output_folder(path: str | Path) -> Path:
    """Create ``path`` (and parents) if needed; raises InputError naming the folder and the reason."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {path}: {exc.strerror or exc}") from None
    if not out.is_dir():
        raise InputError(f"output folder {path} is not a folder")
    return out
