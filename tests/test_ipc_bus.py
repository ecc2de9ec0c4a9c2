"""hil.ipc_bus: the cross-process python-can interface (``ipc``) the SIL node processes use without vcan."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid

import can
import pytest

from hil.bus import open_bus, parse_bus_spec
from hil.ipc_bus import ABSTRACT_PREFIX, IpcBus
from rt.errors import InputError

#: the peer process: open the channel, say so, send every frame it receives back (own frames of one
#: sender in order), stop at id 0x7FF
ECHO = """
import sys, can
with can.Bus(interface="ipc", channel=sys.argv[1]) as bus:
    print("open", flush=True)
    while True:
        m = bus.recv(30)
        if m is None or m.arbitration_id == 0x7FF:
            break
        bus.send(m)
"""


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:10]}"


def _frames() -> list[can.Message]:
    out = []
    for i, n in enumerate((0, 1, 8, 12, 16, 20, 24, 32, 48, 64)):
        fd = n > 8 or i % 2 == 0
        out.append(can.Message(arbitration_id=0x100 + i, data=bytes((i + j) % 256 for j in range(n)),
                               is_extended_id=False, is_fd=fd, bitrate_switch=fd and i % 3 != 0,
                               error_state_indicator=fd and i == 4))
    out.append(can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True))
    out.append(can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False))
    return out * 30  # a few hundred frames: order must hold beyond one socket buffer's worth


def _same(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, bytes(a.data), a.dlc, a.is_extended_id, a.is_fd, a.bitrate_switch,
            a.error_state_indicator, a.is_remote_frame) == (
            b.arbitration_id, bytes(b.data), b.dlc, b.is_extended_id, b.is_fd, b.bitrate_switch,
            b.error_state_indicator, b.is_remote_frame)


def _echo_peer(channel: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", ECHO, channel], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "open"
    return p


@pytest.mark.parametrize("peer_first", [True, False])
def test_frames_round_trip_in_order_between_two_processes(peer_first):
    chan = _channel()
    peer = _echo_peer(chan) if peer_first else None
    try:
        with can.Bus(interface="ipc", channel=chan) as bus:
            assert isinstance(bus, IpcBus)  # resolved by name through python-can's plugin entry point
            if peer is None:
                peer = _echo_peer(chan)
            sent = _frames()
            got = []
            for m in sent:
                bus.send(m, timeout=5)
                # read as we go: the echo's socket buffer is bounded, like any bus's
                while (r := bus.recv(0)) is not None:
                    got.append(r)
            while len(got) < len(sent) and (r := bus.recv(10)) is not None:
                got.append(r)
            bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
        assert len(got) == len(sent)
        assert all(_same(a, b) for a, b in zip(sent, got, strict=True))
        assert all(m.is_rx and m.channel == chan for m in got)
        assert peer.wait(timeout=30) == 0
    finally:
        if peer is not None and peer.poll() is None:
            peer.kill()
            peer.wait()


def test_a_vanished_peer_gives_a_timeout_on_recv_and_an_error_on_send():
    chan = _channel()
    with can.Bus(interface="ipc", channel=chan) as bus:
        peer = _echo_peer(chan)
        bus.send(can.Message(arbitration_id=0x10, data=b"ab", is_extended_id=False))
        assert bytes(bus.recv(10).data) == b"ab"
        peer.kill()  # a crash: no goodbye
        peer.wait()
        assert bus.recv(0.05) is None  # the bus went silent: the timeout, not a hang or a traceback
        assert bus.peer_closed
        with pytest.raises(can.CanOperationError, match="peer has closed"):
            bus.send(can.Message(arbitration_id=0x10, data=b"cd", is_extended_id=False))
        with pytest.raises(can.CanOperationError, match="never return"):
            bus.recv(None)  # no timeout on a bus nobody can speak on again: refused, not a hang


def test_recv_honours_its_timeout_without_a_peer():
    with can.Bus(interface="ipc", channel=_channel()) as bus:
        t0 = time.monotonic()
        assert bus.recv(0.05) is None
        assert time.monotonic() - t0 >= 0.05
        assert bus.recv(0) is None
        bus.send(can.Message(arbitration_id=0x10, is_extended_id=False))  # alone: reaches nobody


def test_receive_own_messages_as_the_virtual_bus():
    chan = _channel()
    with can.Bus(interface="ipc", channel=chan, receive_own_messages=True) as a, \
            can.Bus(interface="ipc", channel=chan) as b:
        a.send(can.Message(arbitration_id=0x20, data=b"x", is_extended_id=False))
        b.send(can.Message(arbitration_id=0x30, data=b"y", is_extended_id=False))
        own = a.recv(1)
        assert (own.arbitration_id, own.is_rx) == (0x20, False)
        other = a.recv(1)
        assert (other.arbitration_id, other.is_rx) == (0x30, True)
        got_b = b.recv(1)
        assert got_b.arbitration_id == 0x20 and b.recv(0) is None  # b echoes nothing of its own


def test_a_third_bus_on_a_channel_is_told_it_is_busy():
    chan = _channel()
    with can.Bus(interface="ipc", channel=chan) as a, can.Bus(interface="ipc", channel=chan) as b, \
            can.Bus(interface="ipc", channel=chan) as c:
        b.send(can.Message(arbitration_id=0x20, is_extended_id=False))
        assert a.recv(1).arbitration_id == 0x20
        assert a.recv(0.05) is None  # the listener turns the third away while it waits
        with pytest.raises(can.CanOperationError, match="already joins two buses"):
            c.recv(1)


def test_channel_in_the_filesystem_and_bad_channels(tmp_path):
    path = str(tmp_path / "link.sock")
    with can.Bus(interface="ipc", channel=path) as a, can.Bus(interface="ipc", channel=path) as b:
        a.send(can.Message(arbitration_id=0x55, data=b"\x07", is_extended_id=False))
        assert bytes(b.recv(1).data) == b"\x07"
    assert not (tmp_path / "link.sock").exists()  # the listener removes its socket file
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="ipc", channel="")
    with pytest.raises(InputError, match="cannot open ipc channel") as exc:
        open_bus(parse_bus_spec(f"ipc:{tmp_path}/no/such/dir/x.sock"))
    assert "\n" not in str(exc.value)


def test_bus_spec_names_the_interface():
    spec = parse_bus_spec("ipc:0")
    assert (spec.kind, spec.channel, spec.describe()) == ("ipc", "0", "ipc:0")  # a name, not an int
    assert parse_bus_spec("ipc").channel is None  # the SIL runner picks a private name


def _late_listener(channel: str, delay_s: float):
    """A socket bound to the channel's abstract name that calls listen only ``delay_s`` later: what
    a bus opening on a loaded machine looks like between its bind and its listen."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.bind("\0" + ABSTRACT_PREFIX + channel)
    t = threading.Timer(delay_s, s.listen, args=(4,))
    t.start()
    return s, t


def test_a_bus_connects_to_a_listener_that_listens_late():
    """A refused connect is retried with pauses (``hil.ipc_bus.OPEN_PAUSES_S``, about 1.7 s): three
    immediate attempts, as before, lost this race on a loaded machine and failed a whole SIL run."""
    from hil.ipc_bus import OPEN_PAUSES_S

    assert len(OPEN_PAUSES_S) == 40 and abs(sum(OPEN_PAUSES_S) - 1.731) < 1e-9
    chan = _channel()
    lst, t = _late_listener(chan, 0.2)
    try:
        t0 = time.monotonic()
        bus = IpcBus(channel=chan)
        try:
            assert bus._peer is not None and bus._listener is None  # it connected: the late one listens
            assert time.monotonic() - t0 >= 0.2
        finally:
            bus.shutdown()
    finally:
        t.join()
        lst.close()


# the C programs' side of the same rendezvous (templates/ab_canio.h.in), opened by a tiny program
_C_OPEN = r"""
#define _GNU_SOURCE
#include "ab_canio.h"
int main(int argc, char **argv)
{
    ab_bus_t b;
    char err[256];
    if (argc != 2 || ab_bus_open(&b, argv[1], err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", argc == 2 ? err : "usage: open SPEC");
        return 2;
    }
    puts(b.lst >= 0 ? "listener" : "peer");
    ab_bus_close(&b);
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_a_c_program_connects_to_a_listener_that_listens_late():
    from sim.codegen.c_main import CANIO, CANIO_HEADER, CLOCK, CLOCK_HEADER
    from sim.common import cbuild

    files = {"open.c": _C_OPEN, CANIO_HEADER: CANIO.read_text(encoding="utf-8"),
             CLOCK_HEADER: CLOCK.read_text(encoding="utf-8")}
    # the node programs' flags (sim.codegen.c_plant, c_main): the header's static functions that this
    # program does not call are not an error here
    exe = cbuild.build_program("the ipc open test", "abipcopen", files, ("open.c",), cbuild.FP_CFLAGS,
                               ("-lm",))
    chan = _channel()
    lst, t = _late_listener(chan, 0.2)
    try:
        r = subprocess.run([str(exe), f"ipc:{chan}"], capture_output=True, text=True, timeout=30)
    finally:
        t.join()
        lst.close()
    assert (r.returncode, r.stdout.strip(), r.stderr) == (0, "peer", "")
    # nobody ever listens: the program gives up after its pauses, in one line
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    chan = _channel()
    s.bind("\0" + ABSTRACT_PREFIX + chan)
    try:
        t0 = time.monotonic()
        r = subprocess.run([str(exe), f"ipc:{chan}"], capture_output=True, text=True, timeout=30)
        took = time.monotonic() - t0
    finally:
        s.close()
    assert r.returncode == 2 and r.stderr == f"ipc channel {chan}: Connection refused\n"
    assert 1.7 <= took < 10.0
