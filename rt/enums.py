"""Enumerations and the tick, taken from the DBC's generated tables (``rt/_generated/frames.py``).

The DBC (``can_dbc/activebelt.dbc``) is the one definition of every frame, signal and value table;
this module only gives the values of its tables names that code can import. Nothing here is a copy
of a number: a label the code needs that the DBC lacks, or two tables that must agree and do not,
stop the import with a ``RuntimeError`` naming the table.

Names (all dimensionless integers)::

    INIT, STANDBY, ACTIVE, SAFE           CtrlStatus_State; STATE_NAMES[value]
    MODE_OFF .. MODE_SAFE                 ActuatorCmd_Mode (== ActuatorStatus_Mode); MODE_NAMES[value]
    PYRO_HOLD, PYRO_FIRE                  ActuatorCmd_Pyro (fire the pretensioner; latched by the device)
    FAULT_ACCEL_E2E .. FAULT_AUTH         CtrlStatus_Faults bit masks; FAULT_NAMES[bit], fault_names(bits)
    ACT_FAULT_OVERCURRENT .. _CMD_AUTH    ActuatorStatus_Fault bit masks; ACT_FAULT_NAMES[bit]
    SENSOR_OK, SENSOR_FAULT               BeltEncoder_Status (== CrashSensor_Status)
    PHASE_RUN .. PHASE_READY              SilSyncPlant_Phase (== SilSyncCtrl_Phase); PHASE_NAMES[value]
    PRECRASH_NO_TARGET, PRECRASH_VALID    PreCrash_Status (the radar's closing-speed estimate); PRECRASH_NAMES
    REF_NONE, REF_CRASH_SENSOR,           CtrlStatus_RefSource (what the on-line reference used);
    REF_PRECRASH                          REF_SOURCE_NAMES[value]
    OCCUPANT_EMPTY_OR_UNKNOWN ..          OccupantClass_Class (the seat's classification);
    OCCUPANT_LARGE                        OCCUPANT_CLASS_NAMES; OCCUPANT_CLASSES: what a design set holds
    OCCUPANT_INVALID, OCCUPANT_VALID      OccupantClass_Status; OCCUPANT_STATUS_NAMES

Cheap to import (the core imports it): the standard library and the generated tables only.
"""

from __future__ import annotations

from rt._generated.frames import CHOICES, TICK_US

#: the core's tick: 100 us (the DBC's schedule is in these ticks)
TICK_NS = TICK_US * 1000
TICK_S = TICK_US / 1e6  # division, not * 1e-6: 100 / 1e6 is exactly the double 1e-4
#: ticks per second (10 kHz)
TICKS_PER_S = 1_000_000 // TICK_US


def _table(frame: str, signal: str, same_as: tuple[str, str] | None = None) -> dict[str, int]:
    """Label -> raw value of one DBC value table; ``same_as`` names a table that must be equal."""
    try:
        pairs = CHOICES[frame][signal]
    except KeyError:
        raise RuntimeError(f"rt.enums: the DBC has no value table {frame}.{signal}; regenerate "
                           f"rt/_generated/frames.py (python -m sim.codegen.frames)") from None
    if same_as is not None and CHOICES.get(same_as[0], {}).get(same_as[1]) != pairs:
        raise RuntimeError(f"rt.enums: DBC value tables {frame}.{signal} and {same_as[0]}.{same_as[1]} "
                           f"differ; they must be equal")
    return {label: int(value) for value, label in pairs}


def _get(table: dict[str, int], label: str, where: str) -> int:
    if label not in table:
        raise RuntimeError(f"rt.enums: the DBC value table {where} has no label {label!r}")
    return table[label]


def _names_by_value(table: dict[str, int], where: str) -> tuple[str, ...]:
    """Labels indexed by value; the table must be 0..n-1 so ``NAMES[value]`` works."""
    by_value = sorted((v, k) for k, v in table.items())
    if [v for v, _ in by_value] != list(range(len(by_value))):
        raise RuntimeError(f"rt.enums: DBC value table {where} is not 0..n-1")
    return tuple(k for _, k in by_value)


def _names_by_bit(table: dict[str, int], where: str) -> tuple[str, ...]:
    """Labels of a bit-flag table indexed by bit number (``NONE`` = 0 left out); bits 0..n-1, no gaps."""
    flags = {k: v for k, v in table.items() if v != 0}
    bits = sorted((v.bit_length() - 1, k) for k, v in flags.items())
    if any(v & (v - 1) for v in flags.values()) or [b for b, _ in bits] != list(range(len(bits))):
        raise RuntimeError(f"rt.enums: DBC value table {where} is not single bits 0..n-1")
    return tuple(k for _, k in bits)


# --- controller state (CtrlStatus_State) ---
_STATE = _table("CtrlStatus", "CtrlStatus_State")
STATE_NAMES = _names_by_value(_STATE, "CtrlStatus_State")
INIT = _get(_STATE, "INIT", "CtrlStatus_State")
STANDBY = _get(_STATE, "STANDBY", "CtrlStatus_State")
ACTIVE = _get(_STATE, "ACTIVE", "CtrlStatus_State")
SAFE = _get(_STATE, "SAFE", "CtrlStatus_State")

# --- actuator mode (ActuatorCmd_Mode; the status echoes it with the same table) ---
_MODE = _table("ActuatorCmd", "ActuatorCmd_Mode", same_as=("ActuatorStatus", "ActuatorStatus_Mode"))
MODE_NAMES = _names_by_value(_MODE, "ActuatorCmd_Mode")
MODE_OFF = _get(_MODE, "OFF", "ActuatorCmd_Mode")
MODE_STANDBY = _get(_MODE, "STANDBY", "ActuatorCmd_Mode")
MODE_ACTIVE = _get(_MODE, "ACTIVE", "ActuatorCmd_Mode")
MODE_SAFE = _get(_MODE, "SAFE", "ActuatorCmd_Mode")

# --- pretensioner command (ActuatorCmd_Pyro) ---
_PYRO = _table("ActuatorCmd", "ActuatorCmd_Pyro")
PYRO_HOLD = _get(_PYRO, "HOLD", "ActuatorCmd_Pyro")
PYRO_FIRE = _get(_PYRO, "FIRE", "ActuatorCmd_Pyro")

# --- controller fault bits (CtrlStatus_Faults) ---
_FAULT = _table("CtrlStatus", "CtrlStatus_Faults")
FAULT_NAMES = _names_by_bit(_FAULT, "CtrlStatus_Faults")
FAULT_ACCEL_E2E = _get(_FAULT, "ACCEL_E2E", "CtrlStatus_Faults")
FAULT_ENCODER_E2E = _get(_FAULT, "ENCODER_E2E", "CtrlStatus_Faults")
FAULT_ACTUATOR_E2E = _get(_FAULT, "ACTUATOR_E2E", "CtrlStatus_Faults")
FAULT_ACCEL_STALE = _get(_FAULT, "ACCEL_STALE", "CtrlStatus_Faults")
FAULT_ENCODER_STALE = _get(_FAULT, "ENCODER_STALE", "CtrlStatus_Faults")
FAULT_ACTUATOR_STALE = _get(_FAULT, "ACTUATOR_STALE", "CtrlStatus_Faults")
FAULT_SENSOR = _get(_FAULT, "SENSOR", "CtrlStatus_Faults")
FAULT_ACTUATOR = _get(_FAULT, "ACTUATOR", "CtrlStatus_Faults")
FAULT_RANGE = _get(_FAULT, "RANGE", "CtrlStatus_Faults")
FAULT_OVERRUN = _get(_FAULT, "OVERRUN", "CtrlStatus_Faults")
FAULT_ESTIMATE = _get(_FAULT, "ESTIMATE", "CtrlStatus_Faults")
FAULT_CLOCK = _get(_FAULT, "CLOCK", "CtrlStatus_Faults")
FAULT_COMMAND = _get(_FAULT, "COMMAND", "CtrlStatus_Faults")
#: a secured frame failed SecOC verification in this step (reported only: not a SAFE cause)
FAULT_AUTH = _get(_FAULT, "AUTH", "CtrlStatus_Faults")


def fault_names(bits: int) -> list[str]:
    """Names of the ``CtrlStatus_Faults`` bits set in ``bits`` (lowest bit first); unknown bits ignored."""
    return [n for i, n in enumerate(FAULT_NAMES) if bits >> i & 1]


# --- actuator fault bits (ActuatorStatus_Fault) ---
_ACT_FAULT = _table("ActuatorStatus", "ActuatorStatus_Fault")
ACT_FAULT_NAMES = _names_by_bit(_ACT_FAULT, "ActuatorStatus_Fault")
ACT_FAULT_OVERCURRENT = _get(_ACT_FAULT, "OVERCURRENT", "ActuatorStatus_Fault")
ACT_FAULT_OVERTEMPERATURE = _get(_ACT_FAULT, "OVERTEMPERATURE", "ActuatorStatus_Fault")
ACT_FAULT_MOTOR_POSITION = _get(_ACT_FAULT, "MOTOR_POSITION", "ActuatorStatus_Fault")
ACT_FAULT_SUPPLY_UNDERVOLTAGE = _get(_ACT_FAULT, "SUPPLY_UNDERVOLTAGE", "ActuatorStatus_Fault")
ACT_FAULT_CMD_TIMEOUT = _get(_ACT_FAULT, "CMD_TIMEOUT", "ActuatorStatus_Fault")
ACT_FAULT_CMD_E2E = _get(_ACT_FAULT, "CMD_E2E", "ActuatorStatus_Fault")
ACT_FAULT_CMD_INVALID = _get(_ACT_FAULT, "CMD_INVALID", "ActuatorStatus_Fault")
#: the actuator locked (latched) after too many ActuatorCmd frames failed SecOC verification
ACT_FAULT_CMD_AUTH = _get(_ACT_FAULT, "CMD_AUTH", "ActuatorStatus_Fault")

# --- sensor status (BeltEncoder_Status; CrashSensor_Status has the same table) ---
_SENSOR = _table("BeltEncoder", "BeltEncoder_Status", same_as=("CrashSensor", "CrashSensor_Status"))
SENSOR_OK = _get(_SENSOR, "OK", "BeltEncoder_Status")
SENSOR_FAULT = _get(_SENSOR, "FAULT", "BeltEncoder_Status")
#: the same values under the stream names, for code that reads better with them
ENCODER_OK = ACCEL_OK = SENSOR_OK
ENCODER_FAULT = ACCEL_FAULT = SENSOR_FAULT

# --- SIL lock-step phase (SilSyncPlant_Phase; SilSyncCtrl_Phase has the same table) ---
_PHASE = _table("SilSyncPlant", "SilSyncPlant_Phase", same_as=("SilSyncCtrl", "SilSyncCtrl_Phase"))
PHASE_NAMES = _names_by_value(_PHASE, "SilSyncPlant_Phase")
PHASE_RUN = _get(_PHASE, "RUN", "SilSyncPlant_Phase")
PHASE_END = _get(_PHASE, "END", "SilSyncPlant_Phase")
PHASE_ABORT = _get(_PHASE, "ABORT", "SilSyncPlant_Phase")
PHASE_READY = _get(_PHASE, "READY", "SilSyncPlant_Phase")

# --- pre-crash sensor status (PreCrash_Status) ---
_PRECRASH = _table("PreCrash", "PreCrash_Status")
PRECRASH_NAMES = _names_by_value(_PRECRASH, "PreCrash_Status")
PRECRASH_NO_TARGET = _get(_PRECRASH, "NO_TARGET", "PreCrash_Status")
PRECRASH_VALID = _get(_PRECRASH, "VALID", "PreCrash_Status")

# --- the information the on-line reference was planned from (CtrlStatus_RefSource) ---
_REF_SOURCE = _table("CtrlStatus", "CtrlStatus_RefSource")
REF_SOURCE_NAMES = _names_by_value(_REF_SOURCE, "CtrlStatus_RefSource")
REF_NONE = _get(_REF_SOURCE, "NONE", "CtrlStatus_RefSource")
REF_CRASH_SENSOR = _get(_REF_SOURCE, "CRASH_SENSOR", "CtrlStatus_RefSource")
REF_PRECRASH = _get(_REF_SOURCE, "PRECRASH", "CtrlStatus_RefSource")

# --- the seat's occupant classification (OccupantClass_Class, OccupantClass_Status) ---
_OCC_CLASS = _table("OccupantClass", "OccupantClass_Class")
OCCUPANT_CLASS_NAMES = _names_by_value(_OCC_CLASS, "OccupantClass_Class")
OCCUPANT_EMPTY_OR_UNKNOWN = _get(_OCC_CLASS, "EMPTY_OR_UNKNOWN", "OccupantClass_Class")
OCCUPANT_SMALL = _get(_OCC_CLASS, "SMALL", "OccupantClass_Class")
OCCUPANT_MID = _get(_OCC_CLASS, "MID", "OccupantClass_Class")
OCCUPANT_LARGE = _get(_OCC_CLASS, "LARGE", "OccupantClass_Class")
#: the classes a design set may hold a design for (EMPTY_OR_UNKNOWN is never one)
OCCUPANT_CLASSES = (OCCUPANT_SMALL, OCCUPANT_MID, OCCUPANT_LARGE)
_OCC_STATUS = _table("OccupantClass", "OccupantClass_Status")
OCCUPANT_STATUS_NAMES = _names_by_value(_OCC_STATUS, "OccupantClass_Status")
OCCUPANT_INVALID = _get(_OCC_STATUS, "INVALID", "OccupantClass_Status")
OCCUPANT_VALID = _get(_OCC_STATUS, "VALID", "OccupantClass_Status")
#: plausible OccupantClass mass estimate (kg): the DBC's range of OccupantClass_MassEst; a frame
#: outside it is invalid (the classifier is not working)
OCCUPANT_MASS_MAX_KG = 250.0
