"""MRI phantom of a synthetic subject: MRI-segmented bones (STAPLE ICL-MRI, right leg and pelvis) scaled and
placed onto the subject's skeleton in its static pose, voxelised into an MRI-like image stack with the true
landmarks known.

The scanner frame is the subject's true pelvis frame at the first static frame (X anterior, Y left, Z up; metres);
``T_lab_mri`` maps it to the lab.  Image axes are (slice z, row y, column x).  Tissue contrast is T1-like: marrow
bright, cortical shell dark, soft tissue grey, air black; partial volume by supersampling, Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from .. import datasets
from ..errors import InputFileError
from ..kinematics.frames import unit

__all__ = ["MriPhantom", "mri_phantom", "load_icl_bone", "voxelise", "ICL_REFERENCE"]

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


def _similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama 1991): target ≈ s R source + t."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    A, B = source - mu_s, target - mu_t
    U, S, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (A ** 2).sum()
    return s, R, mu_t - s * R @ mu_s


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
    for k, z in enumerate(zs):
        height = tri[..., 2] - z
        height = np.where(height == 0, 1e-12, height)                # nudge vertices off the plane
        above = height > 0
        crossing = above.any(axis=1) & ~above.all(axis=1)
        if not crossing.any():
            continue
        t = tri[crossing]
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


def mri_phantom(session, *, spacing=(0.002, 0.002, 0.004), bones=("pelvis", "femur_r", "tibia_r", "talus_r",
                "calcn_r"), noise: float = 0.03, margin: float = 0.03, supersample: int = 2,
                seed: int | None = None) -> MriPhantom:
    """Voxelise the ICL-MRI bones placed on ``session``'s right leg and pelvis (static pose, first frame)."""
    truth = session.static_truth
    R_pelvis, origin_pelvis = truth["R_pelvis"][0], truth["pelvis_origin"][0]
    T_lab_mri = np.eye(4)
    T_lab_mri[:3, :3], T_lab_mri[:3, 3] = R_pelvis, origin_pelvis

    def to_mri(p_lab):
        return (np.asarray(p_lab) - origin_pelvis) @ R_pelvis

    ref = {k: (v / 1000.0 if k != "knee_axis" and k != "ankle_axis" and k != "femoral_head_radius" else v)
           for k, v in ICL_REFERENCE.items()}
    hjc, kjc, ajc = (to_mri(truth["R" + n][0]) for n in ("HJC", "KJC", "AJC"))
    R_femur = R_pelvis.T @ truth["R_femur_R"][0]
    R_tibia = R_pelvis.T @ truth["R_tibia_R"][0]

    # femur and shank bones: two-point maps with scale (ICL hip → true hip, knee → knee; flexion axes aligned)
    F_icl = _frame(ref["knee_centre"], ref["hip_centre"], ref["knee_axis"])
    s_femur = np.linalg.norm(hjc - kjc) / np.linalg.norm(ref["hip_centre"] - ref["knee_centre"])
    T_icl = _frame(ref["ankle_centre"], ref["knee_centre"], ref["knee_axis"])
    s_tibia = np.linalg.norm(kjc - ajc) / np.linalg.norm(ref["knee_centre"] - ref["ankle_centre"])
    maps = {"femur_r": (s_femur, R_femur @ F_icl.T, hjc - s_femur * (R_femur @ F_icl.T) @ ref["hip_centre"]),
            "tibia_r": (s_tibia, R_tibia @ T_icl.T, kjc - s_tibia * (R_tibia @ T_icl.T) @ ref["knee_centre"])}
    maps["talus_r"] = maps["calcn_r"] = maps["tibia_r"]
    # pelvis: similarity from ICL ASIS/PSIS and right hip centre to the subject's landmarks
    pelvis_icl = _pelvis_landmarks_icl()
    r = session.subject.marker_radius
    a, p_half, depth = session.subject.asis_half_width, session.subject.psis_half_width, session.subject.pelvis_depth
    pelvis_true = {"RASIS": np.array([-r, -a, 0.0]), "LASIS": np.array([-r, a, 0.0]),
                   "RPSIS": np.array([-depth + r, -p_half, 0.0]), "LPSIS": np.array([-depth + r, p_half, 0.0]),
                   "RHJC": hjc}
    names = list(pelvis_true)
    s_p, R_p, t_p = _similarity(np.array([pelvis_icl[n] for n in names]), np.array([pelvis_true[n] for n in names]))
    maps["pelvis"] = (s_p, R_p @ _ICL_TO_PIG, t_p)          # ICL axes → PiG pelvis axes, then the similarity

    meshes = {}
    for bone in bones:
        vertices, faces = load_icl_bone(bone)
        s, R, t = maps[bone]
        meshes[bone] = (s * vertices @ R.T + t, faces)
    all_vertices = np.concatenate([v for v, _ in meshes.values()])
    spacing = np.asarray(spacing, dtype=float)
    lo = all_vertices.min(axis=0) - margin
    hi = all_vertices.max(axis=0) + margin
    fine = spacing / np.array([supersample, supersample, 1.0])
    shape = tuple(int(np.ceil((hi - lo)[::-1][n] / fine[::-1][n])) for n in range(3))
    masks = {bone: voxelise(v, f, lo, fine, shape) for bone, (v, f) in meshes.items()}
    bone = np.zeros(shape, bool)
    for m in masks.values():
        bone |= m
    in_plane = np.zeros((1, 3, 3), bool)
    in_plane[0] = ndimage.generate_binary_structure(2, 1)
    # the cortical shell (2 mm) by in-plane erosion, the soft-tissue envelope (20 mm) by in-plane dilation
    marrow = ndimage.binary_erosion(bone, structure=in_plane, iterations=max(int(round(0.002 / fine[0])), 1))
    soft = ndimage.binary_dilation(bone, structure=in_plane, iterations=max(int(round(0.02 / fine[0])), 1))
    intensity = np.where(soft, 0.45, 0.02)
    intensity = np.where(bone, 0.15, intensity)
    intensity = np.where(marrow, 0.8, intensity)
    if supersample > 1:            # partial volume: average the supersampled in-plane voxels
        z, y, x = shape
        y2, x2 = y // supersample * supersample, x // supersample * supersample
        intensity = intensity[:, :y2, :x2].reshape(z, y2 // supersample, supersample, x2 // supersample,
                                                   supersample).mean(axis=(2, 4))
        masks = {b: m[:, :y2:supersample, :x2:supersample] for b, m in masks.items()}
    rng = np.random.default_rng(session.seed if seed is None else seed)
    intensity = intensity + rng.normal(scale=noise, size=intensity.shape)
    image = np.clip(intensity * 4095, 0, 4095).astype(np.uint16)
    origin = lo + np.array([spacing[0] / 2 - fine[0] / 2, spacing[1] / 2 - fine[1] / 2, 0.0])

    knee_axis = -R_femur[:, 1]                                   # right-pointing knee flexion axis
    s_t, R_t, _ = maps["tibia_r"]
    landmarks = {
        "RHJC": hjc, "RKJC": kjc, "RAJC": ajc,
        "femoral_head_centre": hjc, "femoral_head_radius": ref["femoral_head_radius"] / 1000.0 * s_femur,
        "knee_axis": knee_axis, "tibial_axis": unit(kjc - ajc),
        "ankle_axis": unit(R_t @ ICL_REFERENCE["ankle_axis"]), "ankle_centre": s_t * R_t @ ref["ankle_centre"]
        + maps["tibia_r"][2],
    }
    for n in ("RASIS", "LASIS", "RPSIS", "LPSIS"):
        landmarks[n] = s_p * R_p @ pelvis_icl[n] + t_p
    return MriPhantom(image=image, spacing=spacing, origin=origin, T_lab_mri=T_lab_mri, landmarks=landmarks,
                      masks=masks, meshes=meshes)


def _pelvis_landmarks_icl() -> dict[str, np.ndarray]:
    """ASIS (most anterior) and PSIS (most posterior, upper half) vertices of each hemipelvis, ICL frame (m),
    and the right hip centre; mapped to PiG pelvis axes (X anterior, Y left, Z up)."""
    vertices, _ = load_icl_bone("pelvis")
    mid = np.median(vertices[:, 0])
    hip = ICL_REFERENCE["hip_centre"] / 1000.0
    out = {}
    for side, select in (("R", vertices[:, 0] > mid + 0.04), ("L", vertices[:, 0] < mid - 0.04)):
        q = vertices[select]
        out[side + "ASIS"] = q[np.argmax(q[:, 1])]
        top = q[q[:, 2] > hip[2] + 0.02]
        out[side + "PSIS"] = top[np.argmin(top[:, 1])]
    out["RHJC"] = hip
    return {k: _ICL_TO_PIG @ v for k, v in out.items()}


def write_phantom(phantom: MriPhantom, folder: str | Path) -> Path:
    """Write ``folder/mri.npz`` (image, spacing, origin, T_lab_mri) and ``folder/mri_landmarks.json`` (mm)."""
    import json

    from ..io._atomic import atomic_output

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_output(folder / "mri.npz") as temporary:
        np.savez_compressed(temporary, image=phantom.image, spacing=phantom.spacing, origin=phantom.origin,
                            T_lab_mri=phantom.T_lab_mri)
    marks = {k: (np.asarray(v) * (1000.0 if "axis" not in k else 1.0)).tolist() for k, v in phantom.landmarks.items()}
    with atomic_output(folder / "mri_landmarks.json") as temporary:
        temporary.write_text(json.dumps({"units": "mm (axes: unit vectors)", "frame": "scanner = true pelvis frame "
                                         "of the first static frame (X anterior, Y left, Z up)",
                                         "landmarks": marks}, indent=2) + "\n")
    return folder / "mri.npz"
