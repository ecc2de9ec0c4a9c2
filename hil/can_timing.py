"""CAN / CAN FD frame times, bus load and response times of the DBC schedule: re-exported from
``sim.design.can_timing``, where the analysis lives because the design derives its delays from it.
``python -m hil.can_timing`` prints the analysis.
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
    format_table,
    frame_time_s,
    response_times,
)

__all__ = ["DBC_DEFAULT", "FD_LENGTHS", "LOAD_LIMIT", "MAX_DATA_BPS", "MAX_NOMINAL_BPS", "analyse_dbc",
           "classical_frame_bits", "fd_frame_bits", "fd_payload_length", "format_table", "frame_time_s",
           "response_times"]

if __name__ == "__main__":
    print(format_table(analyse_dbc()))
