"""Observer and controller design for the firmware core, and the ``design.json`` it reads.

``observer``: steady-state multi-rate Kalman gain on the ZOH design model with the actuator lag.
``controller``: the loop the PI controller closes, its margins and the choice of K and Kp.
``settings``: every choice behind a design; ``detection``: when the core's crash detection fires.
``tuning``: the score the one design's on-line settings are chosen by, over the training pulses.
``design_file``: assemble ``design.json`` (schema ``rt.config``); ``json_file``: write, read and check it.
The command ``activebelt design`` is ``activebelt.subparsers.design``.
"""
