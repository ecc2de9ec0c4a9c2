"""The ``activebelt`` command: one module per subcommand (``activebelt.subparsers``) over sim, rt and hil.

The library's front door is ``activebelt.api`` (a run as a ``RunSpec``; ``simulate``, ``sil`` and
``write_run_folder``, exported here). ``activebelt.__main__.main`` builds the parser and turns every
bad input into one line ``activebelt: error: ...`` and exit status 2; ``activebelt.reporting``
writes the files of a run.
Nothing in ``rt``, ``sim`` or ``hil`` imports this package (tests/test_import_graph.py).
"""

from activebelt.api import RunResult, RunSpec, run_spec, sil, simulate, write_run_folder

__all__ = ["RunSpec", "RunResult", "run_spec", "simulate", "sil", "write_run_folder"]
