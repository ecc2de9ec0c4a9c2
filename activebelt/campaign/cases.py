"""Cases: each sample as the command line of one ordinary ``activebelt simulate`` run (or ``activebelt
sil --bus virtual --mode lockstep`` with ``runner = "sil"``), and its key.

A case's key is a hash of its command line (without ``--out``; each file it reads, a ``--design``
file or an ``open-loop:FILE.csv`` force history, replaced by the hash of its contents, so a moved
campaign folder keeps its keys) and of the code version, so a stored result is reused only for the
very same run of the very same code.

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
import re
import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path

from activebelt.campaign.spec import (
    DESIGN_ONE,
    DESIGN_PER_PULSE,
    Spec,
    canonical_json,
    is_controlled,
)
from rt.errors import InputError
from sim.model.occupants import body_mass_changes

ROOT = Path(__file__).resolve().parents[2]
SOURCE_DIRS = ("rt", "sim", "hil", "activebelt", "can_dbc")
SOURCE_SUFFIXES = (".py", ".toml", ".c", ".h", ".dbc", ".in", ".sh")
VERSION_ENV = "ACTIVEBELT_CODE_VERSION"
KEY_CHARS = 20  # hex digits of a case key (80 bits)


#: ``activebelt.api.run_spec`` keyword -> the command-line option that says the same: a case's inputs
#: are run as they are (the worker's spec) and shown, rerun and keyed as this command line
OPTION_OF = {"bus": "--bus", "mode": "--mode", "pulse": "--pulse", "restraint": "--restraint",
             "model": "--model", "seed": "--seed", "design": "--design",
             "design_per_pulse": "--design-per-pulse", "actuator": "--actuator", "precrash": "--precrash",
             "plant_params": "--plant-param", "occupant": "--occupant", "objective": "--objective",
             "start": "--start", "max_evals": "--max-evals", "knot_s": "--knot-s", "search": "--search"}
#: the commands a case runs (``sil`` runs the controlled belt, ``bound`` searches the force)
COMMANDS = ("simulate", "sil", "bound")


def argv_of(command: str, inputs: dict) -> list[str]:
    """The command line of a run (everything but ``--out``) from its ``run_spec`` keywords, in their
    order: a flag for ``True``, an option a value for a list."""
    argv = [command]
    for name, value in inputs.items():
        option = OPTION_OF[name]
        if value is True:
            argv.append(option)
        elif isinstance(value, list | tuple):
            for v in value:
                argv += [option, str(v)]
        else:
            argv += [option, str(value)]
    return argv


@dataclass(frozen=True)
class Case:
    """One run: its place in the sample list, its factor values, the command it runs and its
    ``activebelt.api.run_spec`` keywords (no output folder), and its key (of the command line)."""

    index: int
    factors: dict
    run: str
    inputs: dict
    key: str

    @property
    def argv(self) -> tuple[str, ...]:
        """The case's command line without ``--out`` (what ``activebelt`` would run)."""
        return tuple(argv_of(self.run, self.inputs))

    def command(self, out_dir: str) -> str:
        """The shell command that reruns this case alone into ``out_dir`` (paths under the current
        folder written relative to it: the command reads as one types it in the checkout)."""
        return shlex.join(["activebelt", *map(_shown, self.argv), "--out", _shown(out_dir)])


def _shown(arg: str) -> str:
    """``arg`` relative to the current folder if it is an absolute path under it, else as it is."""
    if not os.path.isabs(arg):
        return arg
    try:
        rel = os.path.relpath(arg)
    except ValueError:  # another drive
        return arg
    return arg if rel.startswith("..") else rel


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
        out += body_mass_changes(_text(sample["occupant_mass"]))
    for name, v in sample.items():
        if name.startswith("plant."):
            out.append(f"{name[6:]}={'x' if relative[name] else ''}{_text(v)}")
    return out


def one_design_path(design_dir: str | os.PathLike, actuator: str | None, occupant: str | None = None) -> str:
    """Where the campaign keeps the one design for ``actuator`` (an --actuator text, None: the default)
    and ``occupant`` (an --occupant name, None: the default, whose file name has no occupant).

    The name is the actuator's label when that is a plain file name, else the label made one plus a
    hash of it (two actuators never share a file)."""
    from activebelt.options import resolve_actuator

    label = resolve_actuator(actuator, None).label
    tag = re.sub(r"[^A-Za-z0-9._=-]+", "_", label)
    if tag != label:
        tag += "-" + hashlib.sha256(label.encode()).hexdigest()[:8]
    if occupant is not None:
        tag += f"-{occupant}"  # names are [a-z0-9-] (sim.model.occupants.OCCUPANTS)
    return str(Path(design_dir).resolve() / f"one-{tag}.json")


def _design_inputs(sample: dict, spec: Spec, design_dir) -> dict:
    """The design of a controlled case: ``design`` (the campaign's one design for the case's
    actuator, or the spec's file) or ``design_per_pulse``."""
    if spec.design == DESIGN_PER_PULSE:
        return {"design_per_pulse": True}
    if spec.design == DESIGN_ONE:
        if design_dir is None:
            return {}  # sensitivity: no controlled cases
        return {"design": one_design_path(design_dir, sample.get("actuator"), sample.get("occupant"))}
    return {"design": spec.design}


def case_inputs(sample: dict, spec: Spec, relative: dict[str, bool], design_dir=None) -> tuple[str, dict]:
    """``(command, run_spec keywords)`` of one sample's run (no output folder): ``simulate`` or, for
    ``runner = "sil"``, ``sil`` over the virtual bus in lock-step.

    The inputs only a controlled run takes (design, actuator, pre-crash sensor, sensor-noise seed)
    are given to controlled cases only: passive cases that differ in them alone are one run.

    ``runner = "bound"``: ``bound`` with the campaign's search settings (``Spec.bound``) and the
    case's actuator (default the one design's), whose range and rate bound the force."""
    if spec.runner == "bound":
        from sim.devices.actuator_kinds import DEFAULT_CONTROLLED

        command = "bound"
        inputs = {"pulse": pulse_of(sample), "actuator": sample.get("actuator", DEFAULT_CONTROLLED),
                  **spec.bound}
        controlled = False
    elif spec.runner == "sil":
        command, inputs = "sil", {"bus": "virtual", "mode": "lockstep", "pulse": pulse_of(sample)}
        controlled = True
    else:
        restraint = sample.get("restraint", "passive")
        controlled = is_controlled(restraint)
        command, inputs = "simulate", {"pulse": pulse_of(sample), "restraint": restraint, "model": spec.model}
    if controlled:
        if "seed" in sample:
            inputs["seed"] = int(sample["seed"])
        inputs.update(_design_inputs(sample, spec, design_dir))
        for name in ("actuator", "precrash"):
            if name in sample:
                inputs[name] = sample[name]
    changes = plant_changes(sample, relative)
    if changes:
        inputs["plant_params"] = list(changes)
    if "occupant" in sample:  # after the rest: a campaign without the factor keeps its case keys
        inputs["occupant"] = sample["occupant"]
    return command, inputs


def case_argv(sample: dict, spec: Spec, relative: dict[str, bool], design_dir=None) -> list[str]:
    """The command line of one sample's run (everything but ``--out``): :func:`case_inputs` as
    ``activebelt`` takes it."""
    return argv_of(*case_inputs(sample, spec, relative, design_dir))


def one_designs_needed(cases: list[Case]) -> dict[str, tuple[str | None, str | None]]:
    """``{design path: (actuator text or None, occupant or None)}`` of the campaign's one designs
    that ``cases`` use."""
    out: dict[str, tuple[str | None, str | None]] = {}
    for c in cases:
        a = c.argv
        if "--design" in a:
            def value(option: str, a=a) -> str | None:
                return a[a.index(option) + 1] if option in a else None

            out.setdefault(value("--design"), (value("--actuator"), value("--occupant")))
    return out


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


def keyed_argv(argv) -> list[str]:
    """``argv`` with each file it reads (``inputs_of``) replaced by ``@sha256:<its digest>``: a key
    says what ran, not where the campaign folder was (a folder moved or copied keeps its keys)."""
    inputs = inputs_of(argv)
    out = []
    for a in argv:
        if a in inputs:
            out.append(f"@sha256:{inputs[a]}")
        elif a.startswith("open-loop:") and a.partition(":")[2] in inputs:
            out.append(f"open-loop:@sha256:{inputs[a.partition(':')[2]]}")
        else:
            out.append(a)
    return out


def case_key(argv, version: str) -> str:
    text = canonical_json({"argv": keyed_argv(argv), "code": version})
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_CHARS]


def make_cases(spec: Spec, samples: list[dict], design_dir=None) -> list[Case]:
    """The cases of ``samples`` in order (equal samples give equal keys: run once, listed twice).

    ``design_dir`` is where the campaign keeps its one designs (``design = "one"``); a case's key
    hashes its design file, so the keys are final once those files exist."""
    relative = {f.name: f.relative for f in spec.factors}
    version = code_version()
    out = []
    for i, s in enumerate(samples):
        command, inputs = case_inputs(s, spec, relative, design_dir)
        out.append(Case(index=i, factors=s, run=command, inputs=inputs,
                        key=case_key(argv_of(command, inputs), version)))
    return out


#: distinct plant variations checked together (beyond this many, each factor's values alone)
PLANT_COMBOS_CHECKED = 32


def _run_check(where: str, what: str, command: str, inputs: dict) -> None:
    """``activebelt.api.run_spec`` (``bound_spec`` for a bound) of one case's inputs (what the worker
    will run), its refusal worded as the campaign file's."""
    from activebelt.api import run_spec
    from activebelt.bound_run import bound_spec

    kw = dict(inputs)
    if command == "sil":
        kw["restraint"] = "controlled"
    try:
        bound_spec(**kw) if command == "bound" else run_spec(**kw)
    except InputError as exc:  # rt.config.DesignError is one
        raise InputError(f"{where}: {what}: {exc}") from None


def check_cases(cases: list[Case], spec: Spec) -> None:
    """Refuse (InputError, one line) what ``simulate``, ``sil`` or ``bound`` would refuse in any case,
    before any runs, through the run's own check (``activebelt.api.run_spec``, or
    ``activebelt.bound_run.bound_spec``, which parse every input and refuse a bad combination): every
    distinct pulse is parsed; every distinct combination of the other inputs (restraint, model,
    design, actuator, pre-crash sensor) is checked with the first pulse that has it (a bound's with
    each pulse: its detection and its knots depend on it); every plant factor's values (its levels,
    or a range's ends), alone on the nominal plant, and the distinct plant variations together when
    there are at most :data:`PLANT_COMBOS_CHECKED`. The campaign's one design is checked when it is made."""
    from sim.crash.pulses import parse_pulse

    where = f"campaign file {spec.path}"
    pulses: set = set()
    seen: set = set()
    combos: dict = {}
    for c in cases:
        inputs = dict(c.inputs)
        pulse = inputs["pulse"]
        if pulse not in pulses:
            pulses.add(pulse)
            try:
                parse_pulse(pulse)
            except InputError as exc:
                raise InputError(f"{where}: case {c.index}: {exc}") from None
        plant = tuple(inputs.pop("plant_params", ()))
        combos.setdefault(plant, c.index)
        inputs.pop("seed", None)  # any seed >= 0 runs (the factor is checked as it is read)
        if spec.design == DESIGN_ONE:
            inputs.pop("design", None)  # not made yet: made (and checked) before the cases run
        # plain texts and numbers; a bound's checks (its start's detection, its knots) need the pulse
        sig = tuple((k, v) for k, v in inputs.items() if k != "pulse" or c.run == "bound")
        if sig not in seen:
            seen.add(sig)
            _run_check(where, f"case {c.index}", c.run, inputs)
    if spec.runner == "sil" or not cases:
        return
    first_pulse = cases[0].inputs["pulse"]
    relative = {f.name: f.relative for f in spec.factors}
    for f in spec.factors:
        if f.name != "occupant_mass" and not f.name.startswith("plant."):
            continue
        for v in (f.lo, f.hi) if f.is_range else f.levels:
            changes = plant_changes({f.name: v}, relative)
            _run_check(where, f"factor {f.name!r} = {_text(v)}", "simulate",
                       {"pulse": first_pulse, "plant_params": changes})
    if len(combos) <= PLANT_COMBOS_CHECKED:
        for plant, index in combos.items():
            if plant:
                _run_check(where, f"case {index}", "simulate",
                           {"pulse": first_pulse, "plant_params": list(plant)})
