"""Reading a design file's JSON object (light: no plant or control imports).

The reader is ``rt.config.read_design_json`` (the firmware core's own, through ``rt.files``); this
module only gives it the name the sim side has used, so a design file is read one way everywhere.
"""

from __future__ import annotations

from rt.config import read_design_json


def read_design_file(path) -> dict:
    """The JSON object of a design file (not yet validated).

    Raises
    ------
    InputError
        (``rt.config.DesignError``, a subclass) one line naming the file and the problem: cannot be
        read, not a regular file, too large, not UTF-8, not JSON, nested too deep, not an object.
    """
    return read_design_json(path)
