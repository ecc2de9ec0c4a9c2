"""``activebelt codegen [--design FILE] --out DIR``: C tables, reference C step, CAN C codec and the
Python table module for rt, from one design (and the DBC).

Without ``--design`` the design is made now for the ncap56 pulse (``sim.design.design_file``).
The files written are listed on stdout; the same design always gives the same bytes.
"""

from __future__ import annotations

from pathlib import Path

PY_MODULE = "design_tables.py"  # copy to rt/_generated/ (or run python -m sim.codegen.py_tables)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("codegen", help="C and Python coefficient tables from a design")
    p.add_argument("--design", default=None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=run)


def generate(design: dict, source: str, out: Path) -> list[Path]:
    """Write every generated file for ``design`` into ``out``; returns the paths in write order.

    Parameters
    ----------
    design : dict
        A checked design (``sim.codegen.py_tables.get_design``).
    source : str
        Where the design came from, recorded in the Python table module.
    out : Path
        Output folder, created if needed.
    """
    from rt.errors import InputError
    from sim.codegen import c_tables, py_tables

    files = c_tables.render_all(design)
    files[PY_MODULE] = py_tables.render(design, source)
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name in sorted(files):
            p = out / name
            p.write_bytes(files[name].encode("utf-8"))
            paths.append(p)
    except OSError as exc:
        raise InputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return paths


def run(args) -> int:
    """Generate from ``args.design`` (path or None: designed now) into ``args.out``; list the files."""
    from sim.codegen.py_tables import get_design

    design, source = get_design(args.design)
    for p in generate(design, source, Path(args.out)):
        print(p)
    return 0
