"""A python-can interface between two processes of one host: ``can.Bus(interface="ipc", channel=NAME)``.

For a host without SocketCAN vcan (the SIL's two node processes, ``activebelt sil --bus ipc:NAME``):
a CAN FD link of two nodes over a Unix ``SOCK_SEQPACKET`` socket, one socket message per frame, so
the frames of one sender arrive whole and in order (the lock-step handshake relies on it). It is
registered through python-can's plugin entry point (``can.interface`` in pyproject.toml).

Rendezvous: the channel names the socket, an abstract-namespace name (Linux; nothing left on disk)
or, if it holds a ``/``, a filesystem path. The first bus to open binds the name and listens, the
second connects; either may start first. The listener accepts its peer whenever it next sends or
receives (no thread: nothing competes with a 10 kHz loop for the interpreter). A third bus on a busy
channel is told so and gets ``CanOperationError`` on its first send or receive.

Semantics as python-can's ``virtual`` bus where they apply: a frame sent while no peer is connected
yet reaches nobody; ``receive_own_messages`` echoes sent frames to the sender (``is_rx`` False);
``recv(timeout)`` waits at most ``timeout`` seconds. Once the peer has closed (or died), the bus is
silent: ``recv`` drains what the peer sent and then times out, ``send`` raises ``CanOperationError``.

Wire format of a frame message: ``<IdBB`` header (arbitration id, sender timestamp in s, flags, data
length) and the data bytes; flags are the ``FLAG_*`` bits below. One-byte messages are the
listener's welcome / channel-busy notices.
"""

from __future__ import annotations

import collections
import errno
import os
import select
import socket
import struct
import time
from copy import copy

import can

HEADER = struct.Struct("<IdBB")
MAX_DATA = 64
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD, FLAG_BRS, FLAG_ESI = (1 << i for i in range(6))
WELCOME, BUSY = b"\x01", b"\x02"
ABSTRACT_PREFIX = "python-can-ipc:"
#: send buffer: a peer may fall this far behind (~1 kB per queued frame) before send waits
SNDBUF_BYTES = 1 << 20
#: the pause before each attempt to open a channel (s): 40 attempts, about 1.7 s in all (``IpcBus._open``;
#: the C programs' ``ab_io_open_ipc`` pauses the same)
OPEN_PAUSES_S = (0.0, 0.001, 0.002, 0.004, 0.008, 0.016) + (0.05,) * 34


def address(channel: str) -> str:
    """The socket address of ``channel``: a path if it holds ``/``, else an abstract name."""
    if not isinstance(channel, str) or not channel:
        raise ValueError(f"ipc channel must be a non-empty name or path, got {channel!r}")
    return channel if "/" in channel else "\0" + ABSTRACT_PREFIX + channel


def pack(msg: can.Message, timestamp: float) -> bytes:
    """One socket message of ``msg`` (timestamp in s)."""
    data = bytes(msg.data or b"")
    flags = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
             | (FLAG_ERROR if msg.is_error_frame else 0) | (FLAG_FD if msg.is_fd else 0)
             | (FLAG_BRS if msg.bitrate_switch else 0) | (FLAG_ESI if msg.error_state_indicator else 0))
    # a remote frame carries no data but a DLC; every other frame's length is its data's
    n = msg.dlc if msg.is_remote_frame else len(data)
    if len(data) > MAX_DATA:
        raise ValueError(f"{len(data)} data bytes: a CAN FD frame carries at most {MAX_DATA}")
    return HEADER.pack(msg.arbitration_id, timestamp, flags, n) + data


def unpack(raw: bytes, channel: str) -> can.Message:
    """The frame of one socket message.

    Raises
    ------
    ValueError
        A message that is not a frame of this format.
    """
    if len(raw) < HEADER.size:
        raise ValueError(f"ipc message of {len(raw)} bytes is not a frame")
    fid, ts, flags, n = HEADER.unpack_from(raw)
    data = raw[HEADER.size:]
    remote = bool(flags & FLAG_REMOTE)
    if len(data) != (0 if remote else n):
        raise ValueError(f"ipc frame {fid:#x}: length {n} but {len(data)} data bytes")
    return can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=bool(flags & FLAG_EXTENDED),
                       is_remote_frame=remote, is_error_frame=bool(flags & FLAG_ERROR),
                       is_fd=bool(flags & FLAG_FD), bitrate_switch=bool(flags & FLAG_BRS),
                       error_state_indicator=bool(flags & FLAG_ESI), dlc=n, data=data,
                       channel=channel, is_rx=True, check=False)


class IpcBus(can.BusABC):
    """A CAN FD link of two processes over a Unix ``SOCK_SEQPACKET`` socket (module docstring).

    Parameters
    ----------
    channel : str
        Rendezvous name (abstract namespace) or socket path (contains ``/``).
    receive_own_messages : bool
        Echo sent frames back to this bus.
    fd : bool
        Accepted for python-can's ``can.Bus`` signature; the link always carries CAN FD.
    **kwargs
        Passed to ``can.BusABC`` (``can_filters``); unknown options are ignored as by python-can's
        own interfaces.

    Raises
    ------
    can.CanInitializationError
        The channel is unusable (bad name, path not creatable).
    """

    def __init__(self, channel: str, receive_own_messages: bool = False, fd: bool = True, **kwargs) -> None:
        try:
            self._addr = address(channel)
        except ValueError as exc:
            raise can.CanInitializationError(str(exc)) from None
        self.channel = channel
        self.channel_info = f"ipc channel {channel}"
        self.receive_own_messages = receive_own_messages
        self._own: collections.deque[can.Message] = collections.deque()
        self._listener: socket.socket | None = None
        self._peer: socket.socket | None = None
        self.peer_closed = False
        self._busy = False
        try:
            self._open()
        except OSError as exc:
            raise can.CanInitializationError(f"ipc channel {channel}: {exc}") from None
        super().__init__(channel=channel, **{k: v for k, v in kwargs.items() if k == "can_filters"})
        self._can_protocol = can.CanProtocol.CAN_FD

    # ----------------------------------------------------------------------- rendezvous

    def _open(self) -> None:
        """Listen on the name, or connect to the bus that already listens there. A refused connect
        means the listener has bound but not yet called listen (a loaded machine can hold it there
        for milliseconds), or it has gone: wait and try again (:data:`OPEN_PAUSES_S`, as the C
        programs' ``ab_io_open_ipc``)."""
        for pause in OPEN_PAUSES_S:
            if pause:
                time.sleep(pause)
            lst = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                lst.bind(self._addr)
            except OSError as exc:
                lst.close()
                if exc.errno != errno.EADDRINUSE:
                    raise
            else:
                lst.listen(4)
                lst.setblocking(False)
                self._listener = lst
                return
            s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                s.connect(self._addr)
            except (ConnectionRefusedError, FileNotFoundError):
                s.close()
                if not self._addr.startswith("\0"):
                    # a socket file nobody listens on (its owner died): take it over
                    try:
                        os.unlink(self._addr)
                    except FileNotFoundError:
                        pass
                continue
            self._set_peer(s)
            return
        raise OSError(errno.EADDRINUSE, "the name is taken but nobody accepts on it")

    def _set_peer(self, s: socket.socket) -> None:
        s.setblocking(False)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF_BYTES)
        except OSError:
            pass  # the system maximum applies: a smaller buffer only makes a lagging peer block sooner
        self._peer = s

    def _accept(self) -> None:
        """Listener: take a waiting connection as the peer; tell any further one the channel is busy."""
        while self._listener is not None:
            try:
                s, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            if self._peer is None and not self.peer_closed:
                self._set_peer(s)
                try:
                    s.send(WELCOME)
                except OSError:
                    pass  # it went away already: recv sees the EOF
            else:
                try:
                    s.send(BUSY)
                except OSError:
                    pass
                s.close()

    def _peer_gone(self) -> None:
        if self._peer is not None:
            self._peer.close()
        self._peer = None
        self.peer_closed = True

    def _check_open(self) -> None:
        if self._is_shutdown:
            raise can.CanOperationError(f"ipc channel {self.channel}: the bus is shut down")
        if self._busy:
            raise can.CanOperationError(f"ipc channel {self.channel} already joins two buses")

    # ----------------------------------------------------------------------- python-can API

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` to the peer; waits up to ``timeout`` s (None: forever) for buffer space.

        Raises
        ------
        can.CanOperationError
            The peer has closed, the channel is busy, or the buffer stayed full for ``timeout``.
        """
        self._check_open()
        if self._peer is None:
            self._accept()
        now = time.time()
        raw = pack(msg, now)
        if self.receive_own_messages:
            echo = copy(msg)
            echo.timestamp, echo.channel, echo.is_rx = now, self.channel, False
            self._own.append(echo)
        if self._peer is None:
            if self.peer_closed:
                raise can.CanOperationError(f"ipc channel {self.channel}: the peer has closed")
            return  # nobody on the link yet: the frame reaches nobody, as on a virtual bus alone
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._peer.send(raw)
                return
            except (BlockingIOError, InterruptedError):
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    raise can.CanOperationError(f"ipc channel {self.channel}: transmit buffer full "
                                                "(the peer does not read)") from None
                select.select([], [self._peer], [], left)
            except (BrokenPipeError, ConnectionResetError):
                self._peer_gone()
                raise can.CanOperationError(f"ipc channel {self.channel}: the peer has closed") from None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        if self._own:
            return self._own.popleft(), False
        end = None
        while True:
            if self._peer is None:
                self._accept()
            if self._peer is not None:
                try:
                    raw = self._peer.recv(HEADER.size + MAX_DATA + 1)
                except (BlockingIOError, InterruptedError):
                    raw = None
                except ConnectionResetError:
                    raw = b""
                if raw == b"":
                    self._peer_gone()
                elif raw == WELCOME:
                    continue
                elif raw == BUSY:
                    self._busy = True
                    self._peer_gone()
                    self._check_open()
                elif raw is not None:
                    try:
                        return unpack(raw, self.channel), False
                    except ValueError as exc:
                        raise can.CanOperationError(f"ipc channel {self.channel}: {exc}") from None
            if timeout is not None:
                if timeout <= 0:
                    return None, False  # the 10 kHz drain: no clock read, no system call more
                end = time.monotonic() + timeout if end is None else end
                left = end - time.monotonic()
                if left <= 0:
                    return None, False
            else:
                left = None
            if self.peer_closed and left is None:
                raise can.CanOperationError(f"ipc channel {self.channel}: the peer has closed; "
                                            "a receive without timeout would never return")
            waits = [s for s in (self._peer, self._listener) if s is not None]
            if waits:
                ready, _, _ = select.select(waits, [], [], left)
                if self._listener is not None and self._listener in ready:
                    self._accept()  # a peer to take, or a third bus to turn away
            else:
                time.sleep(left)  # a silent bus: the timeout is all that can happen

    def fileno(self) -> int:
        """The socket a ``can.Notifier`` can wait on (the peer's, else the listener's)."""
        s = self._peer or self._listener
        return s.fileno() if s is not None else -1

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        for s in (self._peer, self._listener):
            if s is not None:
                s.close()
        if self._listener is not None and not self._addr.startswith("\0"):
            try:
                os.unlink(self._addr)
            except OSError:
                pass
        self._peer = self._listener = None

    @staticmethod
    def _detect_available_configs() -> list[dict]:
        return []  # channels are names the user chooses


__all__ = ["IpcBus", "address", "pack", "unpack"]
