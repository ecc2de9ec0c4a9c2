"""The SIL lock-step handshake: ``SilSyncPlant`` / ``SilSyncCtrl`` frames (DBC, ``SilOnly 1``).

Per tick k, each node sends its data frames of tick k and then its SilSync frame with ``Tick = k``;
the peer processes tick k (the plant: tick k + 1) only when it has seen that SilSync. A python-can
bus (SocketCAN, virtual) delivers the frames of one sender in order, so everything sent before
SilSync(k) has arrived when SilSync(k) arrives, and a dropped, delayed or corrupted *data* frame
(fault injection never touches SilSync) cannot stall or skew the loop: the handshake survives it.

Start: the controller node sends ``READY`` (every ``ready_period_s`` until the plant's tick 0
arrives); the plant waits for one before tick 0. End: the plant marks its last tick ``END`` and
both stop after it. ``ABORT`` says the sender gives up (the peer stops with an error).

The SilSync frames carry E2E protection like every frame; a SilSync that fails its CRC is an
error of the rig (never injected), so it aborts the run instead of being tolerated.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import numpy as np

from hil.bus import RX_MAX_FRAMES_PER_CALL, BusStats, make_frame, malformed, send_frame
from rt.codec import E2E_ERROR_CRC, E2E_ERROR_LENGTH, E2E_UNKNOWN_ID, FrameCodec
from rt.enums import PHASE_ABORT, PHASE_END, PHASE_NAMES, PHASE_READY, PHASE_RUN, TICK_NS  # noqa: F401

PLANT_SYNC_ID = 0x7F0
CTRL_SYNC_ID = 0x7F1
SYNC_IDS = frozenset((PLANT_SYNC_ID, CTRL_SYNC_ID))
#: the DBC's SilSync*_Phase values (rt.enums; PHASE_NAMES re-exported) under this module's short names
RUN, END, ABORT, READY = PHASE_RUN, PHASE_END, PHASE_ABORT, PHASE_READY
TICK_MODULO = 1 << 32


class LockstepError(RuntimeError):
    """The handshake broke: peer silent past the timeout, aborted, or a tick out of order."""


class SyncTimeout(LockstepError):
    """No SilSync from the peer within the timeout."""


class SyncCodec:
    """Encode/decode one node's outgoing SilSync and the peer's incoming one (E2E like all frames).

    Parameters
    ----------
    own_id, peer_id : int
        CAN ids of this node's and the peer's SilSync frame.
    """

    def __init__(self, own_id: int, peer_id: int) -> None:
        self.codec = FrameCodec()
        self.own_id, self.peer_id = own_id, peer_id
        self._own = self.codec.index_of(own_id)
        self._peer = self.codec.index_of(peer_id)
        if self._own < 0 or self._peer < 0:
            raise ValueError("the DBC tables lack the SilSync frames (regenerate rt/_generated/frames.py)")
        names = self.codec.signal_names(self._own)
        self._pos = tuple(names.index(f"{self.codec.frame_name(self._own)}_{s}")
                          for s in ("Phase", "Tick", "Frames"))
        self._vals = np.zeros(len(names))
        self._out = np.zeros(len(self.codec.signal_names(self._peer)))
        self._buf = bytearray(8)

    def encode(self, tick: int, phase: int = RUN, n_frames: int = 0) -> bytes:
        """Payload of this node's SilSync for ``tick`` (100 us ticks, taken modulo 2**32)."""
        v, p = self._vals, self._pos
        v[p[0]], v[p[1]], v[p[2]] = phase, tick % TICK_MODULO, min(n_frames, 255)
        self.codec.encode(self._own, v, self._buf)
        return bytes(self._buf)

    def decode(self, data: bytes) -> tuple[int, int, int]:
        """(tick, phase, n_frames) of a peer SilSync payload.

        Raises
        ------
        LockstepError
            CRC or length wrong (the rig's own frame: never tolerated).
        """
        st = self.codec.decode(self.peer_id, data, len(data), self._out)
        if st in (E2E_ERROR_CRC, E2E_ERROR_LENGTH, E2E_UNKNOWN_ID) or st > 3:
            raise LockstepError(f"SilSync {self.peer_id:#05x} failed its E2E check (status {st})")
        o, p = self._out, self._pos
        return int(o[p[1]]), int(o[p[0]]), int(o[p[2]])


def wait_sync(
    recv: Callable[[float], tuple[int, bytes] | None],
    sync: SyncCodec,
    tick: int,
    sink: Callable[[int, bytes], object],
    *,
    timeout_s: float,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Hand every data frame to ``sink`` until the peer's SilSync for ``tick`` arrives.

    Parameters
    ----------
    recv : callable(timeout_s) -> (frame_id, payload) or None
        One frame from the bus (None on timeout).
    sync : SyncCodec
    tick : int
        The tick (100 us) whose SilSync ends the wait.
    sink : callable(frame_id, payload)
        Receives every frame in arrival order, the peer's SilSync frames included (for the log);
        own SilSync echoes never reach it.
    timeout_s : float
        Wall-clock seconds of silence after which the peer counts as gone.

    Returns
    -------
    int
        The phase of that SilSync (``RUN`` or ``END``).

    Raises
    ------
    LockstepError
        Timeout, ``ABORT``, or a SilSync for a later tick (one was lost: determinism is gone).
    """
    want = tick % TICK_MODULO
    deadline = clock() + timeout_s
    while True:
        left = deadline - clock()
        if left <= 0:
            raise SyncTimeout(f"no SilSync {sync.peer_id:#05x} for tick {tick} within {timeout_s:g} s")
        got = recv(left)
        if got is None:
            continue
        fid, data = got
        if fid in SYNC_IDS and fid != sync.peer_id:
            continue  # our own SilSync echoed by a bus with receive_own_messages
        sink(fid, data)
        if fid == sync.peer_id:
            t, phase, _n = sync.decode(data)
            if phase == READY:
                continue  # a repeated start announcement
            if phase == ABORT:
                raise LockstepError(f"the peer aborted at tick {t}")
            if t == want:
                return phase
            raise LockstepError(f"SilSync for tick {t} while waiting for tick {tick}")
        deadline = clock() + timeout_s  # traffic: the peer is alive


def wait_ready(recv, sync: SyncCodec, *, timeout_s: float, clock=time.monotonic) -> bytes:
    """Plant side: block until the controller's READY SilSync arrives (other frames are dropped);
    returns its payload (for the log)."""
    deadline = clock() + timeout_s
    while (left := deadline - clock()) > 0:
        got = recv(left)
        if got is not None and got[0] == sync.peer_id and sync.decode(got[1])[1] == READY:
            return got[1]
    raise SyncTimeout(f"the controller node sent no READY within {timeout_s:g} s")


# ------------------------------------------------------------------------------------ bus glue

#: record channels, in the order frames of one tick are merged into frames.log (the plant consumes
#: the controller's step k-1 output, then sends; the controller receives, then sends). The node
#: channels are what a node produced (tx, before link faults) and took in (rx); ``bus`` and
#: ``attack`` are the bus recorder's: every frame put on the bus in that tick (after the link's
#: faults), the attacker's frames (``hil.faults`` attacks) on ``attack``
PLANT_RX, PLANT_TX, CTRL_RX, CTRL_TX, BUS, ATTACK = 0, 1, 2, 3, 4, 5
CHANNEL_NAMES = ("plant_rx", "plant_tx", "ctrl_rx", "ctrl_tx", "bus", "attack")
#: which link (fault-injection direction) carries which frame; SilSync frames are on neither
DIRECTIONS = {"plant->ctrl": ("BeltEncoder", "CrashSensor", "ActuatorStatus", "PreCrash", "OccupantClass"),
              "ctrl->plant": ("ActuatorCmd", "CtrlStatus")}


class FrameRecord:
    """Every frame a node saw, as (tick, channel, frame_id, payload) rows (100 us ticks).

    Appending is the only work in the tick loop; the runner turns the rows into frames.log/BLF
    after the run, so no file I/O happens while the nodes run.
    """

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, int, bytes]] = []

    def add(self, tick: int, channel: int, frames) -> None:
        rows = self.rows
        for fid, data in frames:
            rows.append((tick, channel, fid, data))

    def arrays(self) -> dict[str, np.ndarray]:
        """Column arrays for an npz side file (payloads zero-padded to 64 bytes)."""
        n = len(self.rows)
        data = np.zeros((n, 64), dtype=np.uint8)
        for i, (_t, _c, _f, d) in enumerate(self.rows):
            data[i, : len(d)] = np.frombuffer(d, dtype=np.uint8)
        return {"frame_tick": np.array([r[0] for r in self.rows], dtype=np.int64),
                "frame_channel": np.array([r[1] for r in self.rows], dtype=np.int8),
                "frame_id": np.array([r[2] for r in self.rows], dtype=np.int64),
                "frame_len": np.array([len(r[3]) for r in self.rows], dtype=np.int64),
                "frame_data": data}


def rows_from_arrays(z) -> list[tuple[int, int, int, bytes]]:
    """Inverse of :meth:`FrameRecord.arrays`."""
    return [(int(t), int(c), int(f), bytes(d[:n])) for t, c, f, n, d in
            zip(z["frame_tick"], z["frame_channel"], z["frame_id"], z["frame_len"], z["frame_data"],
                strict=True)]


class BusPort:
    """A node's python-can bus as (frame_id, payload) pairs, with counters.

    Malformed frames (error, remote, 29-bit, an 11-bit ID above 0x7FF) are counted in
    ``stats.errors`` and skipped; a send failure is counted, not raised (the receiver's E2E timeout
    reports it). Every receive call reads at most ``max_frames`` frames from the bus (malformed ones
    included), so a flooding node cannot hold a tick; a call stopped by that bound counts in
    ``stats.rx_limited`` and leaves the rest queued for the next call.

    Parameters
    ----------
    bus : can.BusABC
    max_frames : int
        Bus reads per :meth:`recv` / :meth:`drain` call, >= 1 (default ``hil.bus.RX_MAX_FRAMES_PER_CALL``).
    """

    def __init__(self, bus, max_frames: int | None = None) -> None:
        max_frames = RX_MAX_FRAMES_PER_CALL if max_frames is None else max_frames
        if not (isinstance(max_frames, int) and max_frames >= 1):
            raise ValueError(f"max_frames must be an integer >= 1, got {max_frames!r}")
        self.bus = bus
        self.max_frames = max_frames
        self.stats = BusStats()

    def send(self, fid: int, data: bytes) -> None:
        send_frame(self.bus, make_frame(fid, data), self.stats, timeout=0.1)

    def _read(self, timeout_s: float, budget: int) -> tuple[tuple[int, bytes] | None, int]:
        """(frame or None, bus reads used): None with ``reads == budget`` and a frame still possible
        means the budget ran out; otherwise the bus was empty, timed out or failed."""
        for used in range(1, budget + 1):
            try:
                msg = self.bus.recv(timeout=max(timeout_s, 0.0))
            except (can.CanError, OSError, ValueError) as exc:
                self.stats.error(f"recv: {exc}")
                return None, -1
            if msg is None:
                return None, -1
            bad = malformed(msg)
            if bad is not None:
                self.stats.error(f"rx {bad}")
                timeout_s = 0.0  # only the first read waits: the skipped frame was traffic
                continue
            self.stats.rx += 1
            return (msg.arbitration_id, bytes(msg.data)), used
        return None, budget

    def recv(self, timeout_s: float) -> tuple[int, bytes] | None:
        """The next well-formed frame, waiting up to ``timeout_s`` seconds for the first read; None on
        timeout, a receive error, or after ``max_frames`` malformed frames in a row."""
        got, used = self._read(timeout_s, self.max_frames)
        if got is None and used == self.max_frames:
            self.stats.rx_limited += 1
        return got

    def drain(self, sink) -> int:
        """Hand the frames already queued to ``sink(frame_id, payload)``, without waiting, at most
        ``max_frames`` bus reads; returns the number of frames handed over."""
        left, n = self.max_frames, 0
        while left > 0:
            got, used = self._read(0.0, left)
            if got is None:
                if used != left:
                    return n  # queue empty (or a receive error, counted)
                break
            sink(*got)
            n += 1
            left -= used
        self.stats.rx_limited += 1
        return n


def make_link(faults, direction: str, seed: int, key: bytes | None = None):
    """The fault injector of one link direction (``hil.faults``), or None when no fault acts on it.

    Seeds: direction ``plant->ctrl`` draws from SeedSequence([seed, 1]), ``ctrl->plant`` from
    [seed, 2]: independent of the sensor noise (seed) and of each other. ``key`` is the sending
    node's SecOC key (None: the published ``rt.secoc.TEST_KEY``): a source fault's changed frame is
    signed by its sender.
    """
    from hil.faults import FaultInjector, value_override
    from rt.e2e import crc8_sae_j1850

    faults = [f for f in faults if f.kind != "actuator_fault"]
    if not faults:
        return None
    hook = value_override if any(f.kind == "value" for f in faults) else None
    frames = FrameCodec()
    ids = {frames.frame_name(i): frames.frame_id(i) for i in range(frames.n_frames)}
    from rt._generated.frames import FRAMES

    data_ids = {f["frame_id"]: f["e2e_data_id"] for f in FRAMES}
    signal_frames = {s[0]: f["name"] for f in FRAMES for s in f["signals"]}
    from rt.secoc import TEST_KEY, Authenticator, secured_data_ids

    signer = Authenticator(TEST_KEY if key is None else key, secured_data_ids(FRAMES)).sign
    ss = np.random.SeedSequence([seed, 1 if direction == "plant->ctrl" else 2])
    return FaultInjector(faults, ids, direction, ss, crc8_sae_j1850, data_ids, directions=DIRECTIONS,
                         encode_override=hook, signal_frames=signal_frames, signer=signer)


#: ``Pacer``'s busy-wait before each deadline (ns) where nothing else is said (hil.node_glue's spins)
SPIN_NS = 50_000


class Pacer:
    """Absolute 100 us deadlines on CLOCK_MONOTONIC (shared by every process of the host).

    ``deadline_k = t0 + k * period``: each deadline follows from the start, never from the
    previous wake-up, so lateness never accumulates into drift. :meth:`wait` sleeps until
    ``spin_ns`` before the deadline (the OS wakes up to ~80 us late) and busy-waits the rest.

    Parameters
    ----------
    t0_ns : int
        Deadline of tick 0, ``time.monotonic_ns()`` clock.
    n : int
        Ticks whose lateness is kept (preallocated).
    period_ns : int
        Deadline spacing (ns), default the core's tick.
    spin_ns : int
        Busy-wait before each deadline (ns), default 50 us (covers most of the sleep's wake-up jitter).
    """

    def __init__(self, t0_ns: int, n: int, period_ns: int = TICK_NS, spin_ns: int = SPIN_NS) -> None:
        self.t0_ns, self.period_ns, self.spin_ns = t0_ns, period_ns, spin_ns
        self.lateness_ns = np.zeros(n, dtype=np.int64)
        self.count = 0
        self.overruns = 0  # ticks whose work ended after the next tick's deadline

    def wait(self, tick: int) -> int:
        """Block until the deadline of ``tick``; returns the lateness (ns, >= 0) and records it."""
        deadline = self.t0_ns + tick * self.period_ns
        now = time.monotonic_ns()
        if deadline - now > self.spin_ns:
            time.sleep((deadline - now - self.spin_ns) * 1e-9)
        while (now := time.monotonic_ns()) < deadline:
            pass
        late = now - deadline
        if self.count < len(self.lateness_ns):
            self.lateness_ns[self.count] = late
        self.count += 1
        return late

    def done(self, tick: int) -> None:
        """Call when the work of ``tick`` is finished: counts an overrun if it crossed the next deadline."""
        if time.monotonic_ns() > self.t0_ns + (tick + 1) * self.period_ns:
            self.overruns += 1

    def figures(self) -> dict:
        """``ticks`` run, ``overruns`` and ``lateness_us`` {median, p99, p999, max} of tick starts (us)."""
        s = self.lateness_ns[: min(self.count, len(self.lateness_ns))]
        lat = dict.fromkeys(("median", "p99", "p999", "max"), 0.0)
        if s.size:
            p50, p99, p999 = np.percentile(s, [50.0, 99.0, 99.9])
            lat = {"median": float(p50) / 1e3, "p99": float(p99) / 1e3, "p999": float(p999) / 1e3,
                   "max": float(s.max()) / 1e3}
        return {"ticks": int(self.count), "overruns": int(self.overruns), "lateness_us": lat}
