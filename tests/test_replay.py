"""Replay: the logged plant->controller frames through a fresh controller node give the logged
commands bit for bit (candump .log and BLF), also for a run with faults; a changed byte shows."""

import pytest

from activebelt.sil_run import run_sil
from hil import lockstep as ls
from hil.runner import SilRun, logged_commands, replay
from sim.crash.pulses import parse_pulse
from sim.design.design_file import design_for


@pytest.fixture(scope="module")
def runs(plant, tmp_path_factory):
    des = design_for(parse_pulse("ncap56"), plant=plant)
    out = {}
    faults = "drop:rate=0.05,duplicate:rate=0.05,delay:ticks=2;rate=0.1,corrupt_crc:rate=0.01"
    for name, spec in (("nominal", ""), ("faults", faults)):
        d = tmp_path_factory.mktemp(f"replay_{name}")
        run_sil(SilRun("ncap56", des, faults_spec=spec, t_end_s=0.1), d, bus_kind="virtual",
                bus_text="virtual", plant_model=plant)
        out[name] = d
    return des, out


@pytest.mark.parametrize("name", ["nominal", "faults"])
@pytest.mark.parametrize("fmt", ["log", "blf"])
def test_replay_reproduces_the_logged_commands_bit_for_bit(runs, name, fmt):
    des, out = runs
    log = out[name] / f"frames.{fmt}"
    logged = logged_commands(log)
    again = replay(log, des)
    assert len(logged) > 500
    assert {fid for _t, fid, _d in logged} == {0x010, 0x050}
    assert again == logged


def test_replay_sees_a_changed_frame(runs, tmp_path):
    des, out = runs
    lines = (out["nominal"] / "frames.log").read_text().splitlines()
    # change the pay-out of one BeltEncoder frame the controller received during the crash (CRC redone)
    from rt.e2e import frame_crc

    i = next(k for k, ln in enumerate(lines) if " ctrl_rx 020##" in ln and ln.startswith("(0.0600"))
    head, data = lines[i].split("##")
    payload = bytearray.fromhex(data[1:17])
    payload[3] ^= 0x01
    payload[0] = frame_crc(0x1102, payload)
    lines[i] = f"{head}##{data[0]}{payload.hex().upper()}{data[17:]}"
    bad = tmp_path / "frames.log"
    bad.write_text("\n".join(lines) + "\n")
    assert replay(bad, des) != logged_commands(bad)
    assert ls.CTRL_SYNC_ID not in {fid for _t, fid, _d in replay(bad, des)}
