"""Sensor models of the belt controller: retractor encoder and crash (vehicle) accelerometer.

Both sample the plant at integer core ticks (100 us) and return ``None`` on ticks where no sample is
due, so the same objects drive the in-process loop (``sim.closed_loop``) and the HIL plant node.

* :class:`Encoder`: webbing pay-out ``x_belt_m`` sampled every ``period_ticks`` ticks (ticks with
  ``tick % period_ticks == phase``), rounded to the encoder resolution (default 10 um, the LSB of
  the DBC signal ``x_belt_m``, so CAN encoding adds no further error). No other noise: a quantizing
  encoder's error is the rounding error, uniform in +-q/2 (variance q^2/12).
* :class:`Accelerometer`: vehicle x acceleration ``a_veh_mps2`` sampled every ``period_ticks``
  ticks (default 10, the CrashSensor frame cycle), plus white Gaussian noise (seeded) and rounded
  to the DBC LSB of 0.05 m/s^2, clipped to the DBC range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rt._generated.frames import FRAMES
from sim.errors import InputError

ENCODER_RESOLUTION_M = 1e-5  # DBC x_belt_m LSB
# the DBC is the one definition of the schedule (read through the generated frame tables)
FRAME_CYCLE_TICKS = {f["name"]: f["cycle_ticks"] for f in FRAMES}
ENCODER_PERIOD_TICKS = FRAME_CYCLE_TICKS["BeltEncoder"]
ACCEL_PERIOD_TICKS = FRAME_CYCLE_TICKS["CrashSensor"]
ACCEL_LSB_MPS2 = 0.05  # DBC a_veh_mps2 LSB
ACCEL_RANGE_MPS2 = (-1000.0, 1000.0)  # DBC a_veh_mps2 range
#: [E] crash accelerometer noise, 1 m/s^2 RMS (about 0.1 g: a +-100 g MEMS sensor with its
#: 400 Hz anti-alias filter); adjustable
ACCEL_NOISE_MPS2 = 1.0


def _check_period(period_ticks: int, phase: int, what: str) -> None:
    if isinstance(period_ticks, bool) or not isinstance(period_ticks, int) or period_ticks < 1:
        raise InputError(f"{what}: period_ticks must be an integer >= 1, got {period_ticks!r}")
    if isinstance(phase, bool) or not isinstance(phase, int) or not 0 <= phase < period_ticks:
        raise InputError(f"{what}: phase must be an integer in [0, {period_ticks}), got {phase!r}")


class Encoder:
    """Quantizing belt pay-out encoder.

    Parameters
    ----------
    resolution_m : float
        Quantization step q (m), > 0.
    period_ticks : int
        Sample period in core ticks.
    phase : int
        Sampling ticks are those with ``tick % period_ticks == phase``.
    """

    def __init__(self, resolution_m: float = ENCODER_RESOLUTION_M, period_ticks: int = ENCODER_PERIOD_TICKS,
                 phase: int = 0) -> None:
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise InputError(f"encoder: resolution_m must be > 0, got {resolution_m!r}")
        _check_period(period_ticks, phase, "encoder")
        self.resolution_m = float(resolution_m)
        self.period_ticks = period_ticks
        self.phase = phase

    @property
    def noise_var_m2(self) -> float:
        """Variance of the rounding error, q^2/12 (m^2)."""
        return self.resolution_m ** 2 / 12.0

    def due(self, tick: int) -> bool:
        return tick % self.period_ticks == self.phase

    def step(self, tick: int, x_belt_m: float) -> float | None:
        """Sample at ``tick`` (true pay-out in m): the quantized reading, or None if not due."""
        if tick % self.period_ticks != self.phase:
            return None
        q = self.resolution_m
        return round(x_belt_m / q) * q


class Accelerometer:
    """Noisy, quantized vehicle accelerometer.

    Parameters
    ----------
    noise_mps2 : float
        Standard deviation of the white Gaussian noise (m/s^2), >= 0.
    period_ticks, phase : int
        As :class:`Encoder`.
    seed : int
        Seed of the noise generator (numpy PCG64): equal seeds give equal sample sequences.
    lsb_mps2 : float
        Output rounding step (m/s^2); 0 for none.
    """

    def __init__(self, noise_mps2: float = ACCEL_NOISE_MPS2, period_ticks: int = ACCEL_PERIOD_TICKS,
                 phase: int = 0, seed: int = 1, lsb_mps2: float = ACCEL_LSB_MPS2) -> None:
        if not (math.isfinite(noise_mps2) and noise_mps2 >= 0):
            raise InputError(f"accelerometer: noise_mps2 must be >= 0, got {noise_mps2!r}")
        if not (math.isfinite(lsb_mps2) and lsb_mps2 >= 0):
            raise InputError(f"accelerometer: lsb_mps2 must be >= 0, got {lsb_mps2!r}")
        _check_period(period_ticks, phase, "accelerometer")
        self.noise_mps2 = float(noise_mps2)
        self.period_ticks = period_ticks
        self.phase = phase
        self.lsb_mps2 = float(lsb_mps2)
        self._rng = np.random.Generator(np.random.PCG64(seed))

    def due(self, tick: int) -> bool:
        return tick % self.period_ticks == self.phase

    def step(self, tick: int, a_veh_mps2: float) -> float | None:
        """Sample at ``tick`` (true vehicle acceleration, m/s^2): the reading, or None if not due."""
        if tick % self.period_ticks != self.phase:
            return None
        a = a_veh_mps2 + self.noise_mps2 * float(self._rng.standard_normal())
        if self.lsb_mps2 > 0:
            a = round(a / self.lsb_mps2) * self.lsb_mps2
        lo, hi = ACCEL_RANGE_MPS2
        return min(max(a, lo), hi)


@dataclass
class SensorSet:
    """The controller's two sensors, stepped together.

    Attributes
    ----------
    encoder : Encoder
    accel : Accelerometer
    """

    encoder: Encoder
    accel: Accelerometer

    @classmethod
    def default(cls, seed: int = 1, **kw) -> SensorSet:
        """DBC periods and resolutions; ``kw`` may set ``encoder_resolution_m``, ``accel_noise_mps2``."""
        return cls(Encoder(kw.get("encoder_resolution_m", ENCODER_RESOLUTION_M)),
                   Accelerometer(kw.get("accel_noise_mps2", ACCEL_NOISE_MPS2), seed=seed))

    def step(self, tick: int, x_belt_m: float, a_veh_mps2: float) -> tuple[float | None, float | None]:
        """Both sensors at ``tick``: (x_belt reading or None, a_veh reading or None)."""
        return self.encoder.step(tick, x_belt_m), self.accel.step(tick, a_veh_mps2)
