"""The foot's contact geometry from MRI (§4.4) as the elastic foot's prior (eq. 25 in 3-D,
:func:`mobilebody.model.foot_spatial.identify_spatial`).

What the scan gives in any pose of the foot (a lying, plantarflexed foot gives the same): the distances from the
ankle centre (the talar trochlea's cylinder) to the centres of the heel's and of the first metatarsal head's
contact circles and between the two, the circles' radii, the heel circle's offset along the ankle axis, and the
heel → first metatarsal line's angle out of the plane normal to the ankle axis.  The element measures the last
two against the ankle axis the kinematics give in K (:attr:`~mobilebody.model.foot_spatial.SpatialStance.
ankle_axis`): a plantarflexed scan turns the bones about that axis, which is inclined against K's lateral axis by
3–8° on the phantoms, so the line's angle out of K's own sagittal plane changes with the scan's flexion.  How
the triangle pitches in the hind foot's neutral frame K comes from the static trial instead (the foot stands flat
on its circles, :meth:`~mobilebody.model.foot_spatial.FootPrior.standing`): the scan does not give the foot's pose
against the static's markers (the scanner's vertical is not the floor's, a lying foot is not in its neutral
pose).  The
lateral fore-foot contact is not used: scans often end in the fore foot (the ICL foot is cut across the metatarsal
shafts, and its lowest lateral point lies on the cut face).
"""

from __future__ import annotations

import numpy as np

from ..errors import MobileBodyError
from ..model.foot_spatial import FootPrior, _heading
from .landmarks import ANKLE_AXIS_SD_FLOOR, BoneLandmarks

__all__ = ["foot_prior", "HEADING_SD", "ANKLE_CENTRE_ALONG_AXIS_SD"]

#: σ (rad) of the heel → first metatarsal line's angle out of the plane normal to the ankle axis: the kinematic
#: ankle axis's direction against the scan's (markers place it to a few degrees, a scan's trochlea to its axis σ
#: floor, :data:`~mobilebody.mri.landmarks.ANKLE_AXIS_SD_FLOOR`), well above the landmarks' own share (about 0.5°
#: over a 15 cm span); a scan's axis less certain than its floor widens it by the excess (:func:`foot_prior`)
HEADING_SD = np.radians(3.0)

#: σ (m) of the kinematic ankle centre's place along the ankle axis against the scan's (the talar trochlea's
#: middle): the markers place it half the ankle's width in from the malleolus marker
ANKLE_CENTRE_ALONG_AXIS_SD = 0.003

_CONTACTS = ("hindfoot_contact", "forefoot_medial_contact")
#: a contact whose outline gives no circle: a typical radius (m; the ICL bones' calcaneal tuberosity 14–16 mm, first
#: metatarsal head 10–12 mm) with :data:`TYPICAL_RADIUS_SD`, the centre that radius above the contact point
TYPICAL_RADII = {"hindfoot_contact": 0.015, "forefoot_medial_contact": 0.011}
TYPICAL_RADIUS_SD = 0.005


def _circle_centres(foot: BoneLandmarks, side: str) -> tuple[dict, dict, dict, dict]:
    """Each contact's circle centre, σ, radius and the radius' σ (landmarks' frame): the outline's circle, or where
    the outline gives none a typical radius (:data:`TYPICAL_RADII`) above the contact point — the lowest point,
    where the outline is level and its circle's centre straight above (the bone frame's y points up on a right
    foot, down on a left one, :func:`mobilebody.mri.landmarks.foot_landmarks`) — with that radius' σ added to
    the centre's."""
    marks = foot.landmarks
    up = None if foot.frame is None else foot.frame[:, 1] * (1.0 if side == "R" else -1.0)
    centres, sds, radii, radius_sds = {}, {}, {}, {}
    for name in _CONTACTS:
        circle, radius = marks.get(name + "_circle"), marks.get(name + "_radius")
        if circle is not None and radius is not None:
            centres[name], spread = circle.value, circle.uncertainty
            radii[name], radius_sds[name] = float(radius.value), float(radius.uncertainty)
        else:
            radii[name], radius_sds[name] = TYPICAL_RADII[name], TYPICAL_RADIUS_SD
            centres[name] = marks[name].value + (0.0 if up is None else radii[name] * up)
            spread = TYPICAL_RADIUS_SD if up is not None else radii[name]
        sds[name] = float(np.hypot(marks[name].uncertainty, spread))
    return centres, sds, radii, radius_sds


def foot_prior(foot: BoneLandmarks, side: str, source: str = "MRI") -> FootPrior:
    """The frame-free contact geometry of foot ``side`` (:func:`mobilebody.mri.landmarks.foot_landmarks`: the ankle
    centre, the heel and first metatarsal contacts and, where the outline gives them, their circles) as a prior:
    the ankle → heel circle, ankle → first metatarsal circle and heel → first metatarsal distances (m) and the two
    radii with σ from the landmarks' uncertainties; with the bone frame (the ankle axis), the heel circle's offset
    along the axis (σ with :data:`ANKLE_CENTRE_ALONG_AXIS_SD`) and the heel → first metatarsal line's angle out of
    the plane normal to it (:data:`HEADING_SD`, widened for a scan's axis less certain than its floor).
    :meth:`~mobilebody.model.foot_spatial.FootPrior.standing` adds the static trial's neutral pose."""
    marks = foot.landmarks
    missing = [n for n in ("ankle_centre",) + _CONTACTS if n not in marks]
    if missing:
        raise MobileBodyError(f"{source}: the foot's {', '.join(missing)} not found (the scan needs the talus, the "
                              f"calcaneus and the first metatarsal head)")
    ankle = marks["ankle_centre"].value
    centres, sds, radii, radius_sds = _circle_centres(foot, side)
    hind, medial = centres["hindfoot_contact"], centres["forefoot_medial_contact"]
    sd_ankle = marks["ankle_centre"].uncertainty
    sd_hind, sd_medial = sds["hindfoot_contact"], sds["forefoot_medial_contact"]
    medial_side = "left" if side == "R" else "right"             # K's y points left: a right foot's medial
    quantities = {
        "hind_distance": (np.linalg.norm(hind - ankle), np.hypot(sd_hind, sd_ankle)),
        f"fore_{medial_side}_distance": (np.linalg.norm(medial - ankle), np.hypot(sd_medial, sd_ankle)),
        f"hind_fore_{medial_side}_span": (np.linalg.norm(medial - hind), np.hypot(sd_hind, sd_medial)),
    }
    for name, quantity in (("hindfoot_contact", "hind_radius"), ("forefoot_medial_contact", "fore_radius")):
        quantities[quantity] = (radii[name], radius_sds[name])
    if foot.frame is not None:
        left = foot.frame[:, 2] * (1.0 if side == "L" else -1.0)
        # the axes' direction error turns the line and moves the heel circle along the axis by its distance times
        # that angle; HEADING_SD holds a scan's axis at its floor, a less certain one (surfaces from thick slices
        # without their normals) adds the excess
        scan_axis = marks.get("ankle_axis")
        excess = 0.0 if scan_axis is None else max(scan_axis.uncertainty ** 2 - ANKLE_AXIS_SD_FLOOR ** 2, 0.0)
        sd_axis = float(np.sqrt(HEADING_SD ** 2 + excess))
        lever = np.linalg.norm(np.cross(hind - ankle, left))
        quantities["hind_across"] = ((hind - ankle) @ left, np.sqrt(sd_hind ** 2 + sd_ankle ** 2
                                                                     + ANKLE_CENTRE_ALONG_AXIS_SD ** 2
                                                                     + (lever * sd_axis) ** 2))
        # the element's own measure (left positive), the same in any ankle flexion of the scan
        quantities[f"hind_fore_{medial_side}_heading"] = (_heading(medial - hind, left), sd_axis)
    return FootPrior({k: (float(v), float(s)) for k, (v, s) in quantities.items()}, radii["hindfoot_contact"],
                     radii["forefoot_medial_contact"], source)
