"""rt.codec (E2E-checked, allocation-free) against cantools' Python encode/decode, per frame.
Prints a table; not a test. cantools does no E2E: its figures exclude the CRC and counter work
that rt.codec includes (so the comparison favours cantools)."""

import gc
import sys
import time
from pathlib import Path

import cantools
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt.codec import FrameCodec  # noqa: E402

N = 50_000
DBC = Path(__file__).resolve().parents[1] / "can_dbc" / "activebelt.dbc"


def median_us(fn, n=N, batch=20):
    t = np.zeros(n // batch, np.int64)
    pc = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(n // batch):
            t0 = pc()
            for _ in range(batch):
                fn()
            t[i] = pc() - t0
    finally:
        gc.enable()
    return float(np.median(t)) / batch / 1e3


def main() -> int:
    db = cantools.database.load_file(str(DBC), strict=True)
    codec = FrameCodec()
    i_cmd, i_enc = codec.names.index("ActuatorCmd"), codec.names.index("BeltEncoder")
    vals, buf, out = np.array([0.0, 0.0, 2.0, 1234.5]), bytearray(8), np.zeros(8)
    codec.encode(i_enc, np.array([0.0, 0.0, 0.0, 0.0123]), buf)
    enc_frame, fid_enc = bytes(buf), codec.frame_id(i_enc)
    msg_cmd = db.get_message_by_name("ActuatorCmd")
    msg_enc = db.get_message_by_name("BeltEncoder")
    cmd_dict = {"ActuatorCmd_CRC": 0, "ActuatorCmd_Counter": 3, "ActuatorCmd_Mode": 2, "f_cmd_n": 1234.5}

    def rt_dec():
        codec.reset()  # keep every decode a first (OK) reception
        codec.decode(fid_enc, enc_frame, 8, out)

    rows = [
        ("encode ActuatorCmd", median_us(lambda: codec.encode(i_cmd, vals, buf)),
         median_us(lambda: msg_cmd.encode(cmd_dict))),
        ("decode BeltEncoder", median_us(rt_dec), median_us(lambda: msg_enc.decode(enc_frame))),
    ]
    print(f"median per call, us ({N} calls)")
    print(f"{'operation':<22}{'rt.codec':>10}{'cantools':>10}{'ratio':>8}")
    for name, a, b in rows:
        print(f"{name:<22}{a:10.3f}{b:10.3f}{b / a:7.1f}x")
    print("(rt.decode includes a codec.reset() per call; rt includes E2E CRC + counter, cantools does not)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
