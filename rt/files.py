"""The one reader of input files: pulse CSV and ISO-MME, belt-force CSV, design JSON, TOML.

Every input file goes through :func:`read_bytes`, which refuses at once (never reads, never waits)
what is not a regular file: a FIFO, a device such as ``/dev/zero``, a directory, a socket. The file
is opened with ``O_NONBLOCK`` and checked with ``fstat`` on the open descriptor, so opening a FIFO
cannot block and the check applies to the very file that is read. Each kind has a size cap
(:data:`MAX_CSV_BYTES` ...), generous for real data and far below what would exhaust memory.

Text is UTF-8, with or without a byte-order mark (:func:`read_text`); anything else is refused with a
hint from the magic bytes ("not UTF-8 text (gzip-compressed?)") or the position of the first bad
byte. ISO-MME channel files may also be ISO-8859-1, which their standard (ISO/TS 13499) allows
(``latin1=True``). JSON is depth-limited (:func:`read_json`) so that a pathological file gives an
error, not a ``RecursionError``, and a key repeated in one object is refused (JSON itself would
silently keep the last one).

Every problem raises :class:`rt.errors.InputError` with one line naming ``what`` and the path, e.g.
``design file out/d.json: is a FIFO (named pipe), not a regular file`` or ``cannot read design file
out/d.json: No such file or directory``. Standard library only: the firmware core reads design files
through this module.
"""

from __future__ import annotations

import json
import os
import re
import stat
import tomllib

from rt.errors import InputError

MiB = 2**20
#: caps per kind (bytes): a 2 s pulse at 1 MHz in CSV is ~50 MiB; a design file is ~0.1 MiB
MAX_CSV_BYTES = 64 * MiB
MAX_MME_BYTES = 64 * MiB
MAX_JSON_BYTES = 16 * MiB
MAX_TOML_BYTES = 4 * MiB
#: deepest JSON nesting accepted (a design file nests 4 levels)
MAX_JSON_DEPTH = 64

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)

# leading bytes of formats that are not text, for the hint in the error message
_MAGIC = (
    (b"\x1f\x8b", "gzip-compressed"),
    (b"PK\x03\x04", "a zip archive"),
    (b"BZh", "bzip2-compressed"),
    (b"\xfd7zXZ\x00", "xz-compressed"),
    (b"\x28\xb5\x2f\xfd", "zstd-compressed"),
    (b"\xff\xfe", "UTF-16"),
    (b"\xfe\xff", "UTF-16"),
    (b"\x89PNG", "a PNG image"),
    (b"%PDF", "a PDF"),
)


def _where(what: str, path) -> str:
    return f"{what} {os.fspath(path)}"


def read_bytes(path, what: str, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str
        What the file is, for the message ("pulse file", "design file").
    max_bytes : int
        Size cap (bytes).

    Raises
    ------
    InputError
        Not found or unreadable (with the system's reason), not a regular file, larger than the cap.
    """
    where = _where(what, path)
    if os.fspath(path) == "":
        raise InputError(f"{what}: empty file name")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
                     | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise InputError(f"cannot read {where}: {exc.strerror or exc}") from None
    except ValueError:  # a NUL character in the name
        raise InputError(f"{what} {os.fspath(path)!r}: not a valid file name") from None
    try:
        st = os.fstat(fd)
        for test, kind in _KINDS:
            if test(st.st_mode):
                raise InputError(f"{where}: is {kind}, not a regular file")
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{where}: not a regular file")
        if st.st_size > max_bytes:
            raise InputError(f"{where}: {st.st_size} bytes, larger than the {_size(max_bytes)} allowed")
        with os.fdopen(fd, "rb", closefd=True) as f:
            fd = -1
            data = f.read(max_bytes + 1)  # +1: a file that grew past the cap while we read it
    except OSError as exc:
        raise InputError(f"cannot read {where}: {exc.strerror or exc}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > max_bytes:
        raise InputError(f"{where}: larger than the {_size(max_bytes)} allowed")
    return data


def _size(n: int) -> str:
    return f"{n // MiB} MiB" if n % MiB == 0 else f"{n} bytes"


def decode_text(data: bytes, where: str, *, latin1: bool = False) -> str:
    """``data`` as text: UTF-8 with or without BOM; ISO-8859-1 as well if ``latin1``.

    A NUL byte is refused in either case (no text format here has one; a binary file does).
    """
    for magic, name in _MAGIC:
        if data.startswith(magic):
            raise InputError(f"{where}: not UTF-8 text ({name}?)")
    nul = data.find(b"\x00")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise InputError(f"{where}: not text (NUL byte at line {line}; a binary file?)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if latin1:
            return data.decode("iso-8859-1")  # decodes any byte; bad cells surface in the parser
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputError(f"{where}: not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}, "
                         f"column {col}; save it as UTF-8)") from None


def read_text(path, what: str, max_bytes: int, *, latin1: bool = False) -> str:
    """The text of a regular file: :func:`read_bytes` then :func:`decode_text` (BOM removed)."""
    return decode_text(read_bytes(path, what, max_bytes), _where(what, path), latin1=latin1)


class _RepeatedKey(Exception):
    """Raised inside the JSON parser (object_pairs_hook) and turned into an InputError."""


def _no_repeats(pairs: list) -> dict:
    d = {}
    for k, v in pairs:
        if k in d:
            raise _RepeatedKey(k)
        d[k] = v
    return d


def json_depth_ok(text: str, max_depth: int) -> bool:
    """True if the brackets of ``text`` nest at most ``max_depth`` deep (strings are skipped).

    Without recursion and at C speed: keep only the brackets outside strings, then remove adjacent
    open-close pairs; each pass lowers the deepest nesting by one. What is left when no pair is
    adjacent (unbalanced input) still counts, because the parser would descend into it.
    """
    s = re.sub(r'"[^"\\]*(?:\\.[^"\\]*)*"', "", text)
    s = "".join(re.findall(r"[\[\]{}]", s)).translate(str.maketrans("[{]}", "(())"))
    passes = 0
    while "()" in s:
        passes += 1
        if passes > max_depth:
            return False
        s = s.replace("()", "")
    return passes + s.count("(") <= max_depth


def loads_json(text: str, where: str, *, max_depth: int = MAX_JSON_DEPTH):
    """Parse JSON text; InputError (one line) for bad syntax, deep nesting or a repeated key."""
    if not json_depth_ok(text, max_depth):
        raise InputError(f"{where}: JSON nested deeper than {max_depth} levels")
    try:
        return json.loads(text, object_pairs_hook=_no_repeats)
    except json.JSONDecodeError as exc:
        raise InputError(f"{where} is not JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    except _RepeatedKey as exc:
        raise InputError(f"{where}: key {exc.args[0]!r} is repeated in one JSON object") from None
    except (ValueError, RecursionError) as exc:  # e.g. an integer literal longer than Python allows
        reason = (str(exc).splitlines() or [type(exc).__name__])[0].split(":")[0][:100]
        raise InputError(f"{where}: not usable JSON ({reason})") from None


def read_json(path, what: str, max_bytes: int = MAX_JSON_BYTES, *, max_depth: int = MAX_JSON_DEPTH):
    """The parsed JSON value of a UTF-8 file (see :func:`loads_json`)."""
    return loads_json(read_text(path, what, max_bytes), _where(what, path), max_depth=max_depth)


def read_toml(path, what: str, max_bytes: int = MAX_TOML_BYTES) -> dict:
    """The parsed table of a UTF-8 TOML file; InputError (one line) for bad syntax."""
    where = _where(what, path)
    text = read_text(path, what, max_bytes)
    if not json_depth_ok(text, MAX_JSON_DEPTH):  # TOML arrays and inline tables nest like JSON
        raise InputError(f"{where}: nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where} is not TOML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise InputError(f"{where}: nested too deeply") from None
