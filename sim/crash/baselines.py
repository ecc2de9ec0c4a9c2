"""Passive belts to compare a controller with: what cars carry, and the best a passive belt could do.

* ``production``: a retractor pretensioner that pulls in up to 100 mm (fired at the plant's
  ``pretensioner_fire_s``, 8 ms, stalling at its ``pretensioner_force_n``) and a 4 kN load limiter,
  one setting for every crash. Production limiters are 3-5 kN and pretensioners pull in about
  100-120 mm (Autoliv product descriptions; 4-6 kN is also widely quoted for belt-only load limits).
* ``low-limiter``: the same pretensioner with a fixed 2 kN load limiter, a belt any car could carry
  (the lowest production-like level; on most pulses of the 50th male it has a lower CTI than a 4 kN
  limiter, where it keeps the occupant within the space);
* ``best-adaptive``: for each pulse, the limiter level in 1-8 kN (0.5 kN steps), with the same
  pretensioner, that gives the lowest CTI keeping the chest excursion <= 0.2 m: a clairvoyant
  adaptive load limiter (it knows the crash in advance), the best an adaptive passive belt can do.
  From 1 kN: on soft and low-speed pulses its best level is below 2 kN (1-1.5 kN), so a grid
  starting at 2 kN overstated what it gives.
* ``adaptive-limiter``: the adaptive limiter a car can carry (``sim.crash.adaptive``): up to three
  built-in levels, one chosen at crash detection from the occupant class and the pre-crash closing
  speed, tuned once over the training pulses and the three occupants: not clairvoyant.
* :func:`best_passive_belt`: the earlier yardstick (limiter 2-10 kN, no pretensioner, lowest a3ms),
  which the closed-loop criteria of the paper's controller still use.

Each run is ``sim.crash.simulate.simulate(pulse, Passive(...), plant=...)`` and is judged by
``sim.injury.metrics.injury_summary``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.crash.pulses import Pulse
from sim.crash.restraint import PRODUCTION, Passive
from sim.crash.simulate import simulate
from sim.crash.trace import Trace
from sim.injury.metrics import trace_injury_summary
from sim.model.plant import DesignModel

#: load-limiter levels searched for :func:`best_passive_belt`: 2-10 kN in 0.5 kN steps
PASSIVE_LEVELS_N = tuple(2000.0 + 500.0 * i for i in range(17))
#: load-limiter levels of the clairvoyant adaptive limiter: 1-8 kN in 0.5 kN steps
ADAPTIVE_LEVELS_N = tuple(1000.0 + 500.0 * i for i in range(15))
#: the fixed low limiter's level (N), with the production pretensioner
LOW_LIMIT_N = 2000.0
#: forward space for the chest excursion of the 50th male (m): the paper's S0 (sternum to steering
#: rim 0.2505 m); a plant's occupant has its own (``plant.occupant.space_m``), the default of ``s0_m``
S0_M = 0.2


@dataclass(frozen=True)
class Baseline:
    """One passive run: its restraint, trace and ``injury_summary``.

    Attributes
    ----------
    name : str
        ``production``, ``low-limiter`` or ``best-adaptive``.
    restraint : Passive
        The setting that ran.
    trace : Trace
    summary : dict
    """

    name: str
    restraint: Passive
    trace: Trace
    summary: dict


def _run(pulse: Pulse, restraint: Passive, plant: DesignModel) -> tuple[Trace, dict]:
    tr = simulate(pulse, restraint, plant=plant)
    s = trace_injury_summary(tr, intercepts=plant.occupant.intercepts)
    return tr, s


def production(pulse: Pulse, plant: DesignModel | None = None) -> Baseline:
    """The production belt (module docstring) on ``pulse``."""
    plant = plant if plant is not None else DesignModel()
    tr, s = _run(pulse, PRODUCTION, plant)
    return Baseline("production", PRODUCTION, tr, s)


def low_limiter(pulse: Pulse, plant: DesignModel | None = None) -> Baseline:
    """The fixed low limiter (module docstring) on ``pulse``: 2 kN with the production pretensioner."""
    plant = plant if plant is not None else DesignModel()
    r = Passive(load_limit_n=LOW_LIMIT_N, pretensioner_m=PRODUCTION.pretensioner_m)
    return Baseline("low-limiter", r, *_run(pulse, r, plant))


def adaptive_limiter(pulse: Pulse, plant: DesignModel | None = None, *, table=None,
                     class_id: int | None = None) -> Baseline:
    """The adaptive limiter a car can carry (module docstring) on ``pulse``: the level its table
    (``sim.crash.adaptive.load_table()`` by default) chooses for the class the seat reports
    (``class_id``, default the plant's occupant's) and the severity band at detection."""
    from sim.crash.adaptive import resolve

    plant = plant if plant is not None else DesignModel()
    r = resolve(pulse, plant, table, class_id)
    return Baseline("adaptive-limiter", r, *_run(pulse, r, plant))


def best_adaptive(pulse: Pulse, plant: DesignModel | None = None, *, s0_m: float | None = None,
                  levels_n: tuple[float, ...] = ADAPTIVE_LEVELS_N) -> Baseline:
    """The clairvoyant adaptive load limiter (module docstring): lowest CTI with the excursion
    <= ``s0_m`` (m; default the occupant's space); if no level keeps it, the level with the
    smallest excursion."""
    plant = plant if plant is not None else DesignModel()
    s0_m = plant.occupant.space_m if s0_m is None else s0_m
    runs = []
    for ll in levels_n:
        r = Passive(load_limit_n=float(ll), pretensioner_m=PRODUCTION.pretensioner_m)
        runs.append((r, *_run(pulse, r, plant)))
    ok = [x for x in runs if x[2]["chest_excursion_max_m"] <= s0_m]
    best = (min(ok, key=lambda x: x[2]["cti"]) if ok
            else min(runs, key=lambda x: x[2]["chest_excursion_max_m"]))
    return Baseline("best-adaptive", *best)


def best_passive_belt(pulse: Pulse, plant: DesignModel | None = None, *, s0_m: float | None = None,
                      levels_n: tuple[float, ...] = PASSIVE_LEVELS_N):
    """The paper-era passive belt to beat: the load-limiter level (no pretensioner) with the lowest
    chest a3ms among those keeping the chest excursion <= ``s0_m`` (default the occupant's space);
    the stiffest level if none does.

    Returns
    -------
    (float, Trace, dict)
        Level (N), its run and its ``sim.injury.metrics.injury_summary``.
    """
    plant = plant if plant is not None else DesignModel()
    s0_m = plant.occupant.space_m if s0_m is None else s0_m
    runs = [(float(ll), *_run(pulse, Passive(load_limit_n=float(ll)), plant)) for ll in levels_n]
    ok = [r for r in runs if r[2]["chest_excursion_max_m"] <= s0_m]
    return min(ok, key=lambda r: r[2]["chest_a3ms_g"]) if ok else runs[-1]
