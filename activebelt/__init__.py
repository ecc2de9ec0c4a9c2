"""The ``activebelt`` command: one module per subcommand (``activebelt.subparsers``) over sim, rt and hil.

``activebelt.__main__.main`` builds the parser and turns every bad input into one line
``activebelt: error: ...`` and exit status 2; ``activebelt.reporting`` writes the files of a run.
Nothing in ``rt``, ``sim`` or ``hil`` imports this package (tests/test_import_graph.py).
"""
