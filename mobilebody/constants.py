"""Physical constants and conventions shared by every layer: one home each.

SI units (m, s, N).  The gravity value is the one Vicon Nexus and Plug-in-Gait use for their kinetics
(9.81 m/s², lab Z up), so that our joint moments compare with Nexus's stored ones without a scale error.

The module imports no NumPy when loaded (the command line's parser reads :data:`UP_AXES` from here, and
``mobilebody --help`` starts without NumPy): :data:`GRAVITY`, the one array, is made on its first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["STANDARD_GRAVITY", "GRAVITY", "CONTACT_THRESHOLD", "DEFAULT_MAX_GAP", "DEMPSTER", "DEFAULT_MARKER_DIAMETER",
           "UP_AXES"]

#: |g|, m/s² (Nexus's value)
STANDARD_GRAVITY = 9.81
#: gravity in the lab frame (Z up), m/s², a read-only array (made on first use by ``__getattr__`` below)
GRAVITY: np.ndarray
#: vertical plate force (N) above which a plate counts as loaded: the COP is defined, a foot is in contact.
#: Nexus's default threshold for force-plate events and COP.
CONTACT_THRESHOLD = 20.0
#: Plug-in-Gait's marker diameter when the subject does not state one, m
DEFAULT_MARKER_DIAMETER = 0.014
#: longest marker gap (s) the smoothers bridge; longer gaps stay missing
DEFAULT_MAX_GAP = 0.2
#: Dempster (1955) via Winter, as Plug-in-Gait uses it: segment → (mass fraction of body mass, centre of mass as
#: a fraction of the segment's length from its proximal end, radius of gyration about the centre of mass as a
#: fraction of the length, transverse axes)
DEMPSTER = {"thigh": (0.100, 0.433, 0.323), "shank": (0.0465, 0.433, 0.302), "foot": (0.0145, 0.50, 0.475)}
#: the accepted names of the lab's up axis (``--up``; :mod:`mobilebody.io.vertical` turns trials to +Z up)
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")


def __getattr__(name: str):
    """``GRAVITY`` on its first use (PEP 562), so that loading the module needs no NumPy."""
    if name == "GRAVITY":
        import numpy as np

        gravity = np.array([0.0, 0.0, -STANDARD_GRAVITY])
        gravity.flags.writeable = False
        return globals().setdefault("GRAVITY", gravity)      # one array, also when two threads get here at once
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
