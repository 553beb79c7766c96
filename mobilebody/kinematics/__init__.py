"""Kinematic models: Plug-in-Gait (the baseline, model ``pig``) and the MobileBody foot-up chains
(:mod:`.footup`), both returning a :class:`KinematicResult`."""

from .pig import PigParameters, calibrate, plug_in_gait
from .result import KinematicResult

__all__ = ["PigParameters", "KinematicResult", "calibrate", "plug_in_gait"]
