"""Sensor models of the belt controller: retractor encoder and crash (vehicle) accelerometer.

Both are stepped by the plant at every core tick (100 us) and return ``None`` on ticks where no
sample is due, so the same objects drive the in-process loop (``sim.loop.closed_loop``) and the HIL plant
node.

* :class:`Encoder`: webbing pay-out ``x_belt_m`` sampled every ``period_ticks`` ticks (ticks with
  ``tick % period_ticks == phase``), rounded to the encoder resolution (default 10 um, the LSB of
  the DBC signal ``x_belt_m``, so CAN encoding adds no further error). No other noise: a quantizing
  encoder's error is the rounding error, uniform in +-q/2 (variance q^2/12).
* :class:`Accelerometer`: the crash sensor as a restraint ECU has it. The true vehicle x
  acceleration ``a_veh_mps2`` (on the 100 us grid) goes through an anti-alias low-pass filter run
  at every tick (2-pole Butterworth, :data:`AA_CUTOFF_HZ`), is sampled every ``period_ticks``
  ticks (default 10: 1 kHz, the CrashSensor frame cycle), gets white Gaussian noise (seeded), and
  is rounded to the DBC LSB of 0.05 m/s^2 and clipped to the DBC range.

Transport: each sensor's frame reaches the core ``age_ticks`` ticks after its sample (default 0).
The design states the age as the frame's worst-case response time on the bus in whole ticks
(``sim.design.schedule``: 2 ticks for BeltEncoder and CrashSensor on the DBC schedule) and its
observer is made for it (``sensors.encoder_age_ticks``, ``sensors.accel_age_ticks``); the plant
gives these sensors the design's ages, so the loop simulated is the loop designed. The sample
taken at tick k is returned by ``step(k + age_ticks, ...)``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from rt._generated.frames import FRAMES
from rt.enums import TICK_S, TICKS_PER_S
from rt.errors import InputError

ENCODER_RESOLUTION_M = 1e-5  # DBC x_belt_m LSB
# the DBC is the one definition of the schedule (read through the generated frame tables)
FRAME_CYCLE_TICKS = {f["name"]: f["cycle_ticks"] for f in FRAMES}
ENCODER_PERIOD_TICKS = FRAME_CYCLE_TICKS["BeltEncoder"]
ACCEL_PERIOD_TICKS = FRAME_CYCLE_TICKS["CrashSensor"]
ACCEL_LSB_MPS2 = 0.05  # DBC a_veh_mps2 LSB
ACCEL_RANGE_MPS2 = (-1000.0, 1000.0)  # DBC a_veh_mps2 range
#: [E] crash accelerometer noise at the sampled output, 1 m/s^2 RMS (about 0.1 g: a +-100 g MEMS
#: sensor); adjustable
ACCEL_NOISE_MPS2 = 1.0
#: longest transport age a sensor accepts (ticks): 10 ms, far beyond any schedulable frame's WCRT
MAX_AGE_TICKS = 100
#: Anti-alias cutoff (Hz) of the crash sensor's 2-pole Butterworth, chosen for the 1 kHz sample stream:
#: (a) at its 500 Hz Nyquist frequency the response is 20.0 dB down (at least 12 dB is the aim), and
#: (b) the Riemann sum of the samples (sum * 1 ms) of a 50 g, 0.5 ms half-sine spike (a hammer blow)
#: equals the spike's velocity change within 3.9 % (5 % is the aim) at every one of the 10 tick
#: phases against the sampling (tests/test_sensors.py checks both). (b) bounds the cutoff from
#: above: the worst phase's error grows with it (5.0 % at 180 Hz, 6.2 % at 200 Hz, 9.7 % at
#: 250 Hz), because what the filter leaves of the spike near the 1 kHz sampling rate aliases to DC.
#: The price is a group delay at DC of 1.41 ms (``Accelerometer.aa_group_delay_s``).
AA_CUTOFF_HZ = 160.0


def _check_period(period_ticks: int, phase: int, what: str, age_ticks: int = 0) -> None:
    if isinstance(period_ticks, bool) or not isinstance(period_ticks, int) or period_ticks < 1:
        raise InputError(f"{what}: period_ticks must be an integer >= 1, got {period_ticks!r}")
    if isinstance(phase, bool) or not isinstance(phase, int) or not 0 <= phase < period_ticks:
        raise InputError(f"{what}: phase must be an integer in [0, {period_ticks}), got {phase!r}")
    if isinstance(age_ticks, bool) or not isinstance(age_ticks, int) or not 0 <= age_ticks <= MAX_AGE_TICKS:
        raise InputError(f"{what}: age_ticks must be an integer in [0, {MAX_AGE_TICKS}], got {age_ticks!r}")


class _Transport:
    """Samples in flight: each leaves ``age_ticks`` after it was taken (FIFO; a fixed age keeps order)."""

    def __init__(self, age_ticks: int) -> None:
        self.age_ticks = age_ticks
        self._q: deque = deque()

    def pass_on(self, tick: int, sample: float | None) -> float | None:
        """Put ``sample`` (taken at ``tick``, None: none) in flight; the one that arrives now, or None."""
        if self.age_ticks == 0:
            return sample
        q = self._q
        if sample is not None:
            q.append((tick + self.age_ticks, sample))
        while q and q[0][0] < tick:  # a skipped tick: what was due then is gone
            q.popleft()
        if q and q[0][0] == tick:
            return q.popleft()[1]
        return None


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
    age_ticks : int
        Transport age (module docstring): the reading of the sample at tick k comes out at
        ``k + age_ticks``; :meth:`step` must then be called at every tick.
    """

    def __init__(self, resolution_m: float = ENCODER_RESOLUTION_M, period_ticks: int = ENCODER_PERIOD_TICKS,
                 phase: int = 0, age_ticks: int = 0) -> None:
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise InputError(f"encoder: resolution_m must be > 0, got {resolution_m!r}")
        _check_period(period_ticks, phase, "encoder", age_ticks)
        self.resolution_m = float(resolution_m)
        self.period_ticks = period_ticks
        self.phase = phase
        self.age_ticks = age_ticks
        self._link = _Transport(age_ticks)

    @property
    def noise_var_m2(self) -> float:
        """Variance of the rounding error, q^2/12 (m^2)."""
        return self.resolution_m ** 2 / 12.0

    def due(self, tick: int) -> bool:
        return tick % self.period_ticks == self.phase

    def step(self, tick: int, x_belt_m: float) -> float | None:
        """One tick (true pay-out in m): the quantized reading that arrives now (sampled
        ``age_ticks`` ago), or None."""
        y = None
        if tick % self.period_ticks == self.phase:
            q = self.resolution_m
            y = round(x_belt_m / q) * q
        return self._link.pass_on(tick, y)


class Accelerometer:
    """Crash (vehicle) accelerometer of a restraint ECU: anti-alias filter, sampling, noise, rounding.

    :meth:`step` must be called at every tick, in tick order (the plant does): the filter runs on the
    100 us grid of the true acceleration; a reading comes out on the sampling ticks only. The filter
    is a 2-pole Butterworth low-pass, bilinear transform at the tick with the cutoff pre-warped
    (the closed form of ``scipy.signal.butter``, at construction), run as one scalar biquad
    (transposed direct form II, no allocation per call), starting at rest (the vehicle is at rest
    before the pulse). Noise, rounding and clipping follow the filter, as the sensor's electronics
    add them after its low-pass.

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
    aa_cutoff_hz : float or None
        Anti-alias cutoff (Hz), within (0, 5000) (below the tick's Nyquist frequency); None or 0 for
        no filter (the true acceleration is sampled directly). Default :data:`AA_CUTOFF_HZ`.
    age_ticks : int
        Transport age, as :class:`Encoder`'s.

    Attributes
    ----------
    aa_ba : Biquad or None
        The filter's coefficients (b0, b1, b2), (1, a1, a2) in the tick's z, or None without filter.
    aa_dc_gain : float
        The filter's gain at DC (1: a Butterworth low-pass passes a constant unchanged).
    aa_group_delay_s : float
        The filter's group delay at DC (s), 0 without filter: a slow acceleration reaches the
        samples this much later (sqrt(2) / omega_c for the 2-pole Butterworth, omega_c pre-warped).
    """

    def __init__(self, noise_mps2: float = ACCEL_NOISE_MPS2, period_ticks: int = ACCEL_PERIOD_TICKS,
                 phase: int = 0, seed: int = 1, lsb_mps2: float = ACCEL_LSB_MPS2,
                 aa_cutoff_hz: float | None = AA_CUTOFF_HZ, age_ticks: int = 0) -> None:
        if not (math.isfinite(noise_mps2) and noise_mps2 >= 0):
            raise InputError(f"accelerometer: noise_mps2 must be >= 0, got {noise_mps2!r}")
        if not (math.isfinite(lsb_mps2) and lsb_mps2 >= 0):
            raise InputError(f"accelerometer: lsb_mps2 must be >= 0, got {lsb_mps2!r}")
        _check_period(period_ticks, phase, "accelerometer", age_ticks)
        self.age_ticks = age_ticks
        self._link = _Transport(age_ticks)
        self.noise_mps2 = float(noise_mps2)
        self.period_ticks = period_ticks
        self.phase = phase
        self.lsb_mps2 = float(lsb_mps2)
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self.aa_cutoff_hz, self.aa_ba = _anti_alias(aa_cutoff_hz)
        if self.aa_ba is None:
            self.aa_dc_gain, self.aa_group_delay_s = 1.0, 0.0
            self._b0 = self._b1 = self._b2 = self._a1 = self._a2 = 0.0
        else:
            (b0, b1, b2), (_, a1, a2) = self.aa_ba
            self._b0, self._b1, self._b2, self._a1, self._a2 = b0, b1, b2, a1, a2
            # H(1) = B(1)/A(1); group delay at DC (in ticks) = sum(n b_n)/B(1) - sum(n a_n)/A(1)
            b_sum, a_sum = b0 + b1 + b2, 1.0 + a1 + a2
            self.aa_dc_gain = b_sum / a_sum
            self.aa_group_delay_s = ((b1 + 2 * b2) / b_sum - (a1 + 2 * a2) / a_sum) * TICK_S
        self._z1 = self._z2 = 0.0  # the biquad's state: at rest

    def due(self, tick: int) -> bool:
        return tick % self.period_ticks == self.phase

    def step(self, tick: int, a_veh_mps2: float) -> float | None:
        """One tick (true vehicle acceleration, m/s^2): the reading that arrives now (sampled
        ``age_ticks`` ago), or None."""
        a = a_veh_mps2
        if self.aa_ba is not None:
            x = a
            a = self._b0 * x + self._z1
            self._z1 = self._b1 * x - self._a1 * a + self._z2
            self._z2 = self._b2 * x - self._a2 * a
        if tick % self.period_ticks != self.phase:
            return self._link.pass_on(tick, None)
        a = a + self.noise_mps2 * float(self._rng.standard_normal())
        if self.lsb_mps2 > 0:
            a = round(a / self.lsb_mps2) * self.lsb_mps2
        lo, hi = ACCEL_RANGE_MPS2
        return self._link.pass_on(tick, min(max(a, lo), hi))


Biquad = tuple[tuple[float, float, float], tuple[float, float, float]]  # (b0, b1, b2), (1, a1, a2)


def _anti_alias(cutoff_hz) -> tuple[float | None, Biquad | None]:
    """Checked cutoff and the 2-pole Butterworth coefficients at the tick (None, None: no filter)."""
    if cutoff_hz is None or (not isinstance(cutoff_hz, bool) and cutoff_hz == 0):
        return None, None
    nyquist_hz = TICKS_PER_S / 2
    if (isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, int | float)
            or not (math.isfinite(cutoff_hz) and 0 < cutoff_hz < nyquist_hz)):
        raise InputError(f"accelerometer: aa_cutoff_hz must be None, 0 or within (0, {nyquist_hz:g}) Hz, "
                         f"got {cutoff_hz!r}")
    # the bilinear transform of 1 / (s^2 + sqrt(2) s + 1) at the pre-warped cutoff, in closed form
    # (what scipy.signal.butter(2, fc, fs=...) gives, tests/test_sensors.py checks; no scipy import
    # here, so a node process in the QEMU guest does not pay for it)
    k = math.tan(math.pi * float(cutoff_hz) / TICKS_PER_S)
    r2 = math.sqrt(2.0)
    norm = 1.0 / (1.0 + r2 * k + k * k)
    b0 = k * k * norm
    b = (b0, 2.0 * b0, b0)
    a = (1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - r2 * k + k * k) * norm)
    return float(cutoff_hz), (b, a)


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
    def for_design(cls, sensors, seed: int = 1) -> SensorSet:
        """The sensors a design states (``rt.config.Sensors``: periods, resolution, noise and the
        transport ages its observer is made for)."""
        return cls(Encoder(sensors.encoder_resolution_m, sensors.encoder_period_ticks,
                           age_ticks=sensors.encoder_age_ticks),
                   Accelerometer(sensors.accel_noise_mps2, sensors.accel_period_ticks, seed=seed,
                                 age_ticks=sensors.accel_age_ticks))

    @classmethod
    def default(cls, seed: int = 1, **kw) -> SensorSet:
        """DBC periods and resolutions; ``kw`` may set ``encoder_resolution_m``, ``accel_noise_mps2``."""
        return cls(Encoder(kw.get("encoder_resolution_m", ENCODER_RESOLUTION_M)),
                   Accelerometer(kw.get("accel_noise_mps2", ACCEL_NOISE_MPS2), seed=seed))

    def step(self, tick: int, x_belt_m: float, a_veh_mps2: float) -> tuple[float | None, float | None]:
        """Both sensors at ``tick``: (x_belt reading or None, a_veh reading or None)."""
        return self.encoder.step(tick, x_belt_m), self.accel.step(tick, a_veh_mps2)
