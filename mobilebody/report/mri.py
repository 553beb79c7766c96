"""Figures of MRI bone fits: the femoral-head scatter plot with its fitted superquadric (paper Fig. 13) and each
bone's surface with its functional landmarks (Figs. 14–17), in patient axes (x anterior, y left, z superior)."""

from __future__ import annotations

import numpy as np

from ..errors import MobileBodyError

__all__ = ["head_fit_figure", "bone_landmarks_figure", "landmark_figures"]

_VIEWS = (("frontal (from the front)", 1, 2, "left (mm)", "superior (mm)"),
          ("sagittal (from the right)", 0, 2, "anterior (mm)", "superior (mm)"),
          ("transverse (from above)", 1, 0, "left (mm)", "anterior (mm)"))


def _subsample(points: np.ndarray, n: int = 6000) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.random.default_rng(0).choice(len(points), n, replace=False)]


def head_fit_figure(points: np.ndarray, femur, M: np.ndarray, title: str = "femoral head"):
    """Fig. 13: (a) the head's surface scatter plot, (b) the fitted superquadric and sphere centre.  ``points``
    in the source frame (m), ``femur`` its :class:`~mobilebody.mri.landmarks.BoneLandmarks`, ``M`` source →
    patient axes."""
    from matplotlib.figure import Figure

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.shapes import fit_superquadric, superquadric_surface

    marks = femur.landmarks
    centre = M @ marks.get("femoral_head_centre_sphere", marks["femoral_head_centre"]).value
    chosen = M @ marks["femoral_head_centre"].value
    radius = float(marks["femoral_head_radius"].value)
    p = points @ M.T
    cap = p[np.linalg.norm(p - centre, axis=1) < radius + 0.004]
    fig = Figure(figsize=(11, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    c = _subsample(cap, 3000) * 1000
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=1, c=c[:, 2], cmap="viridis")
    ax.set_title("(a) scatter plot of the segmented head", fontsize=9)
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=0.5, color="0.6")
    try:
        sq = fit_superquadric(cap)
        X, Y, Z = superquadric_surface(sq, 30)
        ax.plot_wireframe(X * 1000, Y * 1000, Z * 1000, color="tab:red", lw=0.4)
        text = (f"superquadric: semi-axes {', '.join(f'{a * 1000:.1f}' for a in sq.semi_axes)} mm, "
                f"ε {sq.eps1:.2f}/{sq.eps2:.2f}, rms {sq.rms * 1000:.2f} mm")
    except MobileBodyError as error:  # the figure documents a failed fit instead of hiding it
        text = f"superquadric fit failed: {error}"
    ax.scatter(*(centre * 1000), color="k", s=30)
    ax.scatter(*(chosen * 1000), color="tab:red", marker="x", s=40)
    ax.set_title(f"(b) superquadric fit; ● sphere centre; × used: {marks['femoral_head_centre'].method}", fontsize=8)
    for axis in fig.axes:
        axis.set_xlabel("x (mm)", fontsize=7)
        axis.set_ylabel("y (mm)", fontsize=7)
        axis.set_zlabel("z (mm)", fontsize=7)
        axis.tick_params(labelsize=6)
    fig.suptitle(f"{title}: sphere radius {radius * 1000:.1f} mm, rms {marks['femoral_head_radius'].rms * 1000:.2f} mm;"
                 f" {text}", fontsize=9)
    return fig


def bone_landmarks_figure(points: np.ndarray, bone, M: np.ndarray, title: str):
    """A bone's surface (three orthogonal projections) with its point landmarks and axes (patient axes, mm)."""
    from matplotlib.figure import Figure

    p = _subsample(points @ M.T) * 1000
    fig = Figure(figsize=(11.69, 4.6))
    marks = {k: v for k, v in bone.landmarks.items() if v.kind in ("point", "axis")}
    for k, (label, i, j, xl, yl) in enumerate(_VIEWS):
        ax = fig.add_subplot(1, 3, k + 1)
        ax.scatter(p[:, i], p[:, j], s=0.3, color="0.7")
        for n, (name, mark) in enumerate(marks.items()):
            colour = f"C{n % 10}"
            if mark.kind == "point":
                q = M @ mark.value * 1000
                ax.plot(q[i], q[j], "o", color=colour, ms=4, label=name)
            else:
                centre = M @ mark.point * 1000
                d = M @ mark.value * 60.0
                ax.plot([centre[i] - d[i], centre[i] + d[i]], [centre[j] - d[j], centre[j] + d[j]], "-",
                        color=colour, lw=1.5, label=name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel(xl, fontsize=8)
        ax.set_ylabel(yl, fontsize=8)
        ax.tick_params(labelsize=7)
    fig.axes[-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(right=0.82, wspace=0.3)
    return fig


def landmark_figures(source) -> dict:
    """Figures for a :class:`~mobilebody.mri.sources.MriSource` with surfaces: the head fit (Fig. 13) and one
    landmark figure per bone; file-name stem → Figure."""
    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.landmarks import orientation_matrix

    M = orientation_matrix(source.orientation)
    names = {"femur": ("femur",), "pelvis": ("pelvis",), "tibia": ("tibia",),
             "foot": ("talus", "calcn", "calcaneus", "forefoot")}
    figures = {}
    for bone, marks in source.landmarks.items():
        parts = [v for k, v in source.surfaces.items() if k.lower().startswith(names[bone])]
        if not parts:
            continue
        # the foot's landmarks (contacts, Chopart) lie on all its bones; other bones show their first surface
        points = np.vstack(parts) if bone == "foot" else parts[0]
        figures[f"{bone}_landmarks"] = bone_landmarks_figure(points, marks, M, f"{bone}: functional landmarks "
                                                             f"(paper §4, {source.path.name})")
        if bone == "femur":
            figures["femoral_head_fit"] = head_fit_figure(points, marks, M)
    return figures
