"""Every frame the nodes send or receive, logged as candump ``.log`` and Vector BLF.

Timestamps are simulation time (tick * 100 us), not wall-clock time, so two lock-step runs with the
same input give byte-identical ``.log`` files. The channel name says who saw the frame and which
way (``ctrl_rx``, ``plant_tx``, ...); the ``R``/``T`` flag of the candump line and the BLF direction
bit say the same.

Format facts this relies on (python-can 4.6 sources, checked by tests/test_framelog.py):

- candump ``.log`` writes CAN FD as ``ID##F<data>`` with F the flags nibble (BRS 1, ESI 2), and the
  timestamp with ``%f``: 1 us resolution, enough for 100 us ticks.
- candump ``.log`` has no header; ``header`` is written as one ``#`` comment line first (it names
  the SecOC key a run used), which :func:`read_log` skips (python-can's reader does not).
- BLF stores channels as integers, so named channels are numbered (``channel_numbers``; the four
  names of ``DEFAULT_CHANNELS`` always get 0..3). Object timestamps are relative to the file's
  start time, which python-can takes from the first frame rounded down to 1 ms and stores in the
  header only if it looks like a Unix time; sim time would lose that offset, so the writer's start
  is pinned to 0.
"""

from __future__ import annotations

import io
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


def tick_time_s(tick: int) -> float:
    """Simulation time of ``tick`` in seconds (the core's tick); divides so one second of ticks is 1.0."""
    return tick / TICKS_PER_S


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
        next numbers in order of first use.
    header : str, optional
        One line written as a ``#`` comment at the top of the ``.log`` (one line: newlines become
        spaces).
    """

    def __init__(
        self,
        path_base: str | Path,
        formats: Iterable[str] = FORMATS,
        *,
        channels: Iterable[str] = DEFAULT_CHANNELS,
        header: str | None = None,
    ):
        formats = tuple(formats)
        bad = [f for f in formats if f not in FORMATS]
        if bad or not formats:
            raise InputError(f"frame log formats {formats!r}: expected some of {', '.join(FORMATS)}")
        base = Path(path_base)
        self.paths: dict[str, Path] = {f: base.with_name(base.name + "." + f) for f in formats}
        self.channel_numbers: dict[str, int] = {}
        for name in channels:
            self.channel_numbers.setdefault(name, len(self.channel_numbers))
        self.frames = 0
        self._writers: list[can.io.generic.MessageWriter] = []
        try:
            if "log" in self.paths:
                self._log = can.CanutilsLogWriter(self.paths["log"])
                self._writers.append(self._log)
                if header:
                    self._log.file.write("# " + " ".join(str(header).split()) + "\n")
            else:
                self._log = None
            if "blf" in self.paths:
                self._blf = can.BLFWriter(self.paths["blf"])
                self._blf.start_timestamp = 0.0  # see module docstring: keep sim time absolute
                self._writers.append(self._blf)
            else:
                self._blf = None
        except OSError as exc:
            self.close()
            raise InputError(f"cannot write frame log {base}: {exc.strerror}") from None

    def log_message(self, msg: can.Message, tick: int, channel: str, *, is_rx: bool) -> None:
        """Log ``msg`` as seen on ``channel`` at ``tick`` (100 us); ``msg`` itself is not changed.

        python-can's writers read ``timestamp``, ``channel`` and ``is_rx`` from the message, so a
        shallow copy carries the sim-time values (a received message keeps its bus timestamp).
        """
        t = tick_time_s(tick)
        if self._log is not None:
            self._log.on_message_received(self._restamp(msg, t, channel, is_rx))
        if self._blf is not None:
            number = self.channel_numbers.setdefault(channel, len(self.channel_numbers))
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
        """Flush and close every file (idempotent)."""
        while self._writers:
            self._writers.pop().stop()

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
