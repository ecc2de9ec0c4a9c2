"""The firmware core as its callers see it: the interface both cores implement.

:class:`CoreView` is what ``sim.loop.firmware_side.FirmwareSide`` and the tests call on a core:
the lifecycle (``configure``, ``activate``, ``deactivate``, ``trigger``), the feedback override, the
hot-path ``step`` and the views read after a step. Two classes implement it: ``rt.core.Core`` (the
Python core) and ``sim.codegen.c_firmware.CCore`` (the generated C core through ctypes), which
mirrors it by hand; ``tests/test_core_protocol.py`` checks that both satisfy it and that it lists
every public member they share, so a view added to one core and not the other fails there.

The views are read-only properties here whether a core keeps them as attributes (``Core.mode``) or
computes them (``CCore.mode``). Units as in ``rt.core.Core``'s docstrings. rt owns this interface, so
it imports nothing of sim.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

    from rt.config import Design, DesignSet
    from rt.core import RxBatch, TxBatch
    from rt.timing import StepTimer

__all__ = ["CoreView", "ReferenceView"]


@runtime_checkable
class ReferenceView(Protocol):
    """What callers read of ``CoreView.reference``: the source of the plan and whether it has ended."""

    @property
    def source(self) -> int:
        """``rt.enums.REF_*``: where the running plan came from (none, pre-crash, crash sensor)."""

    @property
    def done(self) -> bool:
        """The reference has reached its end."""


@runtime_checkable
class CoreView(Protocol):
    """The firmware core's interface (``rt.core.Core``'s; ``sim.codegen.c_firmware.CCore`` mirrors it)."""

    # ----------------------------------------------------------------------------- lifecycle

    def configure(self, design: Design | DesignSet | dict | str | Path, codec=None, *,
                  key: bytes = ...) -> None:
        """Load the design or design set, set up everything the steps use, set the SecOC key (16 or
        32 bytes)."""

    def activate(self, tick: int) -> None:
        """INIT -> STANDBY at ``tick``; timers start now."""

    def deactivate(self) -> None:
        """Any state -> INIT."""

    def trigger(self, tick: int) -> bool:
        """Request ACTIVE with the reference starting at ``tick``; False if ignored."""

    def override_feedback(self, a_chest_mps2: float) -> None:
        """Diagnosis input: the controller's feedback (m/s^2) instead of the observer's estimate."""

    def clear_feedback_override(self) -> None:
        """Back to the observer's estimate as the controller's feedback."""

    # ----------------------------------------------------------------------------- hot path

    def step(self, tick: int, rx: RxBatch, tx: TxBatch) -> int:
        """Run one tick on the rx batch, fill the tx batch; ``rt.core.ST_*`` bits."""

    # ----------------------------------------------------------------------------- set by configure

    @property
    def design(self) -> Design:
        """The loaded design (of a design set: its fallback class's member)."""

    @property
    def design_set(self) -> DesignSet | None:
        """The loaded design set (None: a single design)."""

    @property
    def design_used(self) -> Design:
        """The design (set member) the core runs now: ``occupant_class``'s, latched at detection."""

    @property
    def timer(self) -> StepTimer:
        """The step's execution-time record (``rt.timing``)."""

    @property
    def key_insecure(self) -> bool:
        """The core runs the published test key."""

    # ----------------------------------------------------------------------------- views

    @property
    def state(self) -> int:
        """``rt.state_machine`` state (INIT before configure)."""

    @property
    def mode(self) -> int:
        """ActuatorCmd mode of the last step."""

    @property
    def f_cmd_n(self) -> float:
        """Force commanded in the last step, N."""

    @property
    def faults(self) -> int:
        """CtrlStatus_Faults bits: latched | active | OVERRUN."""

    @property
    def faults_active(self) -> int:
        """Fault conditions present in the last step."""

    @property
    def faults_seen(self) -> int:
        """Every fault bit seen since activate()."""

    @property
    def a_chest_est_mps2(self) -> float:
        """Estimated chest acceleration, m/s^2 (J211 sign)."""

    @property
    def deflection_est_m(self) -> float:
        """Estimated chest deflection, m."""

    @property
    def a_ref_mps2(self) -> float:
        """Reference of the last ACTIVE step, m/s^2."""

    @property
    def reference(self) -> ReferenceView:
        """The reference (``source``, ``done``)."""

    @property
    def precrash_mps(self) -> tuple[float, float, int]:
        """Last valid PreCrash: closing speed m/s, sigma m/s, tick."""

    @property
    def integral_mps(self) -> float:
        """Controller integral of (a_chest - a_ref), m/s."""

    @property
    def x_hat(self) -> np.ndarray:
        """Read-only view of the observer state (deviation from equilibrium)."""

    @property
    def f_in_n(self) -> float:
        """Force the observer took as the actuator input in the last step, N."""

    @property
    def a_veh_mps2(self) -> float:
        """Last valid vehicle acceleration sample, m/s^2."""

    @property
    def x_belt_m(self) -> float:
        """Last valid belt pay-out sample, m."""

    @property
    def f_meas_n(self) -> float:
        """Last valid measured actuator force, N."""

    @property
    def f_held_n(self) -> float:
        """Force of the last ActuatorCmd sent, N."""

    @property
    def trigger_tick(self) -> int:
        """Tick at which ACTIVE started; very negative if never."""

    @property
    def overruns(self) -> int:
        """Steps longer than the budget since activate()."""

    # ----------------------------------------------------------------------------- counters

    @property
    def rx_e2e_errors(self) -> int:
        """Rx frames with a bad E2E CRC or counter."""

    @property
    def rx_repeated(self) -> int:
        """Rx frames repeating the last counter (no new data)."""

    @property
    def rx_ignored(self) -> int:
        """Rx frames the core does not take (other traffic, unknown ids)."""

    @property
    def tx_errors(self) -> int:
        """Tx frames not sent (batch full, encode or signature failed)."""

    @property
    def tick_slips(self) -> int:
        """Steps whose tick skipped ticks."""

    @property
    def precrash_rejected(self) -> int:
        """PreCrash frames not used (E2E errors, implausible values)."""

    @property
    def auth_rejected(self) -> int:
        """Secured rx frames dropped by SecOC."""

    @property
    def auth_sign_errors(self) -> int:
        """Tx frames whose SecOC signature failed."""

    # ----------------------------------------------------------------------------- occupant class
    @property
    def occupant_class(self) -> int:
        """The OccupantClass_Class whose design runs (latched at detection; a single design: the
        frame's class, 0 without a valid frame)."""

    @property
    def occupant_source(self) -> int:
        """``rt.core.OCC_*``: a valid frame, or why the fallback class (absent, stale, invalid,
        unknown class); ``rt.core.OCCUPANT_SOURCE_NAMES[value]``."""

    @property
    def occupant_mass_kg(self) -> float:
        """The last VALID OccupantClass mass estimate, kg (NaN: none)."""

    @property
    def occupant_mass_used_kg(self) -> float:
        """The mass estimate of the frame that chose the design, kg (latched at detection with the
        class; NaN: the fallback class). A force plan's mass rule reads it."""

    @property
    def occupant_frames(self) -> int:
        """Valid OccupantClass frames taken since activate()."""

    @property
    def occupant_rejected(self) -> int:
        """OccupantClass frames refused since activate() (E2E, status INVALID, implausible mass)."""

    @property
    def occupant_switches(self) -> int:
        """Switches between design-set members in STANDBY since activate()."""

    @property
    def auth_rejected_by(self) -> dict[str, int]:
        """Secured rx frames dropped, per ``rt.secoc`` status name (lower case)."""
