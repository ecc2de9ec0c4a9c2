"""Errors that the command line turns into one-line messages and a non-zero exit."""


class InputError(ValueError):
    """Bad user input: a file, an option or a spec. The message is one line naming the problem."""
