"""Plant parameters: read the TOML data file and flatten it into the vector the generated code takes.

The generated equations of motion are symbolic in every parameter, so editing the TOML file never
needs a regeneration; only the *names* (the layout of the vector) are baked into the generated code,
and the code checks them at load time.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from rt.errors import InputError
from rt.files import read_toml

# unit suffixes of the flattened names (see PlantParams.replace)
_POSITIVE = {"kg", "m"}
_NON_NEGATIVE = {"kgm2", "npm", "nspm", "nmprad", "nmsprad", "n", "beta", "s"}

DEFAULT_PARAMS = "hybrid3_50th.toml"
_SECTIONS = ("gravity", "bodies", "points", "joints", "contacts", "belt", "retractor", "interior")


@dataclass(frozen=True)
class PlantParams:
    """The flattened plant parameters.

    Attributes
    ----------
    names : tuple of str
        Scalar names; a 2-vector ``foo_m`` becomes ``foo_m_x`` and ``foo_m_z``.
    values : tuple of float
        Values in SI units (angles in the file in degrees are converted to radians here and the
        name's ``_deg`` becomes ``_rad``).
    raw : dict
        The parsed file (for reports).
    source : str
        Where the file came from.
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    raw: dict
    source: str

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))

    def replace(self, **changes: float) -> PlantParams:
        """A copy with some scalar values changed (for tests and sensitivity studies).

        A value is checked by the unit its name ends in: masses and lengths > 0; inertias (point
        masses have none), stiffnesses, dampings, forces, times and the friction coefficient >= 0;
        coordinates (``_x``, ``_z``), angles (``_rad``) and gravity only finite.
        """
        d = self.as_dict()
        for k, v in changes.items():
            if k not in d:
                raise InputError(f"unknown plant parameter '{k}'")
            v = float(v)
            unit = k.rsplit("_", 1)[-1]
            if not math.isfinite(v):
                raise InputError(f"plant parameter {k} must be finite, got {v!r}")
            if unit in _POSITIVE and not v > 0:
                raise InputError(f"plant parameter {k} must be > 0, got {v!r}")
            if unit in _NON_NEGATIVE and not v >= 0:
                raise InputError(f"plant parameter {k} must be >= 0, got {v!r}")
            d[k] = v
        return PlantParams(self.names, tuple(d[n] for n in self.names), self.raw, self.source + " (modified)")

    @property
    def sha256(self) -> str:
        """Hash of names and values: identifies the plant in design files."""
        blob = json.dumps([list(self.names), [repr(v) for v in self.values]], separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()


def _flatten(prefix: str, entry: dict, out: list[tuple[str, float]], where: str) -> None:
    if not isinstance(entry, dict) or "value" not in entry or "unit" not in entry or "source" not in entry:
        raise InputError(f"{where}: parameter '{prefix}' needs value, unit and source")
    value = entry["value"]
    name = prefix
    scale = 1.0
    if name.endswith("_deg"):
        name, scale = name[:-4] + "_rad", math.pi / 180.0
    if isinstance(value, list):
        if len(value) != 2:
            raise InputError(f"{where}: parameter '{prefix}' must be a number or an [x, z] pair")
        comps = [(name + "_x", value[0]), (name + "_z", value[1])]
    else:
        comps = [(name, value)]
    for n, v in comps:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise InputError(f"{where}: parameter '{prefix}' is not a finite number")
        out.append((n, float(v) * scale))


def load_params(path: str | Path | None = None) -> PlantParams:
    """Load and flatten a plant parameter file.

    Parameters
    ----------
    path : str or Path, optional
        A TOML file; default the packaged Hybrid III 50th file.

    Raises
    ------
    InputError
        Unreadable file, wrong format, or a parameter without value, unit and source.
    """
    if path is None:
        where = f"sim/params/{DEFAULT_PARAMS}"
        try:
            raw = tomllib.loads(resources.files("sim.params").joinpath(DEFAULT_PARAMS).read_text())
        except tomllib.TOMLDecodeError as exc:  # the packaged file: a defect, said in one line
            raise InputError(f"{where}: not valid TOML ({exc})") from None
    else:
        where = str(path)
        raw = read_toml(path, "plant parameters")
    if raw.get("format") != "activebelt-plant" or raw.get("version") != 1:
        raise InputError(f"{where}: not an activebelt-plant version 1 file")
    flat: list[tuple[str, float]] = []
    for section in _SECTIONS:
        if section not in raw:
            raise InputError(f"{where}: missing section [{section}]")
        block = raw[section]
        if section in ("bodies", "contacts"):
            for sub, entries in block.items():
                for key, entry in entries.items():
                    if key == "body":  # structure, not a number: read by the derivation
                        continue
                    _flatten(f"{sub}_{key}", entry, flat, where)
        else:
            for key, entry in block.items():
                _flatten(key, entry, flat, where)
    names = tuple(n for n, _ in flat)
    if len(set(names)) != len(names):
        raise InputError(f"{where}: duplicate parameter names")
    return PlantParams(names, tuple(v for _, v in flat), raw, where)
