"""Observer and controller design for the firmware core, and the ``design.json`` it reads.

``observer``: steady-state multi-rate Kalman gain on the ZOH design model with the actuator lag.
``controller``: the loop the integral controller closes, its margins and the choice of K.
``design_file``: assemble, write, read and check ``design.json`` (schema ``rt.config`` v1).
``cli``: ``activebelt design``.
"""
