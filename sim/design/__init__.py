"""Observer and controller design for the firmware core, and the ``design.json`` it reads.

``observer``: steady-state multi-rate Kalman gain on the ZOH design model with the actuator lag.
``controller``: the loop the PI controller closes, its margins and the choice of K and Kp.
``design_file``: assemble, write, read and check ``design.json`` (schema ``rt.config`` v2).
The command ``activebelt design`` is ``activebelt.subparsers.design``.
"""
