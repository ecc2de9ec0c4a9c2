"""rt.codec (E2E-checked, allocation-free) against cantools' Python encode/decode, per frame.
Prints a table; not a test. cantools does no E2E: its figures exclude the CRC and counter work
that rt.codec includes (so the comparison favours cantools). Both sides handle the DBC's 12-byte
frames (a secured frame's bytes 8..11, freshness and MAC, left zero: SecOC is rt.secoc's work, not
the codec's). ``--quick``: 2,000 calls per figure, for the test that keeps the script from going
stale (its figures are then a smoke run, not a measurement)."""

import argparse
import gc
import sys
import time
from pathlib import Path

import cantools
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt.codec import E2E_OK, ENC_OK, FrameCodec  # noqa: E402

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2,000 calls (a smoke run, not a measurement)")
    n = 2_000 if ap.parse_args(argv).quick else N
    db = cantools.database.load_file(str(DBC), strict=True)
    codec = FrameCodec()
    i_cmd, i_enc = codec.names.index("ActuatorCmd"), codec.names.index("BeltEncoder")
    # values in DBC signal order (CRC, counter, ..., and for a secured frame Freshness and MAC, which
    # the codec ignores); frames of the DBC length (12 bytes for a secured frame)
    vals = np.zeros(codec.n_signals(i_cmd))
    vals[list(codec.signal_names(i_cmd)).index("ActuatorCmd_Mode")] = 2.0
    vals[list(codec.signal_names(i_cmd)).index("f_cmd_n")] = 1234.5
    buf, out = bytearray(max(codec.length(i_cmd), codec.length(i_enc))), np.zeros(8)
    enc_vals = np.zeros(codec.n_signals(i_enc))
    enc_vals[list(codec.signal_names(i_enc)).index("x_belt_m")] = 0.0123
    codec.encode(i_enc, enc_vals, buf)
    len_enc, fid_enc = codec.length(i_enc), codec.frame_id(i_enc)
    enc_frame = bytes(buf[:len_enc])
    msg_cmd = db.get_message_by_name("ActuatorCmd")
    msg_enc = db.get_message_by_name("BeltEncoder")
    cmd_dict = {s.name: 0 for s in msg_cmd.signals}  # every signal (Pyro, Freshness, MAC included)
    cmd_dict.update({"ActuatorCmd_Counter": 3, "ActuatorCmd_Mode": 2, "f_cmd_n": 1234.5})

    def rt_dec():
        codec.reset()  # keep every decode a first (OK) reception
        codec.decode(fid_enc, enc_frame, len_enc, out)

    # time the working path, not an error return (a changed frame layout must fail here, not time it)
    st_enc = codec.encode(i_cmd, vals, buf)
    codec.reset()
    st_dec = codec.decode(fid_enc, enc_frame, len_enc, out)
    if st_enc != ENC_OK or st_dec != E2E_OK:
        raise SystemExit(f"bench_codec_vs_cantools: rt.codec encode status {st_enc}, decode status {st_dec}")
    rows = [
        ("encode ActuatorCmd", median_us(lambda: codec.encode(i_cmd, vals, buf), n),
         median_us(lambda: msg_cmd.encode(cmd_dict), n)),
        ("decode BeltEncoder", median_us(rt_dec, n), median_us(lambda: msg_enc.decode(enc_frame), n)),
    ]
    print(f"median per call, us ({n} calls)")
    print(f"{'operation':<22}{'rt.codec':>10}{'cantools':>10}{'ratio':>8}")
    for name, a, b in rows:
        print(f"{name:<22}{a:10.3f}{b:10.3f}{b / a:7.1f}x")
    print("(rt.decode includes a codec.reset() per call; rt includes E2E CRC + counter, cantools does not)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
