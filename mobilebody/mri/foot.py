"""The foot's contact geometry from MRI (§4.4) as the elastic foot's prior (eq. 25 in 3-D,
:func:`mobilebody.model.foot_spatial.identify_spatial`).

What the scan gives in any pose of the foot (a lying, plantarflexed foot gives the same): the distances from the
ankle centre (the talar trochlea's cylinder) to the centres of the heel's and of the first metatarsal head's
contact circles and between the two, the circles' radii, and the heel → first metatarsal line's direction about
the bones' vertical from their forward direction (normal to the ankle axis).  How the triangle pitches and rolls in
the hind foot's neutral frame K comes from the static trial instead (the foot stands flat on its circles,
:meth:`~mobilebody.model.foot_spatial.FootPrior.standing`): the scan does not give the foot's pose against the
static's markers (the scanner's vertical is not the floor's, a lying foot is not in its neutral pose).  The
lateral fore-foot contact is not used: scans often end in the fore foot (the ICL foot is cut across the metatarsal
shafts, and its lowest lateral point lies on the cut face).
"""

from __future__ import annotations

import numpy as np

from ..errors import MobileBodyError
from ..model.foot import ElasticFoot
from ..model.foot_spatial import FootPrior
from .landmarks import BoneLandmarks

__all__ = ["foot_prior", "HEADING_SD"]

#: σ (rad) of the heel → first metatarsal line's angle out of the plane normal to the ankle axis, taken for its
#: angle out of K's sagittal plane: the ankle axis against K's lateral axis (K's x is the static's heel → toe
#: marker line; the bones' forward direction was 0.6–1.7° from it on the phantoms)
HEADING_SD = np.radians(3.0)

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


def _heading_in(frame: np.ndarray, side: str, v: np.ndarray) -> float:
    """The angle of ``v`` out of the plane normal to the ankle axis (the bone frame's z, pointing laterally), rad,
    positive towards the left as K's heading: the same in any ankle flexion of the scan, and in K, whose lateral
    axis the ankle axis is up to its inclination, the line's heading."""
    lateral_is_left = side == "L"
    return float(np.arcsin(np.clip((v @ frame[:, 2]) / np.linalg.norm(v), -1, 1)) * (1 if lateral_is_left else -1))


def foot_prior(foot: BoneLandmarks, side: str, source: str = "MRI") -> FootPrior:
    """The frame-free contact geometry of foot ``side`` (:func:`mobilebody.mri.landmarks.foot_landmarks`: the ankle
    centre, the heel and first metatarsal contacts and, where the outline gives them, their circles) as a prior:
    the ankle → heel circle, ankle → first metatarsal circle and heel → first metatarsal distances (m) with σ from
    the landmarks' uncertainties, the heel → first metatarsal line's angle out of the plane normal to the ankle
    axis (:data:`HEADING_SD`) and the two radii.  :meth:`~mobilebody.model.foot_spatial.FootPrior.standing` adds the
    static trial's neutral pose."""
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
    if foot.frame is not None:
        span = medial - hind
        quantities[f"hind_fore_{medial_side}_heading"] = (_heading_in(foot.frame, side, span), HEADING_SD)
    return FootPrior({k: (float(v), float(s)) for k, (v, s) in quantities.items()}, radii["hindfoot_contact"],
                     radii["forefoot_medial_contact"], source)
