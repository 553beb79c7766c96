"""Kinematic models: Plug-in-Gait (the baseline, model ``pig``) and, later, the MobileBody foot-up chains."""

from .pig import PigParameters, PigResult, calibrate, plug_in_gait

__all__ = ["PigParameters", "PigResult", "calibrate", "plug_in_gait"]
