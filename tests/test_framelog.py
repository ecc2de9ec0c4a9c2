"""hil.framelog: candump .log and BLF round trips of mixed classical/FD frames in sim time, and a SIL
run's frames.log read by the field's tools: python-can's LogReader, cantools (with the DBC) and can-utils'
canplayer, replayed onto the QEMU guest's vcan0 and seen there by candump.

The canplayer test boots the guest (marked vm, about 20 s of TCG): it runs where the README's set-up
runs the suite (.ci/run installs can-utils and QEMU), so a missing can-utils fails it with the reason;
ACTIVEBELT_SKIP_VM=1 skips it as it skips every guest test.
"""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from hil.framelog import DEFAULT_CHANNELS, FrameLogger, read_log, tick_time_s
from rt.enums import TICKS_PER_S
from rt.errors import InputError

REPO = Path(__file__).resolve().parents[1]
DBC = REPO / "can_dbc" / "activebelt.dbc"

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


def _same_frames(frames, got):
    """``got`` (python-can messages), after checking each against the frame written in its place."""
    assert len(got) == len(frames)
    for (_tick, ch, fid, data, fd, brs, is_rx), m in zip(frames, got, strict=True):
        assert (m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch, m.is_rx, m.channel) == (
            fid, data, fd, brs, is_rx, ch)
    return got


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
    for (tick, _ch, _fid, data, *_), m in zip(frames, _same_frames(frames, got), strict=True):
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
        "(0.012300) ctrl_rx 020##50001020304050607 R",
        "(0.012400) ctrl_tx 010#01 T",
    ]


def test_candump_flags_are_fdf_with_brs_and_esi_as_the_frame_has_them(tmp_path):
    """The flags nibble as candump writes an FD frame (FDF 4 always, BRS 1, ESI 2); python-can's
    reader gives the frame's BRS and ESI back."""
    with FrameLogger(tmp_path / "x", ("log",)) as lg:
        for t, (brs, esi) in enumerate([(True, False), (False, False), (True, True), (False, True)]):
            msg = can.Message(
                arbitration_id=0x123,
                data=b"\xaa",
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=brs,
                error_state_indicator=esi,
            )
            lg.tx(t, "bus", msg)
    lines = lg.paths["log"].read_text().splitlines()
    assert [ln.split()[2] for ln in lines] == ["123##5AA", "123##4AA", "123##7AA", "123##6AA"]
    got = list(can.LogReader(lg.paths["log"]))
    assert [(m.is_fd, m.bitrate_switch, m.error_state_indicator) for m in got] == [
        (True, True, False),
        (True, False, False),
        (True, True, True),
        (True, False, True),
    ]


def test_python_can_and_cantools_read_every_frame_as_written(tmp_path):
    """Every line is a frame line: python-can's own LogReader (no filtering of ours) and cantools'
    log parser each give back exactly the frames written, in order."""
    from cantools.logreader import Parser

    frames = mixed_frames()
    lg, _names = write(tmp_path / "run", frames, formats=("log",))
    got = list(can.LogReader(lg.paths["log"]))
    assert len(got) == len(frames)
    for (tick, *_), m in zip(frames, _same_frames(frames, got), strict=True):
        assert round(m.timestamp * TICKS_PER_S) == tick
    with open(lg.paths["log"]) as f:
        parsed = list(Parser(f).iterlines(keep_unknowns=True))
    assert len(parsed) == len(frames) and all(frame is not None for _line, frame in parsed)
    want = [(ch, fid, data) for _t, ch, fid, data, *_ in frames]
    assert [(f.channel, f.frame_id, f.data) for _line, f in parsed] == want


def test_metadata_goes_to_a_sidecar_not_into_the_log(tmp_path):
    meta = {"log": "test frames", "secoc_key": "TEST KEY (insecure)"}
    with FrameLogger(tmp_path / "f", channels=("a", "b"), metadata=meta) as lg:
        lg.log(0, "b", 0x20, bytes(8), is_rx=True)
        lg.log(1, "c", 0x20, bytes(8), is_rx=False)  # a third channel gets the next number
        assert not lg.metadata_path.exists()  # written when the logs are complete
    assert lg.metadata_path == tmp_path / "f.json"
    assert json.loads(lg.metadata_path.read_text()) == {
        "log": "test frames",
        "secoc_key": "TEST KEY (insecure)",
        "channels": ["a", "b", "c"],
        "files": ["f.log", "f.blf"],
    }
    assert all(ln.startswith("(") for ln in lg.paths["log"].read_text().splitlines())
    with FrameLogger(tmp_path / "g", ("log",)) as lg:
        lg.log(0, "a", 0x20, b"", is_rx=True)
    assert lg.metadata_path is None and not (tmp_path / "g.json").exists()


def test_read_log_still_reads_an_older_run_log_with_its_comment_line(tmp_path):
    old = tmp_path / "old.log"
    old.write_text("# activebelt SIL frames; SecOC key: TEST KEY (insecure)\n(0.000100) ctrl_rx 020##1AB R\n")
    (m,) = read_log(old)
    assert (m.channel, m.arbitration_id, bytes(m.data), m.is_fd, m.bitrate_switch) == (
        "ctrl_rx",
        0x20,
        b"\xab",
        True,
        True,
    )


@pytest.mark.parametrize("name", ["", "two words", "x" * 16, "ctrl\tx", "gr\u00fcn", 3])
def test_channel_names_fit_a_candump_field_and_an_interface_name(tmp_path, name):
    with pytest.raises(InputError, match="frame log channel"):
        FrameLogger(tmp_path / "x", channels=(name,))
    with FrameLogger(tmp_path / "y") as lg, pytest.raises(InputError, match="frame log channel"):
        lg.log(0, name, 0x20, b"", is_rx=True)
    assert lg.frames == 0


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


# ------------------------------------------------------------------------------- a SIL run's frames.log


@pytest.fixture(scope="module")
def sil_run(tmp_path_factory):
    """(folder, summary) of ``activebelt sil --pulse ncap56 --bus virtual``: the full 0.2 s run."""
    out = tmp_path_factory.mktemp("framelog_sil") / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "activebelt",
            "sil",
            "--pulse",
            "ncap56",
            "--bus",
            "virtual",
            "--out",
            str(out),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / "summary.json").read_text())


def _key(m: can.Message) -> tuple:
    return (
        round(m.timestamp * TICKS_PER_S),
        m.channel,
        m.arbitration_id,
        bytes(m.data),
        m.is_fd,
        m.bitrate_switch,
        m.error_state_indicator,
        m.is_rx,
    )


def test_sil_frames_log_is_read_whole_by_python_can(sil_run):
    """python-can's LogReader on the run's file as it is: every line a frame, the same frames as the
    run's BLF (the other format of the same writer) in the same order, the bus recorder's channel
    holding every frame the summary counts on the bus; the key and the channels are in the sidecar."""
    out, s = sil_run
    lines = (out / "frames.log").read_text().splitlines()
    got = list(can.LogReader(out / "frames.log"))
    assert len(got) == len(lines) > 15000  # 2001 ticks: two SilSync frames a tick and the data frames
    side = json.loads((out / "frames.json").read_text())
    assert side["secoc_key"] == s["secoc_key"] == "TEST KEY (insecure)"
    assert side["files"] == ["frames.log", "frames.blf"]
    with can.BLFReader(out / "frames.blf") as blf:
        want = list(blf)
    for m in want:
        m.channel = side["channels"][m.channel]
    assert [_key(m) for m in got] == [_key(m) for m in want]
    assert sum(m.channel == "bus" for m in got) == sum(c["on_bus"] for c in s["frames"].values()) > 2000
    assert all(m.is_fd and m.bitrate_switch and not m.error_state_indicator for m in got)
    assert {ln.split()[2].split("##")[1][0] for ln in lines} == {"5"}  # FDF|BRS, as candump writes them


def test_sil_frames_log_decodes_with_cantools_and_the_dbc(sil_run):
    """``python -m cantools decode`` on the file: every line decoded as the DBC message of its id."""
    import cantools

    out, _s = sil_run
    names = {m.frame_id: m.name for m in cantools.database.load_file(DBC).messages}
    lines = (out / "frames.log").read_text().splitlines()
    with open(out / "frames.log") as f:
        r = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
            stdin=f,
            capture_output=True,
            text=True,
            timeout=300,
        )
    assert r.returncode == 0, r.stderr[-2000:]
    decoded = r.stdout.splitlines()
    assert len(decoded) == len(lines)
    for line, dec in zip(lines, decoded, strict=True):
        fid = int(line.split()[2].split("#")[0], 16)
        assert dec.startswith(line + " :: " + names[fid] + "("), dec


# The guest's side of the canplayer test (hil.vm runs it in the chroot of the host root, where the host's
# can-utils are). candump listens before canplayer starts: probes (0x7FE) until one is dumped; a last
# frame (0x7FF) after canplayer says everything before it is in. The dump goes to the guest's tmpfs
# (a 9p write per line would be slow enough to drop frames), line-buffered so the probe shows at once,
# with a large socket buffer and -d, which writes a DROPCOUNT line for any frame the socket dropped.
REPLAY_SH = r"""
set -u
out=$1; log=$2
stdbuf -oL candump -L -d -r 8388608 vcan0 > "$TMPDIR/dump.log" 2> "$out/candump.err" &
pid=$!
n=0
until grep -q ' 7FE#' "$TMPDIR/dump.log"; do
    n=$((n+1)); [ $n -le 600 ] || { echo "candump never dumped a probe" >&2; exit 3; }
    cansend vcan0 7FE#; sleep 0.1
done
canplayer -I "$log" vcan0=bus || exit 4
cansend vcan0 7FF#
n=0
until grep -q ' 7FF#' "$TMPDIR/dump.log"; do
    n=$((n+1)); [ $n -le 600 ] || { echo "candump never dumped the last frame" >&2; exit 5; }
    sleep 0.1
done
kill $pid
cp "$TMPDIR/dump.log" "$out/dump.log"
"""
CAN_UTILS = ("canplayer", "candump", "cansend")


@pytest.mark.vm
def test_canplayer_replays_the_bus_channel_onto_the_guest_vcan0(sil_run, tmp_path):
    """``canplayer -I frames.log vcan0=bus`` in the guest: candump on vcan0 sees every frame of the
    ``bus`` channel, in order, with the same id, flags and data (the kernel sets FDF on every FD frame
    it delivers, so this also shows the log writes the flags candump writes). The other channels are
    not on vcan0: the mapping names only ``bus``."""
    if os.environ.get("ACTIVEBELT_SKIP_VM") == "1":
        pytest.skip("ACTIVEBELT_SKIP_VM=1")
    missing = [t for t in CAN_UTILS if shutil.which(t) is None]
    assert not missing, f"{', '.join(missing)} not found: apt-get install can-utils (.ci/run installs it)"
    from hil.vm import VmUnavailable, run_in_vm

    out, _s = sil_run
    (tmp_path / "replay.sh").write_text(REPLAY_SH)
    try:
        res = run_in_vm(
            ["sh", str(tmp_path / "replay.sh"), str(tmp_path), str(out / "frames.log")],
            cwd=str(REPO),
            out_dir=tmp_path,
            timeout_s=400,
        )
    except VmUnavailable as e:
        pytest.fail(f"QEMU guest unavailable: {e}")
    err = (tmp_path / "candump.err").read_text() if (tmp_path / "candump.err").exists() else ""
    assert res.returncode == 0, res.stderr_text + err + res.console_text[-2000:]
    dumped = [ln.split() for ln in (tmp_path / "dump.log").read_text().splitlines()]
    assert not [d for d in dumped if d[0].startswith("DROPCOUNT")]
    assert {d[1] for d in dumped} == {"vcan0"}
    frames = [d[2] for d in dumped]
    first = max(i for i, f in enumerate(frames) if f == "7FE#")  # after the last probe ...
    assert frames[-1] == "7FF#"  # ... up to the last frame: what canplayer sent
    want = [ln.split()[2] for ln in (out / "frames.log").read_text().splitlines() if ln.split()[1] == "bus"]
    assert len(want) > 2000
    assert frames[first + 1 : -1] == want
