"""The score the one design's on-line settings are tuned by, over the training pulses.

``benchmarks/tune_online.py`` ranks a grid of settings by :func:`online_score` and prints each
one's pulses and mean CTI. The per-occupant ``sim.design.settings.OCCUPANT_TUNING`` was chosen by
this ranking, and ``tests/test_plan_space.py`` checks each value against its neighbours with the
same function, so a change to the model that moves the optimum fails there instead of going
unnoticed (the class default ``hold_a_bar_g`` was chosen earlier on the printed mean CTI:
docs/ARCHITECTURE.md, "The pretensioner's hand-over").

The score of a setting, for one occupant, is the worst CTI against the production belt's over the
pulses (the issue's goal is relative to production) plus 10 per metre of excursion beyond the
occupant's space, summed over the pulses. Settings are ranked by :attr:`OnlineScore.key`: first the
number of pulses on which the setting meets every goal that the three belts can judge
(``sim.injury.goals.TUNING_GOALS``: against production, the low limiter and the adaptive limiter,
the occupant's space and her deflection limit), more first; then the number of pulses on which the
occupant leaves the space, fewer first; then the score, lower first. The goals are judged per crash
and met or not, so the count of pulses that meet them all is the training pulses' image of the
issue's "on every case". The space and the deflection limit are both the occupant's own limits and
both among those goals; counting the space alone first chose the force plan for the 5th female,
which kept her space on 6 more of the family's 69 crashes but went beyond her deflection limit on 8
more and lost most of the CTI goals (docs/ARCHITECTURE.md, "The plan per occupant"). Among settings
that tie on both counts, the score's penalty still prefers the smaller overshoot.

Over several masses of the occupant (the evaluation runs each at x0.9, x1 and x1.1 of its mass), a
setting is ranked by :func:`ranking_key`: the same three parts, each summed over the masses, so a
pulse counts once per mass it meets every goal at.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SPACE_PENALTY_PER_M", "OnlineScore", "TrainingBaselines", "baseline_summaries", "online_score",
           "ranking_key"]

#: score added per metre of excursion beyond the occupant's space (module docstring)
SPACE_PENALTY_PER_M = 10.0


@dataclass(frozen=True)
class OnlineScore:
    """A setting's score, its parts and its runs' injury summaries (one per pulse).

    Attributes
    ----------
    score : float
        ``cti_ratio_max + SPACE_PENALTY_PER_M * over_space_m``.
    cti_ratio_max : float
        The worst CTI against production's over the pulses.
    over_space_m : float
        Excursion beyond the occupant's space, summed over the pulses (m).
    pulses_over_space : int
        The pulses on which the occupant leaves the space.
    goals_met : int
        The pulses on which every goal of ``sim.injury.goals.TUNING_GOALS`` is met.
    summaries : tuple of dict
        The closed loops' injury summaries, in the order of the pulses.
    """

    score: float
    cti_ratio_max: float
    over_space_m: float
    pulses_over_space: int
    goals_met: int
    summaries: tuple[dict, ...]

    @property
    def key(self) -> tuple[int, int, float]:
        """What settings are ranked by, lower first (module docstring)."""
        return -self.goals_met, self.pulses_over_space, self.score


@dataclass(frozen=True)
class TrainingBaselines:
    """The belts a setting is judged against on each pulse (in the order of the pulses).

    Attributes
    ----------
    production, low_limiter, adaptive : tuple of dict
        The injury summaries of production (``sim.crash.baselines.production``), the fixed low
        limiter (``low_limiter``) and the adaptive limiter a car can carry (``adaptive_limiter``).
    closing_kph : tuple of float
        Each pulse's closing speed (km/h): the goal against production is stated in it.
    """

    production: tuple[dict, ...]
    low_limiter: tuple[dict, ...]
    adaptive: tuple[dict, ...]
    closing_kph: tuple[float, ...]


def baseline_summaries(pulses, plant) -> TrainingBaselines:
    """The baselines' runs on each pulse (the score's and the goals' reference).

    Parameters
    ----------
    pulses : sequence of sim.crash.pulses.Pulse
        The pulses.
    plant : sim.model.plant.DesignModel
        The occupant's model the belts restrain.

    Returns
    -------
    TrainingBaselines
        Every baseline's summary per pulse, in the order of ``pulses``, and the closing speeds.
    """
    from sim.crash.baselines import adaptive_limiter, low_limiter, production
    from sim.devices.precrash import true_closing_speed_mps

    return TrainingBaselines(tuple(production(p, plant).summary for p in pulses),
                             tuple(low_limiter(p, plant).summary for p in pulses),
                             tuple(adaptive_limiter(p, plant).summary for p in pulses),
                             tuple(true_closing_speed_mps(p) * 3.6 for p in pulses))


def online_score(settings, plant, pulses, baselines: TrainingBaselines | None = None, *,
                 run_plant=None, design: dict | None = None) -> OnlineScore:
    """Score the one design made with ``settings`` for ``plant`` over ``pulses`` (module docstring).

    Parameters
    ----------
    settings : sim.design.settings.DesignSettings
        The design's settings (usually ``occupant_settings(plant.occupant)`` with changes).
    plant : sim.model.plant.DesignModel
        The occupant's model: the design is made for it and the closed loops run it.
    pulses : sequence of sim.crash.pulses.Pulse
        The pulses (the training pulses: nothing else may tune the one design).
    baselines : TrainingBaselines, optional
        :func:`baseline_summaries` of the same pulses and of the plant the loops run (computed when
        not given).
    run_plant : sim.model.plant.DesignModel, optional
        The model the closed loops (and the baselines) run, if not ``plant``: the same occupant of
        another mass, say, which the design made for ``plant`` meets unprepared (its OccupantClass
        frame reports that model's mass).
    design : dict, optional
        ``make_design(None, plant=plant, settings=settings)``, if already made (one design scored
        at several masses is made once).

    Returns
    -------
    OnlineScore
        The score, its parts and the closed loops' summaries; rank settings by ``.key``.
    """
    from sim.design.design_file import make_design
    from sim.injury.goals import ADAPTIVE, LOW, PRODUCTION, TUNING_GOALS, margins
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    occ = plant.occupant
    runs = run_plant if run_plant is not None else plant
    base = baselines if baselines is not None else baseline_summaries(pulses, runs)
    if design is None:
        design = make_design(None, plant=plant, settings=settings)
    ss = tuple(trace_injury_summary(run_closed_loop(p, design, plant=runs), intercepts=occ.intercepts)
               for p in pulses)
    ratio = max(s["cti"] / b["cti"] for s, b in zip(ss, base.production, strict=True))
    beyond = [s["chest_excursion_max_m"] - occ.space_m for s in ss]
    over = sum(max(0.0, b) for b in beyond)
    met = 0
    for i, s in enumerate(ss):
        belts = {PRODUCTION: base.production[i], LOW: base.low_limiter[i], ADAPTIVE: base.adaptive[i]}
        m = margins({**s, **occ.summary()}, belts, base.closing_kph[i])
        met += all(m[g] >= 0.0 for g in TUNING_GOALS)
    return OnlineScore(ratio + SPACE_PENALTY_PER_M * over, ratio, over, sum(b > 0.0 for b in beyond), met, ss)


def ranking_key(scores) -> tuple[int, int, float]:
    """What settings are ranked by over several runs of the same pulses (one :class:`OnlineScore`
    per mass of the occupant, say), lower first: :attr:`OnlineScore.key`'s parts summed.

    Parameters
    ----------
    scores : iterable of OnlineScore
        At least one.

    Returns
    -------
    tuple
        ``(-sum of goals_met, sum of pulses_over_space, sum of score)``; for one score its ``key``.

    Raises
    ------
    ValueError
        No score.

    Examples
    --------
    >>> a = OnlineScore(1.0, 0.9, 0.01, 1, 3, ())
    >>> b = OnlineScore(0.8, 0.8, 0.0, 0, 4, ())
    >>> ranking_key([a, b])
    (-7, 1, 1.8)
    >>> ranking_key([a]) == a.key
    True
    """
    keys = [s.key for s in scores]
    if not keys:
        raise ValueError("ranking_key needs at least one score")
    return sum(k[0] for k in keys), sum(k[1] for k in keys), sum(k[2] for k in keys)
