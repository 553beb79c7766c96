"""MRI phantom of a synthetic subject: MRI-segmented bones (STAPLE ICL-MRI, right leg and pelvis) scaled and
placed onto the subject's skeleton in its static pose, voxelised into an MRI-like image stack with the true
landmarks known.

The scanner frame is the subject's true pelvis frame at the first static frame (X anterior, Y left, Z up; metres);
``T_lab_mri`` maps it to the lab.  Image axes are (slice z, row y, column x).  Tissue contrast is T1-like: marrow
bright, cortical shell dark, soft tissue grey, air black; partial volume by supersampling, Gaussian noise.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from .. import datasets
from ..errors import InputFileError, MobileBodyError
from ..io._atomic import atomic_output
from ..io.dicom import write_dicom_series
from ..io.surfaces import sample_surface
from ..kinematics.conventions import ANGLE_SIGNS, clinical_to_rotation, vicon_angle
from ..kinematics.frames import rot_x, rot_z, unit
from ..mri.landmarks import foot_landmarks, pelvis_landmarks, spine_landmarks
from ..mri.registration import rigid_transform, rotation_between
from ..mri.sources import split_calcaneus
from .lab import _axis_rotation, coupled_knee_angles

__all__ = ["MriPhantom", "mri_phantom", "load_icl_bone", "voxelise", "ICL_REFERENCE", "KNEE_SCAN_BONES"]

#: STAPLE's joint centres and axes of the ICL-MRI subject (data/staple-icl-mri/README.md), mm, MRI frame
#: (+X right, +Y anterior, +Z superior).
ICL_REFERENCE = {
    "hip_centre": np.array([80.24, -26.64, 18.37]),
    "knee_centre": np.array([66.34, -28.26, -409.45]),
    "knee_axis": np.array([0.9995, 0.0326, 0.0013]),
    "ankle_centre": np.array([53.76, -29.31, -833.90]),
    "ankle_axis": np.array([0.877, -0.480, 0.006]),
    "femoral_head_radius": 24.3,
}


#: ICL axes (+X right, +Y anterior, +Z up) → Plug-in-Gait pelvis axes (X anterior, Y left, Z up).
_ICL_TO_PIG = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def load_icl_bone(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) in metres (ICL MRI frame) and faces (F, 3) of a bundled STAPLE ICL-MRI bone."""
    path = datasets.data_dir() / "staple-icl-mri" / "npz" / f"{name}.npz"
    if not path.is_file():
        raise InputFileError(path, "bundled bone mesh not found")
    data = np.load(path)
    return data["points"] / 1000.0, data["faces"].astype(np.int64)


def _frame(z_from: np.ndarray, z_to: np.ndarray, lateral_axis: np.ndarray) -> np.ndarray:
    """Rotation with Z from ``z_from`` to ``z_to`` and Y along −``lateral_axis`` (right-pointing axis → left)."""
    z = unit(z_to - z_from)
    y = -lateral_axis - np.dot(-lateral_axis, z) * z
    y = unit(y)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def voxelise(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, spacing: np.ndarray,
             shape: tuple[int, int, int]) -> np.ndarray:
    """Inside mask (Z, Y, X) of a closed triangle mesh by even–odd ray parity along x, slice by slice.

    Voxel (k, j, i) has its centre at ``origin + spacing * (i, j, k)``.  Each slice plane cuts the mesh into
    segments; each row crosses the segments at x values; a voxel is inside when an odd number of crossings lie
    to its left.  Vectorised over triangles, segments and rows; the loop runs over slices.
    """
    nz, ny, nx = shape
    mask = np.zeros(shape, bool)
    tri = vertices[faces]                                            # (F, 3, 3)
    zs = origin[2] + spacing[2] * np.arange(nz)
    ys = origin[1] + spacing[1] * np.arange(ny)
    # triangles sorted by their lowest corner: each slice looks only at those that start below it
    z_low, z_high = tri[..., 2].min(axis=1), tri[..., 2].max(axis=1)
    order = np.argsort(z_low)
    tri, z_low, z_high = tri[order], z_low[order], z_high[order]
    for k, z in enumerate(zs):
        end = np.searchsorted(z_low, z, side="right")
        candidates = np.flatnonzero(z_high[:end] >= z)
        if candidates.size == 0:
            continue
        t = tri[candidates]
        height = t[..., 2] - z
        height = np.where(height == 0, 1e-12, height)                # nudge vertices off the plane
        above = height > 0
        crossing = above.any(axis=1) & ~above.all(axis=1)
        if not crossing.any():
            continue
        t = t[crossing]
        h = height[crossing]
        points = []
        for a, b in ((0, 1), (1, 2), (2, 0)):                        # the two edges that cross the plane
            cut = (h[:, a] > 0) != (h[:, b] > 0)
            w = h[:, a] / (h[:, a] - h[:, b])
            p = t[:, a, :2] + (t[:, b, :2] - t[:, a, :2]) * w[:, None]
            points.append(np.where(cut[:, None], p, np.nan))
        points = np.stack(points, axis=1)                            # (S, 3, 2) with one NaN row each
        valid = np.isfinite(points[..., 0])
        order = np.argsort(~valid, axis=1, kind="stable")[:, :2]
        seg = np.take_along_axis(points, order[..., None], axis=1)   # (S, 2, 2)
        y0, y1 = seg[:, 0, 1], seg[:, 1, 1]
        x0, x1 = seg[:, 0, 0], seg[:, 1, 0]
        lo, hi = np.minimum(y0, y1), np.maximum(y0, y1)
        rows = (ys[:, None] >= lo[None]) & (ys[:, None] < hi[None])  # (J, S)
        jj, ss = np.nonzero(rows)
        if jj.size == 0:
            continue
        frac = (ys[jj] - y0[ss]) / (y1[ss] - y0[ss])
        xc = x0[ss] + frac * (x1[ss] - x0[ss])
        col = np.ceil((xc - origin[0]) / spacing[0]).astype(np.int64)
        col = np.clip(col, 0, nx)
        toggle = np.zeros((ny, nx + 1), np.int32)
        np.add.at(toggle, (jj, col), 1)
        mask[k] = (np.cumsum(toggle, axis=1)[:, :nx] % 2) == 1
    return mask


@dataclass
class MriPhantom:
    """An MRI-like image stack with its geometry and the true landmarks (scanner frame, metres)."""

    image: np.ndarray                 # (Z, Y, X) uint16
    spacing: np.ndarray               # (dx, dy, dz) m
    origin: np.ndarray                # centre of voxel (0, 0, 0), m, scanner frame
    T_lab_mri: np.ndarray             # (4, 4)
    landmarks: dict = field(default_factory=dict)
    masks: dict = field(default_factory=dict)
    meshes: dict = field(default_factory=dict)

    def voxel_centres(self, index: np.ndarray) -> np.ndarray:
        """Scanner coordinates of voxel indices ``(..., 3)`` given as (k, j, i)."""
        index = np.asarray(index, dtype=float)
        return self.origin + self.spacing * index[..., ::-1]


#: Orientation code of the scanner frame (mobilebody.mri.landmarks): X anterior, Y left, Z superior.
PHANTOM_ORIENTATION = "ALS"

#: The bones of a flexed-knee scan (``mri_phantom(..., knee_flexion=, bones=KNEE_SCAN_BONES)``): the knee coupling
#: needs the whole femur (its landmarks start the registration) and the tibia; a scan without the pelvis and the
#: foot voxelises in a seventh of the time.
KNEE_SCAN_BONES = ("femur_r", "tibia_r")

#: Soft tissue between the bony landmark and the skin under the marker (literature.md: ~10 mm over the ASIS,
#: ~20 mm over the PSIS).
SKIN_ASIS, SKIN_PSIS = 0.010, 0.020


@dataclass(frozen=True, eq=False)
class _Similarity:
    """``x ↦ scale · rotation · x + translation``: ICL coordinates (m) onto the scanner frame."""

    scale: float
    rotation: np.ndarray               # (3, 3)
    translation: np.ndarray            # (3,), m

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """The mapped vertices (V, 3)."""
        return self.scale * vertices @ self.rotation.T + self.translation


@dataclass(frozen=True, eq=False)
class _StaticSkeleton:
    """The subject's true right leg and both hip centres at the first static frame, scanner frame (m)."""

    hjc: np.ndarray
    kjc: np.ndarray
    ajc: np.ndarray
    lhjc: np.ndarray
    R_femur: np.ndarray
    R_tibia: np.ndarray


@dataclass(frozen=True, eq=False)
class _ShankDeformation:
    """Torsion and mortise tilt that give the ICL shank the subject's talocrural axis (:func:`_deform_shank`)."""

    ajc: np.ndarray                    # ankle centre, m
    long_axis: np.ndarray              # unit, ankle → knee
    length: float                      # ankle to knee centre, m
    twist: float                       # torsion at the ankle, rad
    R_tilt: np.ndarray                 # (3, 3) mortise and foot tilt about the ankle centre
    ankle_axis: np.ndarray             # the subject's talocrural axis, unit, right-pointing


@dataclass(frozen=True, eq=False)
class _PelvisPlacement:
    """The similarity ``spines`` taking the ICL pelvis landmarks (PiG pelvis axes) onto the subject's spines, and
    the landmark targets (scanner frame, m) the placed bone is then warped onto."""

    spines: _Similarity
    icl: dict[str, np.ndarray]
    targets: dict[str, np.ndarray]

    def mesh_map(self) -> _Similarity:
        """The map of the ICL pelvis mesh: ICL axes → PiG pelvis axes, then the similarity."""
        return _Similarity(self.spines.scale, self.spines.rotation @ _ICL_TO_PIG, self.spines.translation)

    def placed_icl(self) -> dict[str, np.ndarray]:
        """The ICL landmarks where the similarity puts them."""
        s, R, t = self.spines.scale, self.spines.rotation, self.spines.translation
        return {k: s * R @ v + t for k, v in self.icl.items()}


@dataclass(frozen=True, eq=False)
class _Grid:
    """The supersampled voxel lattice the bones are voxelised on (scanner frame, m)."""

    spacing: np.ndarray                # image voxel size (dx, dy, dz)
    fine: np.ndarray                   # supersampled voxel size (dx, dy, dz)
    lo: np.ndarray                     # centre of supersampled voxel (0, 0, 0)
    shape: tuple[int, int, int]        # supersampled (Z, Y, X)
    supersample: int                   # supersampled voxels per image voxel along x and y
    zsample: int                       # supersampled voxels per image voxel along z

    @property
    def origin(self) -> np.ndarray:
        """Centre of image voxel (0, 0, 0): the mean of the supersampled voxels it averages."""
        return self.lo + self.spacing / 2 - self.fine / 2


def mri_phantom(session, *, spacing=(0.002, 0.002, 0.004), bones=("pelvis", "femur_r", "tibia_r", "talus_r",
                "calcn_r"), noise: float = 0.03, margin: float = 0.03, supersample: int = 2,
                seed: int | None = None, knee_flexion: float | None = None) -> MriPhantom:
    """Voxelise the ICL-MRI bones placed on ``session``'s right leg and pelvis (static pose, first frame).

    Femur and tibia follow the subject's true hip, knee and ankle centres and knee axis; talus and calcaneus are
    turned about the true ankle centre so that the ICL talocrural axis lies along the subject's (oblique) one;
    the bony ASIS/PSIS lie ``SKIN_ASIS``/``SKIN_PSIS`` plus a marker radius under the pelvis markers.

    ``knee_flexion`` (rad): a second scan with the knee flexed (a flexed-knee MRI): the shank and foot bones are
    turned about the true knee centre into the subject's true knee pose at that flexion — with the ab/adduction
    and rotation its knee couples to flexion — and moved apart along the tibia so the joint space stays open.
    ``landmarks["knee_angles"]`` holds the true knee angles of the scan (Plug-in-Gait's, rad).
    """
    T_lab_mri, skeleton = _static_skeleton(session.static_truth)
    femur, tibia = _leg_similarities(skeleton)
    shank = _shank_deformation(session, skeleton, tibia)
    pelvis = _pelvis_placement(session, skeleton)
    meshes = _place_bones(bones, femur, tibia, pelvis, shank)
    knee_angles = vicon_angle(skeleton.R_femur[None], skeleton.R_tibia[None], ANGLE_SIGNS["Knee"]["R"])[0]
    if knee_flexion is not None:
        knee_angles = _flex_knee(meshes, session, skeleton.R_femur, skeleton.R_tibia, skeleton.kjc,
                                 float(knee_flexion))
    grid = _voxel_grid(meshes, spacing, margin, supersample)
    masks = {bone: voxelise(v, f, grid.lo, grid.fine, grid.shape) for bone, (v, f) in meshes.items()}
    intensity, masks = _partial_volume(masks, grid)
    rng = np.random.default_rng(session.seed if seed is None else seed)
    intensity = intensity + rng.normal(scale=noise, size=intensity.shape)
    image = np.clip(intensity * 4095, 0, 4095).astype(np.uint16)
    landmarks = _phantom_landmarks(skeleton, shank, pelvis.targets, femur.scale, knee_angles, meshes)
    return MriPhantom(image=image, spacing=grid.spacing, origin=grid.origin, T_lab_mri=T_lab_mri,
                      landmarks=landmarks, masks=masks, meshes=meshes)


def _static_skeleton(truth: dict) -> tuple[np.ndarray, _StaticSkeleton]:
    """``T_lab_mri`` (4, 4) and the true skeleton in the scanner frame, the true pelvis frame of the first static
    frame."""
    R_pelvis, origin_pelvis = truth["R_pelvis"][0], truth["pelvis_origin"][0]
    T_lab_mri = np.eye(4)
    T_lab_mri[:3, :3], T_lab_mri[:3, 3] = R_pelvis, origin_pelvis

    def to_mri(p_lab):
        return (np.asarray(p_lab) - origin_pelvis) @ R_pelvis

    hjc, kjc, ajc = (to_mri(truth["R" + n][0]) for n in ("HJC", "KJC", "AJC"))
    skeleton = _StaticSkeleton(hjc=hjc, kjc=kjc, ajc=ajc, lhjc=to_mri(truth["LHJC"][0]),
                               R_femur=R_pelvis.T @ truth["R_femur_R"][0], R_tibia=R_pelvis.T @ truth["R_tibia_R"][0])
    return T_lab_mri, skeleton


def _leg_similarities(skeleton: _StaticSkeleton) -> tuple[_Similarity, _Similarity]:
    """Femur and tibia maps: two-point maps with scale (ICL hip → true hip, knee → knee; flexion axes aligned)."""
    hip, knee, ankle = (ICL_REFERENCE[k] / 1000.0 for k in ("hip_centre", "knee_centre", "ankle_centre"))
    knee_axis = ICL_REFERENCE["knee_axis"]
    hjc, kjc, ajc = skeleton.hjc, skeleton.kjc, skeleton.ajc
    F_icl = _frame(knee, hip, knee_axis)
    s_femur = np.linalg.norm(hjc - kjc) / np.linalg.norm(hip - knee)
    T_icl = _frame(ankle, knee, knee_axis)
    s_tibia = np.linalg.norm(kjc - ajc) / np.linalg.norm(knee - ankle)
    R_femur, R_tibia = skeleton.R_femur @ F_icl.T, skeleton.R_tibia @ T_icl.T
    return (_Similarity(s_femur, R_femur, hjc - s_femur * R_femur @ hip),
            _Similarity(s_tibia, R_tibia, kjc - s_tibia * R_tibia @ knee))


def _shank_deformation(session, skeleton: _StaticSkeleton, tibia: _Similarity) -> _ShankDeformation:
    """The ICL shank has its own tibial torsion and talocrural obliquity; the subject's true ankle axis differs.
    The shank is deformed so the image carries the subject's axis: a torsion about the tibia's long axis growing
    linearly from the knee to the ankle, then a tilt of the distal 60 mm (mortise) and the foot bones about the
    ankle centre — the knee end stays in place, the bones stay apart."""
    kjc, ajc = skeleton.kjc, skeleton.ajc
    mirror = -1.0                                                 # right leg
    frontal, transverse = session.subject.ankle_axis_tilt[1]
    axis_tibia = rot_x(mirror * frontal) @ rot_z(mirror * transverse) @ np.array([0.0, 1.0, 0.0])
    true_axis = -(skeleton.R_tibia @ axis_tibia)                  # right-pointing, scanner frame
    long_axis = unit(kjc - ajc)
    icl_axis = tibia.rotation @ ICL_REFERENCE["ankle_axis"]
    horizontal = [v - (v @ long_axis) * long_axis for v in (icl_axis, true_axis)]
    twist = np.arctan2(np.cross(horizontal[0], horizontal[1]) @ long_axis, horizontal[0] @ horizontal[1])
    R_tilt = rotation_between(_axis_rotation(long_axis, twist) @ icl_axis, true_axis)
    return _ShankDeformation(ajc=ajc, long_axis=long_axis, length=float(np.linalg.norm(kjc - ajc)),
                             twist=float(twist), R_tilt=R_tilt, ankle_axis=true_axis)


def _pelvis_placement(session, skeleton: _StaticSkeleton) -> _PelvisPlacement:
    """A similarity takes the ICL spines (ASIS, PSIS) onto the subject's: the bony points lie a skin thickness and a
    marker radius under the markers.  :func:`_place_pelvis` then moves the spine regions and acetabula onto these
    targets and onto the subject's hip centres."""
    r = session.subject.marker_radius
    a, p_half, depth = session.subject.asis_half_width, session.subject.psis_half_width, session.subject.pelvis_depth
    targets = {"RASIS": np.array([-r - SKIN_ASIS, -a, 0.0]), "LASIS": np.array([-r - SKIN_ASIS, a, 0.0]),
               "RPSIS": np.array([-depth + r + SKIN_PSIS, -p_half, 0.0]),
               "LPSIS": np.array([-depth + r + SKIN_PSIS, p_half, 0.0]),
               "RHJC": skeleton.hjc, "LHJC": skeleton.lhjc}
    icl = _pelvis_landmarks_icl()
    spines = ("RASIS", "LASIS", "RPSIS", "LPSIS")
    s_p, R_p, t_p = rigid_transform(np.array([icl[n] for n in spines]), np.array([targets[n] for n in spines]),
                                    scale=True)
    return _PelvisPlacement(spines=_Similarity(s_p, R_p, t_p), icl=icl, targets=targets)


def _place_bones(bones, femur: _Similarity, tibia: _Similarity, pelvis: _PelvisPlacement,
                 shank: _ShankDeformation) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Vertices (scanner frame, m) and faces of each of ``bones``, loaded and placed on the subject.

    The pelvis is warped so that each spine region and each acetabulum sits rigidly on its target (the spine's
    residual, the subject's hip centre): the acetabula surround the true hip centres and the landmark definitions
    of mobilebody.mri find the targets.  The shank and foot bones carry the subject's ankle axis."""
    maps = {"femur_r": femur, "tibia_r": tibia, "talus_r": tibia, "calcn_r": tibia, "pelvis": pelvis.mesh_map()}
    meshes = {}
    for bone in bones:
        vertices, faces = load_icl_bone(bone)
        placed = maps[bone].apply(vertices)
        if bone == "pelvis":
            placed = _place_pelvis(placed, pelvis.placed_icl(), pelvis.targets, femur.scale / pelvis.spines.scale)
        if bone in ("tibia_r", "talus_r", "calcn_r"):
            placed = _deform_shank(placed, shank, whole=bone != "tibia_r")
        meshes[bone] = (placed, faces)
    return meshes


def _voxel_grid(meshes: dict, spacing, margin: float, supersample: int) -> _Grid:
    """The supersampled lattice round all bones with ``margin`` (m) to spare."""
    all_vertices = np.concatenate([v for v, _ in meshes.values()])
    spacing = np.asarray(spacing, dtype=float)
    # the grid is snapped to the scanner frame's voxel lattice, so a change of one bone's extent does not move
    # the voxel phase of the others
    lo = np.floor((all_vertices.min(axis=0) - margin) / spacing) * spacing
    hi = all_vertices.max(axis=0) + margin
    # supersampled in-plane and 2× across slices: partial volume, and a cortex on the faces between slices
    zsample = 2
    fine = spacing / np.array([supersample, supersample, zsample])
    shape = tuple(int(np.ceil((hi - lo)[::-1][n] / fine[::-1][n])) for n in range(3))
    return _Grid(spacing=spacing, fine=fine, lo=lo, shape=shape, supersample=supersample, zsample=zsample)


def _tissue(masks: dict[str, np.ndarray], grid: _Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bone, marrow and soft-tissue masks on the supersampled grid."""
    bone = np.zeros(grid.shape, bool)
    for m in masks.values():
        bone |= m
    in_plane = np.zeros((1, 3, 3), bool)
    in_plane[0] = ndimage.generate_binary_structure(2, 1)
    # the cortical shell (2 mm) by in-plane and across-slice erosion, the soft-tissue envelope (20 mm) in-plane
    across = np.zeros((3, 1, 1), bool)
    across[:, 0, 0] = True
    fine = grid.fine
    marrow = ndimage.binary_erosion(bone, structure=in_plane, iterations=max(int(round(0.002 / fine[0])), 1))
    marrow &= ndimage.binary_erosion(bone, structure=across, iterations=max(int(round(0.002 / fine[2])), 1))
    soft = ndimage.binary_dilation(bone, structure=in_plane, iterations=max(int(round(0.02 / fine[0])), 1))
    return bone, marrow, soft


#: image slices whose supersampled intensities are made at a time (a few MB, not the whole fine grid's GB)
_SLAB_SLICES = 8


def _partial_volume(masks: dict[str, np.ndarray], grid: _Grid) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Image-voxel intensity as the mean of its supersampled voxels' T1-like intensity (0–1: marrow bright, cortex
    dark, soft tissue grey, air black; partial volume), and the masks sampled at each image voxel's first
    supersampled voxel."""
    bone, marrow, soft = _tissue(masks, grid)
    xy, zs = grid.supersample, grid.zsample
    z, y, x = grid.shape
    z2, y2, x2 = z // zs * zs, y // xy * xy, x // xy * xy
    intensity = np.empty((z2 // zs, y2 // xy, x2 // xy))
    for k in range(0, z2 // zs, _SLAB_SLICES):
        fine = slice(k * zs, min(k + _SLAB_SLICES, z2 // zs) * zs)
        value = np.where(soft[fine, :y2, :x2], 0.45, 0.02)
        value = np.where(bone[fine, :y2, :x2], 0.15, value)
        value = np.where(marrow[fine, :y2, :x2], 0.8, value)
        intensity[k:k + _SLAB_SLICES] = value.reshape(-1, zs, y2 // xy, xy, x2 // xy, xy).mean(axis=(1, 3, 5))
    return intensity, {b: m[:z2:zs, :y2:xy, :x2:xy] for b, m in masks.items()}


def _phantom_landmarks(skeleton: _StaticSkeleton, shank: _ShankDeformation, pelvis_targets: dict[str, np.ndarray],
                       femur_scale: float, knee_angles: np.ndarray, meshes: dict) -> dict:
    """The true landmarks of the scan (scanner frame, m; axes unit vectors; knee angles rad)."""
    hjc, kjc, ajc = skeleton.hjc, skeleton.kjc, skeleton.ajc
    knee_axis = -skeleton.R_femur[:, 1]                          # right-pointing knee flexion axis
    landmarks = {
        "RHJC": hjc, "RKJC": kjc, "RAJC": ajc,
        "femoral_head_centre": hjc,
        "femoral_head_radius": ICL_REFERENCE["femoral_head_radius"] / 1000.0 * femur_scale,
        "knee_axis": knee_axis, "tibial_axis": unit(kjc - ajc),
        "ankle_axis": shank.ankle_axis, "ankle_centre": ajc, "femur_length": float(np.linalg.norm(hjc - kjc)),
        "tibia_length": float(np.linalg.norm(kjc - ajc)), "knee_angles": knee_angles,
    }
    for n in ("RASIS", "LASIS", "RPSIS", "LPSIS", "LHJC"):
        landmarks[n] = pelvis_targets[n]
    if "pelvis" in meshes:
        # the spines by their definition on the placed bone's surface (area samples: its vertices, dense where the
        # mesh bends, put a flat crest's tip up to 6 mm off): where the placement's iteration stops short of the
        # marker targets, the bone's own spine is the truth (the marker then sits off it, as palpation errs)
        landmarks.update(spine_landmarks(sample_surface(*meshes["pelvis"], spacing=0.0005), PHANTOM_ORIENTATION))
    if "talus_r" in meshes and "calcn_r" in meshes:
        # the Chopart joint line and the contact points with their circles (radius, centre) by their definitions on
        # the placed bones' surfaces (area samples, as the spines), in the frame extract_landmarks returns them in
        calcaneus, others = split_calcaneus(*meshes["calcn_r"], meshes["talus_r"][0])
        foot = foot_landmarks(sample_surface(*meshes["talus_r"], spacing=0.0005),
                              sample_surface(*calcaneus, spacing=0.0005), "R", PHANTOM_ORIENTATION,
                              np.vstack([sample_surface(*shell, spacing=0.0005) for shell in others]))
        if "chopart_axis" not in foot.landmarks:
            raise MobileBodyError("; ".join(foot.extra.get("notes", ["no Chopart joint line"])))
        chopart = ("talar_head_centre", "talonavicular_centre", "calcaneocuboid_centre", "chopart_axis")
        # a contact whose outline is flat (the ICL scan cuts the fore foot) has no circle: its keys are left out
        landmarks.update({name: float(mark.value) if mark.kind == "length" else mark.value
                          for name, mark in foot.landmarks.items() if name in chopart or "_contact" in name})
    return landmarks


def _flex_knee(meshes: dict, session, R_femur: np.ndarray, R_tibia: np.ndarray, kjc: np.ndarray,
               flexion: float) -> np.ndarray:
    """Turn the shank and foot meshes (in place) about the knee centre into the true knee pose at ``flexion``;
    returns that pose's knee angles.  A rotation about the knee centre would press the tibial plateau into the
    condyles (they are not circles about it), so the shank is then moved distally until the narrowest gap between
    tibia and femur vertices is the extended scan's again (rotations, the coupling's signal, are untouched)."""
    from scipy.spatial import cKDTree

    clinical = coupled_knee_angles(flexion, session.model["coupling"]["R"])
    R_flexed = R_femur @ clinical_to_rotation(clinical, "Knee", "R")
    turn = R_flexed @ R_tibia.T
    femur = cKDTree(meshes["femur_r"][0])
    gap = femur.query(meshes["tibia_r"][0])[0].min()
    shank = [b for b in ("tibia_r", "talus_r", "calcn_r") if b in meshes]
    for b in shank:
        meshes[b] = ((meshes[b][0] - kjc) @ turn.T + kjc, meshes[b][1])
    distal = -R_flexed[:, 2]
    for _ in range(50):
        deficit = gap - femur.query(meshes["tibia_r"][0])[0].min()
        if deficit <= 1e-4:
            break
        for b in shank:
            meshes[b] = (meshes[b][0] + (deficit + 1e-4) * distal, meshes[b][1])
    return vicon_angle(R_femur[None], R_flexed[None], ANGLE_SIGNS["Knee"]["R"])[0]


def _deform_shank(vertices: np.ndarray, shank: _ShankDeformation, whole: bool) -> np.ndarray:
    """Torsion (linear from 0 at the knee to ``twist`` at the ankle) then the mortise/foot tilt (full below the
    ankle centre, fading to none 60 mm above it); ``whole``: a foot bone, turned rigidly with the ankle."""
    rel = vertices - shank.ajc
    height = rel @ shank.long_axis
    fraction = np.ones(len(rel)) if whole else np.clip(1.0 - height / shank.length, 0.0, 1.0)
    R_twist = _axis_rotation(shank.long_axis, shank.twist * fraction)
    rel = np.einsum("nij,nj->ni", R_twist, rel)
    tilt_fraction = np.ones(len(rel)) if whole else np.clip(1.0 - height / 0.06, 0.0, 1.0)
    R_tilt = shank.R_tilt
    angle = np.arccos(np.clip((np.trace(R_tilt) - 1.0) / 2.0, -1.0, 1.0))
    if angle > 1e-12:
        axis = unit(np.array([R_tilt[2, 1] - R_tilt[1, 2], R_tilt[0, 2] - R_tilt[2, 0], R_tilt[1, 0] - R_tilt[0, 1]]))
        rel = np.einsum("nij,nj->ni", _axis_rotation(axis, angle * tilt_fraction), rel)
    return rel + shank.ajc


@functools.lru_cache(maxsize=1)
def _pelvis_landmarks_icl() -> dict[str, np.ndarray]:
    """ASIS, PSIS and both hip centres of the ICL pelvis (m), in PiG pelvis axes (X anterior, Y left, Z up),
    by the definitions of :func:`mobilebody.mri.landmarks.pelvis_landmarks`: the hip centres are the acetabular
    spheres.  (The ICL right acetabulum's sphere is 2.1 mm from STAPLE's femoral-head centre; placing the sphere,
    not STAPLE's point, on the subject's hip makes the phantom's joint congruent, as the synthetic subject's one
    hip centre says.)"""
    vertices, _ = load_icl_bone("pelvis")
    hip = ICL_REFERENCE["hip_centre"] / 1000.0
    marks = pelvis_landmarks(vertices, "RAS", hip_guess={"R": hip}, head_radius={"L": 0.0243, "R": 0.0243})
    out = {k: marks.landmarks[k].value for k in ("RASIS", "LASIS", "RPSIS", "LPSIS", "LHJC", "RHJC")}
    return {k: _ICL_TO_PIG @ v for k, v in out.items()}


def _bump(distance: np.ndarray, flat: float, reach: float) -> np.ndarray:
    """1 within ``flat``, 0 beyond ``reach``, a smoothstep in between."""
    t = np.clip((reach - distance) / (reach - flat), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _place_pelvis(vertices: np.ndarray, placed: dict, target: dict, acetabulum_scale: float = 1.0) -> np.ndarray:
    """Translate each spine region (flat 12 mm, fading out by 110 mm) and each acetabulum (flat 36 mm: the cup and
    its rim; 120 mm) of the similarity-placed pelvis onto its target; the spines are re-found by their definition
    and the shift repeated until they sit on the targets (a region's extreme can move to a neighbouring vertex).
    Where an acetabulum's weight is ``h``, the spines' blended shift counts ``1 − h``, so each cup moves rigidly.
    The acetabula are also scaled about their centres by ``acetabulum_scale`` (the femur's scale over the
    pelvis's), so the joint space round the femoral head stays as in the ICL subject.

    The subject's spines and hip centres lie 10–33 mm from where the similarity puts the ICL's (its hip centres
    are Davis's plus a random 10–25 mm per side, its spines have their own proportions), so the shifts fade out
    over long distances: with the former 30 mm fades the displacement's gradient exceeded one and folded 5 % of
    the faces inside out (seeds 0–4) — a fin of crossed surfaces below each PSIS that no segmentation can see as
    bone.  With these fades no face of seeds 0–9 turns over; where the iteration stops short of the targets (up to
    3.5 mm), the bone's own spine is the truth (:func:`mri_phantom`)."""
    out = vertices.copy()
    regions = {"RHJC": (0.036, 0.12), "LHJC": (0.036, 0.12), "RASIS": (0.012, 0.11), "LASIS": (0.012, 0.11),
               "RPSIS": (0.012, 0.11), "LPSIS": (0.012, 0.11)}
    current = dict(placed)
    for _ in range(8):
        spine_shift = np.zeros_like(out)
        spine_weight = np.zeros(len(out))
        hip_shift = np.zeros_like(out)
        hip_weight = np.zeros(len(out))
        for name, (flat, reach) in regions.items():
            w = _bump(np.linalg.norm(out - current[name], axis=1), flat, reach)
            moved = target[name] - current[name]
            if "HJC" in name:
                moved = moved + (acetabulum_scale - 1.0) * (out - current[name])
                hip_shift += w[:, None] * moved
                hip_weight += w
            else:
                spine_shift += w[:, None] * moved
                spine_weight += w
        acetabulum_scale = 1.0                          # applied once; later passes only correct the spines
        # the acetabula take precedence, so a cup moves rigidly whatever the spines' long fades add; what the cups'
        # fades add round a spine, the next pass (the spines re-found) takes back
        spine_shift /= np.maximum(spine_weight, 1.0)[:, None]
        out = out + (1.0 - np.minimum(hip_weight, 1.0))[:, None] * spine_shift + hip_shift
        found = spine_landmarks(out, "ALS")
        current = {k: (found[k] if "HJC" not in k else target[k]) for k in regions}
        if max(np.linalg.norm(current[k] - target[k]) for k in regions) < 2e-4:
            break
    return out


def write_phantom(phantom: MriPhantom, folder: str | Path) -> Path:
    """Write ``folder/mri.npz`` (image, spacing, origin, T_lab_mri) and ``folder/mri_landmarks.json`` (mm)."""
    import json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_output(folder / "mri.npz") as temporary:
        np.savez_compressed(temporary, image=phantom.image, spacing=phantom.spacing, origin=phantom.origin,
                            T_lab_mri=phantom.T_lab_mri, orientation=np.array(PHANTOM_ORIENTATION))
    marks = {k: (np.asarray(v) * (1000.0 if "axis" not in k else 1.0)).tolist() for k, v in phantom.landmarks.items()
             if k != "knee_angles"}
    if "knee_angles" in phantom.landmarks:
        marks["knee_angles_deg"] = np.degrees(phantom.landmarks["knee_angles"]).tolist()
    with atomic_output(folder / "mri_landmarks.json") as temporary:
        temporary.write_text(json.dumps({"units": "mm (axes: unit vectors)", "frame": "scanner = true pelvis frame "
                                         "of the first static frame (X anterior, Y left, Z up)",
                                         "landmarks": marks}, indent=2) + "\n")
    return folder / "mri.npz"


def write_phantom_dicom(phantom: MriPhantom, folder: str | Path, **options) -> list[Path]:
    """Write the phantom as an axial DICOM MR series in LPS patient axes, with its true geometry: the scanner
    frame (ALS) turned to LPS (x left = the phantom's y, y posterior = minus its x).  ``options`` go to
    :func:`mobilebody.io.dicom.write_dicom_series` (file names, series UID and number, rescale)."""
    nx = phantom.image.shape[2]
    volume = np.transpose(phantom.image, (0, 2, 1))[:, ::-1, :]        # rows run posterior, columns left
    dx, dy, dz = phantom.spacing
    ox, oy, oz = phantom.origin
    return write_dicom_series(folder, volume, (dy, dx, dz), (oy, -(ox + (nx - 1) * dx), oz), **options)
