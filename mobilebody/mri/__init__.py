"""MRI data fusion (paper §4): bone surfaces from segmented images, shape fits, functional landmarks, registration
to the marker model and Gaussian fusion.

Data flow: an image stack (:func:`mobilebody.io.surfaces.read_image_stack`) → :func:`.segmentation.segment_bones`
→ per-bone surface points (or surfaces read directly: :func:`mobilebody.io.surfaces.read_surface`) →
:func:`.landmarks.extract_landmarks` (§4.1–4.4) → :func:`.fusion.mri_model` (registration to the marker pelvis
frame) → :func:`.fusion.footup_with_mri` (the MobileBody model with fused hip centres, segment lengths and tibial
torsion) → :func:`.registration.bone_poses` (the MRI femur and tibia in the lab, per frame).  A second, flexed-knee
scan adds the knee's coupled ab/adduction and rotation (:func:`.registration.knee_coupling`, bones registered
between the scans by :func:`.registration.icp`).
"""

from .fitting import CylinderFit, SphereFit, fit_cylinder, fit_sphere
from .fusion import MriModel, footup_with_mri, fuse, gaussian_fusion, mri_model
from .landmarks import BoneLandmarks, Landmark, extract_landmarks
from .registration import KneeCoupling, bone_poses, icp, knee_coupling, rigid_transform
from .segmentation import Segmentation, segment_bones
from .shapes import (
           fit_ellipse,
           fit_ellipse_3d,
           fit_superquadric,
           principal_axis,
           shaft_axis,
)

__all__ = ["SphereFit", "fit_sphere", "CylinderFit", "fit_cylinder", "fit_superquadric", "fit_ellipse",
           "fit_ellipse_3d", "principal_axis", "shaft_axis", "Segmentation", "segment_bones", "Landmark",
           "BoneLandmarks", "extract_landmarks", "MriModel", "mri_model", "fuse", "gaussian_fusion",
           "footup_with_mri", "KneeCoupling", "bone_poses", "icp", "knee_coupling", "rigid_transform"]
