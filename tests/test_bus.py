"""hil.bus: spec parsing, python-can configuration, virtual FD exchange, clean open errors."""

import time

import can
import pytest

import hil.bus as bus_mod
from hil.bus import BusSpec, BusStats, make_frame, open_bus, parse_bus_spec, recv_until, send_frame
from rt.errors import InputError


@pytest.fixture
def no_can_config(monkeypatch, tmp_path):
    """No python-can configuration from the environment, can.rc or the user's files."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "none.conf")])


@pytest.fixture
def two_virtual(no_can_config):
    spec = BusSpec(kind="virtual", channel=f"test-{time.monotonic_ns()}")
    a, b = open_bus(spec), open_bus(spec)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_virtual_buses_exchange_fd_frames(two_virtual):
    a, b = two_virtual
    stats = BusStats()
    sent = [(0x010, bytes(range(8))), (0x020, bytes(8)), (0x7FF, bytes(range(64)))]
    for fid, data in sent:
        assert send_frame(a, make_frame(fid, data), stats)
    got = []
    assert recv_until(b, time.perf_counter() + 30.0, got.append, stats, max_frames=len(sent)) == 3
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == sent
    for m in got:
        assert m.is_fd and m.bitrate_switch and not m.is_extended_id and not m.is_remote_frame
        assert m.dlc == len(m.data)
    assert (stats.tx, stats.rx, stats.errors) == (3, 3, 0)
    assert a.recv(timeout=0) is None  # receive_own_messages is off


def test_make_frame_flags_and_checks():
    m = make_frame(0x30, bytearray(8))
    assert (m.is_extended_id, m.is_fd, m.bitrate_switch, m.dlc) == (False, True, True, 8)
    c = make_frame(0x30, memoryview(b"\x01\x02"), fd=False)
    assert (c.is_fd, c.bitrate_switch, c.dlc, bytes(c.data)) == (False, False, 2, b"\x01\x02")
    for fid, n, fd in [(0x800, 8, True), (-1, 8, True), (0x10, 9, True), (0x10, 12, False), (0x10, 65, True)]:
        with pytest.raises(ValueError):
            make_frame(fid, bytes(n), fd=fd)


def test_recv_until_survives_malformed_frames_and_sink_errors(two_virtual):
    a, b = two_virtual
    a.send(can.Message(arbitration_id=0x1234567, data=bytes(8), is_extended_id=True, is_fd=True))
    a.send(can.Message(arbitration_id=0x20, is_remote_frame=True, is_extended_id=False))
    a.send(can.Message(is_error_frame=True))
    a.send(make_frame(0x20, b"\x00"))  # the sink rejects it
    a.send(make_frame(0x20, bytes(8)))
    time.sleep(0.01)

    def sink(msg):
        if len(msg.data) != 8:
            raise ValueError("short frame")

    stats = BusStats()
    assert recv_until(b, 0.0, sink, stats) == 1  # deadline passed: a pure drain of the queue
    assert (stats.rx, stats.errors) == (1, 4)
    assert "short frame" in stats.last_error


@pytest.mark.parametrize("text, kind, channel", [
    ("virtual", "virtual", "activebelt"), ("virtual:x1", "virtual", "x1"),
    ("socketcan:vcan0", "socketcan", "vcan0"), ("socketcan", "socketcan", "vcan0"),
    (" SocketCAN:can1 ", "socketcan", "can1"), ("vm", "vm", None),
    ("pcan:PCAN_USBBUS1", "pcan", "PCAN_USBBUS1"), ("kvaser:0", "kvaser", 0),
    ("slcan:/dev/ttyACM0", "slcan", "/dev/ttyACM0"), ("slcan:COM3@115200", "slcan", "COM3@115200"),
    ("udp_multicast:239.74.163.2", "udp_multicast", "239.74.163.2"), ("pcan", "pcan", None),
])  # fmt: skip
def test_parse_good_specs(text, kind, channel):
    spec = parse_bus_spec(text)
    assert (spec.kind, spec.channel, spec.source) == (kind, channel, "spec")
    assert spec.interface == (None if kind == "vm" else kind)


@pytest.mark.parametrize("text, words", [
    ("", "expected auto"), ("foo:bar", "unknown interface 'foo'"), ("vcan0", "unknown interface 'vcan0'"),
    ("socketcan:", "empty channel"), ("auto:x", "auto takes no channel"), ("vm:1", "vm takes no channel"),
    (":vcan0", "expected auto"),
])  # fmt: skip
def test_parse_bad_specs(text, words):
    with pytest.raises(InputError, match=words) as info:
        parse_bus_spec(text)
    assert "\n" not in str(info.value)


def test_auto_without_config_or_vcan_is_virtual_with_notice(no_can_config, monkeypatch):
    monkeypatch.setattr(bus_mod, "_host_has_vcan", lambda: False)
    spec = parse_bus_spec("auto")
    assert (spec.kind, spec.channel, spec.source) == ("virtual", "activebelt", "auto")
    assert "virtual" in spec.notice and "\n" not in spec.notice
    monkeypatch.setattr(bus_mod, "_host_has_vcan", lambda: True)
    assert parse_bus_spec("auto") == BusSpec(kind="socketcan", channel="vcan0", source="auto")


def test_host_has_vcan_matches_this_kernel():
    # The CI host has no CAN in its kernel; the check must say so rather than raise.
    assert bus_mod._host_has_vcan() in (True, False)


def test_auto_honours_environment(no_can_config, monkeypatch):
    monkeypatch.setattr(bus_mod, "_host_has_vcan", lambda: True)  # config wins over vcan0
    monkeypatch.setenv("CAN_INTERFACE", "pcan")
    monkeypatch.setenv("CAN_CHANNEL", "PCAN_USBBUS2")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    spec = parse_bus_spec("auto")
    assert (spec.kind, spec.channel, spec.source) == ("pcan", "PCAN_USBBUS2", "environment")
    assert spec.options == {"bitrate": 500000}
    monkeypatch.setenv("CAN_INTERFACE", "nosuchcan")
    with pytest.raises(InputError, match="nosuchcan"):
        parse_bus_spec("auto")


def test_auto_honours_config_file(no_can_config, tmp_path):
    conf = tmp_path / "can.conf"
    conf.write_text("[default]\ninterface = kvaser\nchannel = 0\ndata_bitrate = 8000000\n")
    spec = parse_bus_spec("auto", config_path=conf)
    assert (spec.kind, spec.channel, spec.options) == ("kvaser", 0, {"data_bitrate": 8000000})
    assert BusSpec.from_environment(conf) == spec
    # python-can's default locations are honoured too (patched to the temp file here)
    can.util.CONFIG_FILES[:] = [str(conf)]
    assert parse_bus_spec("auto").kind == "kvaser"
    # an explicit spec is never overridden by the configuration
    assert parse_bus_spec("virtual").kind == "virtual"


def test_from_environment_none_when_unconfigured(no_can_config):
    assert BusSpec.from_environment() is None


def test_missing_socketcan_channel_fails_cleanly():
    if bus_mod._host_has_vcan():
        pytest.skip("this host has vcan0")
    with pytest.raises(InputError) as info:
        open_bus(parse_bus_spec("socketcan:vcan0"))
    msg = str(info.value)
    # "[Errno 97] Address family not supported" without AF_CAN, "[Errno 19] No such device" with it
    assert msg.startswith("cannot open socketcan channel vcan0: [Errno ")
    assert "\n" not in msg


def test_unknown_interface_and_missing_driver_fail_cleanly():
    with pytest.raises(InputError, match="cannot open nosuchcan channel x: .*nosuchcan"):
        open_bus(BusSpec(kind="nosuchcan", channel="x"))
    # a known interface whose vendor library is absent (pcanbasic is not installed on CI)
    try:
        open_bus(parse_bus_spec("pcan:PCAN_USBBUS1")).shutdown()
    except InputError as exc:
        assert str(exc).startswith("cannot open pcan channel PCAN_USBBUS1: ")
    with pytest.raises(InputError, match="resolved by the SIL runner"):
        open_bus(parse_bus_spec("vm"))


# ------------------------------------------------------------------------------ hil.lockstep.BusPort
class _FloodBus:
    """A bus whose receive queue never empties (a babbling node), counting reads."""

    def __init__(self, msg):
        self.msg, self.reads = msg, 0

    def recv(self, timeout=None):
        self.reads += 1
        return self.msg


def test_busport_drain_is_bounded_under_a_flood():
    from hil.lockstep import BusPort

    bus = _FloodBus(make_frame(0x20, bytes(8)))
    port = BusPort(bus, max_frames=50)
    got = []
    assert port.drain(lambda fid, data: got.append(fid)) == 50
    assert bus.reads == 50 and len(got) == 50
    assert (port.stats.rx, port.stats.rx_limited) == (50, 1)
    assert port.drain(lambda fid, data: None) == 50  # the next tick gets the same bounded share
    assert port.stats.rx_limited == 2


def test_busport_default_bound_and_malformed_flood():
    from hil.bus import RX_MAX_FRAMES_PER_CALL
    from hil.lockstep import BusPort

    junk = can.Message(arbitration_id=0x20, is_remote_frame=True, is_extended_id=False)
    bus = _FloodBus(junk)
    port = BusPort(bus)
    assert port.recv(1.0) is None  # malformed frames in a row: recv gives up at the bound, never hangs
    assert bus.reads == RX_MAX_FRAMES_PER_CALL
    assert port.drain(lambda fid, data: pytest.fail("a malformed frame reached the sink")) == 0
    assert bus.reads == 2 * RX_MAX_FRAMES_PER_CALL
    assert (port.stats.rx, port.stats.errors, port.stats.rx_limited) == (0, 2 * RX_MAX_FRAMES_PER_CALL, 2)
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="max_frames"):
            BusPort(bus, max_frames=bad)


def test_busport_refuses_ids_beyond_11_bits(two_virtual):
    from hil.lockstep import BusPort

    a, b = two_virtual
    # check=False: python-can would refuse to build it; a real controller can still deliver such a frame
    a.send(can.Message(arbitration_id=0x800, data=bytes(8), is_extended_id=False, is_fd=True, check=False))
    a.send(make_frame(0x7FF, bytes(8)))
    a.send(make_frame(0x010, bytes(8)))
    time.sleep(0.01)
    port = BusPort(b)
    got = []
    assert port.drain(lambda fid, data: got.append(fid)) == 2
    assert got == [0x7FF, 0x010]
    assert (port.stats.rx, port.stats.errors, port.stats.rx_limited) == (2, 1, 0)
    assert "0x800" in port.stats.last_error


def test_busport_drain_stops_on_an_empty_queue(two_virtual):
    from hil.lockstep import BusPort

    a, b = two_virtual
    for i in range(3):
        a.send(make_frame(0x20 + i, bytes(8)))
    time.sleep(0.01)
    port = BusPort(b, max_frames=3)
    got = []
    assert port.drain(lambda fid, data: got.append(fid)) == 3 and got == [0x20, 0x21, 0x22]
    port2 = BusPort(b, max_frames=10)
    assert port2.drain(lambda fid, data: None) == 0 and port2.stats.rx_limited == 0
    assert port.recv(0.0) is None and port.stats.rx_limited == 1  # the first drain hit its bound exactly


def test_recv_until_counts_a_bounded_stop():
    bus = _FloodBus(make_frame(0x20, bytes(8)))
    stats = BusStats()
    assert recv_until(bus, 0.0, lambda m: None, stats, max_frames=7) == 7
    assert (bus.reads, stats.rx_limited) == (7, 1)
