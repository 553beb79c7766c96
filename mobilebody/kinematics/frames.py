"""Vectorised frame geometry: unit vectors, axis frames, the chord function, Cardan angles, elementary rotations.

Arrays are time first: points ``(T, 3)``, rotations ``(T, 3, 3)`` whose columns are the segment axes expressed in
the lab (``R_lab_segment``).  All functions broadcast over leading axes; no loop over frames.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unit", "axes", "chord", "cardan_yxz", "cardan_yxz_between", "rotation_angle", "angle_about", "rot_x",
           "rot_y", "rot_z", "unwrap_angles", "relative", "to_local", "to_lab"]


def unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|`` along the last axis (NaN where ``v`` is NaN or zero)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def axes(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Stack three axis vectors ``(..., 3)`` as the columns of ``(..., 3, 3)`` rotations."""
    return np.stack([x, y, z], axis=-1)


def long_axis_frame(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Frame (T, 3, 3) with Z along ``z`` exactly and Y the vector ``y`` made normal to it (X = Y × Z): a segment
    frame from its long axis and its flexion axis, the long axis primary."""
    z = unit(z)
    x = unit(np.cross(y, z))
    return axes(x, np.cross(z, x), z)


def chord(joint_marker: np.ndarray, top_joint: np.ndarray, stick: np.ndarray, offset: float | np.ndarray,
          beta: float | np.ndarray = 0.0) -> np.ndarray:
    """Plug-in-Gait's chord function: the joint centre ``J`` with ``|J − M| = offset``, ``∠(top, J, M) = 90°``.

    ``J`` lies in the plane of the joint marker ``M``, the proximal joint centre ``top`` and the wand/stick
    marker, on the side away from the stick; ``beta`` (ThighRotation / ShankRotation offsets) turns it out of
    that plane about the line ``M → top``.  With ``X = top − M``, ``E = X × (X × (stick − M))/|…|``:

        J = M + X · offset² / |X|² + R_X(β) E · offset · √(1 − offset² / |X|²)

    Parameters
    ----------
    joint_marker, top_joint, stick : ndarray, shape (T, 3), m
    offset : float, m
        (joint width + marker diameter) / 2.
    beta : float, rad
    """
    X = top_joint - joint_marker
    T = stick - joint_marker
    E = unit(np.cross(X, np.cross(X, T)))
    length2 = np.einsum("...i,...i->...", X, X)[..., None]
    along = offset * offset / length2
    across = offset * np.sqrt(np.maximum(1.0 - along, 0.0))
    if np.any(beta != 0):
        n = unit(X)
        E = np.cos(beta) * E + np.sin(beta) * np.cross(n, E)
    return joint_marker + X * along + E * across


def cardan_yxz(R: np.ndarray) -> np.ndarray:
    """Angles ``(y, x, z)`` with ``R = R_y(y) R_x(x) R_z(z)`` (rotations about Y, then X′, then Z″), ``(..., 3)``."""
    x = np.arcsin(np.clip(-R[..., 1, 2], -1.0, 1.0))
    y = np.arctan2(R[..., 0, 2], R[..., 2, 2])
    z = np.arctan2(R[..., 1, 0], R[..., 1, 1])
    return np.stack([y, x, z], axis=-1)


def cardan_yxz_between(R_lab_parent: np.ndarray, R_lab_child: np.ndarray) -> np.ndarray:
    """``cardan_yxz(R_parentᵀ R_child)`` computing only the five entries it needs (dot products of axes)."""
    def entry(i: int, j: int) -> np.ndarray:
        return np.einsum("...k,...k->...", R_lab_parent[..., :, i], R_lab_child[..., :, j])

    x = np.arcsin(np.clip(-entry(1, 2), -1.0, 1.0))
    y = np.arctan2(entry(0, 2), entry(2, 2))
    z = np.arctan2(entry(1, 0), entry(1, 1))
    return np.stack([y, x, z], axis=-1)


def _rotation(angle, i: int, j: int) -> np.ndarray:
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle) -> np.ndarray:
    """Rotation about X by ``angle`` (rad); broadcasts, shape ``angle.shape + (3, 3)``."""
    return _rotation(angle, 1, 2)


def rot_y(angle) -> np.ndarray:
    """Rotation about Y by ``angle`` (rad)."""
    return _rotation(angle, 2, 0)


def rot_z(angle) -> np.ndarray:
    """Rotation about Z by ``angle`` (rad)."""
    return _rotation(angle, 0, 1)


def relative(R_lab_parent: np.ndarray, R_lab_child: np.ndarray) -> np.ndarray:
    """``R_parent_child = R_lab_parentᵀ R_lab_child``."""
    return np.swapaxes(R_lab_parent, -1, -2) @ R_lab_child


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation between two frames, ``arccos((tr(R_aᵀ R_b) − 1)/2)``, per frame."""
    M = relative(R_a, R_b)
    return np.arccos(np.clip((np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0))


def angle_about(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angle (rad) from ``a`` to ``b`` about the unit ``axis`` (..., 3): between their projections on the
    plane normal to it, positive by the right-hand rule about the axis."""
    a = a - np.sum(a * axis, axis=-1, keepdims=True) * axis
    b = b - np.sum(b * axis, axis=-1, keepdims=True) * axis
    return np.arctan2(np.sum(np.cross(a, b) * axis, axis=-1), np.sum(a * b, axis=-1))


def to_local(R: np.ndarray, origin: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Coordinates of lab ``point`` in the frame (``R``, ``origin``): ``Rᵀ (point − origin)``."""
    return np.einsum("...ji,...j->...i", R, point - origin)


def to_lab(R: np.ndarray, origin: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Lab coordinates of ``local`` given in the frame (``R``, ``origin``): ``origin + R local``."""
    return origin + np.einsum("...ij,...j->...i", R, local)


def unwrap_angles(angles: np.ndarray) -> np.ndarray:
    """Remove 2π jumps along time (axis 0) in each component; NaN frames are skipped (the next valid frame is
    unwrapped against the last valid one)."""
    out = np.array(angles, dtype=float)
    flat = out.reshape(out.shape[0], -1)
    if np.isfinite(flat).all():
        step = np.diff(flat, axis=0)
        flat[1:] -= 2 * np.pi * np.cumsum(np.round(step / (2 * np.pi)), axis=0)
        return out
    for j in range(flat.shape[1]):   # over components (≤ 3), not frames
        ok = np.isfinite(flat[:, j])
        if ok.sum() > 1:
            values = flat[ok, j]
            values[1:] -= 2 * np.pi * np.cumsum(np.round(np.diff(values) / (2 * np.pi)))
            flat[ok, j] = values
    return out


def time_derivatives(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives along axis 0 (second-order central differences, one-sided ends)."""
    v = np.gradient(x, dt, axis=0, edge_order=2)
    return v, np.gradient(v, dt, axis=0, edge_order=2)


def angular_velocity(R: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity and acceleration (lab frame, (T, 3)) of a rotation series (T, 3, 3): ω̂ = Ṙ Rᵀ."""
    Rdot = np.gradient(R, dt, axis=0, edge_order=2)
    W = Rdot @ np.swapaxes(R, 1, 2)
    w = 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], -1)
    return w, np.gradient(w, dt, axis=0, edge_order=2)


# ------------------------------------------------------------------------------------ component-first arrays
# The fast paths keep vectors component first, ``(3, ..., T)``: ``v[0], v[1], v[2]`` are whole arrays (often
# contiguous rows), so a cross product or a norm is a few whole-array operations without axis handling, and one
# operation serves both sides of the body at once.  Frames are ``(3 axes, 3 components, ..., T)``: ``R[j]`` is
# axis j, i.e. ``R_lab_segment[..., :, j]``.  The results equal those of the time-first functions above to
# rounding (mostly the same operations in the same order).  Like ``np.cross`` these do not silence the warnings of
# 0/0 (the callers hold one ``np.errstate`` around a whole model).

def component_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a · b`` of component-first vectors (broadcasting): ``a[0] b[0] + a[1] b[1] + a[2] b[2]``, as one
    contraction (a single pass, no temporaries)."""
    return np.einsum("k...,k...->...", a, b)


def component_norm(v: np.ndarray) -> np.ndarray:
    """``|v|`` of component-first vectors."""
    return np.sqrt(component_dot(v, v))


def component_unit(v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``v / |v|`` of component-first vectors (NaN where ``v`` is NaN or zero), optionally written into ``out``."""
    return np.divide(v, component_norm(v), out=out)


def component_cross(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a × b`` of component-first vectors (broadcasting), optionally written into ``out``."""
    (a0, a1, a2), (b0, b1, b2) = a, b
    first = a1 * b2
    if out is None:
        out = np.empty((3,) + first.shape)
    x, y, z = out
    np.subtract(first, a2 * b1, out=x)
    np.subtract(a2 * b0, a0 * b2, out=y)
    np.subtract(a0 * b1, a1 * b0, out=z)
    return out


def component_long_axis_frame(z: np.ndarray, y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`long_axis_frame` of component-first vectors, as a component-first frame (optionally into ``out``)."""
    if out is None:
        out = np.empty((3,) + np.shape(z))
    z = component_unit(z, out=out[2])
    component_unit(component_cross(y, z), out=out[0])
    component_cross(z, out[0], out=out[1])
    return out


def component_chord(joint_marker: np.ndarray, top_joint: np.ndarray, stick: np.ndarray, offset, beta=None,
                    out: np.ndarray | None = None) -> np.ndarray:
    """:func:`chord` of component-first points ``(3, ..., T)``; ``offset`` and ``beta`` broadcast against one
    component (e.g. one value per side, shape ``(2, 1)``; ``beta`` None: no turn).  Where ``beta`` is zero the turn
    leaves ``E`` exactly as it is (``cos 0 = 1``, ``sin 0 = 0``), so one side may be turned and the other not.
    ``E`` comes from the expanded triple product, equal to :func:`chord`'s double cross product to rounding."""
    X = top_joint - joint_marker
    T = stick - joint_marker
    length2 = component_dot(X, X)
    E = X * component_dot(X, T)                 # X × (X × T) = X (X · T) − T |X|²: fewer operations, the same
    E -= T * length2                            # vector to rounding (1e-16 relative)
    E = component_unit(E)
    along = offset * offset / length2
    across = offset * np.sqrt(np.maximum(1.0 - along, 0.0))
    if beta is not None and np.any(np.asarray(beta) != 0):
        E = np.cos(beta) * E + np.sin(beta) * component_cross(component_unit(X), E)
    X *= along
    E *= across
    X += joint_marker
    return np.add(X, E, out=out)


def component_cardan_yxz_between(R_lab_parent: np.ndarray, R_lab_child: np.ndarray):
    """:func:`cardan_yxz_between` of component-first frames: the angles ``(y, x, z)`` as a tuple of arrays.

    The five entries of ``R_parentᵀ R_child`` it needs come from two contractions: the parent's axes with the
    child's Z (entries (0, 2), (1, 2), (2, 2)) and the parent's Y with the child's X and Y ((1, 0), (1, 1)).
    """
    with_child_z = np.einsum("ik...,k...->i...", R_lab_parent, R_lab_child[2])
    parent_y_with = np.einsum("k...,jk...->j...", R_lab_parent[1], R_lab_child[:2])
    x = np.arcsin(np.minimum(np.maximum(-with_child_z[1], -1.0), 1.0))       # clipped (as np.clip, NaN kept)
    y = np.arctan2(with_child_z[0], with_child_z[2])
    z = np.arctan2(parent_y_with[0], parent_y_with[1])
    return y, x, z


def unwrap_angles_in_place(angles: np.ndarray) -> np.ndarray:
    """:func:`unwrap_angles` written into ``angles`` (time axis 0, any trailing axes), every component at once.

    NaN samples are skipped as there: each valid sample is unwrapped against the last valid one before it.  The
    values equal those of :func:`unwrap_angles` (the same steps, turns and cumulative sums; the zero turns at NaN
    samples change no sum).  Angles without NaN and without a step of half a turn, the usual case, are checked a
    stretch of frames at a time and left as they are.
    """
    if finite_without_turns(angles):
        return angles
    finite = np.isfinite(angles)
    if finite.all():
        step = np.diff(angles, axis=0)
    else:
        shape = (-1,) + (1,) * (angles.ndim - 1)
        last_valid = np.maximum.accumulate(np.where(finite, np.arange(angles.shape[0]).reshape(shape), -1), axis=0)
        previous = np.concatenate([np.full((1,) + angles.shape[1:], -1), last_valid[:-1]])
        earlier = np.take_along_axis(angles, np.maximum(previous, 0), axis=0)
        step = np.where(finite & (previous >= 0), angles - earlier, 0.0)[1:]
    turns = np.round(step / (2 * np.pi))
    if turns.any():
        angles[1:] -= 2 * np.pi * np.cumsum(turns, axis=0)
    return angles


def finite_without_turns(angles: np.ndarray, stretch: int = 4096) -> bool:
    """Whether ``angles`` (time axis 0) hold no NaN and no step that :func:`unwrap_angles` would turn back (so that
    unwrapping leaves them as they are): every step below 3 rad, so that ``round(step / 2π)`` is zero (a NaN makes
    the step maximum NaN, failing the test); checked a stretch of frames at a time."""
    for start in range(0, angles.shape[0] - 1, stretch):
        step = np.diff(angles[start:start + stretch + 1], axis=0)
        if not (step.max() < 3.0 and step.min() > -3.0):
            return False
    return True
