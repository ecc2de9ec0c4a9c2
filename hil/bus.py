"""One bus interface for the SIL, the unit tests and real CAN hardware: backends by name.

The CLI's ``--bus`` takes ``auto | virtual[:NAME] | socketcan:CHANNEL | vm | INTERFACE[:CHANNEL]``
where ``INTERFACE`` is any python-can interface name (``pcan:PCAN_USBBUS1``, ``kvaser:0``,
``slcan:/dev/ttyACM0``). ``auto`` honours python-can's own configuration (``CAN_INTERFACE`` /
``CAN_CHANNEL`` / ``CAN_CONFIG`` and the config files ``~/.canrc`` etc.) when there is any, else takes
SocketCAN ``vcan0`` if the host has it, else the in-process ``virtual`` bus with a notice for the
caller to print. ``vm`` (SocketCAN inside a QEMU guest) is resolved by the SIL runner, not here.
``ipc[:NAME]`` is ``hil.ipc_bus`` (two processes of one host over a Unix socket); without a name the
SIL runner picks a private one per run.

Frames are CAN FD with bit-rate switch and 11-bit IDs (docs/ARCHITECTURE.md). python-can's
``Message.is_extended_id`` defaults to True, so every frame is built by ``make_frame``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from rt.errors import InputError

VIRTUAL_CHANNEL = "activebelt"  # shared name: two virtual buses in one process see each other
DEFAULT_SOCKETCAN_CHANNEL = "vcan0"
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
MAX_STD_ID = 0x7FF
#: bus reads one receive call may make (hil.lockstep.BusPort): a CAN FD bus at 8 Mbit/s carries about
#: two 8-byte frames per 100 us tick, a lock-step tick of the SIL a handful (delayed and duplicated
#: frames included), so 256 never cuts a legitimate tick short but bounds what a flooding node costs
RX_MAX_FRAMES_PER_CALL = 256
#: the cross-process interface of this project (hil.ipc_bus), registered through python-can's plugin
#: entry point: two node processes of one host without vcan
IPC_INTERFACE = "ipc"
SPEC_HELP = ("auto, virtual[:NAME], socketcan:CHANNEL, ipc[:NAME], vm or INTERFACE[:CHANNEL] "
             "(a python-can interface)")


@dataclass(frozen=True)
class BusSpec:
    """Which bus to open.

    Attributes
    ----------
    kind : str
        ``"virtual"``, ``"vm"`` or a python-can interface name (``"socketcan"``, ``"pcan"``, ...).
    channel : str, int or None
        Channel for python-can; None lets the backend choose its default.
    options : dict
        Further ``can.Bus`` keyword arguments from python-can's configuration (e.g. ``bitrate``).
    source : str
        Where the choice came from: ``"spec"``, ``"environment"`` or ``"auto"``.
    notice : str or None
        A one-line message the caller should print (e.g. why ``auto`` fell back to ``virtual``).
    """

    kind: str
    channel: str | int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    source: str = "spec"
    notice: str | None = None

    @property
    def interface(self) -> str | None:
        """python-can interface name, or None for ``vm`` (not a python-can backend)."""
        return None if self.kind == "vm" else self.kind

    def describe(self) -> str:
        """Short text for logs and reports, e.g. ``socketcan:vcan0``."""
        return self.kind if self.channel is None else f"{self.kind}:{self.channel}"

    @classmethod
    def from_environment(cls, config_path: str | Path | None = None) -> BusSpec | None:
        """The bus python-can's own configuration names, or None if it names none.

        Reads ``can.rc``, the ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_CONFIG`` environment
        variables and the config file (``config_path`` or python-can's default locations) through
        ``can.util.load_config``, which also casts option strings (``bitrate = 500000`` -> int).

        Raises
        ------
        InputError
            If the configuration names an interface python-can does not know.
        """
        # load_config raises when no source names an interface, so look first: "not configured"
        # must fall through to the auto rules, a bad name must be an error.
        raw: dict[str, Any] = {}
        for source in (
            can.util.load_file_config(config_path),
            can.util.load_environment_config(),
            dict(can.rc),
        ):
            raw.update(source)
        if not (raw.get("interface") or raw.get("bustype")):
            return None
        try:
            config = dict(can.util.load_config(path=config_path))
        except (can.CanError, NotImplementedError, ValueError, TypeError) as exc:
            raise InputError(f"python-can configuration: {exc}") from None
        kind = config.pop("interface")
        channel = config.pop("channel", None)
        if isinstance(channel, float):  # cast_from_string turned "0" into 0 but "1.0" into 1.0
            channel = str(channel)
        config.pop("fd", None)  # open_bus decides FD
        return cls(
            kind=kind,
            channel=channel,
            options=config,
            source="environment",
            notice=f"bus from python-can configuration: {kind}:{channel}",
        )


def _host_has_vcan() -> bool:
    # hil.vm owns the check; it is imported lazily because it is large and may be mid-rewrite.
    try:
        from hil.vm import host_has_vcan
    except ImportError:
        import socket

        try:
            socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        except (AttributeError, OSError):
            return False
        return Path("/sys/class/net/vcan0").exists()
    return host_has_vcan()


def _channel(text: str) -> str | int:
    # Integer channels (kvaser:0, ixxat:1) must reach python-can as int; anything else stays text.
    return int(text) if text.isdigit() else text


def parse_bus_spec(spec: str, *, config_path: str | Path | None = None) -> BusSpec:
    """Parse the CLI's ``--bus`` value.

    Parameters
    ----------
    spec : str
        ``auto``, ``virtual[:NAME]``, ``socketcan[:CHANNEL]`` (default ``vcan0``), ``vm`` or
        ``INTERFACE[:CHANNEL]``; only the first ``:`` separates, so ``slcan:/dev/ttyACM0@115200``
        keeps its channel intact.
    config_path : path, optional
        python-can config file consulted by ``auto`` (default: python-can's own locations).

    Returns
    -------
    BusSpec

    Raises
    ------
    InputError
        Empty spec, unknown interface, or a channel where none is allowed.
    """
    text = spec.strip()
    kind, sep, chan = text.partition(":")
    kind = kind.strip().lower()
    chan = chan.strip()
    if sep and not chan:
        raise InputError(f"--bus {spec!r}: empty channel after ':' (expected {SPEC_HELP})")
    if kind in ("auto", "vm"):
        if sep:
            raise InputError(f"--bus {spec!r}: {kind} takes no channel")
        if kind == "vm":
            return BusSpec(kind="vm")
        found = BusSpec.from_environment(config_path)
        if found is not None:
            return found
        if _host_has_vcan():
            return BusSpec(kind="socketcan", channel=DEFAULT_SOCKETCAN_CHANNEL, source="auto")
        return BusSpec(
            kind="virtual",
            channel=VIRTUAL_CHANNEL,
            source="auto",
            notice="no SocketCAN vcan0 on this host: using the in-process python-can "
            "virtual bus (use --bus vm for real SocketCAN in a QEMU guest)",
        )
    if not kind:
        raise InputError(f"--bus {spec!r}: expected {SPEC_HELP}")
    if kind == IPC_INTERFACE:
        if kind not in can.VALID_INTERFACES:
            raise InputError(f"--bus {spec!r}: python-can does not find the ipc interface; install the "
                             "package (pip install -e .) so its can.interface entry point registers")
        return BusSpec(kind=kind, channel=chan or None)  # a name, never an int: "ipc:0" is the name "0"
    if kind not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise InputError(f"--bus {spec!r}: unknown interface {kind!r} (python-can knows: {known})")
    if kind == "virtual":
        return BusSpec(kind="virtual", channel=chan or VIRTUAL_CHANNEL)
    if kind == "socketcan":
        return BusSpec(kind="socketcan", channel=chan or DEFAULT_SOCKETCAN_CHANNEL)
    return BusSpec(kind=kind, channel=_channel(chan) if chan else None)


def open_bus(spec: BusSpec, *, fd: bool = True, receive_own_messages: bool = False, **kw) -> can.BusABC:
    """Open the bus ``spec`` names with python-can.

    Parameters
    ----------
    spec : BusSpec
        Not ``vm``: the SIL runner resolves that into ``socketcan`` inside the guest.
    fd : bool
        CAN FD (the project's frames need it).
    receive_own_messages : bool
        Echo sent frames back to this bus (python-can semantics).
    **kw
        Further ``can.Bus`` arguments; they override ``spec.options``.

    Raises
    ------
    InputError
        Unknown interface, missing driver, or a channel that cannot be opened; the message reads
        e.g. ``cannot open socketcan channel vcan0: [Errno 19] No such device``.
    """
    if spec.kind == "vm":
        raise InputError("--bus vm is resolved by the SIL runner (hil.vm), not by open_bus")
    options = {**spec.options, **kw}
    try:
        return can.Bus(
            interface=spec.kind,
            channel=spec.channel,
            fd=fd,
            receive_own_messages=receive_own_messages,
            **options,
        )
    except Exception as exc:  # noqa: BLE001 - backends raise anything (kvaser: NameError w/o canlib)
        detail = str(exc) if isinstance(exc, OSError | can.CanError) else f"{type(exc).__name__}: {exc}"
        detail = " ".join(detail.split()) or type(exc).__name__  # the CLI wants one line
        raise InputError(f"cannot open {spec.kind} channel {spec.channel}: {detail}") from None


def make_frame(frame_id: int, data: bytes | bytearray | memoryview, *, fd: bool = True) -> can.Message:
    """A standard-ID data frame; CAN FD frames get the bit-rate switch.

    Parameters
    ----------
    frame_id : int
        11-bit identifier 0..0x7FF.
    data : bytes-like
        Payload; its length is the DLC (0..8 classical; a CAN FD length 0..8, 12, ..., 64).

    Raises
    ------
    ValueError
        Identifier out of range or a length the frame type cannot carry (a programming error).
    """
    n = len(data)
    if not 0 <= frame_id <= MAX_STD_ID:
        raise ValueError(f"frame id {frame_id:#x} is not an 11-bit identifier")
    if n not in FD_LENGTHS or (not fd and n > 8):
        raise ValueError(f"{n} bytes is not a valid {'CAN FD' if fd else 'classical CAN'} payload length")
    # check=False: validated above, and Message's own check costs a few microseconds per frame.
    return can.Message(
        arbitration_id=frame_id,
        data=bytes(data),
        dlc=n,
        is_extended_id=False,
        is_fd=fd,
        bitrate_switch=fd,
        check=False,
    )


@dataclass
class BusStats:
    """Frame counters of one node's bus: ``tx`` sent, ``rx`` accepted, ``errors`` (send failures,
    malformed or rejected frames, receive errors); ``last_error`` describes the latest one;
    ``rx_limited`` counts receive calls cut off by their frame bound."""

    tx: int = 0
    rx: int = 0
    errors: int = 0
    last_error: str = ""
    #: receive calls that stopped at their frame bound with frames possibly still queued (a flood)
    rx_limited: int = 0

    def error(self, text: str) -> None:
        self.errors += 1
        self.last_error = text


def send_frame(
    bus: can.BusABC, msg: can.Message, stats: BusStats | None = None, timeout: float | None = 0.0
) -> bool:
    """Send ``msg``; a bus error is counted, not raised (the receiver's E2E timeout reports it).

    ``timeout`` is in seconds (0: never block the 10 kHz loop). Returns True if sent.
    """
    try:
        bus.send(msg, timeout=timeout)
    except can.CanError as exc:
        if stats is not None:
            stats.error(f"send {msg.arbitration_id:#05x}: {exc}")
        return False
    if stats is not None:
        stats.tx += 1
    return True


def malformed(msg: can.Message) -> str | None:
    """Why a received frame is not a usable data frame of this bus (error, remote, not an 11-bit ID
    0..0x7FF), or None if it is."""
    if msg.is_error_frame:
        return "error frame"
    if msg.is_remote_frame:
        return "remote frame"
    if msg.is_extended_id or msg.arbitration_id > MAX_STD_ID:
        return f"extended id {msg.arbitration_id:#x}"
    return None


def recv_until(
    bus: can.BusABC,
    deadline_s: float,
    sink: Callable[[can.Message], object],
    stats: BusStats | None = None,
    *,
    clock: Callable[[], float] = time.perf_counter,
    max_frames: int = 10_000,
) -> int:
    """Hand every frame received before ``deadline_s`` to ``sink``; never raises on bad frames.

    Parameters
    ----------
    bus : can.BusABC
    deadline_s : float
        Absolute time on ``clock`` (seconds). If it has passed, only frames already queued are
        drained (``recv(timeout=0)``), so a lock-step caller can pass 0 for a pure drain.
    sink : callable(can.Message)
        Called once per well-formed frame. If it raises (e.g. a decoder rejecting a short frame),
        the frame is counted as an error and the drain goes on: a node must survive garbage.
    stats : BusStats, optional
        ``rx`` counts accepted frames, ``errors`` malformed/rejected frames and receive errors.
    max_frames : int
        Stop after this many bus reads (malformed frames included) even before the deadline, so a
        babbling node cannot starve the caller's tick; ``stats.rx_limited`` counts such a stop.

    Returns
    -------
    int
        Number of frames accepted by ``sink``.
    """
    stats = stats if stats is not None else BusStats()
    accepted = 0
    for _ in range(max_frames):
        try:
            msg = bus.recv(timeout=max(deadline_s - clock(), 0.0))
        except (can.CanError, OSError, ValueError) as exc:  # a garbled frame the backend rejected
            stats.error(f"recv: {exc}")
            break
        if msg is None:
            break
        bad = malformed(msg)
        if bad is not None:
            stats.error(f"rx {bad}")
            continue
        try:
            sink(msg)
        except Exception as exc:  # noqa: BLE001 - see docstring: garbage must not stop the node
            stats.error(f"rx {msg.arbitration_id:#05x}: {type(exc).__name__}: {exc}")
            continue
        stats.rx += 1
        accepted += 1
    else:
        stats.rx_limited += 1  # the bound, not an empty queue, ended the loop
    return accepted
