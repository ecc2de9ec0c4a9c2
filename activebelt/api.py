"""The front door of a run: one crash run of the design model (``simulate``) or over CAN (``sil``).

A :class:`RunSpec` holds a run's inputs as parsed objects; :func:`run_spec` builds one from the
texts the command line takes (or from objects already parsed), parsing each input once and
refusing a bad combination with a one-line ``rt.errors.InputError`` before any work.
:func:`simulate` and :func:`sil` run a spec and return a :class:`RunResult` (the trace and the
summary); :func:`write_run_folder` writes it as a run folder (summary.json, trace.csv, plot.png;
a SIL run also design.json and frames.log/.blf). ``activebelt simulate`` and ``activebelt sil``
are these calls, and a campaign's workers make them directly.

Every setting of a run is in its spec (the firmware core, the SecOC key, ...): nothing is read from
the environment or a module global, so runs with different settings may run at once in one
process. Example (the README shows the same)::

    from activebelt import run_spec, simulate

    spec = run_spec(pulse="ncap56", restraint="controlled")   # the one design (made once, then cached)
    result = simulate(spec)
    print(f"CTI {result.summary['cti']:.3f}, a3ms {result.summary['chest_a3ms_g']:.1f} g")
    print(f"{result.trace.time_s[-1]:.3f} s, peak belt force {result.trace.f_belt_n.max():.0f} N")
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path

from rt.errors import InputError
from rt.secoc import TEST_KEY
from sim.model.occupants import OCCUPANTS as _OCCUPANTS

__all__ = ["RunSpec", "RunResult", "run_spec", "simulate", "sil", "write_run_folder", "announce",
           "run_plants", "OCCUPANTS", "PLANT_IMPLS", "CONTROLLERS", "FEEDBACKS", "MODELS", "MODES"]

#: the occupants a run can seat (``sim.model.occupants``): the Hybrid III 50th male (the default),
#: 5th female and 95th male
OCCUPANTS = _OCCUPANTS
#: the plant implementations: the design model in Python (with its compiled right-hand side), or the
#: compiled plant node of a SIL run on a process bus (``sim.codegen.c_plant``)
PLANT_IMPLS = ("python", "c")
#: the firmware cores: rt's Python core and the generated C core (sim.loop.firmware_side.CONTROLLERS)
CONTROLLERS = ("python", "c")
FEEDBACKS = ("estimate", "true")
MODELS = ("nonlinear", "linear")
#: how a SIL run's nodes keep time (hil.runner)
MODES = ("lockstep", "realtime")


@dataclass(frozen=True, eq=False)
class RunSpec:
    """One run's inputs, parsed. Build it with :func:`run_spec` (which checks them together).

    Attributes
    ----------
    pulse : sim.crash.pulses.Pulse
        Vehicle acceleration on the 100 us grid.
    pulse_text : str
        The pulse as given (a SIL run's node processes parse it in their own process).
    restraint : sim.crash.restraint.Passive, OpenLoop or Controlled
    model : {"nonlinear", "linear"}
        The plant model of a passive or open-loop run (a controlled run is nonlinear).
    design : dict or None
        ``design.json`` content (checked) of a controlled run given a design; None: made when the
        run starts (the one crash-agnostic design, or the per-pulse one with ``design_per_pulse``),
        or no design (not controlled).
    design_path : Path or None
        The design file the design was read from.
    design_per_pulse : bool
        Design for this pulse, known in advance (the clairvoyant yardstick).
    actuator : sim.devices.actuator_kinds.ActuatorSpec or None
        The actuator asked for (None: the design's; a design is made for the default, electric).
    precrash : sim.devices.precrash.PreCrashSpec or None
        The pre-crash sensor of a controlled run.
    plant : sim.model.plant.DesignModel
        The model that runs (nominal, or varied by ``plant_changes``).
    plant_changes : str or None
        ``"name=value, ..."`` of a varied plant; None: nominal.
    design_plant : sim.model.plant.DesignModel
        The nominal model the design is made for (and a design file checked against).
    occupant : str
        One of :data:`OCCUPANTS`.
    plant_impl : str
        One of :data:`PLANT_IMPLS`.
    key : bytes
        The SecOC key (16 or 32 bytes) both sides sign and verify with.
    key_path : Path or None
        The key's file (a SIL run's node processes get the path, never the key).
    key_label : str or None
        How outputs name the key (never the key): ``TEST KEY (insecure)`` or ``key file <path>``;
        None for a run without firmware (passive, open-loop).
    controller : {"python", "c"}
        The firmware core.
    seed : int
        Sensor-noise seed (>= 0).
    feedback : {"estimate", "true"}
        What the controller integrates (``sim.loop.closed_loop.run_closed_loop``).
    bus : hil.bus.BusSpec or None
        The CAN bus of a SIL run; None: not a SIL run.
    mode : {"lockstep", "realtime"}
        A SIL run's timing.
    faults : list
        A SIL run's fault injection (``hil.faults.parse_faults``), and ``faults_spec`` its text.
    """

    pulse: object
    pulse_text: str
    restraint: object
    plant: object
    design_plant: object
    model: str = "nonlinear"
    design: dict | None = None
    design_path: Path | None = None
    design_per_pulse: bool = False
    actuator: object = None
    precrash: object = None
    plant_changes: str | None = None
    occupant: str = OCCUPANTS[0]
    plant_impl: str = PLANT_IMPLS[0]
    key: bytes = TEST_KEY
    key_path: Path | None = None
    key_label: str | None = None
    controller: str = "python"
    seed: int = 1
    feedback: str = "estimate"
    bus: object = None
    mode: str = "lockstep"
    faults: tuple = ()
    faults_spec: str = ""

    @property
    def controlled(self) -> bool:
        """Whether the firmware runs (``--restraint controlled``)."""
        from sim.crash.restraint import Controlled

        return isinstance(self.restraint, Controlled)


@dataclass(frozen=True, eq=False)
class RunResult:
    """What a run gives.

    Attributes
    ----------
    spec : RunSpec
        The spec that ran, its ``design`` and ``actuator`` those that ran.
    trace : sim.crash.trace.Trace
        The run on the 100 us grid (unfiltered).
    summary : dict
        The figures summary.json holds (JSON types, without ``complete``).
    title : str
        The plot's title.
    frames : list or None
        A SIL run's frame rows (tick, channel, frame id, bytes) as frames.log/.blf hold them.
    """

    spec: RunSpec
    trace: object
    summary: dict
    title: str
    frames: list | None = None


def _check_pulse_is_its_text(pulse) -> None:
    """A SIL run's node processes parse the pulse from its text (its name): a ``Pulse`` made in code
    whose name does not give back the same samples would run another crash there."""
    import numpy as np

    from sim.crash.pulses import parse_pulse

    try:
        again = parse_pulse(pulse.name)
    except InputError:
        again = None
    same = again is not None and np.array_equal(again.t_s, pulse.t_s) and np.array_equal(
        again.a_mps2, pulse.a_mps2)
    if not same:
        raise InputError(f"pulse {pulse.name!r}: a SIL run's nodes parse the pulse from its text, and this "
                         f"name does not give its samples: give the pulse as a built-in name, spec or file")


def _choice(value, allowed: tuple, what: str) -> str:
    if value not in allowed:
        raise InputError(f"{what} {value!r}: expected one of {', '.join(allowed)}")
    return value


def run_spec(*, pulse, restraint="passive", model: str = "nonlinear", design=None,
             design_per_pulse: bool = False, actuator=None, precrash=None, plant_params=None,
             occupant: str = OCCUPANTS[0], plant_impl: str = PLANT_IMPLS[0], key=None,
             controller: str = "python", seed: int = 1, feedback: str = "estimate", bus=None,
             mode: str = "lockstep", faults: str = "") -> RunSpec:
    """A checked :class:`RunSpec`; every input parsed once, a bad one a one-line ``InputError``
    before any work.

    Parameters
    ----------
    pulse : str or sim.crash.pulses.Pulse
        Built-in name, ``shape:dv_kph=..,duration_ms=..``, CSV or ISO-MME path (``--pulse``).
    restraint : str or parsed restraint
        ``passive[:...]``, ``open-loop:FILE.csv`` or ``controlled`` (``--restraint``); a SIL run is
        controlled.
    model : {"nonlinear", "linear"}
    design : None, str, path or dict
        A design file, or ``design.json`` content; None: the one design (made when the run starts).
    design_per_pulse : bool
        Design for this pulse (clairvoyant); not with ``design``.
    actuator : None, str or ActuatorSpec
        ``KIND[:key=value,...]`` (``--actuator``).
    precrash : None, str or PreCrashSpec
        ``off | on[:...]`` (``--precrash``; None: on).
    plant_params : list of str, optional
        ``NAME=VALUE`` / ``NAME=xFACTOR`` plant changes (``--plant-param``).
    occupant, plant_impl : str
        One of :data:`OCCUPANTS`, :data:`PLANT_IMPLS`.
    key : None, str, path or bytes
        A SecOC key file (``--key``) or the key bytes; None: ``rt.secoc.TEST_KEY``.
    controller : {"python", "c"}
    seed : int
        Sensor-noise seed (>= 0).
    feedback : {"estimate", "true"}
    bus : None, str or hil.bus.BusSpec
        A SIL run's bus (``--bus``); None: not a SIL run.
    mode : {"lockstep", "realtime"}
        A SIL run's timing.
    faults : str
        A SIL run's fault injection (``--faults``, hil/faults.py).
    """
    from activebelt.options import design_target, resolve_actuator, resolve_key, resolve_precrash
    from sim.crash.pulses import Pulse, parse_pulse
    from sim.crash.restraint import Controlled, parse_restraint

    _choice(model, MODELS, "model")
    _choice(controller, CONTROLLERS, "controller")
    _choice(feedback, FEEDBACKS, "feedback")
    _choice(occupant, OCCUPANTS, "occupant")
    _choice(plant_impl, PLANT_IMPLS, "plant implementation")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed {seed!r}: expected an integer >= 0")
    sil_run = bus is not None
    if sil_run:
        _choice(mode, MODES, "--mode")
    if sil_run and not isinstance(pulse, Pulse):
        from hil.runner import absolute_pulse_spec

        # the node processes run in another folder: a file path made absolute, once, here
        pulse = absolute_pulse_spec(str(pulse))
        design = design if design is None or isinstance(design, dict) else _absolute(design)
    pulse_text = pulse.name if isinstance(pulse, Pulse) else str(pulse)
    if sil_run and isinstance(pulse, Pulse):
        _check_pulse_is_its_text(pulse)
    pulse = pulse if isinstance(pulse, Pulse) else parse_pulse(pulse)
    restraint = parse_restraint(restraint) if isinstance(restraint, str) else restraint
    controlled = isinstance(restraint, Controlled)
    if sil_run and not controlled:
        raise InputError("a SIL run (a bus) runs the controlled belt: restraint 'controlled'")
    if plant_impl == "c" and not sil_run:
        raise InputError("--plant c is a SIL node program: give a process bus "
                         "(--bus ipc or socketcan:CHANNEL)")
    for given, option in ((faults != "", "--faults"), (mode != "lockstep", "--mode")):
        if given and not sil_run:
            raise InputError(f"{option} applies to a SIL run (a bus) only")
    if sil_run and plant_params:
        raise InputError("--plant-param: a SIL run runs the nominal plant")
    # the seven "controlled only" checks of the command line, in its order
    if feedback != "estimate" and not controlled:
        raise InputError("--feedback applies to --restraint controlled only")
    if controller != "python" and not controlled:
        raise InputError("--controller applies to --restraint controlled only")
    if controller == "c" and feedback != "estimate":
        raise InputError("--feedback true needs --controller python (the C core has no feedback override)")
    if design is not None and not controlled:
        raise InputError("--design applies to --restraint controlled only")
    if actuator is not None and not controlled:
        raise InputError("--actuator applies to --restraint controlled only (a passive belt has its own "
                         "retractor, an open-loop force history an ideal force source)")
    for given, option in ((precrash is not None, "--precrash"), (design_per_pulse, "--design-per-pulse"),
                          (key is not None, "--key")):
        if given and not controlled:
            raise InputError(f"{option} applies to --restraint controlled only")
    if sil_run and feedback != "estimate":
        raise InputError("--feedback true: a SIL run's controller integrates the observer's estimate")
    fields: dict = {}
    if sil_run:
        from hil import lockstep as ls
        from hil.bus import BusSpec, parse_bus_spec
        from hil.faults import parse_faults

        bus = bus if isinstance(bus, BusSpec) else parse_bus_spec(bus)
        if mode == "realtime" and bus.kind == "virtual":
            from hil.runner import REALTIME_NEEDS_PROCESSES

            raise InputError(REALTIME_NEEDS_PROCESSES)
        if mode == "realtime" and bus.kind == "vm" and not (plant_impl == "c" and controller == "c"):
            from hil.runner import VM_REALTIME_NEEDS_PROGRAMS

            raise InputError(VM_REALTIME_NEEDS_PROGRAMS)
        if plant_impl == "c" and bus.kind not in ("socketcan", "ipc", "vm"):
            raise InputError(f"--plant c speaks SocketCAN and ipc: --bus {bus.describe()} is neither "
                             "(use --bus ipc on a host without vcan, or --bus vm)")
    if controlled:
        key_bytes, key_path, key_text = _key(key, resolve_key)
        fields.update(key=key_bytes, key_path=key_path, key_label=key_text)
    if sil_run:
        parsed_faults = parse_faults(faults)  # bad specs fail before the (slow) design and any file
        for direction in ls.DIRECTIONS:  # frame and signal names are checked by the injectors
            ls.make_link(parsed_faults, direction, seed, fields["key"])
        if bus.kind != "virtual" and fields["key_path"] is None and fields["key"] != TEST_KEY:
            raise InputError(f"--bus {bus.describe()}: the node processes take the SecOC key as a file "
                             "(key=PATH; they get the path, never the key)")
        fields.update(bus=bus, mode=mode, faults=tuple(parsed_faults), faults_spec=faults)
    design_dict = design if isinstance(design, dict) else None
    design_file = None if design is None or design_dict is not None else Path(design)
    if controlled:
        if isinstance(actuator, str) or actuator is None:
            actuator = resolve_actuator(actuator, None if design is None else "given")
        precrash = resolve_precrash(precrash) if precrash is None or isinstance(precrash, str) else precrash
        design_target(pulse, None if design is None else "given", design_per_pulse)
        if model != "nonlinear":
            raise InputError("--restraint controlled runs on the nonlinear plant only")
    plant, plant_changes, design_plant = run_plants(plant_params, occupant)
    if controlled and design is not None:
        from sim.design.design_file import design_for

        if design_dict is not None:
            from sim.design.json_file import check_design

            check_design(design_dict, plant=design_plant, actuator=actuator, name="design")
        else:
            design_dict = design_for(None, plant=design_plant, path=design, actuator=actuator)
    return RunSpec(pulse=pulse, pulse_text=pulse_text, restraint=restraint, plant=plant,
                   design_plant=design_plant, model=model, design=design_dict, design_path=design_file,
                   design_per_pulse=design_per_pulse, actuator=actuator if controlled else None,
                   precrash=precrash if controlled else None, plant_changes=plant_changes,
                   occupant=occupant, plant_impl=plant_impl, controller=controller, seed=seed,
                   feedback=feedback, **fields)


def _absolute(path) -> str:
    """``path`` made absolute; a blank path as it is (its check names it)."""
    text = os.fspath(path)
    return text if not text.strip() else str(Path(text).expanduser().resolve())


def _key(key, resolve_key) -> tuple[bytes, Path | None, str]:
    """``(key bytes, path or None, label)`` of a key file path, key bytes or None."""
    from sim.loop.firmware_side import key_label

    if isinstance(key, bytes | bytearray):
        from rt.secoc import KEY_LENGTHS

        if len(key) not in KEY_LENGTHS:
            raise InputError(f"SecOC key: {len(key)} bytes, expected {' or '.join(map(str, KEY_LENGTHS))}")
        return bytes(key), None, key_label(bytes(key))
    return resolve_key(None if key is None else os.fspath(key))


def run_plants(plant_params, occupant: str):
    """(the model that runs, its change label or None, the nominal model of ``occupant``)."""
    from sim.model.occupants import occupant_params
    from sim.model.plant import DesignModel
    from sim.model.variation import varied_plant

    base = occupant_params(occupant)
    varied = varied_plant(list(plant_params) if plant_params else None, base)
    nominal = DesignModel(base)
    return (nominal, None, nominal) if varied is None else (varied[0], varied[1], nominal)


def announce(spec: RunSpec) -> None:
    """Say on stderr that the design is being made when the spec gives none and the design cache
    does not hold it (it takes up to a minute: the console would go quiet)."""
    from activebelt.options import announce_design

    if spec.controlled and spec.design is None:
        target = spec.pulse if spec.design_per_pulse else None
        announce_design(target, spec.pulse.name, None, spec.design_plant, spec.actuator)


def _with_design(spec: RunSpec) -> RunSpec:
    """``spec`` with the design that runs (made now if the spec has none) and its actuator."""
    from sim.design.design_file import design_for
    from sim.design.json_file import design_actuator

    design = spec.design
    if design is None:
        # made for the NOMINAL plant; a varied plant is the mismatch the controller meets
        design = design_for(spec.pulse if spec.design_per_pulse else None, plant=spec.design_plant,
                            actuator=spec.actuator)
    return replace(spec, design=design, actuator=design_actuator(design))


def _json_plain(summary: dict) -> dict:
    """``summary`` in JSON types, exactly as summary.json holds it."""
    from sim.common.run_folder import summary_text

    return json.loads(summary_text(summary))


def _load_core(spec: RunSpec) -> None:
    if spec.controller == "c":
        import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)


def simulate(spec: RunSpec) -> RunResult:
    """One crash run of the design model in this process (``activebelt simulate``).

    A controlled run is the firmware core and the plant over an in-memory frame link
    (``sim.loop.closed_loop.run_closed_loop``); a passive or open-loop run is
    ``sim.crash.simulate.simulate``.

    Raises
    ------
    InputError
        A SIL spec (run it with :func:`sil`), or a varied plant the integrator cannot carry.
    """
    from activebelt.options import design_kind
    from activebelt.reporting import run_summary
    from sim.crash.simulate import simulate as simulate_passive
    from sim.loop.closed_loop import run_closed_loop

    if spec.bus is not None:
        raise InputError("this spec has a bus: run it with sil(spec)")
    pulse = spec.pulse
    if spec.controlled:
        _load_core(spec)
        spec = _with_design(spec)
        kind = design_kind(spec.design, pulse.name)
    try:
        if spec.controlled:
            trace = run_closed_loop(pulse, spec.design, plant=spec.plant, seed=spec.seed,
                                    feedback=spec.feedback, precrash=spec.precrash,
                                    controller=spec.controller, key=spec.key)
        else:
            trace = simulate_passive(pulse, spec.restraint, model=spec.model, plant=spec.plant)
    except FloatingPointError as exc:
        if spec.plant_changes is None:
            raise
        raise InputError(f"the run on the plant with {spec.plant_changes} failed: {exc} (the fixed-step "
                         f"integrator cannot carry this plant)") from None
    if spec.plant_changes is not None:
        trace.meta["plant_changes"] = spec.plant_changes
    title = f"{pulse.name}, {spec.restraint.spec}"
    if spec.controlled:
        trace.meta.update(actuator=spec.actuator.label, precrash=spec.precrash.text, design_kind=kind,
                          controller_impl=spec.controller, secoc_key=spec.key_label)
        title += f", actuator {spec.actuator.label}, {kind}"
    summary = run_summary(trace, pulse, spec.plant.occupant)
    return RunResult(spec=spec, trace=trace, summary=_json_plain(summary), title=title)


def _sil_run(spec: RunSpec, design_path: Path | None):
    from hil.runner import SilRun

    return SilRun(spec.pulse_text, spec.design, design_path=design_path, faults_spec=spec.faults_spec,
                  seed=spec.seed, mode=spec.mode, bus=spec.bus.describe(), precrash=spec.precrash.text,
                  key_path=spec.key_path, controller=spec.controller, secoc_key=spec.key,
                  parsed_pulse=spec.pulse, parsed_precrash=spec.precrash, plant=spec.plant_impl,
                  occupant=spec.occupant)


def sil(spec: RunSpec, folder=None, *, progress: bool = False) -> RunResult:
    """One software-in-the-loop run over ``spec.bus`` (``activebelt sil``).

    Parameters
    ----------
    spec : RunSpec
        With a bus.
    folder : sim.common.run_folder.RunFolder, path or None
        The run folder: design.json is written into it first (the node processes of a process or
        vm bus load it, and leave their files in ``nodes/`` or ``vm_nodes/`` there); the rest is
        :func:`write_run_folder`'s. None: a temporary folder for the node processes, removed after
        the run.
    progress : bool
        Show the run's progress on stderr (tqdm, on a terminal or not: ``activebelt sil``).

    Everything the run compiles (the C core, the node programs, the host-floor loop) is built before
    anything is written: without a C compiler the run is refused with nothing left behind.
    """
    from activebelt.sil_run import execute_sil, sil_title
    from hil.runner import prepare
    from sim.common.run_folder import RunFolder
    from sim.design.json_file import design_text

    if spec.bus is None:
        raise InputError("this spec has no bus: run it with simulate(spec), or give bus=")
    _load_core(spec)
    spec = _with_design(spec)
    text = design_text(spec.design)
    prepare(_sil_run(spec, None))  # a missing compiler is refused here, before any file
    with ExitStack() as stack:
        if folder is not None:
            folder = folder if isinstance(folder, RunFolder) else RunFolder(folder)
            stack.enter_context(folder)  # a failure from here on leaves a summary that says so
            design_path, work = folder.write_text("design.json", text), folder.path
        else:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="activebelt-sil-")))
            design_path = work / "design.json"
            design_path.write_text(text, encoding="utf-8")
        run = _sil_run(spec, design_path)
        bus_text = spec.bus.describe()
        trace, summary, rows = execute_sil(run, work, bus_kind=spec.bus.kind, bus_text=bus_text,
                                           plant_model=spec.design_plant, progress=progress)
    return RunResult(spec=spec, trace=trace, summary=_json_plain(summary), title=sil_title(run, bus_text),
                     frames=rows)


def write_run_folder(folder, result: RunResult) -> dict:
    """Write ``result`` as a run folder: trace.csv, plot.png and, last, summary.json (``"complete":
    true``); a SIL run first design.json (unless :func:`sil` wrote it there) and frames.log/.blf.

    Parameters
    ----------
    folder : sim.common.run_folder.RunFolder or path

    Returns
    -------
    dict
        The summary as summary.json holds it (with ``complete``).
    """
    from activebelt.reporting import write_run
    from sim.common.run_folder import RunFolder

    folder = folder if isinstance(folder, RunFolder) else RunFolder(folder)
    spec = result.spec
    summary = dict(result.summary)
    with folder:
        if result.frames is not None:
            from activebelt.sil_run import write_sil_files

            write_sil_files(folder, _sil_run(spec, None), result.trace, summary, result.frames,
                            bus_text=spec.bus.describe(), plant_model=spec.design_plant)
        else:
            write_run(folder, result.trace, summary, plant=spec.plant, title=result.title)
    return summary
