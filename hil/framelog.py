"""Every frame the nodes send or receive, logged as candump ``.log`` and Vector BLF.

Timestamps are simulation time (tick * 100 us), not wall-clock time, so two lock-step runs with the
same input give byte-identical ``.log`` files. The channel name says who saw the frame and which
way (``ctrl_rx``, ``plant_tx``, ...); the ``R``/``T`` flag of the candump line and the BLF direction
bit say the same.

Format facts this relies on (python-can 4.6 and can-utils 2020.11 sources, Linux 6.1; checked by
tests/test_framelog.py, the can-utils ones in a QEMU guest):

- candump ``.log`` lines are ``(<s>.<us>) <channel> <ID>#<data> R|T``, CAN FD ``<ID>##<F><data>``
  with F the flags nibble (CANFD_BRS 1, CANFD_ESI 2, CANFD_FDF 4). A kernel from 6.0 on sets FDF on
  every FD frame it delivers, so candump writes ``##5`` for FD with BRS and ``##4`` without; the
  writer here does the same (python-can's own writer leaves FDF out). python-can's reader takes the
  nibble as a decimal digit, which every FDF|BRS|ESI value (4..7) is. The timestamp has 6
  decimals (1 us, enough for 100 us ticks); canplayer reads it as seconds and microseconds.
- candump ``.log`` has no header, and python-can's reader rejects any line that is not a frame, so
  every line is a frame. What describes the log (the SecOC key a run used, the channel names in BLF
  channel order) is in a sidecar ``<path_base>.json`` (``metadata``). :func:`read_log` still skips
  ``#`` lines: logs of older runs began with one.
- BLF stores channels as integers, so named channels are numbered (``channel_numbers``; the four
  names of ``DEFAULT_CHANNELS`` always get 0..3). Object timestamps are relative to the file's
  start time, which python-can takes from the first frame rounded down to 1 ms and stores in the
  header only if it looks like a Unix time; sim time would lose that offset, so the writer's start
  is pinned to 0.
"""

from __future__ import annotations

import io
import json
import re
import struct
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path

import can
from can.io.blf import BLFParseError

from hil.bus import make_frame
from rt.enums import TICKS_PER_S
from rt.errors import InputError

DEFAULT_CHANNELS = ("plant_tx", "plant_rx", "ctrl_tx", "ctrl_rx")
FORMATS = ("log", "blf")
# CAN FD flags of a candump line (linux/can.h)
CANFD_BRS, CANFD_ESI, CANFD_FDF = 0x01, 0x02, 0x04
# the id field of an error frame line (CAN_ERR_FLAG | CAN_ERR_BUSERROR), as python-can writes it
_ERROR_ID = 0x20000080
_CHANNEL_NAME = re.compile(r"[!-~]{1,15}")


def tick_time_s(tick: int) -> float:
    """Simulation time of ``tick`` in seconds (the core's tick); divides so one second of ticks is 1.0."""
    return tick / TICKS_PER_S


def candump_line(t_s: float, channel: str, msg: can.Message, *, is_rx: bool) -> str:
    """One candump ``.log`` line, newline included: ``msg`` seen on ``channel`` at ``t_s`` (seconds).

    The fields and digits of python-can's ``CanutilsLogWriter`` (time with 6 decimals, 3 or 8 hex
    digits of id, upper-case data, ``R``/``T`` last, an error frame without direction), but the
    flags of a CAN FD frame as candump writes them: FDF set, BRS and ESI as the frame has them.
    """
    head = f"({t_s:f}) {channel} "
    if msg.is_error_frame:
        return f"{head}{_ERROR_ID:08X}#\n"
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    if msg.is_remote_frame:
        body = "R"
    elif msg.is_fd:
        flags = (
            CANFD_FDF
            | (CANFD_BRS if msg.bitrate_switch else 0)
            | (CANFD_ESI if msg.error_state_indicator else 0)
        )
        body = f"#{flags:X}{msg.data.hex().upper()}"
    else:
        body = msg.data.hex().upper()
    return f"{head}{ident}#{body} {'R' if is_rx else 'T'}\n"


class FrameLogger:
    """Log frames to ``<path_base>.log`` and/or ``<path_base>.blf``.

    Parameters
    ----------
    path_base : path
        File name without extension; the folder must exist.
    formats : iterable of str
        Any of ``"log"`` (candump) and ``"blf"``.
    channels : iterable of str
        Channel names numbered first for BLF (default ``DEFAULT_CHANNELS``); other names get the
        next numbers in order of first use. A name is 1 to 15 printable ASCII characters without
        spaces: a field of the candump line, and an interface name for canplayer (IFNAMSIZ 16).
    metadata : mapping, optional
        What describes the logs (JSON values). Given, :meth:`close` writes it to the sidecar
        ``<path_base>.json`` (``metadata_path``; sorted keys, indent 2) with two entries of its own
        that win over the mapping's: ``channels`` (the names in BLF channel-number order) and
        ``files`` (the logs' file names).
    """

    def __init__(
        self,
        path_base: str | Path,
        formats: Iterable[str] = FORMATS,
        *,
        channels: Iterable[str] = DEFAULT_CHANNELS,
        metadata: Mapping[str, object] | None = None,
    ):
        formats = tuple(formats)
        bad = [f for f in formats if f not in FORMATS]
        if bad or not formats:
            raise InputError(f"frame log formats {formats!r}: expected some of {', '.join(FORMATS)}")
        base = Path(path_base)
        self.paths: dict[str, Path] = {f: base.with_name(base.name + "." + f) for f in formats}
        self.metadata_path: Path | None = None if metadata is None else base.with_name(base.name + ".json")
        self.channel_numbers: dict[str, int] = {}
        for name in channels:
            self._number(name)
        self.frames = 0
        self._metadata: dict | None = None
        # the candump log's time never goes back (python-can's writer kept that rule too)
        self._log_t = float("-inf")
        self._log = self._blf = None
        self._closed = False
        try:
            if "log" in self.paths:
                self._log = open(self.paths["log"], "w", encoding="ascii")  # closed by close()
            if "blf" in self.paths:
                self._blf = can.BLFWriter(self.paths["blf"])
                self._blf.start_timestamp = 0.0  # see module docstring: keep sim time absolute
        except OSError as exc:
            self.close()
            raise InputError(f"cannot write frame log {base}: {exc.strerror}") from None
        self._metadata = None if metadata is None else dict(metadata)

    def _number(self, name: str) -> int:
        """The BLF number of channel ``name``, given at its first use (the name checked then)."""
        number = self.channel_numbers.get(name)
        if number is None:
            if not (isinstance(name, str) and _CHANNEL_NAME.fullmatch(name)):
                raise InputError(
                    f"frame log channel {name!r}: expected 1 to 15 printable ASCII characters, no spaces"
                )
            number = self.channel_numbers[name] = len(self.channel_numbers)
        return number

    def log_message(self, msg: can.Message, tick: int, channel: str, *, is_rx: bool) -> None:
        """Log ``msg`` as seen on ``channel`` at ``tick`` (100 us); ``msg`` itself is not changed.

        python-can's BLF writer reads ``timestamp``, ``channel`` and ``is_rx`` from the message, so a
        shallow copy carries the sim-time values (a received message keeps its bus timestamp).
        """
        t = tick_time_s(tick)
        number = self._number(channel)
        if self._log is not None:
            self._log_t = max(self._log_t, t)
            self._log.write(candump_line(self._log_t, channel, msg, is_rx=is_rx))
        if self._blf is not None:
            # BLF stores int(ns) (truncation): half a ns up makes tick 3 read back as 300000 ns, not 299999
            self._blf.on_message_received(self._restamp(msg, t + 0.5e-9, number, is_rx))
        self.frames += 1

    def log(
        self, tick: int, channel: str, frame_id: int, data: bytes, *, is_rx: bool, fd: bool = True
    ) -> None:
        """Log a raw frame (``make_frame`` flags: 11-bit id, FD with BRS unless ``fd=False``)."""
        self.log_message(make_frame(frame_id, data, fd=fd), tick, channel, is_rx=is_rx)

    def tx(self, tick: int, channel: str, msg: can.Message) -> None:
        self.log_message(msg, tick, channel, is_rx=False)

    def rx(self, tick: int, channel: str, msg: can.Message) -> None:
        self.log_message(msg, tick, channel, is_rx=True)

    @staticmethod
    def _restamp(msg: can.Message, t: float, channel: str | int, is_rx: bool) -> can.Message:
        return can.Message(
            timestamp=t,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            channel=channel,
            dlc=msg.dlc,
            data=msg.data,
            is_fd=msg.is_fd,
            is_rx=is_rx,
            bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator,
            check=False,
        )

    def channel_names(self) -> dict[int, str]:
        """BLF channel number -> name, for ``read_log(..., channel_names=...)``."""
        return {n: name for name, n in self.channel_numbers.items()}

    def close(self) -> None:
        """Flush and close every file, then write the sidecar (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._log is not None:
            self._log.close()
        if self._blf is not None:
            self._blf.stop()
        if self._metadata is not None:
            files = [p.name for p in self.paths.values()]
            meta = {**self._metadata, "channels": list(self.channel_numbers), "files": files}
            try:
                self.metadata_path.write_text(
                    json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8"
                )
            except OSError as exc:
                raise InputError(f"cannot write {self.metadata_path}: {exc.strerror}") from None

    def __enter__(self) -> FrameLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: str | Path, *, channel_names: Mapping[int, str] | None = None) -> list[can.Message]:
    """All frames of a ``.log`` (candump) or ``.blf`` file, in file order.

    Parameters
    ----------
    path : path
    channel_names : mapping int -> str, optional
        For BLF, turn channel numbers back into names (``FrameLogger.channel_names()``; by default
        the numbering of ``DEFAULT_CHANNELS``). Numbers not in the mapping stay integers.

    Raises
    ------
    InputError
        Missing file, unknown extension, or a file the reader cannot parse.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        if suffix == ".log":
            text = p.read_text(encoding="ascii", errors="replace")
            lines = "".join(ln for ln in text.splitlines(keepends=True) if not ln.lstrip().startswith("#"))
            with can.CanutilsLogReader(io.StringIO(lines)) as reader:
                return list(reader)
        if suffix == ".blf":
            names = dict(enumerate(DEFAULT_CHANNELS)) if channel_names is None else dict(channel_names)
            with can.BLFReader(p) as reader:
                msgs = list(reader)
            for m in msgs:
                m.channel = names.get(m.channel, m.channel)
            return msgs
    except OSError as exc:
        raise InputError(f"cannot read frame log {p}: {exc.strerror or exc}") from None
    except (ValueError, IndexError, struct.error, zlib.error, BLFParseError, can.CanError) as exc:
        raise InputError(f"cannot parse frame log {p}: {exc}") from None
    raise InputError(f"frame log {p}: expected a .log or .blf file")
