"""MRI pipeline: opencv segmentation of a phantom stack and the landmark fits, with the sub-voxel edge
refinement (vectorised over all contour points of a slice) against a per-point loop of the same computation."""

from __future__ import annotations

import numpy as np
from _timing import seconds
from scipy import ndimage

from mobilebody.mri.landmarks import extract_landmarks
from mobilebody.mri.segmentation import _slice_contours, _subpixel_edges, marrow_threshold, segment_bones
from mobilebody.synthetic import generate
from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, mri_phantom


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


def main():
    phantom = mri_phantom(generate(3, strides=2))
    voxels = phantom.image.size
    segmentation = None

    def run():
        nonlocal segmentation
        segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)

    t_seg = seconds(run, repeat=2)
    t_lm = seconds(lambda: extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION))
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


if __name__ == "__main__":
    main()
