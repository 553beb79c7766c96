"""Bone segmentation of an MRI stack with opencv (paper §4: "after the segmentation of a bone from the MRI images,
one obtains the surface as a scatter plot", Fig. 13a).

T1-weighted contrast: fatty marrow is bright, the cortical shell dark (no signal), soft tissue grey, air black.
The cortex is about as thin as an in-plane voxel, so its outer edge against soft tissue has almost no contrast
(partial volume blends marrow and cortex into soft-tissue grey).  The marrow is the reliable signal, so per slice:

1. marrow = intensity above the marrow threshold (Otsu between soft tissue and marrow, over the voxels brighter
   than the volume's Otsu air/tissue threshold), cleaned by a morphological opening, holes filled (contours
   filled with ``cv2.drawContours``);
2. the marrow contours (``cv2.findContours``, every boundary pixel) are refined to sub-pixel: the intensity
   profile along each contour point's in-plane normal is sampled and the crossing of the edge level located by
   linear interpolation.  The edge is the step from marrow to cortex, so its level is half-way between the
   marrow plateau (median of the marrow two voxels in from its edge) and the cortex (median over the contour
   points of the darkest sample within three voxels outward), :func:`edge_level`.  The mask's threshold lies
   between marrow and soft tissue, higher up the step: a blurred step crosses it inside the bone, by about a
   fifth of the voxel size along the normal (phantom, 2 × 2 × 4 mm voxels: 0.35–0.55 mm in-plane, 0.95–1.3 mm
   across the slices; at the edge level 0.12–0.26 and 0.5–0.77 mm, the rest because the darkest sample across
   a cortex as thin as a voxel is a partial volume, which puts the level a little high);
3. the bone surface is the marrow surface moved outward by the cortical thickness along the normal;
4. faces looking up or down (between slices) add points where the intensity crosses the edge level between
   the two slices, so the top of the talar dome or the distal condyles are sampled as densely as the sides, and
   the top of a plate too thin for the face to have an interior (the iliac crest) is sampled at all.

Bones are the 3-D connected components of the filled marrow masks; :func:`label_bones` names them from their
position along the superior axis (image z up, as in the MRI phantom and in scanner patient coordinates of a
supine leg scan).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from ..errors import MobileBodyError

_IN_PLANE = np.zeros((1, 3, 3), bool)
_IN_PLANE[0] = ndimage.generate_binary_structure(2, 1)
_BOX = np.ones((1, 3, 3), bool)

__all__ = ["Segmentation", "segment_bones", "marrow_threshold", "edge_level", "label_bones"]


@dataclass(frozen=True)
class Segmentation:
    """Bone surfaces segmented from an image stack (coordinates in metres, in the stack's frame)."""

    surfaces: dict                     # bone name → (N, 3) surface points, m
    normals: dict                      # bone name → (N, 3) outward in-plane unit normals
    masks: dict                        # bone name → (Z, Y, X) bool filled marrow mask
    threshold: float                   # marrow intensity level of the masks (image units)
    cortical_thickness: float          # m, the outward offset applied
    components: list = field(default_factory=list)   # per component: volume (m³), z range, assigned name
    edge: float = float("nan")         # intensity level of the sub-voxel marrow edges (image units)


def _otsu(values: np.ndarray) -> float:
    """Otsu's threshold of a 1-D sample (256-bin histogram), in the sample's units."""
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        raise MobileBodyError("image stack: constant intensity, nothing to segment")
    scaled = np.clip((values - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    level, _ = cv2.threshold(scaled.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return lo + (level + 0.5) / 255.0 * (hi - lo)


def marrow_threshold(image: np.ndarray) -> float:
    """Intensity between soft tissue and marrow: Otsu among the voxels above the air/tissue Otsu level."""
    values = np.asarray(image, dtype=float).ravel()
    values = values[np.isfinite(values)]
    if values.size < 100:
        raise MobileBodyError("image stack: fewer than 100 finite voxels")
    tissue = values[values > _otsu(values)]
    if tissue.size < 100:
        raise MobileBodyError("image stack: no tissue above the background level")
    return _otsu(tissue)


def edge_level(volume: np.ndarray, marrow: np.ndarray, contours: list) -> float:
    """Half-way between the marrow plateau and the cortex (see the module docstring, step 2).

    ``marrow``: the (Z, Y, X) filled marrow masks; ``contours``: per slice ``(k, pixels, normals)`` of its
    boundary.  Marrow too thin to have an interior gives its plateau from all its voxels.
    """
    interior = ndimage.binary_erosion(marrow, structure=_IN_PLANE, iterations=2)
    plateau = float(np.median(volume[interior if interior.any() else marrow]))
    steps = np.linspace(0.0, 3.0, 13)
    darkest = [_profiles(volume[k], pixels, normals, steps).min(axis=1) for k, pixels, normals in contours]
    if not darkest:
        raise MobileBodyError("image stack: the bone masks have no contour to find the marrow edge on")
    return 0.5 * (plateau + float(np.median(np.concatenate(darkest))))


def _fill_slice(binary: np.ndarray, opening: int) -> np.ndarray:
    """Opened and hole-filled marrow of one slice (uint8 0/1)."""
    binary = binary.astype(np.uint8)
    if opening > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * opening + 1, 2 * opening + 1))
        binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(binary)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    return filled


def _slice_contours(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boundary pixels (x, y) of a slice's mask and their outward unit normals, from cv2 contour chains."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    points, normals = [], []
    for chain in contours:
        c = chain[:, 0, :].astype(float)
        if len(c) < 5:
            continue
        # tangent by central differences over two neighbours (smoother than one); cv2 outer contours run
        # counter-clockwise in image coordinates (y down), so the outward normal is the tangent turned by +90°
        tangent = np.roll(c, -2, axis=0) - np.roll(c, 2, axis=0)
        normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
        length = np.linalg.norm(normal, axis=1)
        ok = length > 0
        normal = normal[ok] / length[ok, None]
        c = c[ok]
        # orientation check: the normal must point out of the mask (holes run the other way)
        probe = np.rint(c + 1.5 * normal).astype(int)
        inside = mask[np.clip(probe[:, 1], 0, mask.shape[0] - 1), np.clip(probe[:, 0], 0, mask.shape[1] - 1)] > 0
        if inside.mean() > 0.5:
            normal = -normal
        points.append(c)
        normals.append(normal)
    if not points:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(points), np.concatenate(normals)


def _profiles(image_slice: np.ndarray, pixels: np.ndarray, normals: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Bilinearly sampled intensity (N, S) at ``steps`` pixels along each boundary pixel's (x, y) normal."""
    samples = pixels[:, None, :] + steps[None, :, None] * normals[:, None, :]          # (N, S, 2) x, y
    return ndimage.map_coordinates(image_slice, [samples[..., 1].ravel(), samples[..., 0].ravel()], order=1,
                                   mode="nearest").reshape(samples.shape[:2])


def _subpixel_edges(image_slice: np.ndarray, pixels: np.ndarray, normals: np.ndarray, level: float,
                    reach: float = 2.0) -> np.ndarray:
    """Move each boundary pixel along its normal to the crossing of ``level`` (linear interpolation of the
    bilinearly sampled profile from −reach to +reach pixels); pixels without a crossing keep a half-pixel shift."""
    steps = np.linspace(-reach, reach, int(8 * reach) + 1)
    profile = _profiles(image_slice, pixels, normals, steps)
    above = profile >= level
    # the first inside → outside crossing at or after the boundary pixel
    start = np.searchsorted(steps, 0.0)
    falls = above[:, :-1] & ~above[:, 1:]
    falls[:, :max(start - 2, 0)] = False
    has = falls.any(axis=1)
    k = np.argmax(falls, axis=1)
    rows = np.arange(len(pixels))
    p0, p1 = profile[rows, k], profile[rows, np.minimum(k + 1, len(steps) - 1)]
    frac = np.clip((p0 - level) / np.where(p0 != p1, p0 - p1, 1.0), 0.0, 1.0)
    offset = np.where(has, steps[k] + frac * (steps[1] - steps[0]), 0.5)
    return pixels + offset[:, None] * normals


def _cap_points(mask: np.ndarray, volume: np.ndarray, level: float, spacing: np.ndarray, origin: np.ndarray,
                cortical_thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Surface points of the faces that look up or down (the top of the talar dome, the distal condyles, the top
    of the femoral head), which slice contours miss: every pixel inside on slice k and outside on slice k ± 1,
    at the height where the intensity crosses the edge level between the two slices, moved by the cortical
    thickness along z; the face's one-pixel rim is left out (it lies on steep walls the contours cover) except
    where the face is too thin to have an interior."""
    if not mask.any():
        return np.zeros((0, 3)), np.zeros((0, 3))
    # the bone's bounding box and a voxel round it: the morphology runs on the bone, not on the whole stack
    box = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in ndimage.find_objects(mask.astype(np.uint8))[0])
    mask, volume = mask[box], volume[box]
    origin = origin + spacing * np.array([box[2].start, box[1].start, box[0].start])
    points, normals = [], []
    for step in (1, -1):                        # +1: the face looks up (outside above), −1: down
        inside = mask[:-1] if step == 1 else mask[1:]
        outside = ~mask[1:] if step == 1 else ~mask[:-1]
        # only the interior of such a face: on a steep wall the exposed rim is a pixel wide and its points would sit
        # half a pixel off the surface.  But where the face is a pixel or two wide with no bone on the next slice
        # within a pixel — the top of a thin plate such as the iliac crest by the PSIS — the rim is all the face there
        # is, and without it the plate's top was missing (up to 5 mm of the PSIS's height on the phantom)
        face = inside & outside
        exposed = ndimage.binary_erosion(face, structure=_IN_PLANE)
        beyond = mask[1:] if step == 1 else mask[:-1]
        thin = ~ndimage.binary_dilation(beyond, structure=_BOX) & ~ndimage.binary_dilation(exposed, structure=_BOX)
        exposed |= face & thin
        k, j, i = np.nonzero(exposed)
        if step == -1:
            k = k + 1
        if k.size == 0:
            continue
        a, b = volume[k, j, i].astype(float), volume[k + step, j, i].astype(float)
        frac = np.clip((a - level) / np.where(a != b, a - b, 1.0), 0.0, 1.0)
        z = origin[2] + spacing[2] * (k + step * frac) + step * cortical_thickness
        points.append(np.column_stack([origin[0] + spacing[0] * i, origin[1] + spacing[1] * j, z]))
        normals.append(np.tile([0.0, 0.0, float(step)], (k.size, 1)))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(points), np.concatenate(normals)


def segment_bones(image: np.ndarray, spacing, origin, *, threshold: float | None = None,
                  cortical_thickness: float = 0.002, min_volume: float = 2e-6, opening_mm: float = 2.0,
                  names: bool = True) -> Segmentation:
    """Segment the bones of ``image`` (Z, Y, X) with voxel ``spacing`` (dx, dy, dz, m) and ``origin`` (centre of
    voxel (0, 0, 0), m) into surface point clouds (see the module docstring).

    ``min_volume`` (m³) drops small components (vessels, noise); with ``names`` the components are named by
    :func:`label_bones`, otherwise ``bone1``, ``bone2``, … by decreasing volume.
    """
    image = np.asarray(image)
    if image.ndim != 3 or min(image.shape) < 2:
        raise MobileBodyError(f"image stack must be 3-D with at least 2 voxels per axis, got shape {image.shape}")
    spacing = np.asarray(spacing, dtype=float)
    origin = np.asarray(origin, dtype=float)
    if spacing.shape != (3,) or not np.all(spacing > 0) or not np.all(np.isfinite(spacing)):
        raise MobileBodyError(f"image stack: voxel spacing must be three positive lengths (m), got {spacing}")
    volume = image.astype(np.float32)
    level = marrow_threshold(volume) if threshold is None else float(threshold)
    opening = int(round(opening_mm / 1000.0 / min(spacing[0], spacing[1]) / 2))
    marrow = np.stack([_fill_slice(volume[k] > level, opening) for k in range(volume.shape[0])]).astype(bool)
    labels, n = ndimage.label(marrow)
    if n == 0:
        raise MobileBodyError(f"image stack: no voxel above the marrow threshold {level:.4g}")
    voxel = float(np.prod(spacing))
    sizes = np.bincount(labels.ravel())[1:] * voxel
    keep = [c + 1 for c in np.argsort(-sizes) if sizes[c] >= min_volume]
    if not keep:
        raise MobileBodyError(f"image stack: no bone component of at least {min_volume * 1e6:.1f} cm³ "
                              f"(largest {sizes.max() * 1e6:.2f} cm³)")
    objects = ndimage.find_objects(labels)
    z_of = origin[2] + spacing[2] * np.arange(volume.shape[0])
    info = [dict(label=int(c), volume=float(sizes[c - 1]), z_min=float(z_of[objects[c - 1][0].start]),
                 z_max=float(z_of[objects[c - 1][0].stop - 1]), **_shape(labels, objects[c - 1], c, spacing))
            for c in keep]
    assignment = label_bones(info) if names else {f"bone{i + 1}": [d["label"]] for i, d in enumerate(info)}
    for d in info:
        d["name"] = next((k for k, v in assignment.items() if d["label"] in v), None)

    masks = {name: np.isin(labels, members) for name, members in assignment.items()}
    contours = {name: [(k, *_slice_contours(mask[k])) for k in np.flatnonzero(mask.any(axis=(1, 2)))]
                for name, mask in masks.items()}
    contours = {name: [c for c in chains if len(c[1])] for name, chains in contours.items()}
    edge = edge_level(volume, np.logical_or.reduce(list(masks.values())),
                      [c for chains in contours.values() for c in chains])
    surfaces, normals = {}, {}
    for name, mask in masks.items():
        pts, nrm = [], []
        for k, pixels, normal in contours[name]:
            xy = _subpixel_edges(volume[k], pixels, normal, edge) + (cortical_thickness / spacing[:2]) * normal
            pts.append(np.column_stack([origin[0] + spacing[0] * xy[:, 0], origin[1] + spacing[1] * xy[:, 1],
                                        np.full(len(xy), z_of[k])]))
            nrm.append(np.column_stack([normal, np.zeros(len(normal))]))
        caps, cap_normals = _cap_points(mask, volume, edge, spacing, origin, cortical_thickness)
        surfaces[name] = np.concatenate(pts + [caps])
        normals[name] = np.concatenate(nrm + [cap_normals])
    return Segmentation(surfaces, normals, masks, level, cortical_thickness, info, edge)


def _shape(labels: np.ndarray, box: tuple, label: int, spacing: np.ndarray) -> dict:
    """A component's length along its principal axis (that of a uniform rod with the same spread, m) and its
    elongation (principal spread over the second)."""
    index = np.argwhere(labels[box] == label)
    if len(index) < 3:
        return {"length": 0.0, "elongation": 1.0}
    spread = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov((index * spacing[::-1]).T)), 0.0))[::-1]
    return {"length": float(np.sqrt(12.0) * spread[0]), "elongation": float(spread[0] / max(spread[1], 1e-9))}


def label_bones(components: list[dict]) -> dict[str, list[int]]:
    """Name connected components of a lower-limb scan (z superior) by their extent.

    Long bones are more than 25 cm long along their principal axis and at least three times longer than wide
    (a flexed knee's tibia lies obliquely; without ``length`` and ``elongation`` in a component, its vertical
    extent counts): the highest is the femur, the next the tibia.  Components starting above the femoral
    shaft's upper fifth or reaching above the femoral head are pelvis (hemipelves, sacrum: a small subject's
    ischium reaches below that fifth); below the tibia's distal end the one reaching highest
    is the talus, the largest remaining one the calcaneus, the others (midfoot, metatarsals) ``forefoot``;
    anything else is ``other``.
    """
    def is_long(d):
        if "length" in d:
            return d["length"] > 0.25 and d["elongation"] > 3.0
        return d["z_max"] - d["z_min"] > 0.25

    long_bones = sorted((d for d in components if is_long(d)), key=lambda d: -d["z_max"])
    out: dict[str, list[int]] = {}
    used: set[int] = set()
    if long_bones:
        femur = long_bones[0]
        out["femur"] = [femur["label"]]
        used.add(femur["label"])
        top = femur["z_max"] - 0.2 * (femur["z_max"] - femur["z_min"])
        pelvis = [d["label"] for d in components
                  if d["label"] not in used and (d["z_min"] > top or d["z_max"] > femur["z_max"])]
        if pelvis:
            out["pelvis"] = pelvis
            used.update(pelvis)
        if len(long_bones) > 1:
            tibia = long_bones[1]
            out["tibia"] = [tibia["label"]]
            used.add(tibia["label"])
            foot = [d for d in components if d["label"] not in used and d["z_max"] < tibia["z_min"] + 0.05]
            if foot:
                talus = max(foot, key=lambda d: d["z_max"])
                out["talus"] = [talus["label"]]
                used.add(talus["label"])
                rest = [d for d in foot if d["label"] not in used]
                if rest:
                    calcaneus = max(rest, key=lambda d: d["volume"])
                    out["calcaneus"] = [calcaneus["label"]]
                    used.add(calcaneus["label"])
                    forefoot = [d["label"] for d in foot if d["label"] not in used]
                    if forefoot:
                        out["forefoot"] = forefoot
                        used.update(forefoot)
    other = [d["label"] for d in components if d["label"] not in used]
    if other:
        out["other"] = other
    if not out:
        raise MobileBodyError("image stack: no bone components to name")
    return out
