"""Output folders created up front (the ``design`` command's pattern), and the CSV time-series reader.

Input files are read by ``rt.files`` (one reader: regular files only, size caps, UTF-8, JSON depth);
the files of a run are written by ``sim.common.run_folder.RunFolder`` (nothing created before the first
write, atomic files, ``summary.json`` last). This helper remains for a command that must know the
folder is writable before a slow computation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rt.errors import InputError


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


def parse_number(cell: str, where: str, what: str) -> float:
    """``cell`` as a finite float; an InputError ``WHERE: WHAT 'cell' is not a number`` (or ``is not
    finite``) otherwise."""
    try:
        x = float(cell)
    except ValueError:
        raise InputError(f"{where}: {what} {cell.strip()[:40]!r} is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"{where}: {what} is not finite")
    return x


def read_series_csv(text: str, where: str, columns: tuple[str, ...]):
    """The columns ``columns`` of a CSV time series: a header naming each exactly once (exact names,
    any order; other columns are allowed and ignored), then one row per sample. Plain commas (no
    quoted commas); blank lines and lines starting with ``#`` are skipped. Every error names the file
    line (1 = first line).

    Returns
    -------
    (list of ndarray, list of int)
        One float array per column of ``columns``, and the file line of each row.
    """
    rows = [(i, ln) for i, ln in enumerate(text.splitlines(), 1)
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{where}: no header line")
    hline, header = rows[0]
    names = [c.strip().strip('"').strip() for c in header.split(",")]
    for col in columns:
        if names.count(col) != 1:
            raise InputError(f"{where} line {hline}: header needs exactly one column {col!r} of "
                             f"{','.join(columns)} (found {', '.join(repr(n) for n in names)[:120]})")
    idx = [names.index(c) for c in columns]
    values: list[list[float]] = [[] for _ in columns]
    lines = []
    for i, ln in rows[1:]:
        cells = ln.split(",")
        if len(cells) != len(names):
            raise InputError(f"{where} line {i}: {len(cells)} columns, header has {len(names)}")
        for out, j, col in zip(values, idx, columns, strict=True):
            out.append(parse_number(cells[j], f"{where} line {i}", col))
        lines.append(i)
    return [np.array(v) for v in values], lines
