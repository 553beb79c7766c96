"""MRI pipeline: opencv segmentation of a phantom stack and the landmark fits, with the sub-voxel edge
refinement (vectorised over all contour points of a slice) against a per-point loop of the same computation;
the knee coupling from an extended and a flexed scan, with its ICP (k-d tree pairing) against the same ICP pairing
points by brute force; the acetabulum search from a guess 30 mm off (sphere-shell counts on a grid, then the local
fit) against the former 3 × 3 × 3 grid of local fits."""

from __future__ import annotations

import numpy as np
from _timing import seconds
from scipy import ndimage

from mobilebody.errors import MobileBodyError
from mobilebody.mri.landmarks import _acetabulum, _clean, _support, extract_landmarks
from mobilebody.mri.registration import icp, knee_coupling, rigid_transform
from mobilebody.mri.segmentation import _slice_contours, _subpixel_edges, marrow_threshold, segment_bones
from mobilebody.synthetic import generate
from mobilebody.synthetic.mri import ICL_REFERENCE, KNEE_SCAN_BONES, PHANTOM_ORIENTATION, load_icl_bone, mri_phantom


def _edges_per_point(image_slice, pixels, normals, level, reach=2.0):
    """The naive version: one profile per contour point."""
    steps = np.linspace(-reach, reach, int(8 * reach) + 1)
    out = []
    for p, n in zip(pixels, normals):
        xy = p[None, :] + steps[:, None] * n[None, :]
        profile = ndimage.map_coordinates(image_slice, [xy[:, 1], xy[:, 0]], order=1, mode="nearest")
        above = profile >= level
        falls = np.flatnonzero(above[:-1] & ~above[1:])
        falls = falls[falls >= max(np.searchsorted(steps, 0.0) - 2, 0)]
        if falls.size:
            k = falls[0]
            frac = np.clip((profile[k] - level) / (profile[k] - profile[k + 1]), 0.0, 1.0)
            out.append(p + (steps[k] + frac * (steps[1] - steps[0])) * n)
        else:
            out.append(p + 0.5 * n)
    return np.array(out)


def _icp_brute_force(source, target, iterations, keep=0.8):
    """The naive version: nearest target point of every source point from the full distance matrix."""
    R, t = np.eye(3), np.zeros(3)
    for _ in range(iterations):
        moved = source @ R.T + t
        best = np.empty(len(moved), dtype=np.int64)
        for start in range(0, len(moved), 500):
            chunk = moved[start:start + 500]
            best[start:start + 500] = np.argmin(((chunk[:, None, :] - target[None]) ** 2).sum(axis=2), axis=1)
        distance = np.linalg.norm(moved - target[best], axis=1)
        kept = distance <= np.quantile(distance, keep)
        _, R, t = rigid_transform(source[kept], target[best[kept]])
    return R, t


def _acetabulum_local_grid(points, guess, head_radius, search=0.012):
    """The former search: local fits from the 27 seeds of a 3 × 3 × 3 grid ``search`` apart, the best supported."""
    offsets = np.stack(np.meshgrid(*[np.array([-search, 0.0, search])] * 3, indexing="ij"), -1).reshape(-1, 3)
    fits = []
    for offset in offsets:
        try:
            fits.append(_acetabulum(points, guess + offset, head_radius))
        except MobileBodyError:         # a seed without a cup nearby: the next one
            continue
    return max(fits, key=lambda f: _support(points, f))


def _acetabulum_searches():
    """Both searches on the ICL pelvis from 8 guesses 30 mm off its right cup (seeded directions): the time per
    search, the misses (more than 2 mm from the fit started at STAPLE's hip centre) and the worst distance."""
    vertices, _ = load_icl_bone("pelvis")
    pelvis, head_radius = _clean(vertices, "pelvis"), ICL_REFERENCE["femoral_head_radius"] / 1000.0
    reference = _acetabulum(pelvis, ICL_REFERENCE["hip_centre"] / 1000.0, head_radius)
    directions = np.random.default_rng(1).normal(size=(8, 3))
    guesses = reference.centre + 0.030 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    out = {}
    for name, search in (("shell counts", lambda g: _acetabulum(pelvis, g, head_radius, search=0.036)),
                         ("3x3x3 local fits", lambda g: _acetabulum_local_grid(pelvis, g, head_radius))):
        fits = []
        t = seconds(lambda: fits.extend(search(g) for g in guesses)) / len(guesses)
        miss = [float(np.linalg.norm(f.centre - reference.centre)) for f in fits]
        out[name] = (t, sum(m > 0.002 for m in miss), max(miss))
    return out


def main():
    session = generate(3, strides=2)
    phantom = mri_phantom(session)
    voxels = phantom.image.size
    segmentation = None

    def run():
        nonlocal segmentation
        segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)

    t_seg = seconds(run, repeat=2)
    t_lm = seconds(lambda: extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION, segmentation.normals))
    points = sum(len(v) for v in segmentation.surfaces.values())
    print(f"segmentation of a {phantom.image.shape} stack ({voxels / 1e6:.1f} M voxels): {t_seg:.2f} s "
          f"({voxels / t_seg / 1e6:.1f} M voxels/s, {points} surface points); landmarks of 5 bones {t_lm:.2f} s")
    # sub-voxel edges on the femur's widest slice: vectorised against the per-point loop
    volume = phantom.image.astype(np.float32)
    level = marrow_threshold(volume)
    mask = segmentation.masks["femur"]
    k = int(np.argmax(mask.sum(axis=(1, 2))))
    slices = [kk for kk in range(mask.shape[0]) if mask[kk].any()][::10]
    work = [(volume[kk], *_slice_contours(mask[kk])) for kk in slices]
    t_vec = seconds(lambda: [_subpixel_edges(im, p, n, level) for im, p, n in work], repeat=3)
    t_loop = seconds(lambda: [_edges_per_point(im, p, n, level) for im, p, n in work])
    same = max(np.abs(_subpixel_edges(im, p, n, level) - _edges_per_point(im, p, n, level)).max() for im, p, n in work)
    n_points = sum(len(p) for _, p, _ in work)
    print(f"sub-voxel edges, {n_points} contour points on {len(work)} femur slices (widest slice {k}): vectorised "
          f"{t_vec * 1000:.1f} ms, per-point loop {t_loop * 1000:.0f} ms ({t_loop / t_vec:.0f}x); "
          f"max difference {same:.1e} px")
    # knee coupling: the flexed scan's femur and tibia registered onto the extended scan's
    flexed = mri_phantom(session, knee_flexion=np.radians(40.0), bones=KNEE_SCAN_BONES)
    flexed_surfaces = segment_bones(flexed.image, flexed.spacing, flexed.origin).surfaces
    landmarks = extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION, segmentation.normals)
    t_coupling = seconds(lambda: knee_coupling(segmentation.surfaces, flexed_surfaces, landmarks, "R",
                                               PHANTOM_ORIENTATION))
    # one ICP from a 6 deg / 4 mm start (the tibia's start in the coupling is about that far off)
    source, target = flexed_surfaces["femur"], segmentation.surfaces["femur"]
    angle = np.radians(6.0)
    R0 = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    start = (source - source.mean(axis=0)) @ R0.T + source.mean(axis=0) + np.array([0.004, 0.0, 0.0])
    fit = icp(start, target)
    t_tree = seconds(lambda: icp(start, target), repeat=3) / fit.iterations
    rounds = 3
    t_brute = seconds(lambda: _icp_brute_force(start, target, rounds)) / rounds
    R_tree = icp(start, target, iterations=rounds, tolerance=-1.0).R
    R_brute, _ = _icp_brute_force(start, target, rounds)
    differ = np.degrees(np.arccos(np.clip((np.trace(R_brute.T @ R_tree) - 1) / 2, -1, 1)))
    print(f"knee coupling (two scans: femur and tibia ICP, landmarks of the flexed femur): {t_coupling:.2f} s; "
          f"femur ICP, {len(source)} onto {len(target)} points from 6 deg / 4 mm off, {fit.iterations} iterations, "
          f"per iteration: k-d tree {t_tree * 1000:.1f} ms, brute force {t_brute * 1000:.0f} ms "
          f"({t_brute / t_tree:.0f}x); after {rounds} iterations the rotations differ by {differ:.1e} deg")
    searches = _acetabulum_searches()
    (t_new, miss_new, worst_new), (t_old, miss_old, worst_old) = searches["shell counts"], searches["3x3x3 local fits"]
    print(f"acetabulum search on the ICL pelvis from 8 guesses 30 mm off: shell counts {t_new:.2f} s per search, "
          f"{miss_new} of 8 missed by over 2 mm (worst {worst_new * 1000:.1f} mm); 3x3x3 grid of local fits "
          f"{t_old:.2f} s, {miss_old} of 8 missed (worst {worst_old * 1000:.1f} mm); {t_old / t_new:.1f}x")


if __name__ == "__main__":
    main()
