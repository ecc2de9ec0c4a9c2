"""The score the one design's on-line settings are tuned by, over the training pulses.

``benchmarks/tune_online.py`` ranks a grid of settings by :func:`online_score` and prints each
one's pulses and mean CTI. The per-occupant ``sim.design.settings.PLAN_SPACE_FRACTION`` was chosen by
this ranking, and ``tests/test_plan_space.py`` checks each value against its neighbours with the
same function, so a change to the model that moves the optimum fails there instead of going
unnoticed (``hold_a_bar_g`` was chosen on the printed mean CTI: docs/ARCHITECTURE.md, "The
pretensioner's hand-over").

The score of a setting, for one occupant, is the worst CTI against the production belt's over the
pulses (the issue's goal is relative to production) plus 10 per metre of excursion beyond the
occupant's space, summed over the pulses. Settings are ranked by :attr:`OnlineScore.key`: first the
number of pulses on which the occupant leaves the space, then the score, lower first. The space is
a hard limit, so no CTI gain buys a pulse more beyond it, however small the overshoot; among
settings that leave it on as many pulses, the score's penalty still prefers the smaller overshoot.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SPACE_PENALTY_PER_M", "OnlineScore", "online_score", "production_summaries"]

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
    summaries : tuple of dict
        The closed loops' injury summaries, in the order of the pulses.
    """

    score: float
    cti_ratio_max: float
    over_space_m: float
    pulses_over_space: int
    summaries: tuple[dict, ...]

    @property
    def key(self) -> tuple[int, float]:
        """What settings are ranked by, lower first (module docstring)."""
        return self.pulses_over_space, self.score


def production_summaries(pulses, plant) -> tuple[dict, ...]:
    """The production belt's injury summary on each pulse (the score's reference).

    Parameters
    ----------
    pulses : sequence of sim.crash.pulses.Pulse
        The pulses.
    plant : sim.model.plant.DesignModel
        The occupant's model the belt restrains.

    Returns
    -------
    tuple of dict
        ``sim.crash.baselines.production(pulse, plant).summary`` per pulse, in order.
    """
    from sim.crash.baselines import production

    return tuple(production(p, plant).summary for p in pulses)


def online_score(settings, plant, pulses, production=None) -> OnlineScore:
    """Score the one design made with ``settings`` for ``plant`` over ``pulses`` (module docstring).

    Parameters
    ----------
    settings : sim.design.settings.DesignSettings
        The design's settings (usually ``occupant_settings(plant.occupant)`` with changes).
    plant : sim.model.plant.DesignModel
        The occupant's model: the design is made for it and the closed loops run it.
    pulses : sequence of sim.crash.pulses.Pulse
        The pulses (the training pulses: nothing else may tune the one design).
    production : sequence of dict, optional
        :func:`production_summaries` of the same pulses and plant (computed when not given).

    Returns
    -------
    OnlineScore
        The score, its parts and the closed loops' summaries; rank settings by ``.key``.
    """
    from sim.design.design_file import make_design
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    occ = plant.occupant
    prod = production if production is not None else production_summaries(pulses, plant)
    design = make_design(None, plant=plant, settings=settings)
    ss = tuple(trace_injury_summary(run_closed_loop(p, design, plant=plant), intercepts=occ.intercepts)
               for p in pulses)
    ratio = max(s["cti"] / b["cti"] for s, b in zip(ss, prod, strict=True))
    beyond = [s["chest_excursion_max_m"] - occ.space_m for s in ss]
    over = sum(max(0.0, b) for b in beyond)
    return OnlineScore(ratio + SPACE_PENALTY_PER_M * over, ratio, over, sum(b > 0.0 for b in beyond), ss)
