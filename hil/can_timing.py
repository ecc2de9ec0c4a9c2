"""CAN / CAN FD frame times, bus load and response times of the DBC schedule: re-exported from
``sim.design.can_timing``, where the analysis lives because the design derives its delays from it.
"""

from sim.design.can_timing import (  # noqa: F401
    DBC_DEFAULT,
    FD_LENGTHS,
    LOAD_LIMIT,
    MAX_DATA_BPS,
    MAX_NOMINAL_BPS,
    analyse_dbc,
    classical_frame_bits,
    fd_frame_bits,
    fd_payload_length,
    frame_time_s,
    response_times,
)

__all__ = ["DBC_DEFAULT", "FD_LENGTHS", "LOAD_LIMIT", "MAX_DATA_BPS", "MAX_NOMINAL_BPS", "analyse_dbc",
           "classical_frame_bits", "fd_frame_bits", "fd_payload_length", "frame_time_s",
           "response_times"]
