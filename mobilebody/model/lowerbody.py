"""The 24-DOF lower-body model (paper §3.1): pelvis on a 6-DOF free joint (translations x, y, z, then Bryant
rotations z, x, y), hips, knees and ankles as three revolute joints each (y, x, z — flexion, ab/adduction,
rotation).  One immutable description, two engines: MOBILE-style kinetostatic chains
(:mod:`mobilebody.model.kinetostatics`; the inverse dynamics runs their elements' equations in each frame's own
components) and an Exudyn ``ObjectKinematicTree``; their inverse dynamics must agree.

Frames: x forward, y left, z up; every segment frame sits at its proximal joint centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import DEMPSTER, GRAVITY
from .kinetostatics import (
    Chain,
    MassElement,
    Prismatic,
    Revolute,
    RigidLink,
    Wrench,
)

__all__ = ["Segment", "LowerBody", "standard_lower_body", "kinetostatic_inverse_dynamics", "ExudynLowerBody",
           "COORDINATES", "tree_links", "leg_coordinates"]

X, Y, Z = np.eye(3)

COORDINATES = (["pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_rz", "pelvis_rx", "pelvis_ry"]
               + [f"{s}_{joint}_{axis}" for s in ("L", "R") for joint in ("hip", "knee", "ankle")
                  for axis in ("ry", "rx", "rz")])


@dataclass(frozen=True)
class Segment:
    mass: float
    com: np.ndarray          # in the segment frame (m)
    inertia: np.ndarray      # (3,) principal moments about the CoM, segment axes (kg m²)


@dataclass(frozen=True)
class LowerBody:
    """Geometry and mass properties; ``hip`` (2, 3) hip centres in the pelvis frame, lengths per side."""

    pelvis: Segment
    thigh: tuple[Segment, Segment]
    shank: tuple[Segment, Segment]
    foot: tuple[Segment, Segment]
    hip: np.ndarray
    femur_length: tuple[float, float]
    tibia_length: tuple[float, float]

    def leg_chain(self, i: int) -> Chain:
        """Hip (y, x, z) → thigh mass → knee offset and (y, x, z) → shank → ankle offset and (y, x, z) → foot."""
        def seg(s: Segment):
            return MassElement(s.mass, s.com, np.diag(s.inertia))

        return Chain((RigidLink(self.hip[i]), Revolute(Y), Revolute(X), Revolute(Z), seg(self.thigh[i]),
                      RigidLink(np.array([0, 0, -self.femur_length[i]])), Revolute(Y), Revolute(X), Revolute(Z),
                      seg(self.shank[i]), RigidLink(np.array([0, 0, -self.tibia_length[i]])), Revolute(Y),
                      Revolute(X), Revolute(Z), seg(self.foot[i])))

    def pelvis_chain(self) -> Chain:
        return Chain((Prismatic(X), Prismatic(Y), Prismatic(Z), Revolute(Z), Revolute(X), Revolute(Y),
                      MassElement(self.pelvis.mass, self.pelvis.com, np.diag(self.pelvis.inertia))))


def leg_coordinates(leg: int) -> slice:
    """The columns of leg ``leg`` (0 left, 1 right) in the 24 coordinates (:data:`COORDINATES`): the pelvis's 6,
    then 9 per leg — hip, knee, ankle, 3 rotations each."""
    return slice(6 + 9 * leg, 15 + 9 * leg)


def standard_lower_body(body_mass: float = 75.0, height: float = 1.75) -> LowerBody:
    """Dempster segment masses and proportions (as Plug-in-Gait), head-arms-trunk carried by the pelvis."""
    thigh_l, shank_l = 0.245 * height, 0.246 * height
    (m_thigh, c_thigh, k_thigh), (m_shank, c_shank, k_shank), (m_foot, c_foot, k_foot) = (
        DEMPSTER[name] for name in ("thigh", "shank", "foot"))
    # long-axis radii of gyration (not Dempster's): 0.15, 0.12 of the length; the foot's long axis is its X
    thigh = Segment(m_thigh * body_mass, np.array([0, 0, -c_thigh * thigh_l]),
                    m_thigh * body_mass * (np.array([k_thigh, k_thigh, 0.15]) * thigh_l) ** 2)
    shank = Segment(m_shank * body_mass, np.array([0, 0, -c_shank * shank_l]),
                    m_shank * body_mass * (np.array([k_shank, k_shank, 0.12]) * shank_l) ** 2)
    foot_l = 0.152 * height
    foot = Segment(m_foot * body_mass, np.array([c_foot * foot_l, 0, -0.04]),
                   m_foot * body_mass * (np.array([0.2, k_foot, k_foot]) * foot_l) ** 2)
    hat = 1.0 - 2 * (m_thigh + m_shank + m_foot)
    pelvis = Segment(hat * body_mass, np.array([-0.03, 0, 0.28]), hat * body_mass * np.array([0.18, 0.17, 0.08]) ** 2)
    hip = np.array([[-0.05, 0.085, -0.08], [-0.05, -0.085, -0.08]])
    return LowerBody(pelvis, (thigh, thigh), (shank, shank), (foot, foot), hip, (thigh_l, thigh_l),
                     (shank_l, shank_l))


#: frames per pass of :func:`kinetostatic_inverse_dynamics`: a window's temporaries stay in the processor's caches
ID_WINDOW = 2000

#: the leg joints' axes in chain order (flexion y, ab/adduction x, rotation z) and the pelvis's rotations (z, x, y)
_LEG_AXES, _PELVIS_AXES = (1, 0, 2), (2, 0, 1)
#: the 24 coordinates in the order of :func:`_tree_inverse_dynamics`'s rows: the pelvis's, then for each of the 9
#: leg coordinates the left and the right one
_ROWS = np.array([0, 1, 2, 3, 4, 5] + [6 + 9 * leg + n for n in range(9) for leg in (0, 1)])


def kinetostatic_inverse_dynamics(body: LowerBody, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                                  foot_loads: dict | None = None) -> np.ndarray:
    """Generalised forces (T, 24) that produce the motion (eq. 24): M q̈ + h − Q_ext, by one forward (motion) and
    one backward (force) pass over the tree, :data:`ID_WINDOW` frames at a time; ``foot_loads`` maps 0 (left) /
    1 (right) to an external :class:`Wrench` acting on the foot, at the foot frame origin (the ankle centre)."""
    T = q.shape[0]
    if T <= ID_WINDOW:
        return _tree_inverse_dynamics(body, q, qd, qdd, foot_loads)
    Q = np.empty((T, 24))
    for start in range(0, T, ID_WINDOW):
        s = slice(start, start + ID_WINDOW)
        loads = {i: Wrench(w.f[s], w.tau[s]) for i, w in (foot_loads or {}).items()}
        _tree_inverse_dynamics(body, q[s], qd[s], qdd[s], loads, out=Q[s])
    return Q


def _tree_inverse_dynamics(body: LowerBody, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                           foot_loads: dict | None, out: np.ndarray | None = None) -> np.ndarray:
    """One window of :func:`kinetostatic_inverse_dynamics`: the elements of :meth:`LowerBody.pelvis_chain` and
    :meth:`LowerBody.leg_chain` (eqs. 4–15), each frame's vectors in that frame's own components.

    In own components a revolute joint about a coordinate axis turns two components into each other and a
    segment's inertia stays diagonal, so no rotation matrix is formed; gravity enters as the base acceleration −g,
    and the foot loads (lab components) turn into the foot frames along the forward pass.  Each component is one
    contiguous array over the frames — (T,) on the pelvis, (2, T) on the legs, leg first, so that both legs run
    through every operation in one loop.
    """
    T = q.shape[0]
    angle, rate, acceleration = (x.T[_ROWS[3:]] for x in (q, qd, qdd))      # (21, T), rows in the order of _ROWS
    c, s = _cos_sin(angle)
    Q = np.empty((24, T))
    joints = [(axis, c[n], s[n], rate[n], acceleration[n]) for n, axis in enumerate(_PELVIS_AXES)]
    legs = [x[3:].reshape(9, 2, T) for x in (c, s, rate, acceleration)]
    leg = [(axis, *(x[n] for x in legs)) for n, axis in enumerate(_LEG_AXES * 3)]
    w = dw = [np.zeros(T)] * 3                           # base and pelvis translations do not turn: ω = ω̇ = 0
    a, loads = [qdd[:, n] - GRAVITY[n] for n in range(3)], _foot_loads(foot_loads, T)
    for joint in joints:
        w, dw, (a, *loads) = _revolute_motion(*joint, w, dw, [a, *loads])
    pelvis = body.pelvis
    f, tau = _dalembert(pelvis.mass, list(pelvis.com), list(pelvis.inertia), w, dw, a)
    hip_f, hip_tau = _leg_passes(body, leg, w, dw, a, loads, Q[6:].reshape(9, 2, T))
    f, tau = _add(f, hip_f), _add(tau, hip_tau)
    for n in (2, 1, 0):
        axis, cn, sn = joints[n][:3]
        Q[3 + n] = tau[axis]
        f, tau = _turn_out(axis, cn, sn, f), _turn_out(axis, cn, sn, tau)
    Q[:3] = f                                            # the translations': the force along the lab axes
    out = np.empty((T, 24)) if out is None else out
    out[:, _ROWS] = Q.T
    return out


def _cos_sin(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of ``angle`` by the half-angle tangent t: (1 − t²)/(1 + t²) and 2t/(1 + t²).  One ``np.tan``
    (SIMD in NumPy) costs a fraction of ``np.cos`` and ``np.sin`` on float64; both agree with those to ~2e-16."""
    t = np.tan(0.5 * angle)
    t2 = t * t
    r = 1.0 / (1.0 + t2)
    return (1.0 - t2) * r, 2.0 * t * r


def _leg_passes(body: LowerBody, joints: list, w: list, dw: list, a: list, loads: list, Q: np.ndarray):
    """Both legs' forward and backward passes side by side from the pelvis state ``w, dw, a`` (pelvis
    components): their generalised forces into ``Q`` (9, 2, T), and the wrench they need from the pelvis at its
    origin (pelvis components, both legs summed)."""
    hip, lengths, segments = _leg_constants(body)
    a = _point_acceleration(w, dw, a, hip)
    wrenches = []
    for k in range(3):
        for joint in joints[3 * k:3 * k + 3]:
            w, dw, (a, *loads) = _revolute_motion(*joint, w, dw, [a, *loads])
        wrenches.append(_dalembert(*segments[k], w, dw, a))
        if k < 2:
            a = _axial_point_acceleration(w, dw, a, lengths[k])
    f, tau = wrenches[2]
    if loads:                                            # the chain balances the external load on the foot
        f, tau = [x - y for x, y in zip(f, loads[0])], [x - y for x, y in zip(tau, loads[1])]
    for k in (2, 1, 0):
        for n in (3 * k + 2, 3 * k + 1, 3 * k):
            axis, cn, sn = joints[n][:3]
            Q[n] = tau[axis]
            f, tau = _turn_out(axis, cn, sn, f), _turn_out(axis, cn, sn, tau)
        if k:                             # carried from the knee or the ankle, at −length along z, to the joint above
            tau = [tau[0] + lengths[k - 1] * f[1], tau[1] - lengths[k - 1] * f[0], tau[2]]
            f, tau = _add(f, wrenches[k - 1][0]), _add(tau, wrenches[k - 1][1])
    tau = _add(tau, _cross(hip, f))
    return [x[0] + x[1] for x in f], [x[0] + x[1] for x in tau]


def _leg_constants(body: LowerBody) -> tuple[list, list, list]:
    """Both legs' constants as (2, 1) columns: the hip centre (pelvis frame), the femur and tibia lengths (the knee
    and the ankle lie at −length along the thigh's and the shank's z) and (mass, centre, inertia) of the thigh,
    shank and foot."""
    def column(values):
        return np.asarray(values, dtype=float).reshape(2, 1)

    def segment(pair):
        return (column([s.mass for s in pair]), [column([s.com[n] for s in pair]) for n in range(3)],
                [column([s.inertia[n] for s in pair]) for n in range(3)])

    hip = np.asarray(body.hip, dtype=float)
    return ([column(hip[:, n]) for n in range(3)], [column(body.femur_length), column(body.tibia_length)],
            [segment(body.thigh), segment(body.shank), segment(body.foot)])


def _foot_loads(foot_loads: dict | None, T: int) -> list:
    """The feet's external loads as [f, τ], components of (2, T) (feet first, zero for a foot without a load), or
    [] without loads."""
    if not foot_loads:
        return []
    f, tau = np.zeros((3, 2, T)), np.zeros((3, 2, T))
    for i in (0, 1):
        if i in foot_loads:
            f[:, i], tau[:, i] = np.asarray(foot_loads[i].f).T, np.asarray(foot_loads[i].tau).T
    return [list(f), list(tau)]


def _add(a: list, b: list) -> list:
    return [x + y for x, y in zip(a, b)]


def _cross(a: list, b: list) -> list:
    """a × b of two component lists."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _point_acceleration(w: list, dw: list, a: list, p: list) -> list:
    """Acceleration of the point ``p`` fixed in the frame: a + ω̇ × p + ω × (ω × p) (RigidLink, eq. 9)."""
    return _add(_add(a, _cross(dw, p)), _cross(w, _cross(w, p)))


def _axial_point_acceleration(w: list, dw: list, a: list, length) -> list:
    """:func:`_point_acceleration` of the point (0, 0, −length), written out."""
    return [a[0] - length * (dw[1] + w[0] * w[2]), a[1] - length * (w[1] * w[2] - dw[0]),
            a[2] + length * (w[0] * w[0] + w[1] * w[1])]


def _turn_in(axis: int, c, s, v: list) -> list:
    """The components of ``v`` in a frame turned by β (cos ``c``, sin ``s``) about the coordinate axis ``axis``
    of its parent: Rot(axis, β)ᵀ v.  The sums accumulate in place into the first products (fewer temporaries)."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    out = list(v)
    out[j], out[k] = c * v[j], c * v[k]
    out[j] += s * v[k]
    out[k] -= s * v[j]
    return out


def _turn_out(axis: int, c, s, v: list) -> list:
    """The inverse of :func:`_turn_in`: Rot(axis, β) v, child components to parent components."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    out = list(v)
    out[j], out[k] = c * v[j], c * v[k]
    out[j] -= s * v[k]
    out[k] += s * v[j]
    return out


def _revolute_motion(axis: int, c, s, rate, acceleration, w: list, dw: list, carried: list):
    """Across a revolute joint about a coordinate axis e (Revolute, eqs. 10–13), child components:
    ω' = ω + e β̇, ω̇' = ω̇ + e β̈ + ω' × e β̇; the origin's acceleration and other ``carried`` vectors only turn."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    w, dw = _turn_in(axis, c, s, w), _turn_in(axis, c, s, dw)
    w[axis] = w[axis] + rate
    dw[axis] = dw[axis] + acceleration
    dw[j] = dw[j] + w[k] * rate
    dw[k] = dw[k] - w[j] * rate
    return w, dw, [_turn_in(axis, c, s, v) for v in carried]


def _dalembert(m, centre: list, inertia: list, w: list, dw: list, a: list) -> tuple[list, list]:
    """The wrench a segment needs from its frame (MassElement, eqs. 14–15), frame components about the origin:
    f = m a_c, τ = I ω̇ + ω × I ω + c × f, with the principal inertia ``inertia`` and gravity in ``a``."""
    f = [m * x for x in _point_acceleration(w, dw, a, centre)]
    Iw = [inertia[n] * w[n] for n in range(3)]
    tau = _add(_add([inertia[n] * dw[n] for n in range(3)], _cross(w, Iw)), _cross(centre, f))
    return f, tau


def _inertia(segment: Segment | None):
    from exudyn.utilities import RigidBodyInertia

    if segment is None:
        return RigidBodyInertia(mass=0.0, inertiaTensor=np.zeros((3, 3)), com=[0, 0, 0], inertiaTensorAtCOM=True)
    return RigidBodyInertia(mass=segment.mass, inertiaTensor=np.diag(segment.inertia), com=list(segment.com),
                            inertiaTensorAtCOM=True)


def tree_links(body: LowerBody, extra: list | None = None) -> tuple[list, list[int]]:
    """Exudyn ``TreeLink`` list of the 24-DOF model (coordinates in the order of ``COORDINATES``) and the link
    indices of the two feet.  ``extra``: further links ``(joint type, parent link, RigidBodyInertia, offset)``
    appended after the 24 (e.g. fore feet on the foot links)."""
    import exudyn as exu
    from exudyn.utilities import TreeLink

    JT = exu.JointType
    links = []

    def add(joint, parent, link_inertia=None, offset=None):
        links.append(TreeLink(linkInertia=link_inertia if link_inertia is not None else _inertia(None),
                              jointType=joint, parent=parent,
                              jointHT=exu.HT(translation=list(offset)) if offset is not None else exu.HT(),
                              graphicsDataList=[]))
        return len(links) - 1

    p = add(JT.PrismaticX, -1)
    p = add(JT.PrismaticY, p)
    p = add(JT.PrismaticZ, p)
    p = add(JT.RevoluteZ, p)
    p = add(JT.RevoluteX, p)
    pelvis = add(JT.RevoluteY, p, _inertia(body.pelvis))
    feet = []
    for i in range(2):
        p = add(JT.RevoluteY, pelvis, None, body.hip[i])
        p = add(JT.RevoluteX, p)
        thigh = add(JT.RevoluteZ, p, _inertia(body.thigh[i]))
        p = add(JT.RevoluteY, thigh, None, [0, 0, -body.femur_length[i]])
        p = add(JT.RevoluteX, p)
        shank = add(JT.RevoluteZ, p, _inertia(body.shank[i]))
        p = add(JT.RevoluteY, shank, None, [0, 0, -body.tibia_length[i]])
        p = add(JT.RevoluteX, p)
        feet.append(add(JT.RevoluteZ, p, _inertia(body.foot[i])))
    for joint, parent, link_inertia, offset in extra or []:
        add(joint, parent, link_inertia, offset)
    return links, feet


class ExudynLowerBody:
    """The same model as one Exudyn ``ObjectKinematicTree`` (used as an evaluator of M and the right-hand side)."""

    def __init__(self, body: LowerBody):
        import exudyn as exu

        self.exu = exu
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        mbs = self.mbs
        links, self.foot_links = tree_links(body)
        self.oKT = mbs.CreateKinematicTree(listOfTreeLinks=links, referenceCoordinates=np.zeros(len(links)),
                                           gravity=GRAVITY.tolist(), baseGraphicsDataList=[])
        self.markers = [mbs.AddMarker(exu.itemInterface.MarkerKinematicTreeRigid(
            objectNumber=self.oKT, linkNumber=link, localPosition=[0, 0, 0])) for link in self.foot_links]
        mbs.Assemble()
        self.n = len(links)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, foot_loads: dict | None = None):
        """``M(q) q̈ + lhs(q, q̇) − Q_ext`` per frame (T, 24), with Exudyn's mass matrix and left-hand side."""
        exu, mbs = self.exu, self.mbs
        CI = exu.ComputeItemType if hasattr(exu, "ComputeItemType") else None
        out = np.empty_like(q)
        for t in range(q.shape[0]):    # Exudyn evaluates one configuration per call
            mbs.systemData.SetODE2Coordinates(list(q[t]))
            mbs.systemData.SetODE2Coordinates_t(list(qd[t]))
            M = np.asarray(mbs.ComputeItem(self.oKT, CI.MassMatrix) if CI else None)
            lhs = np.asarray(mbs.ComputeItem(self.oKT, CI.ODE2LHS))
            Q = M @ qdd[t] + lhs
            for i, marker in enumerate(self.markers):
                if foot_loads and i in foot_loads:
                    Jp = np.asarray(mbs.ComputeItem(marker, CI.PositionJacobian))
                    Jr = np.asarray(mbs.ComputeItem(marker, CI.RotationJacobian))
                    Q = Q - Jp.T @ foot_loads[i].f[t] - Jr.T @ foot_loads[i].tau[t]
            out[t] = Q
        return out
