"""The controlled belt in one process: the plant side and the firmware core over an in-memory link.

:func:`run_closed_loop` is the SIL's loop without a bus: ``sim.loop.plant_side.PlantSide`` and the
``rt.core.Core`` (through ``sim.loop.firmware_side.FirmwareSide``) exchange the same CAN frames, decoded and
E2E-checked by the same code, that the SIL nodes exchange over python-can; a lock-step SIL run
therefore reproduces it exactly. The tick timeline is in docs/ARCHITECTURE.md.

Reference timing: the firmware starts the reference at the detection tick; the design's profile was
computed from the expected detection time (``sim.design.detection.detection_tick``), so both
agree unless sensor noise moves detection by a sample.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rt.config import base_design, load_design, load_design_or_set
from rt.enums import REF_SOURCE_NAMES
from rt.errors import InputError
from rt.observer import AccelAge, Observer
from rt.secoc import TEST_KEY
from sim.common.constants import G0
from sim.crash.pulses import Pulse
from sim.crash.trace import Trace
from sim.devices.sensors import Accelerometer, Encoder
from sim.loop.firmware_side import occupant_counters
from sim.loop.frame_loop import FirmwareSide, build_trace, failed_time_s, run_frame_loop
from sim.loop.plant_side import PlantSide
from sim.model.plant import DesignModel

_FAULT_KEYS = {"encoder_lost_from_s"}
#: what a controlled run's meta (and so its summary) says about the occupant the firmware used
_OCCUPANT_META = ("occupant_class_used", "occupant_class_name", "occupant_class_source", "occupant_design",
                  "occupant_mass_used_kg")
FEEDBACKS = ("estimate", "true")


def _check_faults(faults: dict | None) -> dict:
    faults = dict(faults or {})
    unknown = sorted(set(faults) - _FAULT_KEYS)
    if unknown:
        raise InputError(f"unknown fault key '{unknown[0]}' (expected {', '.join(sorted(_FAULT_KEYS))})")
    return faults


def run_closed_loop(pulse: Pulse, design: dict, *, plant: DesignModel | None = None, seed: int = 1,
                    faults: dict | None = None, feedback: str = "estimate", precrash=None,
                    controller: str = "python", key: bytes = TEST_KEY,
                    occupant_class: int | None = None, occupant_mass_kg: float | None = None) -> Trace:
    """Closed-loop crash run: the plant side and the firmware core, frames between them.

    Parameters
    ----------
    pulse : Pulse
        Vehicle acceleration on the 100 us grid.
    design : dict
        ``design.json`` content (checked by ``rt.config.load_design``), or a design set's
        (``rt.config.load_design_set``: the firmware selects by the OccupantClass frame).
    plant : DesignModel, optional
        The model that runs; nominal by default.
    seed : int
        Accelerometer-noise seed.
    faults : dict, optional
        ``encoder_lost_from_s``: the BeltEncoder frames are lost from that time on (the core's
        timeout fires). Link faults of every kind are the SIL's (``activebelt sil --faults``).
    feedback : {"estimate", "true"}
        What the controller integrates: the observer's estimate (the firmware), or the plant's TRUE
        chest acceleration at t_k (a diagnosis: it separates what the observer costs from what the
        controller can do at all). The observer runs and is recorded either way.
    precrash : sim.devices.precrash.PreCrashSpec, optional
        The pre-crash sensor (default ``sim.devices.precrash.DEFAULT``: on;
        ``sim.devices.precrash.OFF``: none).
    controller : {"python", "c"}
        The firmware core that runs (``sim.loop.firmware_side.FirmwareSide``; "c" needs
        ``sim.codegen.c_firmware`` imported, which registers it).
    key : bytes
        The SecOC key both sides sign and verify with (16 or 32 bytes; default the published
        ``rt.secoc.TEST_KEY``).
    occupant_class, occupant_mass_kg : int, float, optional
        What the plant's seat classification reports in its OccupantClass frame
        (``sim.loop.plant_side.PlantSide``; default the plant's occupant's class and mass).

    Returns
    -------
    Trace
        With extra columns ``a_chest_est_mps2``, ``a_ref_mps2``, ``f_cmd_n``, ``state``,
        ``deflection_est_m``.

    Raises
    ------
    FloatingPointError
        The plant's integration failed (non-finite belt force).
    """
    faults = _check_faults(faults)
    if feedback not in FEEDBACKS:
        raise InputError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {feedback!r}")
    loaded = load_design_or_set(design)
    des = base_design(loaded)
    ts = des.ts_s
    if abs(pulse.dt_s - ts) > 1e-12:
        raise InputError(f"pulse {pulse.name!r} has step {pulse.dt_s} s; the closed loop runs at {ts} s")
    plant = plant if plant is not None else DesignModel()
    side = PlantSide(pulse, loaded, plant=plant, seed=seed, precrash=precrash, key=key,
                     occupant_class=occupant_class, occupant_mass_kg=occupant_mass_kg)
    fw = FirmwareSide(loaded, record_ticks=side.n_ticks, controller=controller, key=key)
    link = None
    t_lost = faults.get("encoder_lost_from_s", math.inf)
    if math.isfinite(t_lost):
        enc_id = side.frames.codec.frame_id(side.frames.codec.names.index("BeltEncoder"))
        k_lost = math.ceil(t_lost / ts - 1e-9)

        def link(k, frames):
            return frames if k < k_lost else [f for f in frames if f[0] != enc_id]

    run_frame_loop(side, fw, feedback_true=feedback == "true", link=link)
    if side.failed_at is not None:
        raise FloatingPointError(f"plant integration failed at t = {failed_time_s(side):.4f} s")
    c = fw.core.design_used.controller
    truth = side.truth()
    fired = float(truth["pyro_fired_s"][0])
    meta = {"model": "nonlinear", "restraint": "controlled", "pulse": pulse.name, "design_hash": loaded.hash,
            "seed": seed, "k_n_per_mps": c.k_n_per_mps, "kp_n_per_mps2": c.kp_n_per_mps2,
            "feedback": feedback, "ref_source": REF_SOURCE_NAMES[fw.core.reference.source],
            "trigger_tick": fw.core.trigger_tick if fw.core.trigger_tick >= 0 else None,
            "pyro_fired_s": None if math.isnan(fired) else fired,
            # what the firmware used for the occupant (latched at detection) and why
            **{k: v for k, v in occupant_counters(fw.core).items() if k in _OCCUPANT_META}}
    return build_trace(truth, fw.records(), plant, meta)


def plot_fig4(trace: Trace, path: str | Path) -> None:
    """A figure like the paper's Fig. 4: a_veh and a_ref; belt force; a_chest true, estimated and
    reference; belt pay-out. Written as PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = trace.time_s * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(t, trace.a_veh_mps2 / G0, "r--", label="a_veh")
    if "a_ref_mps2" in trace.extra:
        ax[0].plot(t, trace.extra["a_ref_mps2"] / G0, "b", label="a_ref")
    ax[0].set_ylabel("accel [g]")
    ax[1].plot(t, trace.f_belt_n / 1e3, label="F_belt")
    if "f_cmd_n" in trace.extra:
        ax[1].plot(t, trace.extra["f_cmd_n"] / 1e3, ":", label="F_cmd")
    ax[1].set_ylabel("belt force [kN]")
    ax[2].plot(t, trace.a_chest_mps2 / G0, label="a_chest (plant)")
    for key, style in (("a_chest_est_mps2", ":"), ("a_ref_mps2", "--")):
        if key in trace.extra:
            ax[2].plot(t, trace.extra[key] / G0, style, label=key.replace("_mps2", ""))
    ax[2].set_ylabel("chest accel [g]")
    ax[3].plot(t, trace.x_belt_m * 1e3)
    ax[3].set_ylabel("x_belt [mm]")
    ax[3].set_xlabel("time [ms]")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def observe_trace(trace: Trace, design: dict, *, seed: int = 1) -> np.ndarray:
    """Run the firmware observer alone on a recorded run (e.g. a passive belt), with the sensor models.

    The force input is the force the plant held (trace ``f_belt_n`` row k+1 over [t_k, t_k+1)),
    turned into the command that the design model's actuator lag maps onto exactly that force
    (``c_k = (F_k - alpha F_{k-1}) / (1 - alpha)``): a measured-force observer on the same gains.

    Returns
    -------
    ndarray (n, 2)
        Estimates [a_chest m/s^2, chest deflection m] per trace row.
    """
    des = load_design(design)
    ts = des.ts_s
    alpha = math.exp(-2.0 * math.pi * des.actuator.bandwidth_hz * ts)
    s = des.sensors
    enc = Encoder(s.encoder_resolution_m, s.encoder_period_ticks, age_ticks=s.encoder_age_ticks)
    acc = Accelerometer(s.accel_noise_mps2, s.accel_period_ticks, seed=seed, age_ticks=s.accel_age_ticks)
    obs = Observer(des)
    age = AccelAge(s.accel_delay_s, s.accel_period_ticks, ts)  # as the core takes the samples
    f = trace.f_belt_n
    obs.reset(f[0])
    n = len(trace.time_s)
    out = np.zeros((n, 2))
    a_last = 0.0
    f_prev = f[0]
    for k in range(n):
        f_k = f[k + 1] if k + 1 < n else f[k]
        c_k = (f_k - alpha * f_prev) / (1.0 - alpha)
        f_prev = f_k
        y = enc.step(k, float(trace.x_belt_m[k]))
        a_s = acc.step(k, float(trace.a_veh_mps2[k]))
        if a_s is not None:
            a_last = age.sample(a_s, k)
        obs.step(y is not None, y if y is not None else 0.0, c_k, a_last)
        out[k] = obs.a_chest_mps2, obs.deflection_m
    return out


def estimation_error(true_mps2: np.ndarray, est_mps2: np.ndarray, t_s: np.ndarray,
                     te_s: float) -> tuple[float, float]:
    """Infinity norm and RMSE (m/s^2) of ``est - true`` over the rows with ``0 <= t <= te_s``."""
    sel = t_s <= te_s + 1e-9
    e = np.asarray(est_mps2)[sel] - np.asarray(true_mps2)[sel]
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))
