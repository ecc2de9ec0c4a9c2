"""The store of a campaign folder: one JSON record per finished case, written as the case completes.

Layout of ``--out DIR``::

    DIR/cases/<key>.json    the record of a finished case (ok or failed), atomic (temp file + rename)
    DIR/runs/<key>/         the case's ordinary run folder (summary.json, trace.csv, plot.png)

Only the client process writes records, one file each, so an interruption at any moment leaves every
record whole: a case is either stored or missing, and a rerun runs the missing ones. A record that
cannot be read (a disk error) counts as missing.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from rt.errors import InputError


class Store:
    """The records and run folders under ``out_dir``."""

    def __init__(self, out_dir: str | os.PathLike):
        self.root = Path(out_dir).resolve()
        self.cases_dir = self.root / "cases"
        self.runs_dir = self.root / "runs"

    def check_writable(self) -> None:
        """Create the folders and write a probe file; InputError (one line) if the folder is unusable."""
        try:
            for d in (self.root, self.cases_dir, self.runs_dir):
                d.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=self.cases_dir, prefix=".probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            where = exc.filename or self.root
            raise InputError(f"cannot write the campaign folder {where}: {exc.strerror or exc}") from None

    def run_dir(self, key: str) -> str:
        return str(self.runs_dir / key)

    def get(self, key: str) -> dict | None:
        """The record of case ``key``, or None if it is not stored."""
        try:
            return json.loads((self.cases_dir / f"{key}.json").read_text())
        except (OSError, ValueError):
            return None

    def put(self, record: dict) -> None:
        """Store ``record`` (it has ``key``) atomically."""
        write_atomic(self.cases_dir / f"{record['key']}.json", json.dumps(record, sort_keys=True, indent=1))


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".tmp-{path.name}-")
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide the files from the other users of a shared folder
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
