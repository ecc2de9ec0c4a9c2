"""Errors that the command line turns into one-line messages and a non-zero exit.

:class:`InputError` is ``rt.errors.InputError`` (one class for ``rt`` and ``sim``), so
``rt.config.DesignError`` is caught with it too.
"""

from rt.errors import InputError

__all__ = ["InputError"]
