"""The one result type of both kinematic models (Plug-in-Gait and MobileBody), consumed by the writers, the
kinetics, the reports and the notebooks alike."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .footup import MobileBodyModel
    from .pig import PigParameters

__all__ = ["KinematicResult"]


@dataclass(frozen=True)
class KinematicResult:
    """A kinematic model's outputs for one trial.

    Attributes
    ----------
    angles : mapping of str to ndarray, shape (T, 3), rad
        Vicon-named angles (``LHipAngles`` …), components X/Y/Z as Vicon writes them.
    segment_points : mapping of str to ndarray, shape (T, 3), m
        Vicon's bones (``PELO`` … ``RTOP``; MobileBody adds the knee-axis tibia ``LTK*``/``RTK*``).
    joint_centres : mapping of str to ndarray, shape (T, 3), m
        ``LHJC``, ``LKJC``, ``LAJC`` (and R).
    frames : mapping of str to ndarray, shape (T, 3, 3)
        ``R_lab_segment`` of ``pelvis``, ``L/R femur``, ``L/R tibia`` (torsioned), ``L/R tibia_untorsioned``,
        ``L/R foot`` (anatomical; Plug-in-Gait also ``L/R foot_uncorrected``).
    progression : ndarray, shape (3, 3)
        ``R_lab_progression``.
    parameters : PigParameters
        The subject's parameters the model ran with.
    model : MobileBodyModel or None
        MobileBody's identified model and diagnostics; None for Plug-in-Gait.
    flags : mapping
        Frames the model flags, per side (MobileBody: singular foot/tibia geometry, frames without output).
    joint_axes : mapping of str to ndarray, shape (T, 3)
        MobileBody's knee and ankle axes (``LKneeAxis``, ``LAnkleAxis``), unit vectors pointing laterally (lab).
    """

    angles: Mapping[str, np.ndarray]
    segment_points: Mapping[str, np.ndarray]
    joint_centres: Mapping[str, np.ndarray]
    frames: Mapping[str, np.ndarray]
    progression: np.ndarray
    parameters: PigParameters
    source: str = ""
    extras: Mapping[str, float] = field(default_factory=dict)
    model: MobileBodyModel | None = None
    flags: Mapping[str, list] = field(default_factory=dict)
    joint_axes: Mapping[str, np.ndarray] = field(default_factory=dict)
