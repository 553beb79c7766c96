"""An OpenSim model scaled to a subject as OpenSim's ScaleTool scales it: manual per-body scale factors, preserved
mass distribution, a subject mass.

Why: the C3D route gives one scale factor per segment (from the distances of our joint centres), and the muscle
analysis needs the subject's model.  Scaling here instead of running OpenSim's ScaleTool keeps OpenSim optional,
and matching its rules (OpenSim 4.6, ``ModelScaler`` with ``scaling_order manualScale`` and
``preserve_mass_distribution true``; ``Model::scale``) keeps our numbers those of the model OpenSim would use.
What each body's factors (sx, sy, sz) multiply, componentwise:

* everything expressed in that body's frame: the translations of the joint frames fixed in it (a joint's parent
  or child offset frame), its centre of mass, the locations of muscle path points on it (fixed and conditional),
  and the function values of its moving path points (each axis driven by a coordinate, as OpenSim's
  ``MovingPathPoint`` scales only those);
* a CustomJoint's translation functions (the knee's coupled translations of knee_angle): they are expressed in the
  joint's parent frame, so the PARENT body's factors scale them, each by ``|axis| · (sx, sy, sz)``
  (``SpatialTransform::scale``); a translation ``Linear(1, 0)`` is a degree of freedom (the pelvis translations)
  and is left alone.  Ground has no factors: frames and functions on ground are not scaled;
* the inertia about the centre of mass (``Body::scaleInertialProperties``, masses kept): by s² for a uniform factor;
  otherwise the body is taken for a cylinder about its smallest principal moment, its radius and length found from
  the moments, scaled, and the moments recomputed, the products scaled by sᵢ sⱼ;
* with a subject ``mass``, every body's mass and inertia then by the one ratio ``mass / total mass`` (the
  distribution of mass over the bodies is the generic model's);
* each muscle's ``optimal_fiber_length`` and ``tendon_slack_length`` by the ratio of its musculotendon length
  after to before scaling, both at the model's DEFAULT pose: ``Model::scale`` puts the model in its default
  configuration before ``preScale`` stores the lengths and recreates the system (default state) before
  ``postScale`` compares them, whatever pose the state was in.

Function changes are wrapped as OpenSim does, in a ``MultiplierFunction`` (:class:`~mobilebody.io.osim.Multiplier`;
an existing multiplier has its scale multiplied), so a scaled model reads the same as OpenSim's scaled file.
Markers, wrap objects and geometry are not part of the model representation and are not scaled.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from ...io.osim import Linear, Multiplier, OsimBody, OsimJoint, OsimModel, PathPoint, TransformAxis
from .paths import muscle_paths

__all__ = ["scale_model"]

#: SimTK's ``isNumericallyEqual`` tolerance (SignificantReal = ε^(7/8)), by which OpenSim decides a scale is uniform
_UNIFORM_TOLERANCE = np.finfo(float).eps ** 0.875
#: SimTK::Eps: a body this light has its inertia set to zero
_MASSLESS = np.finfo(float).eps
#: the muscle properties OpenSim's ``postScale`` multiplies by the path-length ratio
_LENGTH_PROPERTIES = ("optimal_fiber_length", "tendon_slack_length")


def _numerically_equal(a: float, b: float) -> bool:
    return abs(a - b) <= max(abs(a), abs(b), 1.0) * _UNIFORM_TOLERANCE


def _body_factors(model: OsimModel, factors: Mapping[str, float | Sequence[float]]) -> dict[str, np.ndarray]:
    """(sx, sy, sz) for every body of ``model`` (1 where not named); unknown names and bad factors are errors."""
    names = [b.name for b in model.bodies]
    unknown = [name for name in factors if name not in names]
    if unknown:
        raise ValueError(f"scale factors name bodies the model does not have: {unknown} (bodies: {names})")
    out = {name: np.ones(3) for name in names}
    for name, value in factors.items():
        xyz = np.asarray(value, float)
        if xyz.ndim == 0:
            xyz = np.full(3, float(xyz))
        if xyz.shape != (3,):
            raise ValueError(f"scale factor of body {name!r} must be one number or three (x, y, z), got {value!r}")
        if not np.all(np.isfinite(xyz) & (xyz > 0)):
            raise ValueError(f"scale factors must be positive and finite; body {name!r} has {xyz.tolist()}")
        out[name] = xyz
    return out


def _times(function: object, factor: float) -> object:
    """``function`` with its values multiplied by ``factor``, as OpenSim wraps it (a MultiplierFunction)."""
    if factor == 1.0:
        return function
    if isinstance(function, Multiplier):
        return Multiplier(function.function, function.scale * factor)
    return Multiplier(function, factor)


def _cylinder_inertia(inertia: np.ndarray, mass: float, s: np.ndarray) -> np.ndarray:
    """OpenSim's inertia for non-uniform factors: a cylinder about the smallest moment, resized (the mass kept)."""
    moments = np.diag(inertia)
    if moments[0] <= moments[1]:
        axis = 0 if moments[0] <= moments[2] else 2
    else:
        axis = 1 if moments[1] <= moments[2] else 2
    # the smallest moment is m r²/2, another one m (l²/12 + r²/4); a negative term means no radius (or length)
    term = 2.0 * moments[axis] / mass
    radius = np.sqrt(term) if term >= 0 else 0.0
    other = 1 if axis == 0 else 0
    term = 12.0 * (moments[other] - 0.25 * mass * radius * radius) / mass
    length = (np.sqrt(term) if term >= 0 else 0.0) * s[axis]
    across = [i for i in range(3) if i != axis]
    radius_squared = radius * s[across[0]] * radius * s[across[1]]
    out = inertia * np.outer(s, s)                   # the products: each by the two factors of its axes
    for i in range(3):
        out[i, i] = (0.5 * mass * radius_squared if i == axis
                     else mass * (length * length / 12.0 + 0.25 * radius_squared))
    return out


def _scaled_body(body: OsimBody, s: np.ndarray) -> OsimBody:
    if body.mass <= _MASSLESS:
        inertia = np.zeros((3, 3))
    elif _numerically_equal(s[0], s[1]) and _numerically_equal(s[1], s[2]):
        inertia = body.inertia * (s[0] * s[0])
    else:
        inertia = _cylinder_inertia(body.inertia, body.mass, s)
    return replace(body, mass_center=body.mass_center * s, inertia=inertia)


def _scaled_joint(joint: OsimJoint, scales: dict[str, np.ndarray]) -> OsimJoint:
    parent, child = joint.parent_frame, joint.child_frame
    if parent.body in scales:
        parent = replace(parent, translation=parent.translation * scales[parent.body])
    if child.body in scales:
        child = replace(child, translation=child.translation * scales[child.body])
    axes = joint.axes
    if parent.body in scales:
        # the translations move the child frame in the parent frame: the parent body's factors, weighted by the axis
        s = scales[parent.body]
        axes = tuple(a if a.rotation or _is_degree_of_freedom(a)
                     else replace(a, function=_times(a.function, float(np.abs(a.axis) @ s))) for a in joint.axes)
    return replace(joint, parent_frame=parent, child_frame=child, axes=axes)


def _is_degree_of_freedom(axis: TransformAxis) -> bool:
    """A translation that is its coordinate itself (``Linear(1, 0)``), which OpenSim does not scale."""
    f = axis.function
    return isinstance(f, Linear) and f.slope == 1.0 and f.intercept == 0.0


def _scaled_point(point: PathPoint, scales: dict[str, np.ndarray]) -> PathPoint:
    if point.body not in scales:
        return point
    s = scales[point.body]
    moving = tuple((coordinate, function if coordinate is None else _times(function, float(s[i])))
                   for i, (coordinate, function) in enumerate(point.moving))
    return replace(point, location=point.location * s, moving=moving)


def scale_model(model: OsimModel, factors: Mapping[str, float | Sequence[float]],
                mass: float | None = None) -> OsimModel:
    """``model`` scaled as OpenSim 4.6's ScaleTool scales it with manual scale factors and preserved mass
    distribution (see the module docstring for what is scaled by what).

    ``factors`` maps body names to a uniform factor or to (sx, sy, sz); bodies not named keep factor 1.  A name
    that is not a body of the model (ground included) or a factor that is not positive and finite is a
    ``ValueError``.  ``mass`` (kg, the subject's) multiplies every body's mass and inertia by one ratio so that the
    total is ``mass``; None keeps the masses.  The model is not changed; the scaled one is returned.
    """
    scales = _body_factors(model, factors)
    bodies = tuple(_scaled_body(b, scales[b.name]) for b in model.bodies)
    if mass is not None:
        if not (np.isfinite(mass) and mass > 0):
            raise ValueError(f"subject mass must be positive and finite, got {mass!r}")
        total = sum(b.mass for b in bodies)
        if total > 0:
            ratio = mass / total
            bodies = tuple(replace(b, mass=b.mass * ratio, inertia=b.inertia * ratio) for b in bodies)
    joints = tuple(_scaled_joint(j, scales) for j in model.joints)
    muscles = tuple(replace(m, points=tuple(_scaled_point(p, scales) for p in m.points)) for m in model.muscles)
    scaled = replace(model, bodies=bodies, joints=joints, muscles=muscles)
    if not muscles:
        return scaled
    # the length ratio at the default pose, where OpenSim's preScale and postScale both take the path lengths
    default = np.array([[c.default for c in model.coordinates]])
    before = muscle_paths(model).lengths(default)[0]
    after = muscle_paths(scaled).lengths(default)[0]
    ratios = np.where(before > 0, after / np.where(before > 0, before, 1.0), 1.0)
    muscles = tuple(replace(m, properties=m.properties | {key: m.properties[key] * float(r) for key in
                                                          _LENGTH_PROPERTIES if key in m.properties})
                    for m, r in zip(muscles, ratios))
    return replace(scaled, muscles=muscles)
