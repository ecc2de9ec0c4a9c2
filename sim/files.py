"""Output folders created up front (the ``design`` command's pattern).

Input files are read by ``rt.files`` (one reader: regular files only, size caps, UTF-8, JSON depth);
the files of a run are written by ``sim.run_folder.RunFolder`` (nothing created before the first
write, atomic files, ``summary.json`` last). This helper remains for a command that must know the
folder is writable before a slow computation.
"""

from __future__ import annotations

from pathlib import Path

from sim.errors import InputError


def output_folder(path: str | Path) -> Path:
    """Create ``path`` (and parents) if needed; raises InputError naming the folder and the reason."""
    if not str(path).strip():
        raise InputError("output folder: empty path (give --out FOLDER)")
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {path}: {exc.strerror or exc}") from None
    if not out.is_dir():
        raise InputError(f"output folder {path} is not a folder")
    return out
