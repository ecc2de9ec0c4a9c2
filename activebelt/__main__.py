"""The ``activebelt`` command line: a thin layer over pure functions of sim, rt and hil.

Every bad input ends in one line ``activebelt: error: ...`` on stderr and exit status 2, never a
traceback; an interrupt ends in one line and exit status 130.
"""

from __future__ import annotations

import argparse
import sys

from activebelt.subparsers import COMMANDS
from rt.errors import InputError

EXIT_INPUT = 2  # as argparse exits on a bad option
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports it


class _Parser(argparse.ArgumentParser):
    """argparse with its refusals in the command's one form: ``activebelt: error: ...`` and exit 2
    (argparse's own prints the usage first and names the subcommand: ``activebelt campaign: error``).
    The subcommands' parsers are of this class too (``add_subparsers`` makes them so)."""

    def error(self, message: str):
        _error(f"{message} (activebelt {self.prog.removeprefix('activebelt').strip() or ''} --help "
               f"lists the options)".replace("activebelt  --help", "activebelt --help"))
        raise SystemExit(EXIT_INPUT)


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand of ``activebelt.subparsers.COMMANDS``."""
    ap = _Parser(prog="activebelt", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return ap


def _os_message(exc: OSError) -> str:
    """``FILE: reason`` (``FILE -> FILE2: reason`` for a rename), or the reason alone."""
    reason = exc.strerror or str(exc)
    if exc.filename is None:
        return reason
    names = str(exc.filename) + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
    return f"{names}: {reason}"


def _error(message: str) -> int:
    one_line = " ".join(message.split("\n")).strip() or "failed"
    print(f"activebelt: error: {one_line}", file=sys.stderr)
    return EXIT_INPUT


def main(argv: list[str] | None = None) -> int:
    """Run ``activebelt`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:  # rt.config.DesignError is one
        return _error(str(exc))
    except OSError as exc:
        return _error(_os_message(exc))
    except KeyboardInterrupt:
        print("activebelt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
