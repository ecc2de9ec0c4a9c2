"""The one writer of run folders (``--out``): atomic files and a ``summary.json`` that tells the truth.

Usage (the command line's pattern)::

    run = RunFolder(args.out)                 # checks the path only; creates nothing yet
    ...                                       # checks and the run itself: a failure here leaves nothing
    with run:
        run.write_with("trace.csv", trace.write_csv)          # fn(tmp_path) writes the file
        run.write_with("plot.png", lambda p: plot(trace, p))  # keeps the suffix: savefig finds png
        run.write_text("design.json", text)
        run.write_bytes("frames.blf", data)
        run.finish(summary)                   # summary.json LAST, with "complete": true

Rules it keeps:

* Nothing is created until the first write, so a run that fails its checks leaves nothing new.
* Each file is written under a temporary name in the folder (``.tmp-<pid>-<n>.<name>``) and moved
  into place with ``os.replace``: a reader sees the old file or the new one, never half of one.
* The first write replaces an older ``summary.json`` by one saying ``"complete": false`` (reason: the
  run is in progress), so that even a killed run never leaves an old "complete" summary next to new
  files. :meth:`RunFolder.finish` writes ``summary.json`` last, with ``"complete": true``.
* An exception or KeyboardInterrupt inside the ``with`` block after something was written ends with a
  ``summary.json`` saying ``"complete": false`` and ``"incomplete_reason"`` (one line), the temporary
  files removed, and the exception re-raised.
* An ``OSError`` on any write becomes an :class:`InputError` naming the file and the reason, e.g.
  ``cannot write out/x/plot.png: No space left on device``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from rt.errors import InputError

SUMMARY = "summary.json"


def _json_default(obj):
    """numpy scalars and arrays in a summary (``.item()`` / ``.tolist()``)."""
    for attr in ("tolist", "item"):
        f = getattr(obj, attr, None)
        if callable(f):
            return f()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def summary_text(summary: dict) -> str:
    """The text of ``summary.json``: sorted keys, indent 2, newline at the end."""
    return json.dumps(summary, indent=2, sort_keys=True, default=_json_default) + "\n"


def _one_line(exc: BaseException) -> str:
    """The reason of a failed run in one line: an InputError's message, else type and first line."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (KeyboardInterrupt)"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, InputError):
        return text or "bad input"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class RunFolder:
    """An output folder written file by file, finished by ``summary.json``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``--out`` folder. It may exist (a folder: its files are replaced one by one) or not (it is
        created with its parents at the first write).

    Raises
    ------
    InputError
        ``path`` is empty, or exists and is not a folder.

    Attributes
    ----------
    path : Path
        The folder.
    written : list of str
        Names written so far by this run, in order (``summary.json`` not included).
    complete : bool
        True once :meth:`finish` has written ``summary.json``.
    """

    def __init__(self, path):
        text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else None
        if text is None or not str(text).strip():
            raise InputError("output folder: empty path (give --out FOLDER)")
        self.path = Path(text)
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"output folder {self.path} exists and is not a folder")
        self.written: list[str] = []
        self.complete = False
        self._started = False
        self._tmp: set[Path] = set()
        self._n = 0

    # ------------------------------------------------------------------------------------- writing

    def write_text(self, name: str, text: str) -> Path:
        """Write ``name`` with ``text`` (UTF-8); returns the final path."""
        data = text.encode("utf-8")
        return self.write_with(name, lambda p: Path(p).write_bytes(data))

    def write_bytes(self, name: str, data: bytes) -> Path:
        """Write ``name`` with ``data``; returns the final path."""
        return self.write_with(name, lambda p: Path(p).write_bytes(data))

    def write_with(self, name: str, fn) -> Path:
        """Write ``name`` by calling ``fn(tmp_path)``, then move it into place; returns the final path.

        ``fn`` gets a ``Path`` in the folder with the same suffix as ``name`` (``.tmp-<pid>-<n>.name``),
        e.g. ``trace.write_csv`` or ``lambda p: fig.savefig(p)``. If ``fn`` raises, the temporary
        file is removed and the exception propagates (an OSError as an InputError).
        """
        self._check_name(name)
        if name == SUMMARY:
            raise ValueError("summary.json is written by RunFolder.finish only")
        self._start()
        self._put(name, fn)
        if name not in self.written:
            self.written.append(name)
        return self.path / name

    def finish(self, summary: dict) -> Path:
        """Write ``summary.json`` LAST: ``summary`` plus ``"complete": true``; returns its path."""
        if not isinstance(summary, dict):
            raise TypeError("summary must be a dict")
        if "complete" in summary or "incomplete_reason" in summary:
            raise ValueError("'complete' and 'incomplete_reason' are set by RunFolder, not by the caller")
        self._start()
        text = summary_text({**summary, "complete": True})
        self._put(SUMMARY, lambda p: Path(p).write_text(text, encoding="utf-8"))
        self.complete = True
        return self.path / SUMMARY

    # ------------------------------------------------------------------------- context management

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is not None and self._started and not self.complete:
            self._mark_incomplete(_one_line(exc))
        self._remove_tmp()
        return False  # re-raise

    # ---------------------------------------------------------------------------------- internals

    @staticmethod
    def _check_name(name: str) -> None:
        if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or os.sep in name:
            raise ValueError(f"a run-folder file name is a plain name, not {name!r}")

    def _start(self) -> None:
        """First write: create the folder and mark any older summary as not (yet) complete."""
        if self._started:
            return
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create output folder {self.path}: {exc.strerror or exc}") from None
        if not self.path.is_dir():
            raise InputError(f"output folder {self.path} exists and is not a folder")
        self._started = True
        text = summary_text({"complete": False, "incomplete_reason": "run in progress (or killed)"})
        self._put(SUMMARY, lambda p: Path(p).write_text(text, encoding="utf-8"))

    def _put(self, name: str, fn) -> None:
        self._n += 1
        tmp = self.path / f".tmp-{os.getpid()}-{self._n}.{name}"
        self._tmp.add(tmp)
        try:
            fn(tmp)
            os.replace(tmp, self.path / name)
            self._tmp.discard(tmp)
        except OSError as exc:
            raise InputError(f"cannot write {self.path / name}: {exc.strerror or exc}") from None
        finally:
            if tmp in self._tmp:
                self._unlink(tmp)

    def _mark_incomplete(self, reason: str) -> None:
        text = summary_text({"complete": False, "incomplete_reason": reason, "files": list(self.written)})
        try:
            self._put(SUMMARY, lambda p: Path(p).write_text(text, encoding="utf-8"))
        except InputError:
            pass  # the folder cannot take even that; the original error is what the user sees

    def _remove_tmp(self) -> None:
        for tmp in list(self._tmp):
            self._unlink(tmp)

    def _unlink(self, tmp: Path) -> None:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            return  # leave it in the set: nothing more to do about it here
        self._tmp.discard(tmp)
