"""The pretensioner's hand-over (rt.controller, rt.core): the webbing the pyro pulls in stays in.

When the stroke ends, the belt force is what the controller commands. A PI that winds down during the
stroke, as the chest decelerates harder than the on-line reference has ramped up to, would drop
the belt to f_min there and give the pulled-in webbing straight back (27 mm within 5 ms for the
5th female on ncap56, before the hand-over). With the hand-over the commands that reach the device
during the stroke hold at least the belt force the load cell reads, so the motor (or the brake)
keeps what the pyro took in.

The criterion, on ncap56 with either kind that has a pretensioner (the ideal source has none, and
no hold): over the 5 ms after the stroke the belt pays out less than half of the webbing the
stroke took in. Measured (the one design per occupant, this test's quantities):
without the hand-over 76-163 % of it (the 5th female's electric belt 31.7 of 30.6 mm, the 95th
male's 42.3 of 26.0 mm, both with the ride-down plan); with it 0-24 % (the 95th male's force plan,
his one design now: electric 1.5 of 26.0 mm, semi-active 6.1 of 26.1 mm). Half lies between the two
with room on both sides.
"""

from __future__ import annotations

import pytest

from rt.enums import TICK_S
from sim.crash.pulses import parse_pulse
from sim.design.design_file import make_design
from sim.design.settings import occupant_settings
from sim.devices.actuator_kinds import default_spec
from sim.loop.closed_loop import run_closed_loop
from sim.model.plant import occupant_model

AFTER_S = 0.005  # the window after the stroke


@pytest.mark.parametrize("kind", ["electric", "semi-active"])
@pytest.mark.parametrize("occupant", ["h3-05f", "h3-50m", "h3-95m"])
def test_the_webbing_the_pretensioner_pulls_in_stays_in(kind, occupant):
    plant = occupant_model(occupant)
    act = default_spec(kind)
    design = make_design(None, plant=plant, settings=occupant_settings(plant.occupant), actuator=act)
    tr = run_closed_loop(parse_pulse("ncap56"), design, plant=plant)
    fired = tr.meta["pyro_fired_s"]
    assert fired is not None
    t = tr.time_s
    k0 = int(round(fired / TICK_S))
    k1 = int(round((fired + act.pyro_time_s) / TICK_S))  # the stroke's end
    k2 = k1 + int(round(AFTER_S / TICK_S))
    taken_in = tr.x_belt_m[k0] - tr.x_belt_m[k1]  # pay-out is positive: the stroke lowers it
    given_back = tr.x_belt_m[k1:k2 + 1].max() - tr.x_belt_m[k1]
    assert taken_in > 0.01, (kind, taken_in)  # the stroke did take webbing in
    assert given_back < 0.5 * taken_in, (kind, occupant, taken_in, given_back, t[k1])
