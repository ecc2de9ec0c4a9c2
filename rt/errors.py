"""The one error type for bad input: every file, option or spec a user can get wrong.

``rt`` defines it (standard library only) because the firmware core reads design files too; ``sim``,
``hil`` and ``activebelt`` raise this same class, and ``rt.config.DesignError`` is a subclass, so a front
end that catches :class:`InputError` catches every bad input and prints its one-line message.
"""


class InputError(ValueError):
    """Bad user input: a file, an option or a spec. The message is one line naming the problem."""
