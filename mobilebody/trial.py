"""The measured trial: markers, analog channels, force plates, events and the subject.

Data containers only (frozen dataclasses with validated fields and selection helpers); the readers that fill
them live in :mod:`mobilebody.io`.  Conventions, throughout MobileBody:

* SI units: metres, seconds, newtons, newton-metres, radians.
* Time is axis 0: marker sets ``(T, N, 3)``, analog channels ``(Ta, C)``, plate wrenches ``(Ta, P, 3)``.
* Missing samples are NaN.
* Frame numbers follow Vicon: the first sample of the capture is frame 1, and ``first_frame`` is the frame
  number of sample 0 of the arrays (so sample index = frame - first_frame).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import MissingMarkersError
from .subject import Subject

__all__ = ["Trial", "ForcePlates", "Event", "Gap", "missing_runs"]


@dataclass(frozen=True)
class Event:
    """A gait event, e.g. ``Event("Left", "Foot Strike", 2.02, 203)``.

    ``time`` is in seconds from the start of the capture (as stored in ``EVENT:TIMES``); ``frame`` is the
    Vicon frame number, ``round(time * rate) + 1``.
    """

    context: str
    label: str
    time: float
    frame: int


@dataclass(frozen=True)
class Gap:
    """A run of missing samples of one marker: ``length`` frames starting at Vicon frame ``first_frame``."""

    marker: str
    first_frame: int
    length: int


def missing_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Start indices and lengths of the runs of ``True`` in a 1-D boolean array."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 1:
        raise ValueError(f"Expected `mask` to have shape (T,), got {mask.shape}")
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2]
    return [(int(a), int(b - a)) for a, b in zip(starts, stops)]


@dataclass(frozen=True)
class ForcePlates:
    """Ground reaction wrenches of all force platforms of a trial, in the lab frame.

    Attributes
    ----------
    force : ndarray, shape (Ts, P, 3), N
        Ground reaction force acting **on the subject** (vertical component positive when loaded).
    moment : ndarray, shape (Ts, P, 3), N·m
        Moment of the ground reaction about the centre of the plate's working surface (``centre``).
    cop : ndarray, shape (Ts, P, 3), m
        Centre of pressure on the plate surface; NaN where the vertical force is below ``threshold``.
    free_moment : ndarray, shape (Ts, P, 3), N·m
        Moment of the ground reaction about the COP (normal to the plate; NaN where the COP is).
    corners : ndarray, shape (P, 4, 3), m
        Plate corners in the lab, numbered as in ``FORCE_PLATFORM:CORNERS`` (+x+y, -x+y, -x-y, +x-y of the plate).
    centre : ndarray, shape (P, 3), m
        Centre of the working surface (mean of the corners).
    rotation : ndarray, shape (P, 3, 3)
        ``R_lab_plate``: columns are the plate axes in lab coordinates.
    origin : ndarray, shape (P, 3), m
        ``FORCE_PLATFORM:ORIGIN`` as stored (transducer offset in plate axes).
    types : tuple of int
        ``FORCE_PLATFORM:TYPE`` of each plate.
    rate : float, Hz
        Sampling rate of the arrays (the analog rate, or the marker rate after :meth:`resampled`).
    threshold : float, N
        Vertical force below which the COP is undefined.
    """

    force: np.ndarray
    moment: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    corners: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    origin: np.ndarray
    types: tuple[int, ...]
    rate: float
    threshold: float

    @property
    def n_plates(self) -> int:
        return int(self.corners.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.force.shape[0])

    @property
    def vertical_force(self) -> np.ndarray:
        """Lab-vertical (Z) ground reaction force, shape (Ts, P), N."""
        return self.force[..., 2]

    def resampled(self, factor: int, n_frames: int) -> ForcePlates:
        """The wrenches at the marker rate.

        Force and moment are averaged over a window of ``factor`` analog samples centred on each marker frame
        (a box-car anti-aliasing filter without delay: analog sample ``i*factor`` is simultaneous with marker
        frame ``i``), then the COP and free moment are recomputed from the averaged wrench, so that the COP is
        never an average of undefined values.
        """
        if factor < 1:
            raise ValueError(f"Expected `factor` >= 1, got {factor}")
        if factor == 1:
            return self
        force = _centred_decimate(self.force, factor, n_frames)
        moment = _centred_decimate(self.moment, factor, n_frames)
        cop, free = centre_of_pressure(force, moment, self.centre, self.rotation, self.threshold)
        return ForcePlates(force, moment, cop, free, self.corners, self.centre, self.rotation, self.origin,
                           self.types, self.rate / factor, self.threshold)


def _centred_decimate(x: np.ndarray, factor: int, n_frames: int) -> np.ndarray:
    """Mean of ``x`` over windows of ``factor`` samples centred on samples ``0, factor, 2*factor, ...``.

    Windows are truncated at both ends of the record (the mean is taken over the samples that exist).
    """
    n = x.shape[0]
    half = factor // 2
    # window of frame i: [i*factor - half, i*factor - half + factor)
    cumsum = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)], axis=0)
    lo = np.clip(np.arange(n_frames) * factor - half, 0, n)
    hi = np.clip(np.arange(n_frames) * factor - half + factor, 0, n)
    count = np.maximum(hi - lo, 1).reshape((-1,) + (1,) * (x.ndim - 1))
    out = (cumsum[hi] - cumsum[lo]) / count
    out[hi <= lo] = np.nan
    return out


def centre_of_pressure(force: np.ndarray, moment: np.ndarray, centre: np.ndarray, rotation: np.ndarray,
                       threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of pressure and free moment from a wrench about the plate surface centre.

    With the wrench expressed in plate axes (``f = Rᵀ F``, ``m = Rᵀ M``, z normal to the surface), the COP on the
    surface plane is ``(-m_y/f_z, m_x/f_z, 0)`` and the free moment is ``m - p × f``.

    Parameters
    ----------
    force, moment : ndarray, shape (Ts, P, 3)
        Lab-frame ground reaction force (N) and its moment about ``centre`` (N·m).
    centre : ndarray, shape (P, 3), m
    rotation : ndarray, shape (P, 3, 3)
        ``R_lab_plate``.
    threshold : float, N
        The COP is NaN where the force component normal to the plate is below this value.
    """
    f = np.einsum("pji,tpj->tpi", rotation, force)
    m = np.einsum("pji,tpj->tpi", rotation, moment)
    fz = f[..., 2]
    defined = np.abs(fz) >= threshold
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.stack([-m[..., 1] / fz, m[..., 0] / fz, np.zeros_like(fz)], axis=-1)
    p[~defined] = np.nan
    free = m - np.cross(p, f)
    cop = centre[None] + np.einsum("pij,tpj->tpi", rotation, p)
    free_lab = np.einsum("pij,tpj->tpi", rotation, free)
    return cop, free_lab


@dataclass(frozen=True)
class Trial:
    """One recorded trial.

    Attributes
    ----------
    markers : ndarray, shape (T, N, 3), m
        Positions of all length-valued points (markers and model-computed segment points) in the lab frame;
        NaN where a marker is missing.
    labels : tuple of str, length N
        Point labels, subject prefixes removed.
    rate : float, Hz
        Marker frame rate.
    first_frame : int
        Vicon frame number (1-based from the start of the capture) of sample 0.
    analog : ndarray, shape (Ta, C)
        Analog channels after the C3D scale factors, in ``analog_units``.
    analog_labels, analog_units : tuple of str
    analog_rate : float, Hz
    force_plates : ForcePlates or None
        Ground reaction wrenches at the analog rate.
    events : tuple of Event
        Sorted by time.
    subject : Subject or None
        Measurements stored with the trial (C3D ``PROCESSING`` group).
    outputs : mapping of str to ndarray, shape (T, 3)
        Non-length model outputs stored in the file (angles, forces, moments, powers, scalars), in the file's
        units (``output_units``), e.g. Vicon's ``LKneeAngles`` in degrees.
    output_units : mapping of str to str
    modelled : frozenset of str
        Labels of ``markers`` that a model computed (``POINT:MODELED_MARKERS``) rather than cameras measured.
    source : str
        The file the trial was read from.
    file_bytes : bytes or None
        That file's content as read (C3D), so that outputs are written from the same read without opening the
        input again.
    lab_rotation : ndarray, shape (3, 3), or None
        The rotation applied to the file's lab frame to make +Z up (:func:`mobilebody.io.vertical.to_z_up`);
        None when the trial is in the file's own frame.  Writers turn positions back with it.
    """

    markers: np.ndarray
    labels: tuple[str, ...]
    rate: float
    first_frame: int = 1
    analog: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    analog_labels: tuple[str, ...] = ()
    analog_units: tuple[str, ...] = ()
    analog_rate: float = 0.0
    force_plates: ForcePlates | None = None
    events: tuple[Event, ...] = ()
    subject: Subject | None = None
    outputs: Mapping[str, np.ndarray] = field(default_factory=dict)
    output_units: Mapping[str, str] = field(default_factory=dict)
    modelled: frozenset[str] = frozenset()
    source: str = ""
    file_bytes: bytes | None = field(default=None, repr=False, compare=False)
    lab_rotation: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        m = self.markers
        if m.ndim != 3 or m.shape[2] != 3:
            raise ValueError(f"Expected `markers` to have shape (T, N, 3), got {m.shape}")
        if m.shape[1] != len(self.labels):
            raise ValueError(f"Expected {m.shape[1]} labels for `markers` of shape {m.shape}, got {len(self.labels)}")
        if not self.rate > 0:
            raise ValueError(f"Expected a positive marker rate, got {self.rate}")

    # ----------------------------------------------------------------------------------------------- timing
    @property
    def n_frames(self) -> int:
        return int(self.markers.shape[0])

    @property
    def time(self) -> np.ndarray:
        """Time of each sample from the start of the capture, shape (T,), s (frame 1 is at t = 0)."""
        return (np.arange(self.n_frames) + self.first_frame - 1) / self.rate

    @property
    def frames(self) -> np.ndarray:
        """Vicon frame number of each sample, shape (T,)."""
        return np.arange(self.n_frames) + self.first_frame

    @property
    def duration(self) -> float:
        return self.n_frames / self.rate

    @property
    def analog_per_frame(self) -> int:
        """Analog samples per marker frame (0 without analog data)."""
        if self.analog_rate <= 0:
            return 0
        return int(round(self.analog_rate / self.rate))

    def index(self, frame: int) -> int:
        """Sample index of a Vicon frame number."""
        return int(frame) - self.first_frame

    # ----------------------------------------------------------------------------------------------- markers
    def marker(self, label: str) -> np.ndarray:
        """Trajectory of one marker, shape (T, 3), m."""
        return self.marker_set([label])[:, 0]

    def marker_set(self, labels: Iterable[str], purpose: str = "") -> np.ndarray:
        """Trajectories of several markers, shape (T, len(labels), 3), m.

        Raises
        ------
        MissingMarkersError
            Listing every label that is absent and every one that has no valid sample.
        """
        labels = list(labels)
        self.require(labels, purpose)
        idx = [self.labels.index(name) for name in labels]
        return self.markers[:, idx]

    def require(self, labels: Iterable[str], purpose: str = "") -> None:
        """Check that all ``labels`` exist and hold at least one valid sample (raises MissingMarkersError)."""
        labels = list(labels)
        missing = [name for name in labels if name not in self.labels]
        present = [name for name in labels if name in self.labels]
        empty = [name for name, valid in zip(present, self._has_valid_sample(present)) if not valid]
        if missing or empty:
            raise MissingMarkersError(self.source or "trial", missing, empty, purpose, self.labels)

    def _has_valid_sample(self, labels: list[str]) -> np.ndarray:
        """Whether each of the (present) ``labels`` has a sample with a finite x: one gather of their x columns
        and one scan, instead of one scan of the marker array per label."""
        columns = [self.labels.index(name) for name in labels]
        return np.isfinite(self.markers[:, columns, 0]).any(axis=0)

    def presence(self) -> np.ndarray:
        """Fraction of frames in which each marker is present, shape (N,)."""
        if self.n_frames == 0:
            return np.zeros(len(self.labels))
        return np.isfinite(self.markers).all(axis=2).mean(axis=0)

    def gaps(self, label: str | None = None) -> list[Gap]:
        """Runs of missing samples, for one marker or for all (in label order)."""
        names = [label] if label is not None else list(self.labels)
        if label is not None and label not in self.labels:
            raise MissingMarkersError(self.source or "trial", [label])
        out = []
        finite = np.isfinite(self.markers).all(axis=2)
        for name in names:
            j = self.labels.index(name)
            out += [Gap(name, start + self.first_frame, n) for start, n in missing_runs(~finite[:, j])]
        return out

    @property
    def measured_labels(self) -> tuple[str, ...]:
        """Labels of camera-measured markers (excluding model-computed points)."""
        return tuple(name for name in self.labels if name not in self.modelled)

    # ----------------------------------------------------------------------------------------------- plates
    def force_plates_at_marker_rate(self) -> ForcePlates | None:
        """Force-plate wrenches resampled to the marker rate (see :meth:`ForcePlates.resampled`)."""
        if self.force_plates is None:
            return None
        return self.force_plates.resampled(self.analog_per_frame, self.n_frames)

    def events_of(self, context: str | None = None, label: str | None = None) -> tuple[Event, ...]:
        """Events filtered by context ('Left', 'Right', 'General') and/or label ('Foot Strike', ...)."""
        return tuple(e for e in self.events
                     if (context is None or e.context == context) and (label is None or e.label == label))
