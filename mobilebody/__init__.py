"""MobileBody: gait-laboratory kinematics and dynamics built from the feet upward (Tändl et al. 2009)."""

from .errors import MobileBodyError

__version__ = "0.1.0"
__all__ = ["MobileBodyError", "__version__"]
