"""Known synthetic truth for the elastic foot in 3-D with the MRI prior (eq. 25 with
:func:`mobilebody.mri.foot.foot_prior`): an element whose heel circle and first-metatarsal circle are a phantom's
bones', loaded by a stance whose measured pose is the element's equilibrium with noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.surfaces import sample_surface
from ..model.foot import ElasticFoot, StanceData
from ..model.foot_spatial import SpatialStance, _fore_centre, _hind_centre, static_equilibrium
from ..mri.landmarks import BoneLandmarks, foot_landmarks
from .lab import generate
from .mri import PHANTOM_ORIENTATION, mri_phantom

__all__ = ["PhantomFootStance", "phantom_foot_stance", "BODY_MASS"]

#: body mass (kg) eq. 25 is started with on these stances (:func:`mobilebody.model.foot.initial_foot`'s segment
#: masses); the true element keeps :class:`~mobilebody.model.foot.ElasticFoot`'s own
BODY_MASS = 60.0


@dataclass(frozen=True, eq=False)
class PhantomFootStance:
    """A right foot's stance with its known truth (:func:`phantom_foot_stance`)."""

    #: the stance: the truth's equilibria with noise as the measured pose, the loads that hold them
    stance: SpatialStance
    #: the true heel circle's and first-metatarsal circle's centres, K's neutral axes (m)
    hind_centre: np.ndarray
    medial_centre: np.ndarray
    #: the foot's landmarks on the placed bones' surfaces (1 mm samples), scanner frame: the MRI prior's input
    landmarks: BoneLandmarks
    #: the true element
    foot: ElasticFoot

    def circle_errors(self, foot: ElasticFoot) -> tuple[float, float]:
        """Distances (m) of ``foot``'s heel circle centre and first-metatarsal circle centre (the fore pair's left
        circle: a right foot's medial) from the truth's, in K's neutral axes."""
        return (float(np.linalg.norm(_hind_centre(foot) - self.hind_centre)),
                float(np.linalg.norm(_fore_centre(foot, +1) - self.medial_centre)))


def phantom_foot_stance(seed: int, noise: float = 1.0) -> PhantomFootStance:
    """Known synthetic truth for eq. 25 with the MRI prior: a 3-D element whose heel circle and medial fore-foot
    circle are subject ``seed``'s phantom bones' (their outlines' circles on the placed talus and calcaneus,
    :func:`mobilebody.synthetic.mri.mri_phantom`), standing flat in K (x the bones' forward direction), loaded by a
    stance (COP from the heel circle to the fore foot, a small roll moment); its equilibria with ``noise`` (mm
    and degrees, seeded by ``seed``) are the measured pose."""
    phantom = mri_phantom(generate(seed, strides=2), bones=("talus_r", "calcn_r"))
    truth = phantom.landmarks
    marks = foot_landmarks(sample_surface(*phantom.meshes["talus_r"], spacing=0.001),
                           sample_surface(*phantom.meshes["calcn_r"], spacing=0.001), "R", PHANTOM_ORIENTATION)
    forward = marks.frame[:, 0] * np.array([1.0, 1.0, 0.0])
    forward /= np.linalg.norm(forward)
    K = np.column_stack([forward, np.cross([0.0, 0.0, 1.0], forward), [0.0, 0.0, 1.0]])
    hind, medial = (K.T @ (truth[n + "_circle"] - truth["ankle_centre"]) for n in ("hindfoot_contact",
                                                                                   "forefoot_medial_contact"))
    r_hind, r_medial = truth["hindfoot_contact_radius"], truth["forefoot_medial_contact_radius"]
    axis = -(K.T @ marks.frame[:, 2])                  # the right foot's ankle axis, pointing left, in K
    hind, medial = _standing(hind, medial, r_hind, r_medial, axis)
    joint_x, joint_z, w = 0.55 * medial[0], 0.5 * hind[2], 0.025
    foot = ElasticFoot(hind_circle_x=hind[0], hind_circle_y=hind[1], hind_circle_z=hind[2], hind_radius=r_hind,
                       joint_x=joint_x, joint_z=joint_z, fore_circle_x=medial[0] - joint_x, fore_circle_y=medial[1] - w,
                       fore_half_width=w, fore_circle_z=medial[2] - joint_z, fore_radius=r_medial,
                       joint_stiffness=150.0)
    return PhantomFootStance(_loaded_stance(foot, hind, medial, axis, seed, noise), hind, medial, marks, foot)


def _standing(hind: np.ndarray, medial: np.ndarray, r_hind: float, r_medial: float,
              axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The circles' centres (K, m) turned about the ankle ``axis`` until both circles stand on one floor: the
    scan's foot is plantarflexed."""
    angles = np.linspace(-1.0, 1.0, 4001)

    def turned(v, angle):
        return (v * np.cos(angle) + np.cross(axis, v) * np.sin(angle)
                + axis * (axis @ v) * (1.0 - np.cos(angle)))

    a = angles[np.argmin([abs(turned(hind, x)[2] - r_hind - turned(medial, x)[2] + r_medial) for x in angles])]
    return turned(hind, a), turned(medial, a)


def _loaded_stance(foot: ElasticFoot, hind: np.ndarray, medial: np.ndarray, axis: np.ndarray, seed: int,
                   noise: float) -> SpatialStance:
    """A stance of 40 instants on ``foot``: vertical load 0.7–1.1 × 700 N, braking then propulsion, the COP from
    just ahead of the heel circle to behind the first metatarsal circle with a lateral wave, a small heading; the
    measured pose is the element's equilibrium with ``noise`` (mm and degrees) added."""
    m, height = 40, foot.hind_radius - hind[2]
    s = np.linspace(0.05, 0.95, m)
    vertical, horizontal = 700.0 * (0.7 + 0.4 * np.sin(np.pi * s)), -120.0 * np.cos(np.pi * s)
    cop = np.column_stack([hind[0] + 0.008 + (medial[0] - 0.023 - hind[0]) * s,
                           hind[1] + (foot.fore_circle_y - hind[1]) * s + 0.004 * np.sin(3 * s), np.full(m, -height)])
    grf = np.column_stack([horizontal, np.zeros(m), vertical])
    force, moment, yaw = -grf, -np.cross(cop, grf), np.full(m, 0.05)
    guess = np.column_stack([np.full(m, height), np.zeros((m, 3))])
    pose = static_equilibrium(foot, np.zeros((m, 2)), yaw, force, moment, guess)
    rng = np.random.default_rng(seed)
    measured = pose[:, :3] + rng.normal(size=(m, 3)) * np.array([noise * 1e-3, np.radians(noise), np.radians(noise)])
    sagittal = StanceData("R", np.arange(m), np.zeros(m), measured[:, 0], measured[:, 2], force[:, [0, 2]],
                          moment[:, 1], cop[:, 0], height)
    return SpatialStance(sagittal, np.array([1.0, 0.0, 0.0]), np.column_stack([np.zeros((m, 2)), measured, yaw]),
                         force, moment, np.column_stack([cop[:, :2], np.zeros(m)]), axis)
