"""The 24-DOF lower-body model (paper §3.1): pelvis on a 6-DOF free joint (translations x, y, z, then Bryant
rotations z, x, y), hips, knees and ankles as three revolute joints each (y, x, z — flexion, ab/adduction,
rotation).  One immutable description, two engines: MOBILE-style kinetostatic chains
(:mod:`mobilebody.model.kinetostatics`) and an Exudyn ``ObjectKinematicTree``; their inverse dynamics must agree.

Frames: x forward, y left, z up; every segment frame sits at its proximal joint centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import DEMPSTER, GRAVITY
from .kinetostatics import (
    Chain,
    FrameState,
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
#: (100k frames at once: 162k frames/s here; in windows of 2048-8192: 263-273k)
ID_WINDOW = 4096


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
        Q[s] = _tree_inverse_dynamics(body, q[s], qd[s], qdd[s], loads)
    return Q


def _tree_inverse_dynamics(body: LowerBody, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                           foot_loads: dict | None) -> np.ndarray:
    T = q.shape[0]
    base = FrameState.at_rest(T)
    pelvis_chain = body.pelvis_chain()
    pelvis_states = pelvis_chain.motion(base, q[:, :6], qd[:, :6], qdd[:, :6])
    pelvis_frame = pelvis_states[-1]
    Q = np.zeros((T, 24))
    hip_loads = Wrench.zero(T)
    for i in range(2):
        chain = body.leg_chain(i)
        cols = leg_coordinates(i)
        states = chain.motion(pelvis_frame, q[:, cols], qd[:, cols], qdd[:, cols])
        tip = Wrench.zero(T)
        if foot_loads and i in foot_loads:
            tip = Wrench(-foot_loads[i].f, -foot_loads[i].tau)       # the chain must balance the external load
        W, Q[:, cols] = chain.force(states, tip)
        hip_loads = hip_loads + Wrench(W.f, W.tau + np.cross(states[0].r - pelvis_frame.r, W.f))
    _, Q[:, :6] = pelvis_chain.force(pelvis_states, hip_loads)
    return Q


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
