"""The foot's contact geometry from MRI (§4.4) as the elastic foot's prior (eq. 25 in 3-D,
:func:`mobilebody.model.foot_spatial.identify_spatial`).

What the scan gives without a frame: the distances from the ankle centre (the talar trochlea's cylinder) to the
centres of the heel's and of the first metatarsal head's contact circles, the distance between the two, and the
circles' radii.  These hold in any pose of the scan (a lying, plantarflexed foot gives the same ones); how the
triangle sits in the hind foot's neutral frame K, level in the static trial, is left to the stance.  (Placing it
there would need the scanned foot's pose against the static trial's markers, which the scan does not give: the
scanner's vertical is not the floor's, and a lying foot is not in its neutral pose.)  The lateral fore-foot contact
is not used: scans often end in the fore foot (the ICL foot is cut across the metatarsal shafts, and its lowest
lateral point lies on the cut face).
"""

from __future__ import annotations

import numpy as np

from ..errors import MobileBodyError
from ..model.foot import ElasticFoot
from ..model.foot_spatial import FootPrior
from .landmarks import BoneLandmarks

__all__ = ["foot_prior"]

_CONTACTS = ("hindfoot_contact", "forefoot_medial_contact")
#: the element's radii (m) where the outline gives no circle (:class:`mobilebody.model.foot.ElasticFoot`'s)
DEFAULT_RADII = {"hindfoot_contact": ElasticFoot.hind_radius, "forefoot_medial_contact": ElasticFoot.fore_radius}


def _circle_centres(foot: BoneLandmarks) -> tuple[dict, dict, dict]:
    """Each contact's circle centre, σ and radius (landmarks' frame): the outline's circle, or where the outline
    gives none the contact point, with the default radius added to its σ (the centre lies a radius away)."""
    marks = foot.landmarks
    centres, sds, radii = {}, {}, {}
    for name in _CONTACTS:
        circle, radius = marks.get(name + "_circle"), marks.get(name + "_radius")
        radii[name] = float(radius.value) if radius is not None else DEFAULT_RADII[name]
        centres[name] = circle.value if circle is not None else marks[name].value
        spread = circle.uncertainty if circle is not None else DEFAULT_RADII[name]
        sds[name] = float(np.hypot(marks[name].uncertainty, spread))
    return centres, sds, radii


def foot_prior(foot: BoneLandmarks, side: str, source: str = "MRI") -> FootPrior:
    """The frame-free contact geometry of foot ``side`` (:func:`mobilebody.mri.landmarks.foot_landmarks`: the ankle
    centre, the heel and first metatarsal contacts and, where the outline gives them, their circles) as a prior:
    the ankle → heel circle, ankle → first metatarsal circle and heel → first metatarsal distances (m) with σ from
    the landmarks' uncertainties, and the two radii."""
    marks = foot.landmarks
    missing = [n for n in ("ankle_centre",) + _CONTACTS if n not in marks]
    if missing:
        raise MobileBodyError(f"{source}: the foot's {', '.join(missing)} not found (the scan needs the talus, the "
                              f"calcaneus and the first metatarsal head)")
    ankle = marks["ankle_centre"].value
    centres, sds, radii = _circle_centres(foot)
    hind, medial = centres["hindfoot_contact"], centres["forefoot_medial_contact"]
    sd_ankle = marks["ankle_centre"].uncertainty
    sd_hind, sd_medial = sds["hindfoot_contact"], sds["forefoot_medial_contact"]
    medial_side = "left" if side == "R" else "right"             # K's y points left: a right foot's medial
    quantities = {
        "hind_distance": (np.linalg.norm(hind - ankle), np.hypot(sd_hind, sd_ankle)),
        f"fore_{medial_side}_distance": (np.linalg.norm(medial - ankle), np.hypot(sd_medial, sd_ankle)),
        f"hind_fore_{medial_side}_span": (np.linalg.norm(medial - hind), np.hypot(sd_hind, sd_medial)),
    }
    return FootPrior({k: (float(v), float(s)) for k, (v, s) in quantities.items()}, radii["hindfoot_contact"],
                     radii["forefoot_medial_contact"], source)
