"""Functional landmarks of the pelvis, femur, tibia and foot from bone surfaces (paper §4.1–4.4, Figs. 14–17).

Inputs are surface point clouds in metres in the source's frame; ``orientation`` says where the source's axes
point (three letters as in DICOM/ITK: ``"RAS"`` = +x right, +y anterior, +z superior — STAPLE/ICL; ``"ALS"`` =
+x anterior, +y left, +z superior — the Plug-in-Gait pelvis axes of the MRI phantom; ``"ASR"`` — OpenSim bodies).
Internally everything runs in patient axes (x anterior, y left, z superior); results go back to the source frame.

Each landmark carries the fit it comes from (residual RMS, inliers) and an uncertainty (m for points, rad for
axes) that the fusion (:mod:`.fusion`) turns into weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MobileBodyError
from ..kinematics.conventions import pelvis_frame
from ..kinematics.frames import unit
from .fitting import CylinderFit, _perpendicular_basis, fit_cylinder, fit_sphere
from .shapes import _fit_circle_2d, _mad_scale, _tukey_weights, fit_ellipse_3d, fit_superquadric, shaft_axis

__all__ = ["Landmark", "BoneLandmarks", "orientation_matrix", "pelvis_landmarks", "spine_landmarks", "femur_landmarks",
           "tibia_landmarks", "foot_landmarks", "extract_landmarks", "slice_faces"]

_CORNER = np.tan(np.radians(25.0))
#: Floors of a fitted landmark's stated uncertainty, for what a fit's own scatter does not see: sub-voxel edges
#: err systematically by up to a quarter voxel (0.5 mm at 2 mm), which moves a fitted centre or radius by about as
#: much and, over the 20–30 mm of a condyle's or the trochlea's arc, tilts a cylinder's axis by 1–1.5°.  On the
#: phantom (seeds 0–9) the sphere fits' own σ was 0.1 mm against 0.4 mm RMS error (femoral head), the cylinders'
#: 0.4–0.5° against 2.3° (knee) and 3.4° (ankle) in 3-D; the fusion uses the axes only about the shank's long axis.
SURFACE_SD = 0.0005
AXIS_SD_FLOOR = np.radians(1.5)
#: ... the ankle's: on phantoms of subjects with tibial torsion and toe-out up to 30° (seeds 0-11 of the synthetic
#: lab, 4 mm slices) the trochlea's cylinder axis errs by 2.3° mean, 4.4° max in 3-D (:func:`slice_faces`)
ANKLE_AXIS_SD_FLOOR = np.radians(2.5)
#: The ankle axis's σ is also the spread of the axes refitted to block-bootstrap resamples of the trochlea's points
#: (blocks of ANKLE_BOOTSTRAP_BLOCK (m) in the height map, ANKLE_BOOTSTRAP_RESAMPLES of them, seeded): a surface
#: segmented from thick slices errs in patches (the slices' terraces), and the cylinder's axis follows them by
#: degrees where the fit's own σ says a fraction of one.  On the ICL talus's mesh the spread is 2.5°; on the
#: segmented phantoms' faces between slices 2.5–3.5° (errors 1.0–4.4°); on all their points, in-plane edges too
#: (a surface without normals, from other software), 3–29° against 0.7–7.8° of error.
ANKLE_BOOTSTRAP_BLOCK = 0.004
ANKLE_BOOTSTRAP_RESAMPLES = 16
#: Farthest a tibial plafond's cylinder centre may lie from the tibia's axis (m): the talar dome sits under the
#: distal tibia, its centre within a few millimetres of the shaft's axis.
PLAFOND_OFF_AXIS = 0.012
#: Radius (m) within which the points round a surface point count its share of the surface (the area weights of
#: :func:`_tip`): 1.5 slice spacings of a 4 mm scan, so every ball reaches the neighbouring slices and
#: the count does not flicker with the slice phase (at 4 mm it did: PSIS up to 3.5 mm off, at 6–8 mm 1.7–2.3 mm).
AREA_RADIUS = 0.006
#: A joint's facets: each bone's surface within JOINT_BAND (m) of the narrowest gap between the two, within
#: FACET_REACH of the first estimate.  The band is wider than a segmentation's erosion of the facets (1–2 mm), so
#: both bones' facets keep their extent (at 2–4 mm the calcaneocuboid centre was 2.0–2.8 mm off, at 5–8 mm
#: 1.4–1.9 mm, phantom seeds 0–14).
JOINT_BAND, FACET_REACH = 0.006, 0.03
#: A femoral-head fit's stated σ counts as supported when its centres on complementary halves of the head's cap
#: lie within HEAD_HALVES_AGREE × √(σ₁² + σ₂²) of each other (:func:`_head_halves_disagreement`).  The σ are 3-D
#: RMS errors, so an adequate model's ratio is χ₃/√3: above 2 with probability 0.7 % per split.  Each half is fitted
#: on at most HEAD_HALF_POINTS points (the superquadric's cost).
HEAD_HALVES_AGREE, HEAD_HALF_POINTS = 2.0, 600
#: A foot contact circle's outline (:func:`_contact_circle`): the surface within CONTACT_ACROSS (m) of the contact
#: point across the foot and CONTACT_ALONG along it, its lowest point per CONTACT_BIN along the foot.
CONTACT_ACROSS, CONTACT_ALONG, CONTACT_BIN = 0.004, 0.015, 0.001
#: Radii (m) a contact circle may have (on the phantom's ICL bones: the first metatarsal head 10–12 mm, the
#: calcaneal tuberosity 14–16 mm); a flatter outline has no circle.
CONTACT_RADII = (0.003, 0.05)
#: The fewest points of a bone's surface (or part of it) a landmark is fitted to
MIN_SURFACE_POINTS = 200
#: The contacts' local low points (:func:`_most_medial_low_point`): lowest within LOW_POINT_SEPARATION (m) across
#: the floor, within HEEL_BAND of the heel's lowest point or HEAD_BAND of the fore foot's (chosen on phantoms 0–15
#: from 6–10 mm, heel 4–8 mm, heads 4–12 mm)
LOW_POINT_SEPARATION, HEEL_BAND, HEAD_BAND = 0.010, 0.004, 0.008
_LETTERS = {"A": (0, 1.0), "P": (0, -1.0), "L": (1, 1.0), "R": (1, -1.0), "S": (2, 1.0), "I": (2, -1.0)}


def orientation_matrix(code: str) -> np.ndarray:
    """Matrix ``M`` with ``patient = M @ source`` for a three-letter orientation code (e.g. ``"RAS"``)."""
    code = code.upper()
    if len(code) != 3 or any(c not in _LETTERS for c in code) or len({_LETTERS[c][0] for c in code}) != 3:
        raise MobileBodyError(f"orientation {code!r}: expected three letters, one of R/L, A/P, S/I each (e.g. RAS)")
    M = np.zeros((3, 3))
    for source_axis, letter in enumerate(code):
        patient_axis, sign = _LETTERS[letter]
        M[patient_axis, source_axis] = sign
    return M


@dataclass(frozen=True)
class Landmark:
    """A point (``kind="point"``, m), a direction (``"axis"``, unit vector, with ``point`` on it) or a length (m)."""

    kind: str
    value: np.ndarray
    uncertainty: float                 # m for points and lengths, rad for axes
    rms: float = float("nan")          # residual RMS of the fit it comes from, m
    point: np.ndarray | None = None    # a point on the axis (axes only)
    method: str = ""

    def transformed(self, M: np.ndarray) -> "Landmark":
        value = self.value if self.kind == "length" else M @ self.value
        point = None if self.point is None else M @ self.point
        return Landmark(self.kind, value, self.uncertainty, self.rms, point, self.method)


@dataclass
class BoneLandmarks:
    """Landmarks of one bone (source frame) and the bone frame of §4.2–4.4 (rotation columns, origin)."""

    bone: str
    landmarks: dict = field(default_factory=dict)
    frame: np.ndarray | None = None     # (3, 3) columns x, y, z in the source frame
    origin: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def _select_sphere(points: np.ndarray, guess: np.ndarray, radius_range=(0.015, 0.035), reach: float = 0.035,
                   iterations: int = 6):
    """Sphere fitted to the points near ``guess``, re-selecting the points within 5 mm of the current sphere."""
    near = points[np.linalg.norm(points - guess, axis=1) < reach]
    if len(near) < 20:
        raise MobileBodyError(f"fewer than 20 surface points within {reach * 1000:.0f} mm of the expected joint "
                              f"centre {np.round(guess * 1000, 1)} mm")
    fit = fit_sphere(near)
    for _ in range(iterations):
        distance = np.linalg.norm(points - fit.centre, axis=1)
        shell = points[np.abs(distance - fit.radius) < max(0.005, 3 * fit.rms)]
        shell = shell[np.linalg.norm(shell - guess, axis=1) < reach + 0.01]
        if len(shell) < 20:
            break
        new = fit_sphere(shell)
        if not radius_range[0] < new.radius < radius_range[1]:
            break
        moved = np.linalg.norm(new.centre - fit.centre)
        fit = new
        if moved < 1e-5:
            break
    if not radius_range[0] < fit.radius < radius_range[1]:
        raise MobileBodyError(f"joint sphere radius {fit.radius * 1000:.1f} mm outside "
                              f"{radius_range[0] * 1000:.0f}–{radius_range[1] * 1000:.0f} mm")
    return fit


def _point(value, uncertainty, rms=float("nan"), method=""):
    return Landmark("point", np.asarray(value, dtype=float), float(uncertainty), float(rms), None, method)


def _axis(direction, point, uncertainty, rms=float("nan"), method=""):
    return Landmark("axis", unit(np.asarray(direction, dtype=float)), float(uncertainty), float(rms),
                    np.asarray(point, dtype=float), method)


def _finish(bone: str, landmarks: dict, M: np.ndarray, frame=None, origin=None, extra=None) -> BoneLandmarks:
    """Landmarks from patient axes back to the source frame (``M`` maps source → patient)."""
    back = M.T
    return BoneLandmarks(bone, {k: v.transformed(back) for k, v in landmarks.items()},
                         None if frame is None else back @ frame, None if origin is None else back @ origin,
                         extra or {})


# ------------------------------------------------------------------------------------------------ femur §4.2
def femur_landmarks(points: np.ndarray, side: str = "R", orientation: str = "RAS") -> BoneLandmarks:
    """Femur (§4.2, Fig. 15): head centre (a sphere's or a superquadric's, whichever the head's halves support:
    :func:`_femoral_head`, the choice in ``extra["head_fit"]``), femur axis, tip of the greater trochanter, knee
    axis (cylinder through the posterior condyles), condyle centre point, condyle ellipse, neck and shaft diameters.

    Femur frame: origin at the head centre, ``z_f`` parallel to the knee axis (pointing laterally), ``x_f``
    normal to the plane through the knee axis and the head centre (anterior), ``y_f = z_f × x_f``.
    """
    M = orientation_matrix(orientation)
    p = _clean(points, "femur") @ M.T
    lateral = np.array([0.0, 1.0 if side == "L" else -1.0, 0.0])
    z = p[:, 2]
    top, bottom = z.max(), z.min()
    length = top - bottom
    if length < 0.2:
        raise MobileBodyError(f"femur surface spans only {length * 1000:.0f} mm vertically: not a whole femur "
                              f"(or wrong orientation {orientation!r})")
    # head: the most proximal medial region; start where the medial proximal quarter's highest points are
    proximal = p[z > top - 0.25 * length]
    medial_side = proximal @ -lateral
    head_region = proximal[medial_side > np.percentile(medial_side, 60)]
    guess = head_region[np.argmax(head_region[:, 2])] - np.array([0.0, 0.0, 0.02])
    head = _select_sphere(p, guess)
    landmarks, head_fit = _femoral_head(p, head)
    centre = landmarks["femoral_head_centre"].value
    # shaft axis between 25 % and 75 % of the length, pointing proximally
    shaft = shaft_axis(p, np.array([0.0, 0.0, 1.0]), 0.3, 0.75)
    axis_dir = shaft.direction * np.sign(shaft.direction[2])
    landmarks["femur_axis"] = _axis(axis_dir, shaft.point, shaft.direction_std, shaft.rms, "cross-section centres")
    landmarks["shaft_min_diameter"] = Landmark("length", np.array(2 * shaft.min_radius), 0.001)
    # knee axis (the paper's item 5): a sphere fitted to each posterior condyle seeds a cylinder through both
    knee_axis, knee_centre, cylinder, condyles = _condyle_axis(p, lateral, bottom, length)
    on_axis = (condyles[cylinder.inliers] - knee_centre) @ knee_axis
    lo, hi = np.percentile(on_axis, [1, 99])
    n_in = int(cylinder.inliers.sum())
    axis_sd = max(cylinder.rms / max(0.5 * (hi - lo), 1e-3) / np.sqrt(max(n_in / 4, 1)), AXIS_SD_FLOOR)
    landmarks["knee_axis"] = _axis(knee_axis, knee_centre, axis_sd, cylinder.rms, "robust cylinder (posterior "
                                   "condyles)")
    landmarks["condyle_centre"] = _point(knee_centre, cylinder.rms / np.sqrt(max(n_in / 8, 1)) + SURFACE_SD,
                                         cylinder.rms, "centre between the condyles on the knee axis")
    landmarks["condyle_radius"] = Landmark("length", np.array(cylinder.radius), cylinder.rms)
    distal = p[z < bottom + 0.12 * length]
    across = (distal - knee_centre) @ knee_axis
    lo, hi = (float(v) for v in np.percentile(across, [0.5, 99.5]))
    landmarks["condyle_width"] = Landmark("length", np.array(hi - lo), 0.001)
    # condyle ellipse (§4.2 item 6): the lateral condyle's outline in the sagittal plane
    try:
        outline = distal[np.abs((distal - knee_centre) @ knee_axis - 0.25 * (hi - lo)) < 0.004]
        ellipse = fit_ellipse_3d(outline, normal=knee_axis)
        landmarks["condyle_ellipse_a"] = Landmark("length", np.array(ellipse.semi_axes[0]), ellipse.rms)
        landmarks["condyle_ellipse_b"] = Landmark("length", np.array(ellipse.semi_axes[1]), ellipse.rms)
    except MobileBodyError:
        pass
    # greater trochanter tip: the highest point lateral of the shaft axis
    offset = (p - shaft.point) @ lateral
    trochanter = p[offset > 0.02]
    if len(trochanter):
        tip = trochanter[np.argmax(trochanter[:, 2])]
        landmarks["trochanter_tip"] = _point(tip, 0.002, method="most proximal point lateral of the shaft")
    # femoral neck: the narrowest cross-section between the head and the shaft axis, of the surface within two
    # head radii of the line from the head centre to the shaft axis (the slices across that line must not reach
    # the shaft and the trochanters beyond the neck)
    on_shaft = shaft.point + axis_dir * ((head.centre - shaft.point) @ axis_dir)
    neck_axis = unit(head.centre - on_shaft)
    along = (p - head.centre) @ -neck_axis
    across = np.linalg.norm((p - head.centre) + np.outer(along, neck_axis), axis=1)
    reach = float(np.linalg.norm(head.centre - on_shaft))
    near = (along > 0.005) & (along < reach) & (across < 2.0 * head.radius)
    try:
        neck = shaft_axis(p[near], neck_axis, 0.0, 0.6, slice_width=0.003)
        landmarks["neck_min_diameter"] = Landmark("length", np.array(2 * neck.min_radius), 0.001)
    except MobileBodyError:
        pass
    head_scatter = landmarks["femoral_head_centre"].uncertainty - SURFACE_SD          # the chosen fit's own σ
    landmarks["femur_length"] = Landmark("length", np.array(np.linalg.norm(centre - knee_centre)),
                                         float(np.hypot(head_scatter, landmarks["condyle_centre"].uncertainty)))
    frame, origin = _femur_frame(centre, knee_centre, knee_axis)
    return _finish("femur", landmarks, M, frame, origin, {"head_fit": head_fit})


def _femoral_head(p: np.ndarray, head) -> tuple[dict, dict]:
    """The femoral head's landmarks (patient axes) from the robust sphere ``head`` and a superquadric on its cap
    (the surface within 4 mm outside the sphere): both centres (``femoral_head_centre_sphere``,
    ``femoral_head_centre_superquadric``), the radius, and ``femoral_head_centre``, the centre of the fit whose
    stated uncertainty the cap's halves support (:func:`_head_halves_disagreement`: its halves' centres agree
    within ``HEAD_HALVES_AGREE`` σ).  Of two supported fits the one with the smaller supported σ, the stated σ
    scaled by the halves' disagreement where that exceeds 1σ, is taken; of none, the sphere (fewer parameters).
    Returns the landmarks and the record of the choice (``extra["head_fit"]``, σ in m).

    The fits' own scatter cannot judge them: on a cap of a hemisphere or so the superquadric trades its exponents
    and the semi-axis along the opening against the centre, so that its σ (and a random-subset one) is as small
    as the sphere's while its centre errs twice as far.  Fits to complementary halves of the cap see the shape
    the whole cap averages over: where a model is adequate, the halves' centres agree within their σ.  Both fits'
    stated σ are mostly ``SURFACE_SD`` and differ by hundredths of a millimetre, so the halves' disagreement
    also weighs the choice between two supported fits."""
    sd = float(np.linalg.norm(head.centre_std)) + SURFACE_SD
    fits = {"sphere": _point(head.centre, sd, head.rms, "robust sphere")}
    cap = p[np.linalg.norm(p - head.centre, axis=1) < head.radius + 0.004]
    try:
        sq = fit_superquadric(cap)
        fits["superquadric"] = _point(sq.centre, np.linalg.norm(sq.centre_std) + SURFACE_SD, sq.rms, "superquadric")
    except MobileBodyError:
        pass
    disagreement = _head_halves_disagreement(cap, head.centre, tuple(fits))
    supported_sd = {m: fits[m].uncertainty * max(1.0, disagreement[m]) for m in fits}
    supported = [m for m in fits if disagreement[m] <= HEAD_HALVES_AGREE]
    chosen = min(supported, key=supported_sd.get) if supported else "sphere"
    figures = "; ".join(f"{m} {disagreement[m]:.1f}σ" for m in fits if m != chosen)
    rule = (f"halves agree to {disagreement[chosen]:.1f}σ" if chosen in supported
            else f"no fit's halves agree within {HEAD_HALVES_AGREE:.0f}σ: {disagreement[chosen]:.1f}σ")
    best = fits[chosen]
    landmarks = {"femoral_head_centre": replace(best, method=f"{chosen} ({rule}{'; ' if figures else ''}{figures})"),
                 "femoral_head_radius": Landmark("length", np.array(head.radius), head.radius_std + SURFACE_SD,
                                                 head.rms)}
    landmarks.update({f"femoral_head_centre_{m}": fit for m, fit in fits.items()})
    record = {"chosen": chosen, "threshold_sigma": HEAD_HALVES_AGREE}
    for m in ("sphere", "superquadric"):
        record[f"{m}_disagreement_sigma"] = float(disagreement.get(m, np.nan))
        record[f"{m}_supported_sd"] = float(supported_sd.get(m, np.nan))
    return landmarks, record


def _head_halves_disagreement(cap: np.ndarray, centre: np.ndarray, models) -> dict[str, float]:
    """How far each model's centres fitted to complementary halves of the femoral-head ``cap`` (patient axes)
    disagree, in their stated σ: the largest, over three splits, of d / √(σ₁² + σ₂²) (σ as the whole cap's fit
    states it: the fit's own scatter plus ``SURFACE_SD``); ``inf`` where a half has no fit.

    The splits halve the cap at the median along its opening axis (from ``centre`` to the cap's centroid: the
    pole against the rim, where the superquadric's exponents trade against its centre) and by the two planes
    through ``centre`` that contain the opening axis, one normal to the anterior direction made perpendicular to
    it, the other normal to both (anterior/posterior, and roughly proximal/distal halves).  Each half is thinned
    evenly to at most ``HEAD_HALF_POINTS`` points."""
    opening = unit(cap.mean(axis=0) - centre)
    helper = np.array([1.0, 0.0, 0.0]) if abs(opening[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    across = unit(helper - (helper @ opening) * opening)
    relative = cap - centre
    height = relative @ opening
    splits = (height < np.median(height), relative @ across < 0, relative @ np.cross(opening, across) < 0)
    worst = dict.fromkeys(models, 0.0)
    for half in splits:
        parts = [cap[half], cap[~half]]
        parts = [q[::max(1, -(-len(q) // HEAD_HALF_POINTS))] for q in parts]
        for model in models:
            try:
                centres = [_head_fit_centre(q, model) for q in parts]
            except MobileBodyError:
                worst[model] = np.inf
                continue
            (c1, s1), (c2, s2) = centres
            worst[model] = max(worst[model], float(np.linalg.norm(c1 - c2) / np.hypot(s1, s2)))
    return worst


def _head_fit_centre(points: np.ndarray, model: str) -> tuple[np.ndarray, float]:
    """Centre and stated σ (m) of the ``model`` (``"sphere"`` or ``"superquadric"``) fitted to ``points``."""
    if len(points) < 20:
        raise MobileBodyError(f"{len(points)} points on a half of the femoral head")
    fit = fit_sphere(points) if model == "sphere" else fit_superquadric(points)
    return fit.centre, float(np.linalg.norm(fit.centre_std)) + SURFACE_SD


def _condyle_axis(p: np.ndarray, lateral: np.ndarray, bottom: float, length: float):
    """Knee flexion axis of the femur (patient axes): the posterior condyles are the part of the distal femur
    behind and below its distal centre, split at the notch into a medial and a lateral one; a robust sphere
    through each gives a first axis (centre to centre), and a robust cylinder through both posterior condyles,
    started from it, the final axis and radius.  The axis centre is the middle of the condyles along it."""
    distal = p[p[:, 2] < bottom + 0.08 * length]
    centre0 = np.median(distal, axis=0)
    spheres = []
    across = (distal - centre0) @ lateral
    for half in (across < 0, across >= 0):
        q = distal[half]
        condyle = q[(q[:, 0] < np.median(q[:, 0])) & (q[:, 2] < np.percentile(q[:, 2], 70))]
        spheres.append(fit_sphere(condyle))
    axis0 = unit(spheres[1].centre - spheres[0].centre)
    mid0 = 0.5 * (spheres[0].centre + spheres[1].centre)
    radius0 = 0.5 * (spheres[0].radius + spheres[1].radius)
    # the articular arc about the first axis, from 45° above posterior round to 30° in front of distal (the
    # surface the tibia rolls on in gait, as STAPLE's condyle cylinder), within 10 mm of the first radius
    rel = distal - mid0
    radial = rel - np.outer(rel @ axis0, axis0)
    distance = np.linalg.norm(radial, axis=1)
    along = rel @ axis0
    notch = np.abs(along) < 0.1 * np.ptp(along)
    angle = np.degrees(np.arctan2(radial[:, 2], radial[:, 0]))          # 180° posterior, −90° distal
    arc = (angle > 135.0) | (angle < -60.0)
    posterior = arc & (np.abs(distance - radius0) < 0.010) & ~notch
    condyles = distal[posterior]
    cylinder = fit_cylinder(condyles, axis_guess=axis0)
    axis = cylinder.axis * np.sign(cylinder.axis @ lateral)
    on_axis = (condyles[cylinder.inliers] - cylinder.point) @ axis
    lo, hi = np.percentile(on_axis, [1, 99])
    return axis, cylinder.point + 0.5 * (lo + hi) * axis, cylinder, condyles


def _femur_frame(head_centre, knee_point, knee_axis):
    z_f = unit(knee_axis)
    x_f = unit(np.cross(z_f, head_centre - knee_point))            # normal to the plane (knee axis, head)
    if x_f[0] < 0:
        x_f = -x_f
    return np.column_stack([x_f, np.cross(z_f, x_f), z_f]), np.asarray(head_centre)


def _clean(points, bone) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise MobileBodyError(f"{bone} surface: expected (N, 3) points, got shape {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < MIN_SURFACE_POINTS:
        raise MobileBodyError(f"{bone} surface: only {len(points)} points (need at least {MIN_SURFACE_POINTS})")
    return points


# ----------------------------------------------------------------------------------------------- pelvis §4.1
def spine_landmarks(points: np.ndarray, orientation: str = "RAS") -> dict[str, np.ndarray]:
    """ASIS and PSIS of a pelvis surface (source frame, m) by the definition of :func:`pelvis_landmarks`."""
    M = orientation_matrix(orientation)
    return {k: M.T @ v for k, v in _spines(_clean(points, "pelvis") @ M.T).items()}


def _spines(p: np.ndarray) -> dict[str, np.ndarray]:
    """The spines in patient axes (see :func:`pelvis_landmarks`)."""
    # the mid-sagittal plane half-way between the lateral extremes (the iliac crests): the median of the points
    # is one of the sampling (a segmentation's lies 0.2–5 mm from a mesh's) and its plane 0–7 mm off the middle,
    # enough to move the 40 mm cut through a PSIS 42–60 mm out
    midline = 0.5 * (p[:, 1].max() + p[:, 1].min())
    # the extremes are taken in the source axes: the fixed point "extremes of the frame they span" does not
    # settle on real pelves (it tilts until the posterior extreme is the top of the crest)
    marks = {}
    for side, sign in (("L", 1.0), ("R", -1.0)):
        half = p[sign * (p[:, 1] - midline) > 0.04]
        if len(half) < 50:
            raise MobileBodyError("pelvis surface: a hemipelvis is missing (no points 40 mm from the midline)")
        # the iliac half above the middle of the hemipelvis's height: excludes the pubis (in a tilted pelvis it
        # can reach further forward than the ASIS) and the ischial tuberosity.  The middle of its extent, not the
        # median of its points: that one moves with the sampling (7–60 mm below the spines on the phantom, a
        # segmentation's up to 10 mm off a mesh's), and where it came within the tip's reach it cut the border
        # the soft tip spreads along (an ASIS 2.4 mm off)
        low, high = half[:, 2].min(), half[:, 2].max()
        upper = half[half[:, 2] > 0.5 * (low + high)]
        # the spines are corners of the ilium (anterior/posterior border meets the crest): the extremes in a
        # direction tilted 25° upward, unlike the pure fore/aft extremes, do not slide along a flat border;
        # each is a soft-weighted mean of the points near the extreme (:func:`_tip`)
        marks[side + "ASIS"] = _tip(upper, np.array([1.0, 0.0, _CORNER]))
        marks[side + "PSIS"] = _tip(upper, np.array([-1.0, 0.0, _CORNER]))
    return marks


def pelvis_landmarks(points: np.ndarray, orientation: str = "RAS", hip_guess: dict | None = None,
                     head_radius: dict | None = None) -> BoneLandmarks:
    """Pelvis (§4.1, Fig. 14): both hip joint centres (spheres fitted to the acetabula), ASIS and PSIS.

    ASIS and PSIS: the extreme points forward and backward, tilted 25° upward (the spines are the corners where the
    anterior and posterior borders of the ilium meet the crest), of the upper half of each hemipelvis (at least
    40 mm from the mid-sagittal plane half-way between the lateral extremes, which excludes the sacrum; above the
    middle of its height, which excludes the pubis and the ischium), each a soft-weighted tip (:func:`_tip`, 2 mm,
    area-weighted), in the source axes: a pelvis lying tilted by θ in the scanner moves them along the crest
    and the anterior border (about 1 mm per degree).  ``hip_guess`` (side → point, source frame, e.g. femoral-head centres) seeds the acetabulum
    search; otherwise Harrington's regression from the bony ASIS/PSIS does.
    """
    M = orientation_matrix(orientation)
    p = _clean(points, "pelvis") @ M.T
    world = _spines(p)
    R, origin = _pelvis_axes(world)
    # localisation on the phantom (seeds 0–14, mean / max): ASIS 0.6 / 1.3 mm, PSIS (a broad, flat prominence)
    # 1.1 / 1.9 mm
    landmarks = {k: _point(v, 0.002 if "ASIS" in k else 0.003, method="corner tip of the ilium (source axes)")
                 for k, v in world.items()}
    width = np.linalg.norm(world["LASIS"] - world["RASIS"])
    depth = np.linalg.norm(0.5 * (world["LASIS"] + world["RASIS"]) - 0.5 * (world["LPSIS"] + world["RPSIS"]))
    guesses = {}
    for side, sign in (("L", 1.0), ("R", -1.0)):
        if hip_guess and side in hip_guess:
            guesses[side] = M @ np.asarray(hip_guess[side], dtype=float)
    def mirrored(point):
        return origin + R @ ((R.T @ (point - origin)) * np.array([1.0, -1.0, 1.0]))

    found = {}
    for side in ("L", "R"):
        radius = None if not head_radius else head_radius.get(side)
        if side in guesses:          # a given guess (the femoral head) is close
            found[side] = _acetabulum(p, guesses[side], radius)
            continue
        # searched round the other side's centre mirrored in the mid-sagittal plane and round Harrington et
        # al.'s (2007) regression from pelvic width and depth (mm): either may be 30 mm off, so each seeds a
        # search 36 mm round it
        sign = 1.0 if side == "L" else -1.0
        seeds = [origin + R @ (np.array([-0.24 * depth * 1000 - 9.9, sign * (0.33 * width * 1000 + 7.3),
                                         -0.30 * width * 1000 - 10.9]) / 1000.0)]
        other = "R" if side == "L" else "L"
        if other in guesses:
            seeds.insert(0, mirrored(guesses[other]))
        fits = []
        for seed in seeds:
            try:
                fits.append(_acetabulum(p, seed, radius, 0.036))
            except MobileBodyError:
                continue
        if not fits:
            raise MobileBodyError(f"no acetabular sphere found on the {side} side (searched round "
                                  + " and ".join(str(np.round(q * 1000, 1)) for q in seeds) + " mm)")
        found[side] = max(fits, key=lambda f: _support(p, f))
    # without femoral heads, a regression seed 30–40 mm off can miss its cup and settle on a wall (a pelvis-only
    # phantom at 2 × 2 × 2 mm: 28 mm off on 1 of 5 subjects): the other side's cup, mirrored, seeds a second search
    # and the sphere the more points lie on wins (a cup ~600, a wall ~300–450 within 1.5 mm)
    for side, other in (("L", "R"), ("R", "L")):
        if side in guesses or other in guesses:      # the other side's head, mirrored, was a seed already
            continue
        try:
            again = _acetabulum(p, mirrored(found[other].centre), None if not head_radius else head_radius.get(side),
                                0.036)
        except MobileBodyError:
            continue
        if _support(p, again) > _support(p, found[side]):
            found[side] = again
    for side, fit in found.items():
        landmarks[side + "HJC"] = _point(fit.centre, np.linalg.norm(fit.centre_std) + SURFACE_SD, fit.rms,
                                         "robust sphere (acetabulum)")
    return _finish("pelvis", landmarks, M, R, origin, {"asis_width": float(width), "pelvis_depth": float(depth)})


def _tip(points: np.ndarray, direction: np.ndarray, scale: float = 0.002) -> np.ndarray:
    """A bony prominence's tip: the mean of the points weighted by ``exp((h − h_max)/scale)``, ``h`` their height
    along ``direction``, and by the surface area each point stands for (:func:`_area_weights`).  A single extreme
    point jitters with the surface sampling by a voxel or more; soft weights move continuously with the surface.

    Without the area weights the mean is one of the sampling, not of the surface: a segmentation samples contours
    every slice (4 mm) and pixel (2 mm) and the faces between slices on the pixel grid, so within a few
    millimetres of a tip 2–5 points carried the weight, against some 300 of a mesh's area samples; a flat
    prominence's tip then jumped between slices (PSIS up to 5.5 mm off on the phantom, seeds 0–9) and leaned
    towards wherever points are dense.  Points more than twelve scales below the maximum carry no weight."""
    height = points @ unit(direction)
    top = height > height.max() - 12.0 * scale
    weight = np.exp((height[top] - height.max()) / scale) * _area_weights(points, top)
    return (weight[:, None] * points[top]).sum(axis=0) / weight.sum()


def _area_weights(points: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """The surface area the ``chosen`` points (a boolean mask) stand for, up to a factor: one over the number of
    ``points`` within ``AREA_RADIUS`` (see :func:`_tip`)."""
    return 1.0 / cKDTree(points).query_ball_point(points[chosen], AREA_RADIUS, return_length=True)


def _area_quantiles(values: np.ndarray, weights: np.ndarray, fractions) -> np.ndarray:
    """The ``fractions`` quantiles of ``values`` over the surface area the points stand for (``weights``,
    :func:`_area_weights`): the smallest value below which that fraction of the area lies."""
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    index = np.searchsorted(cumulative, np.asarray(fractions) * cumulative[-1])
    return values[order][np.minimum(index, len(values) - 1)]


def _area_mean(points: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """The area-weighted centroid of the ``chosen`` part of a surface."""
    weight = _area_weights(points, chosen)
    return (weight[:, None] * points[chosen]).sum(axis=0) / weight.sum()


def _support(points: np.ndarray, fit) -> int:
    """Number of points within 1.5 mm of a fitted sphere."""
    return int(np.sum(np.abs(np.linalg.norm(points - fit.centre, axis=1) - fit.radius) < 0.0015))


def _cup_radii(head_radius: float | None) -> np.ndarray:
    """Candidate acetabular sphere radii: 18–36 mm, or with the femoral head's radius 1–8 mm beyond it (the joint
    space and the cartilage)."""
    return np.arange(0.018, 0.0365, 0.002) if head_radius is None else head_radius + np.arange(0.001, 0.0085, 0.0015)


def _cup_candidates(points: np.ndarray, guess: np.ndarray, head_radius: float | None, reach: float,
                    step: float = 0.004, keep: int = 4) -> np.ndarray:
    """Centres within ``reach`` of ``guess`` (a grid ``step`` apart) whose sphere shells (±1.5 mm, the radii of
    :func:`_cup_radii`) hold the most surface points per unit shell area: a cup is a large part of a sphere and wins
    over walls, which cross a shell in a thin ring.  Returns the ``keep`` best centres at least 10 mm apart."""
    from scipy.spatial import cKDTree

    radii = _cup_radii(head_radius)
    near = points[np.linalg.norm(points - guess, axis=1) < reach + radii.max() + 0.005]
    if len(near) < 30:
        return np.zeros((0, 3))
    axis = np.arange(-reach, reach + 1e-9, step)
    centres = guess + np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    tree = cKDTree(near)
    # neighbouring shells share edges (radii 1.5 mm apart with the head's radius): each ball is counted once
    edges = np.unique(np.round(np.concatenate([radii - 0.0015, radii + 0.0015]), 9))
    inside = np.stack([tree.query_ball_point(centres, edge, return_length=True) for edge in edges])
    score = np.zeros(len(centres))
    for radius in radii:
        outer, inner = np.searchsorted(edges, np.round([radius + 0.0015, radius - 0.0015], 9))
        score = np.maximum(score, (inside[outer] - inside[inner]) / radius ** 2)
    chosen: list[np.ndarray] = []
    for index in np.argsort(-score):
        if score[index] <= 0 or len(chosen) == keep:
            break
        if all(np.linalg.norm(centres[index] - c) >= 0.01 for c in chosen):
            chosen.append(centres[index])
    return np.array(chosen).reshape(-1, 3)


def _acetabulum(points: np.ndarray, guess: np.ndarray, head_radius: float | None = None, search: float = 0.0):
    """Sphere of the acetabular cup near ``guess``.

    Candidate shells of radius 18–36 mm (or, with the femoral head's radius, 1–8 mm beyond it: the joint space)
    are cut from the points around ``guess`` and refitted; each candidate is scored by the points within 1.5 mm of
    its sphere — the cup, a large part of a sphere, wins over the flatter walls around it.  With ``search`` (m),
    the guess may be that far off (a regression or a mirrored hip centre): the fit starts from the best shells of
    a grid search (:func:`_cup_candidates`) round it.
    """
    if search > 0:
        # a 3 × 3 × 3 grid of local fits 12 mm apart missed a cup 32 mm from its mirrored seed and settled 37 mm
        # off on a wall: the global shell count finds the cup wherever it lies within reach
        fits = []
        for start in np.vstack([_cup_candidates(points, guess, head_radius, search), guess[None]]):
            try:
                fits.append(_acetabulum(points, start, head_radius))
            except MobileBodyError:
                continue
        if not fits:
            raise MobileBodyError(f"no acetabular sphere found near {np.round(guess * 1000, 1)} mm")
        return max(fits, key=lambda f: _support(points, f))
    radii = _cup_radii(head_radius)
    distance0 = np.linalg.norm(points - guess, axis=1)
    best = None
    for radius in radii:
        shell = points[np.abs(distance0 - radius) < 0.003]
        if len(shell) < 30:
            continue
        try:
            fit = fit_sphere(shell)
            # the ±3 mm band settles on the cup; two last passes at ±2 mm drop the rim and fossa points it
            # still holds (phantom hip centres: max error 1.7 → 1.4 mm)
            for band in (0.003,) * 4 + (0.002,) * 2:
                d = np.linalg.norm(points - fit.centre, axis=1)
                shell = points[(np.abs(d - fit.radius) < band) & (distance0 < radius + 0.012)]
                if len(shell) < 30:
                    break
                fit = fit_sphere(shell)
        except MobileBodyError:
            continue
        if not 0.015 < fit.radius < 0.04 or np.linalg.norm(fit.centre - guess) > 0.02:
            continue
        support = _support(points, fit)
        if best is None or support > best[0]:
            best = (support, fit)
    if best is None:
        raise MobileBodyError(f"no acetabular sphere found within 20 mm of {np.round(guess * 1000, 1)} mm")
    return best[1]


def _pelvis_axes(marks: dict) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis frame of the bony spines by Plug-in-Gait's definition (origin mid-ASIS, y to LASIS, x anterior)."""
    return pelvis_frame(marks["LASIS"], marks["RASIS"], 0.5 * (marks["LPSIS"] + marks["RPSIS"]))


# ------------------------------------------------------------------------------------------------ tibia §4.3
def tibia_landmarks(points: np.ndarray, side: str = "R", orientation: str = "RAS",
                    talus: np.ndarray | None = None, foot: BoneLandmarks | None = None) -> BoneLandmarks:
    """Shank (§4.3, Fig. 16): tibia axis, knee axis (through the centres of the medial and lateral plateaus),
    upper ankle joint cylinder (axis, radius, centre: fitted to the talar trochlea when ``talus`` is given, else
    to the distal tibial articular surface, kept only if it lies under the tibia's axis; otherwise the ankle is
    left out with a note in ``extra["notes"]``; with ``foot``, the landmarks :func:`foot_landmarks` found on
    that talus, their cylinder is taken instead of fitted again).  Frame origin: the point of the knee axis nearest
    the tibia axis; z along the tibia axis (proximal), y along the knee axis made normal to it."""
    M = orientation_matrix(orientation)
    p = _clean(points, "tibia") @ M.T
    lateral = np.array([0.0, 1.0 if side == "L" else -1.0, 0.0])
    z = p[:, 2]
    top = z.max()
    if top - z.min() < 0.2:
        raise MobileBodyError(f"tibia surface spans only {(top - z.min()) * 1000:.0f} mm vertically: not a whole "
                              f"tibia (or wrong orientation {orientation!r})")
    shaft = shaft_axis(p, np.array([0.0, 0.0, 1.0]), 0.25, 0.8)
    axis_dir = shaft.direction * np.sign(shaft.direction[2])
    landmarks = {"tibia_axis": _axis(axis_dir, shaft.point, shaft.direction_std, shaft.rms,
                                     "cross-section centres")}
    plateau = p[z > top - 0.02]
    across = (plateau - shaft.point) @ lateral
    medial, lateral_part = plateau[across < np.median(across)], plateau[across >= np.median(across)]
    c_med, c_lat = medial.mean(axis=0), lateral_part.mean(axis=0)
    knee_axis = unit(c_lat - c_med)
    landmarks["knee_axis"] = _axis(knee_axis, 0.5 * (c_med + c_lat), 0.05, method="plateau compartment centres")
    notes = []
    if foot is not None:
        landmarks.update({k: foot.landmarks[k].transformed(M) for k in ("ankle_axis", "ankle_centre", "ankle_radius")})
    elif talus is not None:
        landmarks.update(ankle_cylinder(talus @ M.T, lateral, from_talus=True))
    else:
        # the plafond is a shallow arc (a few mm deep over its 25–30 mm): a cylinder fitted to it is ill-posed, so
        # it is kept only where it sits as the joint does, under the tibia's axis; on the ICL tibia and the
        # phantom's it does not (22–28 mm off the axis, 35–70 mm from the ankle centre) or finds no cylinder
        try:
            ankle = ankle_cylinder(p, lateral, from_talus=False)
            offset = ankle["ankle_centre"].value - shaft.point
            off_axis = float(np.linalg.norm(offset - (offset @ axis_dir) * axis_dir))
            if off_axis > PLAFOND_OFF_AXIS:
                raise MobileBodyError(f"the plafond's cylinder lies {off_axis * 1000:.0f} mm off the tibia's axis")
            landmarks.update(ankle)
        except MobileBodyError as error:
            notes.append(f"no ankle cylinder from the tibia alone ({error}); the talus gives it")
    origin_t = _closest_point_on_line(shaft.point, axis_dir, 0.5 * (c_med + c_lat), knee_axis)
    y = knee_axis - (knee_axis @ axis_dir) * axis_dir
    y = unit(y * (1.0 if side == "L" else -1.0))                   # Plug-in-Gait Y points left
    frame = np.column_stack([np.cross(y, axis_dir), y, axis_dir])
    if "ankle_centre" in landmarks:
        landmarks["tibia_length"] = Landmark("length", np.array(
            np.linalg.norm(origin_t - landmarks["ankle_centre"].value)), landmarks["ankle_centre"].uncertainty)
    return _finish("tibia", landmarks, M, frame, origin_t, {"notes": notes} if notes else None)


def ankle_cylinder(points: np.ndarray, lateral: np.ndarray, from_talus: bool = True,
                   trochlea: np.ndarray | None = None) -> dict:
    """Upper ankle joint cylinder (patient axes).

    On the talus: the trochlea is the top of the bone, so its surface is taken as a height map (the highest point
    in each 2 × 2 mm column) within 10 mm of the summit; cylinders are fitted with axis guesses turned about the
    vertical from −60° to +60° off the lateral direction (a talus lies in the scanner at any toe-out angle) and the
    best-fitting one kept.  On a tibia alone: the distal articular surface (the lowest 8 mm, a concave cylinder).
    ``trochlea``: the talus's points the axis is taken from where not all ``points`` are fit for it (a segmented
    stack's faces between slices, :func:`slice_faces`); the radius and centre then come from all ``points`` about
    that axis, whose arc reaches further down the dome's slopes than the faces' (on the segmented phantoms, seeds
    0–11, the centre errs by 0.9 mm on average this way, by 1.5 mm from the faces alone).
    """
    region = _articular_region(points, from_talus)
    axis_region = region if trochlea is None else _articular_region(trochlea, from_talus)
    cylinder = _best_cylinder(axis_region, lateral, from_talus)
    axis = cylinder.axis * np.sign(cylinder.axis @ lateral)
    if trochlea is not None:
        cylinder = _cylinder_about(region, axis)
    along = (region[cylinder.inliers] - cylinder.point) @ axis
    lo, hi = np.percentile(along, [2, 98])
    centre = cylinder.point + 0.5 * (lo + hi) * axis
    n_in = int(cylinder.inliers.sum())
    sd = max(cylinder.rms / max(0.5 * (hi - lo), 1e-3) / np.sqrt(max(n_in / 4, 1)), ANKLE_AXIS_SD_FLOOR,
             _axis_spread(axis_region, axis))
    method = "robust cylinder (talar trochlea)" if from_talus else "robust cylinder (tibial plafond)"
    return {"ankle_axis": _axis(axis, centre, sd, cylinder.rms, method),
            "ankle_centre": _point(centre, cylinder.rms / np.sqrt(max(n_in / 8, 1)) + SURFACE_SD, cylinder.rms, method),
            "ankle_radius": Landmark("length", np.array(cylinder.radius), cylinder.rms)}


def _articular_region(points: np.ndarray, from_talus: bool) -> np.ndarray:
    """The ankle cylinder's surface (:func:`ankle_cylinder`): the talar dome's height map within 10 mm of its
    summit, or the tibia's lowest 8 mm."""
    if from_talus:
        cell = np.floor(points[:, :2] / 0.002).astype(np.int64)
        _, inverse = np.unique(cell, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        order = np.lexsort((-points[:, 2], inverse))
        first = np.ones(len(order), bool)
        first[1:] = inverse[order][1:] != inverse[order][:-1]
        top = points[order[first]]
        region = top[top[:, 2] > top[:, 2].max() - 0.010]
    else:
        region = points[points[:, 2] < points[:, 2].min() + 0.008]
    if len(region) < 20:
        raise MobileBodyError(f"ankle cylinder: only {len(region)} points on the articular surface")
    return region


def _best_cylinder(region: np.ndarray, lateral: np.ndarray, from_talus: bool) -> CylinderFit:
    """The best-fitting cylinder of plausible radius (8–50 mm) from the axis guesses of :func:`ankle_cylinder`."""
    best = None
    for angle in np.radians(np.arange(-60, 61, 10) if from_talus else [0.0]):
        c, s_ = np.cos(angle), np.sin(angle)
        guess = np.array([c * lateral[0] - s_ * lateral[1], s_ * lateral[0] + c * lateral[1], 0.0])
        try:
            fit = fit_cylinder(region, axis_guess=guess)
        except MobileBodyError:
            continue
        if not 0.008 < fit.radius < 0.05 or fit.inliers.mean() < 0.6:
            continue
        if best is None or fit.rms < best.rms:
            best = fit
    if best is None:
        raise MobileBodyError("ankle cylinder: no cylinder of plausible radius (8–50 mm) fits the articular surface")
    return best


def _cylinder_about(region: np.ndarray, axis: np.ndarray) -> CylinderFit:
    """The cylinder of the given ``axis`` through ``region``: a robust circle (:func:`.shapes._fit_circle_2d`) of
    the points projected on the plane normal to it, inliers within three robust σ of it."""
    u, v = _perpendicular_basis(axis)
    circle = _fit_circle_2d(np.column_stack([region @ u, region @ v]), robust=True)
    if circle is None:
        raise MobileBodyError("ankle cylinder: the articular surface gives no circle about the axis")
    (cu, cv), radius = circle
    residual = np.hypot(region @ u - cu, region @ v - cv) - radius
    inliers = np.abs(residual) < 3.0 * _mad_scale(residual, 1e-12)
    point = cu * u + cv * v + ((region.mean(axis=0) @ axis) * axis)
    return CylinderFit(axis, point, radius, float(np.sqrt(np.mean(residual[inliers] ** 2))), inliers)


def _axis_spread(region: np.ndarray, axis: np.ndarray) -> float:
    """RMS angle (rad) between ``axis`` and the cylinder axes fitted, from it, to block-bootstrap resamples of the
    articular ``region`` (:data:`ANKLE_BOOTSTRAP_BLOCK`, :data:`ANKLE_BOOTSTRAP_RESAMPLES`; a resample without a fit
    counts as a right angle)."""
    _, block = np.unique(np.floor(region[:, :2] / ANKLE_BOOTSTRAP_BLOCK).astype(np.int64), axis=0,
                         return_inverse=True)
    block = block.ravel()
    members = np.split(np.argsort(block, kind="stable"), np.cumsum(np.bincount(block))[:-1])
    rng = np.random.default_rng(0)
    angles = np.full(ANKLE_BOOTSTRAP_RESAMPLES, 0.5 * np.pi)
    for k in range(ANKLE_BOOTSTRAP_RESAMPLES):
        chosen = np.concatenate([members[b] for b in rng.integers(0, len(members), len(members))])
        try:
            refit = fit_cylinder(region[chosen], axis_guess=axis).axis
        except MobileBodyError:
            continue
        angles[k] = np.arccos(min(abs(float(refit @ axis)), 1.0))
    return float(np.sqrt(np.mean(angles ** 2)))


def slice_faces(normals: np.ndarray) -> np.ndarray:
    """Which points of a segmented stack's surface lie on faces between its slices: their normal (in the stack's
    frame) along its slice axis, z (:mod:`.segmentation`'s cap points).  On the talar dome these are the ones to
    fit the ankle cylinder to: the dome is shallower than a slice is thick, so a slice's in-plane edge there smears
    across its slab (and the cortex is offset in the plane, not along the surface).  With the edges in the fit the
    axis erred by 4.3° on average (0.7–7.8°, 4 mm slices, phantom seeds 0–11), without them by 2.3° (1.0–4.4°)."""
    return np.abs(np.asarray(normals, dtype=float) @ np.array([0.0, 0.0, 1.0])) > 0.5


def _closest_point_on_line(p0, d0, p1, d1):
    """Point on line (p0, d0) nearest to line (p1, d1)."""
    w = p0 - p1
    a, b, c, d, e = d0 @ d0, d0 @ d1, d1 @ d1, d0 @ w, d1 @ w
    denominator = a * c - b * b
    s = (b * e - c * d) / denominator if abs(denominator) > 1e-12 else 0.0
    return p0 + s * d0


# ------------------------------------------------------------------------------------------------- foot §4.4
def foot_landmarks(talus: np.ndarray, calcaneus: np.ndarray | None = None, side: str = "R",
                   orientation: str = "RAS", forefoot: np.ndarray | None = None,
                   trochlea: np.ndarray | None = None) -> BoneLandmarks:
    """Foot (§4.4, Fig. 17): the upper ankle joint cylinder (axis, radius, centre) from the talar trochlea; the
    hind-foot contact point (lowest calcaneus point); with the fore-foot bones (``forefoot``, or a calcaneus
    surface that carries the midfoot and metatarsals, as STAPLE's ``calcn``), the medial and lateral fore-foot
    contact points: the lowest points of the front quarter of the foot, medial and lateral of its long axis;
    at each contact point the radius and centre of the bone's lower outline in the foot's sagittal plane (the
    foot model's contact circles, :func:`_contact_circle`: ``*_contact_radius``, ``*_contact_circle``); with a
    calcaneus on its own, the axis between hind and mid foot (item 3, :func:`chopart_landmarks`).
    Frame: origin at the centre of the ankle axis, z along it (laterally), x forward in the plane of z and the
    vertical.  The axis between mid and fore foot (Lisfranc, item 4) needs the cuneiforms and metatarsal bases
    one by one, which segmented feet fuse; it is not extracted.  ``trochlea``: the talus's points to take the
    ankle axis from, where not all of them are fit for it (:func:`ankle_cylinder`)."""
    M = orientation_matrix(orientation)
    lateral = np.array([0.0, 1.0 if side == "L" else -1.0, 0.0])
    t = _clean(talus, "talus") @ M.T
    notes = []
    if trochlea is not None and np.isfinite(trochlea).all(axis=1).sum() < MIN_SURFACE_POINTS:
        # a small talus in thick slices: the faces between slices alone cannot carry a cylinder
        notes.append(f"the talar dome's faces between slices ({len(trochlea)} points) are too few for the ankle "
                     "axis: fitted on all the talus's points")
        trochlea = None
    landmarks = ankle_cylinder(t, lateral, True, None if trochlea is None else _clean(trochlea, "talar dome") @ M.T)
    z = landmarks["ankle_axis"].value
    x = _foot_forward(z)
    if calcaneus is not None:
        heel_bone = _clean(calcaneus, "calcaneus") @ M.T
        midfoot = None if forefoot is None else _clean(forefoot, "fore-foot bone") @ M.T
        # a calcaneus alone ends 1–4 cm in front of the ankle centre; one that carries the midfoot, 10 cm or more
        if (heel_bone @ x).max() - landmarks["ankle_centre"].value @ x < 0.06:
            try:
                landmarks.update(_chopart(t, heel_bone, landmarks["ankle_centre"].value, x, z, midfoot))
            except MobileBodyError as error:     # the scan may cut the talar head off: the rest still holds
                notes.append(f"no Chopart joint line: {error}")
        else:
            notes.append("no Chopart joint line: the calcaneus surface carries the mid foot (give it on its own)")
        foot = heel_bone if midfoot is None else np.vstack([heel_bone, midfoot])
        forward = foot[:, 0]
        length = np.ptp(forward)
        heel = foot[forward < forward.min() + 0.3 * min(length, 0.09)]
        # the tuberosity's medial process, the larger, where the processes lie level to a few millimetres: their
        # lowest point alone flips between them with the sampling (22–24 mm on 3 of 28 phantoms, the truth on
        # the bones' surfaces as unstable as a segmentation)
        medial_sign = -1.0 if side == "L" else 1.0          # left (K's y) is medial on a right foot
        landmarks["hindfoot_contact"] = _point(
            _most_medial_low_point(heel, medial_sign * (heel @ np.cross([0.0, 0.0, 1.0], x)), HEEL_BAND), 0.002,
            method="lowest point of the calcaneal tuberosity's medial process")
        heel_to_ankle = landmarks["ankle_centre"].value[0] - forward.min()
        # a calcaneus alone ends ~4 cm before the ankle; the metatarsal heads lie 12–16 cm in front of it
        if length > heel_to_ankle + 0.08:
            in_front = forward > forward.max() - 0.25 * length
            front = foot[in_front]
            long_axis = unit(np.array([front[:, 0].mean() - forward.min(), front[:, 1].mean() - foot[:, 1].mean(),
                                       0.0]))
            across = (front - front.mean(axis=0)) @ np.cross(np.array([0.0, 0.0, 1.0]), long_axis)
            medial = medial_sign * across
            landmarks["forefoot_medial_contact"] = _point(_most_medial_low_point(front, medial, HEAD_BAND), 0.003,
                                                          method="most medial low point of the fore foot")
            # the fifth metatarsal head: the lowest point of the lateral third (of the surface's area: a
            # segmentation samples slices and faces unevenly, and by point counts the third moves with the slices)
            lateral_third = _area_quantiles(medial, _area_weights(foot, in_front), (1 / 3,))[0]
            q = front[medial < lateral_third]
            if len(q):
                landmarks["forefoot_lateral_contact"] = _point(q[np.argmin(q[:, 2])], 0.003,
                                                               method="lowest fore-foot point")
        notes += _contact_circles(landmarks, foot, x)
    frame = np.column_stack([x, np.cross(z, x), z])
    return _finish("foot", landmarks, M, frame, landmarks["ankle_centre"].value, {"notes": notes} if notes else None)


def _most_medial_low_point(points: np.ndarray, medial: np.ndarray, band: float) -> np.ndarray:
    """The most medial of the local low points of ``points`` (patient axes, z up; ``medial`` their offset towards
    the medial side): lowest within ``LOW_POINT_SEPARATION`` across the floor, within ``band`` of the lowest.

    The metatarsal heads stand 15–20 mm apart, each a local low point, the first the most medial; the lowest point
    of the fore foot's medial third instead picks whichever of the first and second heads lies lower inside it, and
    a segmentation from 4 mm slices loses the lowest few millimetres of a head (to 11 mm higher than on the bones,
    phantom 12), so the first head's place flipped to the second's (13–18 mm on 3 of 28 phantoms).  The heel's
    medial and lateral processes are two such low points, the medial one the larger."""
    height = points[:, 2]
    low = np.flatnonzero(height < height.min() + band)
    # a point lower than one in the band lies in the band: only the band's points can make one not the lowest;
    # its neighbour pairs are taken a block of points at a time (their number grows with the sampling density)
    xy, h = points[low, :2], height[low]
    tree, above = cKDTree(xy), np.zeros(len(low), bool)
    for start in range(0, len(low), 2048):
        pairs = cKDTree(xy[start:start + 2048]).sparse_distance_matrix(tree, LOW_POINT_SEPARATION,
                                                                       output_type="ndarray")
        i = pairs["i"] + start
        above[i[h[i] > h[pairs["j"]]]] = True
    local = low[~above]
    return points[local[np.argmax(medial[local])]]


def _contact_circles(landmarks: dict, foot: np.ndarray, forward: np.ndarray) -> list[str]:
    """Add the contact circle (:func:`_contact_circle`: ``<contact>_radius``, ``<contact>_circle``) at each contact
    point in ``landmarks`` (patient axes) on the ``foot`` bones' surface; returns notes for those without one."""
    notes = []
    for name in ("hindfoot_contact", "forefoot_medial_contact", "forefoot_lateral_contact"):
        if name not in landmarks:
            continue
        try:
            landmarks.update(_contact_circle(foot, landmarks[name].value, forward, name))
        except MobileBodyError as error:
            notes.append(f"no {name} circle: {error}")
    return notes


def _contact_circle(points: np.ndarray, contact: np.ndarray, forward: np.ndarray, name: str = "contact") -> dict:
    """The circle of a foot contact in the foot's sagittal plane (§4.4: the foot model rolls a hind-foot and a
    fore-foot circle on the ground), patient axes: the bone's lower outline round ``contact``, a circle fitted to it.

    The outline is the lower envelope of the surface ``points`` within ``CONTACT_ACROSS`` of ``contact`` across the
    foot (along the horizontal normal to ``forward``, the foot's forward direction) and ``CONTACT_ALONG`` along
    it: the lowest point of each ``CONTACT_BIN`` bin along ``forward``, of those the ones within ``SURFACE_SD``
    of the envelope's lower convex hull (:func:`_lower_hull`), and of those, once a circle is fitted, the ones
    below its centre (refitted until none is dropped).  A circle rolling on the ground touches only the hull's lower
    half; a segmentation's surface, sampled on slices 4 mm apart, leaves bins whose lowest point lies on the next
    slice up, 1.5–3 mm above the outline (on the phantom the heel's radius came out 2–5 mm too large with them);
    and the window's ends reach the bone's shaft or body, above the circle (a metatarsal head's radius came out
    17 instead of 10 mm).  The circle (:func:`.shapes._fit_circle_2d`: algebraic start, robust Gauss–Newton)
    lies in the vertical plane through ``contact`` along ``forward``.  Returns ``<name>_radius`` (a length) and
    ``<name>_circle`` (its centre), their σ from the fit's residuals (Gauss–Newton covariance) plus
    ``SURFACE_SD``; raises where fewer than 6 bins remain or no circle of ``CONTACT_RADII`` fits them (a flat
    outline: a scan's cut through the fore foot, a flat plantar face)."""
    up = np.array([0.0, 0.0, 1.0])
    forward = unit(forward - (forward @ up) * up)
    relative = points - contact
    along, height = relative @ forward, relative @ up
    near = (np.abs(relative @ np.cross(up, forward)) < CONTACT_ACROSS) & (np.abs(along) < CONTACT_ALONG)
    bins = np.floor(along[near] / CONTACT_BIN).astype(np.int64)
    order = np.lexsort((height[near], bins))
    first = np.r_[True, bins[order][1:] != bins[order][:-1]]
    outline = np.column_stack([along[near], height[near]])[order[first]]
    if len(outline) >= 3:
        outline = outline[outline[:, 1] <= _lower_hull(outline) + SURFACE_SD]
    fitted = _fit_circle_2d(outline, robust=True) if len(outline) >= 6 else None
    for _ in range(3):                      # the circle's lower half: what rolls on the ground
        lower = outline[outline[:, 1] <= fitted[0][1]] if fitted is not None else outline
        if len(lower) == len(outline):
            break
        outline = lower
        fitted = _fit_circle_2d(outline, robust=True) if len(outline) >= 6 else None
    if fitted is None or not CONTACT_RADII[0] < fitted[1] < CONTACT_RADII[1]:
        found = "none" if fitted is None else f"{fitted[1] * 1000:.0f} mm"
        raise MobileBodyError(f"no circle of {CONTACT_RADII[0] * 1000:.0f}–{CONTACT_RADII[1] * 1000:.0f} mm "
                              f"through the {len(outline)} outline bins round the contact point ({found})")
    centre, radius = fitted
    offset = outline - centre
    distance = np.linalg.norm(offset, axis=1)
    residual = distance - radius
    inliers = _tukey_weights(residual, _mad_scale(residual, 1e-6 * radius)) > 0
    J = np.column_stack([-offset / distance[:, None], -np.ones(len(outline))])[inliers]
    rms = float(np.sqrt(np.mean(residual[inliers] ** 2)))
    std = np.sqrt(np.clip(np.diag(np.linalg.pinv(J.T @ J)), 0.0, None)) * rms * np.sqrt(
        inliers.sum() / max(int(inliers.sum()) - 3, 1))
    method = f"circle fitted to the lower outline ({int(inliers.sum())} of {len(outline)} bins)"
    return {f"{name}_radius": Landmark("length", np.array(radius), float(std[2]) + SURFACE_SD, rms, None, method),
            f"{name}_circle": _point(contact + centre[0] * forward + centre[1] * up,
                                     float(np.hypot(std[0], std[1])) + SURFACE_SD, rms, method)}


def _lower_hull(xy: np.ndarray) -> np.ndarray:
    """Height of the lower convex hull of 2-D points ``xy`` (along, height) at each point's ``along`` (Andrew's
    monotone chain over the points sorted along; a few dozen outline bins)."""
    ordered = xy[np.lexsort((xy[:, 1], xy[:, 0]))]
    hull: list[np.ndarray] = []
    for q in ordered:
        while len(hull) >= 2 and ((hull[-1][0] - hull[-2][0]) * (q[1] - hull[-2][1])
                                  - (hull[-1][1] - hull[-2][1]) * (q[0] - hull[-2][0])) <= 0:
            hull.pop()
        hull.append(q)
    chain = np.array(hull)
    return np.interp(xy[:, 0], chain[:, 0], chain[:, 1])


def _foot_forward(ankle_axis: np.ndarray) -> np.ndarray:
    """The foot's forward direction (patient axes): horizontal, normal to the ankle axis, pointing anteriorly."""
    x = unit(np.cross(np.array([0.0, 0.0, 1.0]), ankle_axis))
    return x if x[0] >= 0 else -x


def chopart_landmarks(talus: np.ndarray, calcaneus: np.ndarray, forefoot: np.ndarray | None = None, side: str = "R",
                      orientation: str = "RAS") -> dict[str, np.ndarray]:
    """The talonavicular and calcaneocuboid joint centres and the axis between hind and mid foot (source frame,
    m), as :func:`foot_landmarks` finds them: the phantom's truth on its bone surfaces.  Raises where it finds
    none."""
    foot = foot_landmarks(talus, calcaneus, side, orientation, forefoot)
    if "chopart_axis" not in foot.landmarks:
        raise MobileBodyError("; ".join(foot.extra.get("notes", ["no Chopart joint line"])))
    return {k: foot.landmarks[k].value for k in ("talar_head_centre", "talonavicular_centre",
                                                  "calcaneocuboid_centre", "chopart_axis")}


def _chopart(talus: np.ndarray, calcaneus: np.ndarray, ankle_centre: np.ndarray, forward: np.ndarray,
             lateral: np.ndarray, midfoot: np.ndarray | None = None) -> dict:
    """The transverse tarsal (Chopart) joint line, between hind and mid foot (§4.4 item 3), in patient axes.

    Each joint centre is, with the mid-foot bones (``midfoot``), the middle of the two facets that face each other
    across the joint (:func:`_facet_middle`): a segmentation that erodes both facets keeps the middle.  The talar
    head, a robust sphere on the front 12 mm of the talus (along the foot's forward direction, normal to the ankle
    axis), gives the talonavicular joint's first estimate, its articular pole (the sphere's point on the neck line
    from the ankle centre); the calcaneus's soft-weighted tip forward (:func:`_tip`, 3 mm), the centre of its
    anterior facet, the calcaneocuboid joint's.  Without the mid-foot bones these are the centres.  The axis runs
    from the first to the second, pointing laterally (and, in a normal foot, backwards and down: the joint line's
    obliquity).  On the phantom (seeds 0–14, mean / max) the facets' middles are 0.7 / 1.1 mm (talonavicular) and
    0.85 / 1.8 mm (calcaneocuboid) from their truth, against 0.8 / 1.3 mm for the talar head's pole and 1.3 /
    2.8 mm for the middle between the calcaneus's tip and the nearest mid-foot point."""
    h = talus @ forward
    head = fit_sphere(talus[h > h.max() - 0.012])
    if not 0.008 < head.radius < 0.03:
        raise MobileBodyError(f"talar head: no sphere of plausible radius (8–30 mm) on the front of the talus "
                              f"(fitted {head.radius * 1000:.1f} mm)")
    talonavicular = head.centre + head.radius * unit(head.centre - ankle_centre)
    tn_method = "articular pole of the talar head"
    calcaneocuboid = _tip(calcaneus, forward, 0.003)
    cc_method = "anterior tip of the calcaneus"
    if midfoot is not None and len(midfoot):
        across = _facet_middle(talus, midfoot, talonavicular)
        if across is not None:
            talonavicular, tn_method = across, "middle of the talonavicular facets"
        across = _facet_middle(calcaneus, midfoot, calcaneocuboid)
        if across is not None:
            calcaneocuboid, cc_method = across, "middle of the calcaneocuboid facets"
    line = calcaneocuboid - talonavicular
    sd_head = float(np.linalg.norm(head.centre_std)) + SURFACE_SD
    sd = np.hypot(sd_head + head.radius_std, 0.002) / max(float(np.linalg.norm(line)), 0.01)
    method = "talonavicular to calcaneocuboid joint centre"
    return {"talar_head_centre": _point(head.centre, sd_head, head.rms, "robust sphere (talar head)"),
            "talar_head_radius": Landmark("length", np.array(head.radius), head.radius_std, head.rms),
            "talonavicular_centre": _point(talonavicular, sd_head + head.radius_std, head.rms, tn_method),
            "calcaneocuboid_centre": _point(calcaneocuboid, 0.002, method=cc_method),
            "chopart_axis": _axis(line * np.sign(line @ lateral), 0.5 * (talonavicular + calcaneocuboid), sd,
                                  method=method)}


def _facet_middle(bone: np.ndarray, neighbour: np.ndarray, near: np.ndarray) -> np.ndarray | None:
    """The centre of the joint between ``bone`` and ``neighbour`` round ``near`` (all surfaces, m): the middle of
    the two facets that face each other across it, each the area-weighted centroid of its bone's surface within
    ``FACET_REACH`` of ``near`` and ``JOINT_BAND`` of the narrowest gap there.  ``None`` where the bones are more
    than 15 mm apart there (no joint)."""
    reach_bone = np.linalg.norm(bone - near, axis=1) < FACET_REACH
    reach_neighbour = np.linalg.norm(neighbour - near, axis=1) < FACET_REACH
    if not reach_bone.any() or not reach_neighbour.any():
        return None
    # the gaps are needed within reach only: each surface's points there, against the whole other surface
    gap_bone = np.full(bone.shape[0], np.inf)
    gap_bone[reach_bone] = cKDTree(neighbour).query(bone[reach_bone])[0]
    if gap_bone[reach_bone].min() > 0.015:
        return None
    gap_neighbour = np.full(neighbour.shape[0], np.inf)
    gap_neighbour[reach_neighbour] = cKDTree(bone).query(neighbour[reach_neighbour])[0]
    narrowest = gap_bone[reach_bone].min()
    return 0.5 * (_area_mean(bone, reach_bone & (gap_bone < narrowest + JOINT_BAND))
                  + _area_mean(neighbour, reach_neighbour & (gap_neighbour < narrowest + JOINT_BAND)))


def extract_landmarks(surfaces: dict, side: str = "R", orientation: str = "RAS",
                      normals: dict | None = None) -> dict[str, BoneLandmarks]:
    """Landmarks of every recognised bone in ``surfaces`` (name → (N, 3) points, m).

    Names are matched loosely (``femur``, ``femur_r``, ``pelvis``, ``tibia``, ``talus``, ``calcn``/``calcaneus``);
    the femoral-head centre seeds the acetabulum search on the same side.  With a segmented stack's ``normals``
    (name → (N, 3), :class:`~mobilebody.mri.segmentation.Segmentation`) the ankle cylinder is fitted to the talus's
    faces between slices (:func:`slice_faces`).
    """
    def find(*keys):
        for name in surfaces:
            low = name.lower()
            if any(low == k or low.startswith(k + "_") or low.startswith(k) for k in keys) and "no_sacrum" not in low:
                return name
        return None

    out: dict[str, BoneLandmarks] = {}
    names = [find("femur"), find("pelvis"), find("tibia"), find("talus"), find("calcn", "calcaneus"), find("forefoot")]
    femur, pelvis, tibia, talus, calcaneus, forefoot = (None if n is None else surfaces[n] for n in names)
    trochlea = None
    if talus is not None and normals is not None and names[3] in normals:
        trochlea = talus[slice_faces(normals[names[3]])]
    if femur is not None:
        out["femur"] = femur_landmarks(femur, side, orientation)
    if pelvis is not None:
        guess = radius = None
        if "femur" in out:
            guess = {side: out["femur"].landmarks["femoral_head_centre"].value}
            radius = {s: float(out["femur"].landmarks["femoral_head_radius"].value) for s in ("L", "R")}
        out["pelvis"] = pelvis_landmarks(pelvis, orientation, guess, radius)
    if talus is not None:
        out["foot"] = foot_landmarks(talus, calcaneus, side, orientation, forefoot, trochlea)
    if tibia is not None:
        out["tibia"] = tibia_landmarks(tibia, side, orientation, talus, out.get("foot"))
    if not out:
        raise MobileBodyError(f"no recognised bone among {sorted(surfaces)} (expected pelvis, femur, tibia, talus)")
    return out
