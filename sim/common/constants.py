"""Physical constants of ``sim``, each once (the firmware's own, such as the tick, are in ``rt.enums``)."""

#: standard acceleration of gravity, m/s^2 (3rd CGPM, 1901): for g figures and g-unit pulse files
G0 = 9.80665

__all__ = ["G0"]
