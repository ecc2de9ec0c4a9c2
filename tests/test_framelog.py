"""hil.framelog: candump .log and BLF round trips of mixed classical/FD frames in sim time."""

import re

import can
import numpy as np
import pytest

from hil.framelog import DEFAULT_CHANNELS, FrameLogger, read_log, tick_time_s
from rt.errors import InputError

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def mixed_frames(n=1000, seed=7):
    """(tick, channel, id, data, fd, brs, is_rx): classical and FD, every length, ids 0..0x7FF."""
    rng = np.random.default_rng(seed)
    channels = (*DEFAULT_CHANNELS, "logger")
    tick, out = 0, []
    for i in range(n):
        tick += int(rng.integers(0, 30))  # several frames per tick too (step 0)
        fd = bool(rng.integers(2))
        length = int(rng.choice(FD_LENGTHS)) if fd else int(rng.integers(0, 9))
        fid = (0, 0x7FF)[i] if i < 2 else int(rng.integers(0, 0x800))
        data = rng.integers(0, 256, length, dtype=np.uint8).tobytes()
        out.append(
            (
                tick,
                channels[i % len(channels)],
                fid,
                data,
                fd,
                fd and bool(rng.integers(2)),
                bool(rng.integers(2)),
            )
        )
    return out


def write(base, frames, formats=("log", "blf")):
    with FrameLogger(base, formats) as lg:
        for tick, ch, fid, data, fd, brs, is_rx in frames:
            if brs or not fd:
                lg.log(tick, ch, fid, data, is_rx=is_rx, fd=fd)
            else:  # FD without BRS: through log_message, as a received can.Message would come
                msg = can.Message(
                    arbitration_id=fid,
                    data=data,
                    is_extended_id=False,
                    is_fd=True,
                    bitrate_switch=False,
                    timestamp=12345.0,
                    channel="vcan0",
                )
                (lg.rx if is_rx else lg.tx)(tick, ch, msg)
                assert msg.timestamp == 12345.0 and msg.channel == "vcan0"  # not mutated
        names = lg.channel_names()
    return lg, names


@pytest.mark.parametrize("fmt", ["log", "blf"])
def test_round_trip_exact(tmp_path, fmt):
    frames = mixed_frames()
    lg, names = write(tmp_path / "run", frames)
    assert lg.frames == len(frames)
    got = read_log(lg.paths[fmt], channel_names=names)
    assert len(got) == len(frames)
    for (tick, ch, fid, data, fd, brs, is_rx), m in zip(frames, got, strict=True):
        assert (m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch, m.is_rx, m.channel) == (
            fid,
            data,
            fd,
            brs,
            is_rx,
            ch,
        )
        assert not m.is_extended_id and not m.is_remote_frame and not m.error_state_indicator
        assert m.dlc == len(data)
        assert abs(m.timestamp - tick * 100e-6) < (1e-6 if fmt == "log" else 1e-9)


def test_blf_default_channel_names(tmp_path):
    with FrameLogger(tmp_path / "x", ("blf",)) as lg:
        for i, ch in enumerate(DEFAULT_CHANNELS):
            lg.log(5 + i, ch, 0x20, bytes(8), is_rx=ch.endswith("rx"))
    got = read_log(lg.paths["blf"])  # default numbering maps back without a mapping
    assert [m.channel for m in got] == list(DEFAULT_CHANNELS)
    assert [m.timestamp for m in got] == pytest.approx([tick_time_s(5 + i) for i in range(4)], abs=1e-9)


def test_log_file_is_deterministic(tmp_path):
    frames = mixed_frames(300, seed=3)
    a, _ = write(tmp_path / "a", frames)
    b, _ = write(tmp_path / "b", frames)
    for fmt in ("log", "blf"):
        assert a.paths[fmt].read_bytes() == b.paths[fmt].read_bytes(), fmt
    first = a.paths["log"].read_text().splitlines()[0]
    assert re.fullmatch(
        r"\(0\.00[0-9]{4}\) plant_tx 000#[0-9A-F#]* [RT]", first
    )  # sim time, name, 3-digit id


def test_candump_fd_line_format(tmp_path):
    with FrameLogger(tmp_path / "x", ("log",)) as lg:
        lg.log(123, "ctrl_rx", 0x20, bytes(range(8)), is_rx=True)
        lg.log(124, "ctrl_tx", 0x10, b"\x01", is_rx=False, fd=False)
    assert lg.paths["log"].read_text().splitlines() == [
        "(0.012300) ctrl_rx 020##10001020304050607 R",
        "(0.012400) ctrl_tx 010#01 T",
    ]


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="formats"):
        FrameLogger(tmp_path / "x", ("asc",))
    with pytest.raises(InputError, match="cannot write frame log"):
        FrameLogger(tmp_path / "missing" / "x")
    with pytest.raises(InputError, match="cannot read frame log"):
        read_log(tmp_path / "nope.log")
    (tmp_path / "x.csv").write_text("")
    with pytest.raises(InputError, match="expected a .log or .blf"):
        read_log(tmp_path / "x.csv")
    for name, content in [
        ("bad.blf", b"not a blf file at all" * 20),
        ("short.blf", b"LOGG"),
        ("bad.log", b"(0.1) can0 zz#00\n"),
        ("cut.log", b"(0.1) can0\n"),
    ]:
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match="cannot parse frame log"):
            read_log(tmp_path / name)
