"""OpenSim model files (``.osim``, format 4.0) and force-set files read with the standard library's XML parser.

What is read is what a musculoskeletal computation needs: bodies (mass, centre of mass, inertia), joints
(CustomJoint, PinJoint, SliderJoint, WeldJoint with their offset frames and, for a CustomJoint, the six transform
axes with their functions of the coordinates), coordinates (range, default, locked), muscles (path points — fixed,
conditional, moving — and the numeric muscle properties) and actuators (CoordinateActuator, PointActuator,
TorqueActuator).  Geometry, markers, wrap objects and controllers are not read; a muscle with a wrap object is
refused, since its length would be wrong without it.  Units are the file's: metres, kilograms, radians.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputFileError

__all__ = ["Constant", "Linear", "SimmSpline", "PiecewiseLinear", "Polynomial", "Multiplier", "simm_spline",
           "OsimBody", "OsimCoordinate", "TransformAxis", "OsimFrame", "OsimJoint", "PathPoint", "OsimMuscle",
           "OsimActuator", "OsimModel", "read_osim", "osim_model", "read_force_set", "write_force_set"]


# --- functions of a coordinate --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Constant:
    value: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.full(np.shape(x), self.value)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(x))


@dataclass(frozen=True)
class Linear:
    slope: float
    intercept: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.slope * np.asarray(x, float) + self.intercept

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return np.full(np.shape(x), self.slope)


@dataclass(frozen=True)
class SimmSpline:
    """SIMM's cubic spline (Forsythe, Malcolm & Moler's ``spline``): the third derivative at each end equals that of
    the cubic through the four end knots; straight-line continuation beyond the knots with the end slope.

    ``b``, ``c``, ``d`` are the coefficients of ``y[k] + b[k] dx + c[k] dx² + d[k] dx³`` on knot interval ``k``.
    """

    x: np.ndarray
    y: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def _pieces(self, x: np.ndarray):
        x = np.asarray(x, float)
        k = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.x) - 2)
        return x, k, x - self.x[k]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x, k, dx = self._pieces(x)
        inside = self.y[k] + dx * (self.b[k] + dx * (self.c[k] + dx * self.d[k]))
        below = self.y[0] + (x - self.x[0]) * self.b[0]
        above = self.y[-1] + (x - self.x[-1]) * self.b[-1]
        return np.where(x < self.x[0], below, np.where(x > self.x[-1], above, inside))

    def derivative(self, x: np.ndarray) -> np.ndarray:
        x, k, dx = self._pieces(x)
        inside = self.b[k] + dx * (2.0 * self.c[k] + 3.0 * dx * self.d[k])
        return np.where(x < self.x[0], self.b[0], np.where(x > self.x[-1], self.b[-1], inside))


def simm_spline(x: Sequence[float], y: Sequence[float]) -> SimmSpline:
    """The :class:`SimmSpline` through the knots ``(x, y)`` (at least two, increasing)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = len(x)
    h = np.maximum(np.diff(x), 1e-10)
    if n == 2:
        slope = (y[1] - y[0]) / h[0]
        return SimmSpline(x, y, np.full(2, slope), np.zeros(2), np.zeros(2))
    slopes = np.diff(y) / h
    # sigma (a third of the second derivative) solves a tridiagonal system: interior rows are the C2 conditions,
    # the end rows match the third derivative of the cubic through the four end knots
    system = np.zeros((n, n))
    rhs = np.zeros(n)
    for i in range(1, n - 1):
        system[i, i - 1:i + 2] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        rhs[i] = slopes[i] - slopes[i - 1]
    system[0, :2] = -h[0], h[0]
    system[-1, -2:] = h[-1], -h[-1]
    if n > 3:
        third = np.diff(slopes) / (x[2:] - x[:-2])
        rhs[0] = (third[1] - third[0]) / (x[3] - x[0]) * h[0] ** 2
        rhs[-1] = -(third[-1] - third[-2]) / (x[-1] - x[-4]) * h[-1] ** 2
    sigma = np.linalg.solve(system, rhs)
    b = np.empty(n)
    b[:-1] = slopes - h * (sigma[1:] + 2.0 * sigma[:-1])
    b[-1] = slopes[-1] + h[-1] * (sigma[-2] + 2.0 * sigma[-1])
    d = np.empty(n)
    d[:-1] = (sigma[1:] - sigma[:-1]) / h
    d[-1] = d[-2]
    return SimmSpline(x, y, b, 3.0 * sigma, d)


@dataclass(frozen=True)
class PiecewiseLinear:
    x: np.ndarray
    y: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        slope = np.diff(self.y) / np.diff(self.x)
        x = np.asarray(x, float)
        k = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.x) - 2)
        return self.y[k] + slope[k] * (x - self.x[k])

    def derivative(self, x: np.ndarray) -> np.ndarray:
        slope = np.diff(self.y) / np.diff(self.x)
        k = np.clip(np.searchsorted(self.x, np.asarray(x, float), side="right") - 1, 0, len(self.x) - 2)
        return slope[k]


@dataclass(frozen=True)
class Polynomial:
    """``coefficients`` highest power first, as OpenSim's PolynomialFunction stores them."""

    coefficients: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.polyval(self.coefficients, np.asarray(x, float))

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return np.polyval(np.polyder(self.coefficients), np.asarray(x, float))


@dataclass(frozen=True)
class Multiplier:
    function: object
    scale: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.scale * self.function(x)

    def derivative(self, x: np.ndarray) -> np.ndarray:
        return self.scale * self.function.derivative(x)


# --- the model -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class OsimBody:
    name: str
    mass: float
    mass_center: np.ndarray
    inertia: np.ndarray  # (3, 3) about the centre of mass, in the body frame


@dataclass(frozen=True)
class OsimCoordinate:
    name: str
    joint: str
    default: float
    range: tuple[float, float]
    locked: bool
    rotational: bool


@dataclass(frozen=True)
class TransformAxis:
    """One of a joint's rotation (about ``axis``, unit) or translation (along ``axis``) axes; its value is
    ``function`` of the coordinate ``coordinate`` (None: constant)."""

    rotation: bool
    axis: np.ndarray
    coordinate: str | None
    function: object


@dataclass(frozen=True)
class OsimFrame:
    """A frame fixed in ``body``: origin at ``translation``, turned by X-Y-Z body-fixed ``orientation`` angles."""

    body: str
    translation: np.ndarray
    orientation: np.ndarray


@dataclass(frozen=True)
class OsimJoint:
    """A joint: its child frame M (fixed in the child body) moves in its parent frame F (fixed in the parent)."""

    name: str
    parent_frame: OsimFrame
    child_frame: OsimFrame
    axes: tuple[TransformAxis, ...]
    coordinates: tuple[str, ...]

    @property
    def parent(self) -> str:
        return self.parent_frame.body

    @property
    def child(self) -> str:
        return self.child_frame.body


@dataclass(frozen=True)
class PathPoint:
    """A muscle path point in body ``body``.  ``kind`` is ``"fixed"``, ``"conditional"`` (on the path while
    ``coordinate`` lies in ``range``) or ``"moving"`` (location ``(x(qx), y(qy), z(qz))`` of ``moving``)."""

    name: str
    body: str
    location: np.ndarray
    kind: str = "fixed"
    coordinate: str | None = None
    range: tuple[float, float] = (-np.inf, np.inf)
    moving: tuple = ()  # ((coordinate, function), ) * 3 for x, y, z


@dataclass(frozen=True)
class OsimMuscle:
    name: str
    kind: str
    points: tuple[PathPoint, ...]
    properties: dict = field(default_factory=dict)


@dataclass(frozen=True)
class OsimActuator:
    """A CoordinateActuator (``coordinate``), PointActuator (force on ``body`` at ``point`` along ``direction``)
    or TorqueActuator (torque on ``body`` about ``direction``); force = control · ``optimal_force``."""

    name: str
    kind: str
    optimal_force: float
    min_control: float
    max_control: float
    coordinate: str | None = None
    body: str | None = None
    point: np.ndarray | None = None
    direction: np.ndarray | None = None
    point_is_global: bool = False
    force_is_global: bool = True


@dataclass(frozen=True)
class OsimModel:
    name: str
    gravity: np.ndarray
    bodies: tuple[OsimBody, ...]
    joints: tuple[OsimJoint, ...]
    coordinates: tuple[OsimCoordinate, ...]
    muscles: tuple[OsimMuscle, ...]
    actuators: tuple[OsimActuator, ...]
    source: str = ""

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.coordinates)

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    def with_actuators(self, actuators: Sequence[OsimActuator]) -> OsimModel:
        """The model with ``actuators`` added (as OpenSim's ``force_set_files`` with ``replace_force_set`` false)."""
        return OsimModel(self.name, self.gravity, self.bodies, self.joints, self.coordinates, self.muscles,
                         self.actuators + tuple(actuators), self.source)


# --- parsing -------------------------------------------------------------------------------------------------

MUSCLE_TYPES = ("Thelen2003Muscle", "Millard2012EquilibriumMuscle", "Schutte1993Muscle_Deprecated",
                "DeGrooteFregly2016Muscle", "RigidTendonMuscle", "Delp1990Muscle_Deprecated")
JOINT_TYPES = ("CustomJoint", "PinJoint", "SliderJoint", "WeldJoint")
FUNCTION_TYPES = ("Constant", "LinearFunction", "SimmSpline", "PiecewiseLinearFunction", "PolynomialFunction",
                  "MultiplierFunction")


class _Reader:
    """Element access that names the file and the element in every error."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, what: str) -> InputFileError:
        return InputFileError(self.path, what)

    def text(self, element: ET.Element, tag: str, default: str | None = None) -> str:
        found = element.find(tag)
        if found is None or found.text is None:
            if default is None:
                raise self.fail(f"{element.tag} {element.get('name', '')!r} has no <{tag}>")
            return default
        return found.text.strip()

    def numbers(self, element: ET.Element, tag: str, count: int | None = None,
                default: Sequence[float] | None = None) -> np.ndarray:
        raw = self.text(element, tag, None if default is None else "")
        if raw == "" and default is not None:
            return np.asarray(default, float)
        try:
            values = np.array([float(v) for v in raw.split()])
        except ValueError:
            raise self.fail(f"{element.tag} {element.get('name', '')!r}: <{tag}> is not numbers: {raw[:40]!r}") \
                from None
        if count is not None and len(values) != count:
            raise self.fail(f"{element.tag} {element.get('name', '')!r}: <{tag}> has {len(values)} values, "
                            f"expected {count}")
        return values

    def flag(self, element: ET.Element, tag: str, default: bool) -> bool:
        return self.text(element, tag, "true" if default else "false").lower() == "true"

    def function(self, element: ET.Element, owner: str):
        """The function element inside ``element`` (a TransformAxis, an x_location …), or a constant 0."""
        for child in element:
            if child.tag in FUNCTION_TYPES:
                return self._function(child, owner)
            if child.tag.endswith("Function") or child.tag.endswith("Spline"):
                raise self.fail(f"{owner}: function type {child.tag} is not supported "
                                f"(supported: {', '.join(FUNCTION_TYPES)})")
        return Constant(0.0)

    def _function(self, element: ET.Element, owner: str):
        kind = element.tag
        if kind == "Constant":
            return Constant(float(self.text(element, "value")))
        if kind == "LinearFunction":
            slope, intercept = self.numbers(element, "coefficients", 2)
            return Linear(float(slope), float(intercept))
        if kind == "PolynomialFunction":
            return Polynomial(self.numbers(element, "coefficients"))
        if kind == "MultiplierFunction":
            inner = element.find("function")
            return Multiplier(self.function(inner if inner is not None else element, owner),
                              float(self.text(element, "scale", "1")))
        x, y = self.numbers(element, "x"), self.numbers(element, "y")
        if len(x) != len(y) or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise self.fail(f"{owner}: {kind} needs at least two knots with increasing x")
        return simm_spline(x, y) if kind == "SimmSpline" else PiecewiseLinear(x, y)


def _socket_name(path: str) -> str:
    """``/bodyset/femur_r`` → ``femur_r``; ``/ground`` → ``ground``; ``../femur_r_offset`` → ``femur_r_offset``."""
    return path.rstrip("/").split("/")[-1]


def _frames(reader: _Reader, joint: ET.Element) -> dict[str, OsimFrame]:
    """The joint's offset frames by name."""
    return {frame.get("name", ""): OsimFrame(_socket_name(reader.text(frame, "socket_parent")),
                                             reader.numbers(frame, "translation", 3, (0, 0, 0)),
                                             reader.numbers(frame, "orientation", 3, (0, 0, 0)))
            for frame in joint.iter("PhysicalOffsetFrame")}


def _joint_axes(reader: _Reader, joint: ET.Element, kind: str, coordinates: list[str]) -> tuple[TransformAxis, ...]:
    name = joint.get("name", "")
    if kind == "WeldJoint":
        return ()
    if kind in ("PinJoint", "SliderJoint"):
        if len(coordinates) != 1:
            raise reader.fail(f"{kind} {name!r} needs one coordinate, has {len(coordinates)}")
        return (TransformAxis(kind == "PinJoint", np.array([1.0, 0, 0]) if kind == "SliderJoint"
                              else np.array([0, 0, 1.0]), coordinates[0], Linear(1.0, 0.0)),)
    transform = joint.find("SpatialTransform")
    if transform is None:
        raise reader.fail(f"CustomJoint {name!r} has no <SpatialTransform>")
    axes = []
    for element in transform.findall("TransformAxis"):
        axis = reader.numbers(element, "axis", 3)
        if not np.linalg.norm(axis) > 0:
            raise reader.fail(f"CustomJoint {name!r}: TransformAxis {element.get('name')!r} has a zero axis")
        driving = reader.text(element, "coordinates", "").split()
        if len(driving) > 1:
            raise reader.fail(f"CustomJoint {name!r}: TransformAxis {element.get('name')!r} depends on "
                              f"{len(driving)} coordinates; one is supported")
        function = reader.function(element, f"CustomJoint {name!r} {element.get('name')}")
        axes.append(TransformAxis(element.get("name", "").startswith("rotation"), axis / np.linalg.norm(axis),
                                  driving[0] if driving else None, function))
    if len(axes) != 6:
        raise reader.fail(f"CustomJoint {name!r} has {len(axes)} transform axes, expected 6")
    return tuple(axes)


def _joint(reader: _Reader, joint: ET.Element) -> tuple[OsimJoint, list[OsimCoordinate]]:
    kind, name = joint.tag, joint.get("name", "")
    frames = _frames(reader, joint)

    def frame(socket: str) -> OsimFrame:
        target = _socket_name(reader.text(joint, socket))
        return frames.get(target, OsimFrame(target, np.zeros(3), np.zeros(3)))

    parent, child = frame("socket_parent_frame"), frame("socket_child_frame")
    coordinates = []
    element = joint.find("coordinates")
    for c in (element.findall("Coordinate") if element is not None else []):
        low, high = reader.numbers(c, "range", 2, (-np.inf, np.inf))
        coordinates.append([c.get("name", ""), float(reader.text(c, "default_value", "0")), (low, high),
                            reader.flag(c, "locked", False)])
    names = [c[0] for c in coordinates]
    axes = _joint_axes(reader, joint, kind, names)
    # a coordinate that turns any rotation axis is rotational (OpenSim's motion type: the knee angle also drives
    # the knee's translations, and its values in a .mot are degrees)
    rotational: dict[str, bool] = {}
    for a in axes:
        if a.coordinate is not None:
            rotational[a.coordinate] = rotational.get(a.coordinate, False) or a.rotation
    unknown = set(rotational) - set(names)
    if unknown:
        raise reader.fail(f"{kind} {name!r}: transform axes use coordinates {sorted(unknown)} of no joint here")
    coords = [OsimCoordinate(n, name, d, r, lock, rotational.get(n, True)) for n, d, r, lock in coordinates]
    return OsimJoint(name, parent, child, axes, tuple(names)), coords


def _path_point(reader: _Reader, element: ET.Element, muscle: str) -> PathPoint:
    name = element.get("name", "")
    body = _socket_name(reader.text(element, "socket_parent_frame"))
    if element.tag == "MovingPathPoint":
        moving = []
        for axis in "xyz":
            coordinate = _socket_name(reader.text(element, f"socket_{axis}_coordinate", ""))
            location = element.find(f"{axis}_location")
            function = reader.function(location, f"muscle {muscle!r} point {name!r}") if location is not None \
                else Constant(0.0)
            moving.append((coordinate or None, function))
        return PathPoint(name, body, np.zeros(3), "moving", moving=tuple(moving))
    location = reader.numbers(element, "location", 3)
    if element.tag == "ConditionalPathPoint":
        low, high = reader.numbers(element, "range", 2)
        coordinate = _socket_name(reader.text(element, "socket_coordinate"))
        return PathPoint(name, body, location, "conditional", coordinate, (float(low), float(high)))
    if element.tag != "PathPoint":
        raise reader.fail(f"muscle {muscle!r}: path point type {element.tag} is not supported")
    return PathPoint(name, body, location)


def _muscle(reader: _Reader, element: ET.Element) -> OsimMuscle:
    name = element.get("name", "")
    path = element.find("GeometryPath")
    if path is None:
        raise reader.fail(f"muscle {name!r} has no <GeometryPath>")
    wraps = path.find("PathWrapSet/objects")
    if wraps is not None and len(wraps):
        raise reader.fail(f"muscle {name!r} wraps over {len(wraps)} surface(s); wrapping is not supported")
    points_element = path.find("PathPointSet/objects")
    points = tuple(_path_point(reader, p, name) for p in (points_element if points_element is not None else []))
    if len(points) < 2:
        raise reader.fail(f"muscle {name!r} has {len(points)} path point(s), needs at least 2")
    properties = {}
    for child in element:
        if child.tag != "GeometryPath" and child.text is not None:
            try:
                properties[child.tag] = float(child.text)
            except ValueError:
                if child.text.strip().lower() in ("true", "false"):
                    properties[child.tag] = float(child.text.strip().lower() == "true")
    return OsimMuscle(name, element.tag, points, properties)


def _actuator(reader: _Reader, element: ET.Element) -> OsimActuator:
    kind, name = element.tag, element.get("name", "")
    common = dict(name=name, kind=kind, optimal_force=float(reader.text(element, "optimal_force", "1")),
                  min_control=float(reader.text(element, "min_control", "-inf")),
                  max_control=float(reader.text(element, "max_control", "inf")))
    if kind == "CoordinateActuator":
        return OsimActuator(coordinate=_socket_name(reader.text(element, "coordinate")), **common)
    if kind == "PointActuator":
        return OsimActuator(body=_socket_name(reader.text(element, "body")),
                            point=reader.numbers(element, "point", 3, (0, 0, 0)),
                            direction=reader.numbers(element, "direction", 3),
                            point_is_global=reader.flag(element, "point_is_global", False),
                            force_is_global=reader.flag(element, "force_is_global", False), **common)
    return OsimActuator(body=_socket_name(reader.text(element, "bodyA")),
                        direction=reader.numbers(element, "axis", 3),
                        force_is_global=reader.flag(element, "torque_is_global", True), **common)


ACTUATOR_TYPES = ("CoordinateActuator", "PointActuator", "TorqueActuator")


def _forces(reader: _Reader, root: ET.Element) -> tuple[list[OsimMuscle], list[OsimActuator]]:
    muscles, actuators = [], []
    for objects in root.iter("objects"):
        for element in objects:
            if reader.text(element, "appliesForce", "true").lower() == "false":
                continue
            if element.tag in MUSCLE_TYPES:
                muscles.append(_muscle(reader, element))
            elif element.tag in ACTUATOR_TYPES:
                actuators.append(_actuator(reader, element))
    return muscles, actuators


def _parse(path: Path) -> ET.Element:
    if not path.is_file():
        raise InputFileError(path, "file not found")
    raw = path.read_bytes()
    if b"<!DOCTYPE" in raw or b"<!ENTITY" in raw:
        raise InputFileError(path, "XML with a document type or entities is refused (OpenSim files have none)")
    try:
        return ET.fromstring(raw)
    except ET.ParseError as exc:
        raise InputFileError(path, f"not readable XML ({exc})") from None


def read_osim(path: str | Path) -> OsimModel:
    """Read an OpenSim 4 model file; an older format or an unsupported joint, function or path point is an
    :class:`~mobilebody.errors.InputFileError` naming the element."""
    path = Path(path)
    return osim_model(_parse(path), path)


def osim_model(root: ET.Element, path: str | Path) -> OsimModel:
    """The model of an already parsed ``<OpenSimDocument>`` (``path`` names it in errors and as the source)."""
    path = Path(path)
    if any(not isinstance(e.tag, str) for e in root.iter()):
        # a tree parsed with its comments kept (to write it back with them): the reader sees elements only
        root = ET.fromstring(ET.tostring(root))
    reader = _Reader(path)
    model = root.find("Model")
    if root.tag != "OpenSimDocument" or model is None:
        raise reader.fail("not an OpenSim model (no <OpenSimDocument><Model>)")
    if int(root.get("Version", "0")) < 40000:
        raise reader.fail(f"OpenSim format version {root.get('Version')} is older than 4.0; open and save the model "
                          f"in OpenSim 4 first")
    bodies = []
    for body in model.iter("Body"):
        inertia = reader.numbers(body, "inertia", 6)
        xx, yy, zz, xy, xz, yz = inertia
        bodies.append(OsimBody(body.get("name", ""), float(reader.text(body, "mass")),
                               reader.numbers(body, "mass_center", 3),
                               np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])))
    joints, coordinates = [], []
    jointset = model.find("JointSet/objects")
    for element in (jointset if jointset is not None else []):
        if element.tag not in JOINT_TYPES:
            raise reader.fail(f"joint {element.get('name')!r}: type {element.tag} is not supported "
                              f"(supported: {', '.join(JOINT_TYPES)})")
        joint, coords = _joint(reader, element)
        joints.append(joint)
        coordinates.extend(coords)
    constraints = model.find("ConstraintSet/objects")
    if constraints is not None and any(reader.text(c, "isEnforced", "true").lower() == "true" for c in constraints):
        raise reader.fail(f"the model has {len(constraints)} kinematic constraint(s); constraints are not supported")
    forceset = model.find("ForceSet")
    muscles, actuators = _forces(reader, forceset) if forceset is not None else ([], [])
    names = {b.name for b in bodies} | {"ground"}
    for joint in joints:
        for body in (joint.parent, joint.child):
            if body not in names:
                raise reader.fail(f"joint {joint.name!r} names body {body!r}, which the model does not have")
    for muscle in muscles:
        for point in muscle.points:
            if point.body not in names:
                raise reader.fail(f"muscle {muscle.name!r} point {point.name!r} is on body {point.body!r}, which "
                                  f"the model does not have")
    gravity = reader.numbers(model, "gravity", 3, (0, -9.80665, 0))
    return OsimModel(model.get("name", path.stem), gravity, tuple(bodies), tuple(joints), tuple(coordinates),
                     tuple(muscles), tuple(actuators), str(path))


def read_force_set(path: str | Path) -> tuple[OsimActuator, ...]:
    """The actuators of an OpenSim force-set file (reserve and residual actuators for static optimisation)."""
    path = Path(path)
    root = _parse(path)
    _, actuators = _forces(_Reader(path), root)
    if not actuators:
        raise InputFileError(path, "no enabled CoordinateActuator, PointActuator or TorqueActuator")
    return tuple(actuators)


def _bound(value: float) -> str:
    return "Inf" if value == np.inf else "-Inf" if value == -np.inf else f"{value:g}"


def write_force_set(path: str | Path, actuators: Sequence[OsimActuator], name: str = "mobilebody") -> None:
    """Write CoordinateActuators as an OpenSim force-set file (``force_set_files`` of an AnalyzeTool setup); the
    inverse of :func:`read_force_set` for them.  Other actuator kinds raise ValueError naming the actuator."""
    root = ET.Element("OpenSimDocument", Version="40000")
    objects = ET.SubElement(ET.SubElement(root, "ForceSet", name=name), "objects")
    for actuator in actuators:
        if actuator.kind != "CoordinateActuator" or not actuator.coordinate:
            raise ValueError(f"actuator {actuator.name!r}: only CoordinateActuators are written, not {actuator.kind}")
        element = ET.SubElement(objects, "CoordinateActuator", name=actuator.name)
        for tag, text in (("appliesForce", "true"), ("min_control", _bound(actuator.min_control)),
                          ("max_control", _bound(actuator.max_control)), ("coordinate", actuator.coordinate),
                          ("optimal_force", f"{actuator.optimal_force:g}")):
            ET.SubElement(element, tag).text = text
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
