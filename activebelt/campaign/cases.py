"""Cases: each sample as the command line of one ordinary ``activebelt simulate`` run, and its key.

A case's key is a hash of its command line (without ``--out``), of the contents of the files it reads
(a ``--design`` file, an ``open-loop:FILE.csv`` force history) and of the code version, so a stored
result is reused only for the very same run of the very same code.

The code version is the package version and a hash of the source tree (every file the runs execute
or read: rt, sim, hil, activebelt, can_dbc); ``git describe`` is recorded beside it when the tree is a
git checkout, but it does not tell an edited tree from a clean one, so it is not part of the key.
The environment variable ``ACTIVEBELT_CODE_VERSION`` replaces the computed version (every client and
worker must then have the same value): for a tree that others edit while a campaign runs, when the
edits are known not to change the runs, and for the tests.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path

from activebelt.campaign.spec import DUMMY_BODIES, Spec, canonical_json
from sim.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
SOURCE_DIRS = ("rt", "sim", "hil", "activebelt", "can_dbc")
SOURCE_SUFFIXES = (".py", ".toml", ".c", ".h", ".dbc", ".in", ".sh")
VERSION_ENV = "ACTIVEBELT_CODE_VERSION"
KEY_CHARS = 20  # hex digits of a case key (80 bits)


@dataclass(frozen=True)
class Case:
    """One run: its place in the sample list, its factor values, simulate's argv (no --out), its key."""

    index: int
    factors: dict
    argv: tuple[str, ...]
    key: str

    def command(self, out_dir: str) -> str:
        """The shell command that reruns this case alone into ``out_dir``."""
        return shlex.join(["activebelt", *self.argv, "--out", out_dir])


@functools.cache
def source_hash() -> str:
    """SHA-256 over the relative paths and contents of the source tree's files (sorted)."""
    h = hashlib.sha256()
    for d in SOURCE_DIRS:
        for p in sorted((ROOT / d).rglob("*")):
            if p.suffix in SOURCE_SUFFIXES and p.is_file() and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(ROOT)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def code_version() -> str:
    """``<package version>+src.<first 12 hex digits of source_hash()>``, or ``$ACTIVEBELT_CODE_VERSION``."""
    from importlib.metadata import PackageNotFoundError, version

    pinned = os.environ.get(VERSION_ENV, "").strip()
    if pinned:
        return pinned
    try:
        v = version("activebelt")
    except PackageNotFoundError:
        v = "0+unknown"
    return f"{v}+src.{source_hash()[:12]}"


def git_describe() -> str | None:
    """``git describe --always --dirty`` of the checkout, or None (no git, not a checkout)."""
    if not (ROOT / ".git").exists():
        return None
    try:
        r = subprocess.run(
            ["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def simulate_options() -> set[str]:
    """The option strings ``activebelt simulate`` takes (from its own parser)."""
    import argparse

    from activebelt.subparsers import simulate

    ap = argparse.ArgumentParser(prog="activebelt")
    simulate.add_parser(ap.add_subparsers(dest="command"))
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction)).choices["simulate"]
    return {s for a in sub._actions for s in a.option_strings}


def _text(v) -> str:
    return f"{v:.10g}" if isinstance(v, float) else str(v)


def pulse_of(sample: dict) -> str:
    if "pulse" in sample:
        return sample["pulse"]
    return f"{sample['shape']}:dv_kph={_text(sample['dv_kph'])},duration_ms={_text(sample['duration_ms'])}"


def plant_changes(sample: dict, relative: dict[str, bool]) -> list[str]:
    """The ``--plant-param`` specs of a sample (``occupant_mass`` first, then the plant factors)."""
    out = []
    if "occupant_mass" in sample:
        out += [f"{b}_mass_kg=x{_text(sample['occupant_mass'])}" for b in DUMMY_BODIES]
    for name, v in sample.items():
        if name.startswith("plant."):
            out.append(f"{name[6:]}={'x' if relative[name] else ''}{_text(v)}")
    return out


def is_controlled(restraint: str) -> bool:
    return restraint.strip().lower() == "controlled"


def case_argv(sample: dict, spec: Spec, relative: dict[str, bool]) -> list[str]:
    """simulate's argv for one sample (everything but ``--out``)."""
    restraint = sample.get("restraint", "passive")
    argv = ["simulate", "--pulse", pulse_of(sample), "--restraint", restraint, "--model", spec.model]
    if "seed" in sample:
        argv += ["--seed", str(sample["seed"])]
    if spec.design is not None and is_controlled(restraint):
        argv += ["--design", spec.design]
    if "actuator" in sample:
        argv += ["--actuator", sample["actuator"]]
    for change in plant_changes(sample, relative):
        argv += ["--plant-param", change]
    return argv


@functools.cache
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_digest(path: str) -> str:
    """SHA-256 of a file's contents (cached per path, modification time and size)."""
    st = os.stat(path)
    return _file_digest(path, st.st_mtime_ns, st.st_size)


def inputs_of(argv: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``{path: sha256}`` of the files a command line reads besides the code (design, force history)."""
    files = []
    for opt, val in zip(argv, argv[1:], strict=False):
        if opt == "--design":
            files.append(val)
        elif opt == "--restraint" and val.startswith("open-loop:"):
            files.append(val.partition(":")[2])
    return {p: file_digest(p) for p in files if os.path.isfile(p)}


def case_key(argv, version: str) -> str:
    text = canonical_json({"argv": list(argv), "inputs": sorted(inputs_of(argv).values()), "code": version})
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_CHARS]


def make_cases(spec: Spec, samples: list[dict]) -> list[Case]:
    """The cases of ``samples`` in order (equal samples give equal keys: run once, listed twice)."""
    relative = {f.name: f.relative for f in spec.factors}
    version = code_version()
    out = []
    for i, s in enumerate(samples):
        argv = tuple(case_argv(s, spec, relative))
        out.append(Case(index=i, factors=s, argv=argv, key=case_key(argv, version)))
    return out


def check_cases(cases: list[Case], spec: Spec) -> None:
    """Refuse (InputError, one line) what ``simulate`` would refuse in every case, before any runs.

    Every distinct pulse and restraint is parsed as simulate parses it, every distinct set of plant
    changes is checked against the nominal parameters, and an actuator factor needs simulate's
    ``--actuator``.
    """
    from sim.model.params import load_params
    from sim.plant_variation import parse_plant_changes
    from sim.pulses import parse_pulse
    from sim.restraint import parse_restraint

    where = f"campaign file {spec.path}"
    if spec.factor("actuator") is not None and "--actuator" not in simulate_options():
        raise InputError(f"{where}: factor 'actuator': this activebelt's simulate has no --actuator")
    base = load_params()
    seen: set = set()
    for c in cases:
        a = c.argv
        pulse, restraint = a[a.index("--pulse") + 1], a[a.index("--restraint") + 1]
        changes = tuple(v for o, v in zip(a, a[1:], strict=False) if o == "--plant-param")
        for kind, item in (("pulse", pulse), ("restraint", restraint), ("plant", changes)):
            if (kind, item) in seen:
                continue
            seen.add((kind, item))
            try:
                if kind == "pulse":
                    parse_pulse(item)
                elif kind == "restraint":
                    parse_restraint(item)
                else:
                    parse_plant_changes(list(item), base)
            except InputError as exc:
                raise InputError(f"{where}: case {c.index}: {exc}") from None
