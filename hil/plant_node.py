"""The SIL plant node: nonlinear design model, sensor models and belt-force actuator behind CAN frames.

Timeline of tick k (``t_k = k * 100 us``), the same as ``sim.closed_loop`` so the SIL reproduces the
in-process loop to within the CAN quantization:

1. the ActuatorCmd frames received since tick k-1 (the controller's step k-1) are E2E-checked and
   handed to the actuator (``sim.actuator.Actuator.command``); no valid command for more than
   ``cmd_timeout_ticks`` puts the actuator into SAFE on its own;
2. the actuator takes its command -> force F_k held over [t_k, t_k+1) (SAFE: locked retractor with
   the load limiter at the commanded fallback force);
3. the sensors sample the plant at t_k (``sim.sensors``: encoder every 2 ticks, accelerometer every 10);
   the node encodes BeltEncoder / CrashSensor when a sample exists, ActuatorStatus every 10 ticks;
4. the model steps from t_k to t_k+1 (``sim.model.plant.Stepper``) and the truth is recorded.

A run of ``n`` steps has ``n + 1`` ticks 0..n: at tick n the sensors sample once more (the core's
step n sees them) but the model does not step, as in ``sim.closed_loop``.
Link faults (drop, delay, ...) are not applied here but on the wire (``hil.lockstep.make_link``);
this node applies the plant-side faults: ``actuator_fault`` (the status frame's fault flag) and,
through :func:`value_override`, the raw patterns of ``value`` faults.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque

import numpy as np

from hil.faults import actuator_fault_tick
from rt._generated.frames import FRAMES
from rt.codec import E2E_OK, E2E_OK_SOME_LOST, E2E_REPEATED, ENC_OK, FrameCodec
from rt.config import Design, load_design
from sim.actuator import SAFE, STANDBY, Actuator
from sim.model.plant import IDX, DesignModel, Stepper
from sim.sensors import FRAME_CYCLE_TICKS, Accelerometer, Encoder

#: [E] the actuator locks (SAFE) when no valid ActuatorCmd came for this long: 5 command periods (1 ms)
CMD_TIMEOUT_TICKS = 10
ACT_FAULT_INJECTED = 1  # ActuatorStatus_Fault OVERCURRENT: what an injected actuator_fault raises
ACT_FAULT_CMD_TIMEOUT = 16
ACT_FAULT_CMD_E2E = 32
STATUS_CYCLE_TICKS = FRAME_CYCLE_TICKS["ActuatorStatus"]
_FRAME_BY_NAME = {f["name"]: f for f in FRAMES}


def value_override(frame_name: str, signal_name: str, value: float, data: bytes) -> bytes:
    """Put a bad physical ``value`` into ``signal_name`` of a payload (``hil.faults`` encode hook).

    A CAN signal is an integer, so NaN and out-of-range values become raw patterns that decode to
    a value OUTSIDE the DBC range, which the receiver's range check must catch: NaN is the most
    negative raw value of a signed signal and all ones of an unsigned one; +-inf and any value
    beyond the raw limits saturate at the raw limits (not at the DBC limits: cantools' encoders do
    not saturate either). Other values are rounded to the raw LSB. The CRC is left to the injector.
    """
    f = _FRAME_BY_NAME.get(frame_name)
    sig = None if f is None else next((s for s in f["signals"] if s[0] == signal_name), None)
    if sig is None:
        raise ValueError(f"value fault: frame {frame_name!r} has no signal {signal_name!r}")
    _name, start, nbits, signed, scale, offset, *_ = sig
    lo, hi = (-(1 << (nbits - 1)), (1 << (nbits - 1)) - 1) if signed else (0, (1 << nbits) - 1)
    if math.isnan(value):
        raw = lo if signed else hi
    else:
        r = (value - offset) / scale
        raw = hi if r >= hi else lo if r <= lo else round(r)
    w = int.from_bytes(data, "little")
    mask = ((1 << nbits) - 1) << start
    w = (w & ~mask) | ((raw & ((1 << nbits) - 1)) << start)
    return w.to_bytes(len(data), "little")


class PlantNode:
    """Plant side of the SIL: the model, its sensors and the actuator, as a pure per-tick function.

    Parameters
    ----------
    pulse : sim.pulses.Pulse
        Vehicle acceleration on the 100 us grid; ``n = len(pulse.t_s) - 1`` model steps.
    design : dict, path or rt.config.Design
        The design the controller runs: sensor periods/resolution/noise, actuator settings and
        limits (the same objects as ``sim.closed_loop`` builds).
    plant : DesignModel, optional
    seed : int
        Accelerometer-noise seed (as ``run_closed_loop``'s).
    faults : list of hil.faults.Fault
        Only ``actuator_fault`` acts here (see the module docstring).
    cmd_timeout_ticks : int
        Ticks (100 us) without a valid ActuatorCmd after which the actuator goes SAFE on its own.

    Real-time contract of :meth:`step`: no I/O, no blocking, no exceptions for any frame content
    (ids, lengths, bytes); bounded work (one decode per received frame, at most three encodes and
    one model step). It allocates only the payloads it returns: this node is the simulated
    vehicle, not firmware, and runs on the host's clock only in ``realtime`` mode.
    """

    def __init__(self, pulse, design, *, plant: DesignModel | None = None, seed: int = 1, faults=(),
                 cmd_timeout_ticks: int = CMD_TIMEOUT_TICKS) -> None:
        des = design if isinstance(design, Design) else load_design(design)
        self.design, self.pulse = des, pulse
        self.plant = plant if plant is not None else DesignModel()
        ts = des.ts_s
        if abs(pulse.dt_s - ts) > 1e-12:
            raise ValueError(f"pulse step {pulse.dt_s} s differs from the design tick {ts} s")
        c, s = des.controller, des.sensors
        # exactly the objects of sim.closed_loop, so both loops draw the same noise at the same ticks
        self.encoder = Encoder(s.encoder_resolution_m, s.encoder_period_ticks)
        self.accel = Accelerometer(s.accel_noise_mps2, s.accel_period_ticks, seed=seed)
        self.actuator = Actuator(bandwidth_hz=des.actuator.bandwidth_hz,
                                 f_rate_max_n_per_s=c.f_rate_max_n_per_s,
                                 f_max_n=c.f_max_n, f_min_n=c.f_min_n, f_fallback_n=c.f_fallback_n,
                                 delay_ticks=des.actuator.delay_ticks, ts_s=ts, f0_n=c.f_pretension_n)
        self.stepper = Stepper(self.plant, dt_s=ts)
        self.f_fallback_n = c.f_fallback_n
        self.f_max_n = c.f_max_n
        self.n_steps = len(pulse.a_mps2) - 1
        self.cmd_timeout_ticks = cmd_timeout_ticks
        self.fault_from_tick = actuator_fault_tick(faults)
        self._e2e_budget, self._e2e_window = des.safety.e2e_error_budget, des.safety.e2e_window_ticks
        self._e2e_ticks: deque[int] = deque()

        self.codec = FrameCodec()
        cd = self.codec
        self._i_cmd, self._i_enc, self._i_acc, self._i_st = (
            cd.names.index(n) for n in ("ActuatorCmd", "BeltEncoder", "CrashSensor", "ActuatorStatus"))
        self._id_cmd = cd.frame_id(self._i_cmd)
        self._v_rx = np.zeros(8)
        self._v = {i: np.zeros(cd.n_signals(i)) for i in (self._i_enc, self._i_acc, self._i_st)}
        self._buf = bytearray(8)
        names = {i: cd.signal_names(i) for i in (self._i_cmd, self._i_enc, self._i_acc, self._i_st)}
        self._p_cmd = (names[self._i_cmd].index("f_cmd_n"), names[self._i_cmd].index("ActuatorCmd_Mode"))
        self._p_enc = (names[self._i_enc].index("x_belt_m"), names[self._i_enc].index("BeltEncoder_Status"))
        self._p_acc = (names[self._i_acc].index("a_veh_mps2"), names[self._i_acc].index("CrashSensor_Status"))
        st = names[self._i_st]
        self._p_st = (st.index("f_meas_n"), st.index("ActuatorStatus_Mode"), st.index("ActuatorStatus_Fault"))

        n = self.n_steps
        self.x_s0 = float(self.stepper.x[IDX["x_s"]])
        self.states = np.zeros((n + 1, len(self.stepper.x)))
        self.f_belt_n = np.zeros(n + 1)
        self.mode_applied = np.zeros(n + 1, dtype=np.int8)  # actuator mode over [t_k, t_k+1)
        self.states[0] = self.stepper.x
        self.f_belt_n[0] = self.plant.equilibrium().f_belt_n
        self.last_cmd_tick = 0  # grace from the start, as the core's timeouts
        self.cmd_rx = {"ok": 0, "repeated": 0, "e2e_errors": 0, "timeouts": 0}
        self.clamped = {"BeltEncoder": 0, "CrashSensor": 0, "ActuatorStatus": 0}  # encodes saturated
        self.timed_out = False
        self.failed_at: int | None = None

    @property
    def n_ticks(self) -> int:
        """Ticks 0..n the node runs (one more than model steps)."""
        return self.n_steps + 1

    # ------------------------------------------------------------------------------- hot path
    def step(self, tick: int, rx_frames) -> list[tuple[int, bytes]]:
        """Run tick ``tick`` (100 us) with the frames received since the previous tick.

        Parameters
        ----------
        tick : int
            0 .. n, increasing by one.
        rx_frames : iterable of (frame_id, payload)
            What the controller sent in its step ``tick - 1`` (after the link's faults).

        Returns
        -------
        list of (frame_id, bytes)
            The frames this tick produces, in send order (before the link's faults).
        """
        act = self.actuator
        for fid, data in rx_frames:
            if fid == self._id_cmd:
                self._command(tick, data)
        if tick - self.last_cmd_tick > self.cmd_timeout_ticks and not self.timed_out:
            self.timed_out = True  # the controller is gone: lock the retractor at the fallback level
            self.cmd_rx["timeouts"] += 1
            act.f_fallback_n = self.f_fallback_n
            act.command(SAFE, self.f_fallback_n)
        n = self.n_steps
        mode_p = f_in = None
        if tick < n:
            mode_p, f_in = act.step(self.stepper)
            self.mode_applied[tick] = act.mode
        x = self.stepper.x
        y = self.encoder.step(tick, float(x[IDX["x_s"]] - self.x_s0))
        a_s = self.accel.step(tick, float(self.pulse.a_mps2[tick]))
        out = []
        if y is not None:
            out.append(self._encode(self._i_enc, self._p_enc, y, 0.0))
        if a_s is not None:
            out.append(self._encode(self._i_acc, self._p_acc, a_s, 0.0))
        if tick % STATUS_CYCLE_TICKS == 0:
            out.append(self._status(tick))
        if mode_p is not None and self.failed_at is None:
            a = self.pulse.a_mps2
            t_s = tick * self.design.ts_s
            f_out = self.stepper.step(t_s, mode_p, f_in, float(a[tick]), float(a[tick + 1]))
            if not math.isfinite(f_out):
                self.failed_at = tick  # recorded, reported by the runner; the node keeps talking
            act.after_step(f_out)
            self.states[tick + 1] = self.stepper.x
            self.f_belt_n[tick + 1] = f_out
        return out

    def _command(self, tick: int, data) -> None:
        v = self._v_rx
        st = self.codec.decode(self._id_cmd, data, len(data), v)
        if st == E2E_OK or st == E2E_OK_SOME_LOST:
            f, mode = v[self._p_cmd[0]], v[self._p_cmd[1]]
            self.cmd_rx["ok"] += 1
            self.last_cmd_tick = tick - 1  # sent in the controller's previous step
            self.timed_out = False
            if mode == SAFE and 0.0 <= f <= self.f_max_n:
                self.actuator.f_fallback_n = float(f)  # SAFE: the limiter at the commanded level
            self.actuator.command(int(mode), float(f))
        elif st == E2E_REPEATED:
            self.cmd_rx["repeated"] += 1  # no new data: keep the last command
        else:
            self.cmd_rx["e2e_errors"] += 1
            self._e2e_ticks.append(tick)

    def _status_fault(self, tick: int) -> int:
        bits = 0
        if self.fault_from_tick is not None and tick >= self.fault_from_tick:
            bits |= ACT_FAULT_INJECTED
        if self.timed_out:
            bits |= ACT_FAULT_CMD_TIMEOUT
        q = self._e2e_ticks
        while q and q[0] <= tick - self._e2e_window:
            q.popleft()
        if len(q) > self._e2e_budget:  # the core's own budget rule, applied to the commands
            bits |= ACT_FAULT_CMD_E2E
        return bits

    def _status(self, tick: int) -> tuple[int, bytes]:
        i, p = self._i_st, self._p_st
        v = self._v[i]
        act = self.actuator
        v[p[0]] = act.f_meas_n
        v[p[1]] = act.mode if act.mode in (0, 1, 2, 3) else STANDBY
        v[p[2]] = self._status_fault(tick)
        if self.codec.encode(i, v, self._buf) != ENC_OK:
            self.clamped["ActuatorStatus"] += 1
        return self.codec.frame_id(i), bytes(self._buf)

    def _encode(self, i: int, p: tuple, value: float, status: float) -> tuple[int, bytes]:
        v = self._v[i]
        v[p[0]], v[p[1]] = value, status
        if self.codec.encode(i, v, self._buf) != ENC_OK:  # saturated at the DBC range: the SIL's
            self.clamped[self.codec.frame_name(i)] += 1  # frames then differ from the float loop
        return self.codec.frame_id(i), bytes(self._buf)

    # ------------------------------------------------------------------------------- results
    def truth(self) -> dict[str, np.ndarray]:
        """Recorded truth: states (n+1, 28), f_belt_n (n+1,), a_veh (n+1,), actuator mode per step."""
        return {"states": self.states, "f_belt_n": self.f_belt_n, "a_veh_mps2": np.asarray(self.pulse.a_mps2),
                "time_s": np.asarray(self.pulse.t_s), "mode_applied": self.mode_applied}


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.plant_node --bus SPEC --pulse P --design FILE [--lockstep] --out DIR``."""
    from hil.runner import add_node_arguments, run_node_process

    ap = argparse.ArgumentParser(prog="python -m hil.plant_node", description=__doc__.splitlines()[0])
    add_node_arguments(ap, plant=True)
    return run_node_process("plant", ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
