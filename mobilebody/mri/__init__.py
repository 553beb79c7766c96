"""MRI data fusion (paper §4): bone surfaces from segmented images, shape fits, functional landmarks.

So far: robust primitive fits (:mod:`.fitting`); segmentation, landmarks, registration and fusion follow.
"""

from .fitting import CylinderFit, SphereFit, fit_cylinder, fit_sphere

__all__ = ["SphereFit", "fit_sphere", "CylinderFit", "fit_cylinder"]
