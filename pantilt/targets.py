"""Targets as data: what a caller, a stream line, a script, a preset or a protocol asks the rig to point at.

Every kind of target is one small frozen type here, and this module is the only place that tells the kinds
apart: each kind knows how it is solved on a geometry, how it reads and writes its JSON form, which boresight it
asks for (for a pointing error) and how it is described in a progress line. Everything above (the controller,
the scenario runner, the CLI) works on :data:`Target`. (How the rig moves between the keyframes of a script is
planned in joint space by :mod:`pantilt.scenario.paths`, never by interpolating targets: a slerp of orientations
asks for roll that two axes cannot do.)

* :class:`OrientationTarget` — a world camera orientation (Quaternion, scalar first); remembers whether it was
  given as Euler angles, so it is written back the way it came;
* :class:`DirectionTarget` — a world boresight direction (any non-zero length);
* :class:`PointTarget` — a world point to aim the optical axis through (metres; the camera offset included);
* :class:`JointsTarget` — pan and tilt joint angles (radians), limited by the geometry;
* :class:`GeoTarget` — a place on the globe (WGS84 latitude, longitude in radians; a height in metres in the
  datum given: above the ellipsoid, above mean sea level, or above the site), aimed at as a world point through
  the rig's site;
* :class:`SolvedTarget` — a :class:`~pantilt.kinematics.JointTarget` already solved (kept as it is when within
  the limits);
* :class:`PresetTarget` — a named pose of the rig config (a preset, or the park pose) around one of the above.

Each has ``current`` (an optional ``(pan, tilt)`` in radians to move from, overriding the caller's) and
``solve(geometry, current=None, strict=False)`` giving a JointTarget.

:func:`parse_target_line` reads one JSON object (the ``pantilt solve --stdin``, ``track`` and ``sim`` format)::

    {"quat": [w, x, y, z]}             scalar first, a unit quaternion (norm within 0.01 of 1)
    {"quat_xyzw": [x, y, z, w]}        scalar last (scipy, ROS), converted here
    {"ypr_deg": [yaw, pitch, roll]}    intrinsic Z-Y'-X'' Euler angles, degrees
    {"dir": [x, y, z]}                 world direction
    {"point": [x, y, z]}               world point, metres
    {"pan_deg": p, "tilt_deg": t}      joint angles, degrees (or "pan_rad"/"tilt_rad", radians)
    {"geo": [lat, lon, h]}             a place: WGS84 degrees, metres above the ellipsoid; with
                                       "altitude": "msl" (above mean sea level, the site's geoid
                                       separation) or "relative" (above the site's height)

plus an optional ``"current_deg": [pan, tilt]``; and, where the caller gives the rig's presets,
``{"preset": "NAME"}`` and ``{"park": true}``. Exactly one target form per line; unknown keys, wrong lengths,
non-numbers (booleans included), NaN/Infinity, a zero quaternion or direction, a latitude beyond ±90° or a
longitude beyond ±180° (refused, not wrapped), a height beyond −12 km … 1e8 m raise
:class:`~pantilt.errors.InputError` with a message naming the key. :func:`as_target` turns anything the API
accepts as a target into a Target.

A stream line may also be a **detection** — ``{"pixel": [u, v]}``, ``{"bbox": [x, y, w, h]}`` or
``{"lost": true}``, what a detector saw in a camera frame (:mod:`pantilt.vision.detection` has the forms):
:func:`parse_stream_line` reads every stream line, a target or a detection, and is what ``solve --stdin``,
``track`` and ``sim`` use.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, TypeAlias

from pantilt._validate import describe, real, vec3
from pantilt.errors import InputError
from pantilt.kinematics.site import ALTITUDES, Altitude, check_altitude, check_place, check_place_deg
from pantilt.quaternion import Quaternion
from pantilt.vision.detection import DETECTION_KEYS, Detection, parse_detection

if TYPE_CHECKING:
    from pantilt.kinematics import JointTarget, PanTiltGeometry
    from pantilt.vision.intrinsics import Intrinsics

__all__ = [
    "FORM_KEYS",
    "NAMED_KEYS",
    "DirectionTarget",
    "GeoTarget",
    "JointsTarget",
    "OrientationTarget",
    "PointTarget",
    "PresetTarget",
    "SolvedTarget",
    "Target",
    "as_target",
    "parse_stream_line",
    "parse_target",
    "parse_target_line",
    "solve_target",
    "target_lines",
]

Joints: TypeAlias = tuple[float, float]
Vec3: TypeAlias = tuple[float, float, float]

_X_AXIS: Vec3 = (1.0, 0.0, 0.0)


def _pick(current: Joints | None, fallback: object) -> object:
    return current if current is not None else fallback


def _angle(a: Sequence[float], b: Sequence[float]) -> float:
    """Radians between two 3-vectors (atan2 of the cross and dot products: exact near 0 and π)."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)


class _Kind:
    """What every target kind provides (the methods are overridden per kind)."""

    kind: ClassVar[str]
    current: Joints | None

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        raise NotImplementedError  # pragma: no cover - every kind overrides it

    def to_data(self) -> dict[str, Any]:
        """The JSON form (degrees, metres) that :func:`parse_target` reads back as this target."""
        raise NotImplementedError  # pragma: no cover

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        """The world direction this target asks the boresight to have, with the rig at (pan, tilt) radians."""
        raise NotImplementedError  # pragma: no cover

    def pointing_error(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> float:
        """Radians between the boresight this target asks for and the boresight at (pan, tilt)."""
        present = [float(c) for c in geometry.boresight(pan, tilt)]
        return _angle(self.wanted_boresight(geometry, pan, tilt), present)

    def describe(self) -> str:
        """A short human description (degrees, metres) for progress lines."""
        raise NotImplementedError  # pragma: no cover


@dataclass(frozen=True)
class OrientationTarget(_Kind):
    """A world-frame camera orientation (unit quaternion, scalar first). ``ypr_deg``: the intrinsic Z-Y′-X″
    angles in degrees it was given as, if it was (kept as given, for its JSON form)."""

    orientation: Quaternion
    current: Joints | None = None
    # How it was given: part of its JSON form, not of the target (two equal orientations are equal targets).
    ypr_deg: tuple[float, float, float] | None = field(default=None, compare=False)
    kind: ClassVar[str] = "orientation"

    @classmethod
    def from_ypr_deg(
        cls, yaw: float, pitch: float, roll: float, current: Joints | None = None
    ) -> OrientationTarget:
        """From intrinsic Z-Y′-X″ Euler angles in degrees (world frame), as a config or a stream gives them."""
        q = Quaternion.from_euler(math.radians(yaw), math.radians(pitch), math.radians(roll))
        return cls(q, current, (float(yaw), float(pitch), float(roll)))

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        """:meth:`PanTiltGeometry.solve`; ``self.current``, when set, overrides ``current``."""
        return geometry.solve(self.orientation, current=_pick(self.current, current), strict=strict)

    def to_data(self) -> dict[str, Any]:
        if self.ypr_deg is not None:
            return {"ypr_deg": list(self.ypr_deg)}
        return {"quat": [float(c) for c in self.orientation.as_wxyz()]}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        x, y, z = self.orientation.normalized().rotate(_X_AXIS)
        return (float(x), float(y), float(z))

    def describe(self) -> str:
        if self.ypr_deg is not None:
            return "ypr_deg " + ",".join(f"{a:g}" for a in self.ypr_deg)
        return "quat " + ",".join(f"{c:g}" for c in self.orientation.as_wxyz())


@dataclass(frozen=True)
class DirectionTarget(_Kind):
    """A world-frame boresight direction (non-zero)."""

    vector: Vec3
    current: Joints | None = None
    kind: ClassVar[str] = "direction"

    @classmethod
    def of(cls, vector: Sequence[float] | Any, current: Joints | None = None) -> DirectionTarget:
        """From any 3-vector (a sequence or a numpy array); InputError for anything else. The length is checked
        when it is solved (a zero vector gives no direction)."""
        return cls(vec3(vector, "direction"), current)

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        """:meth:`PanTiltGeometry.solve_direction`; ``self.current``, when set, overrides ``current``."""
        return geometry.solve_direction(self.vector, current=_pick(self.current, current), strict=strict)

    def to_data(self) -> dict[str, Any]:
        return {"dir": [float(c) for c in self.vector]}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        return (float(self.vector[0]), float(self.vector[1]), float(self.vector[2]))

    def describe(self) -> str:
        return "dir " + ",".join(f"{c:g}" for c in self.vector)


@dataclass(frozen=True)
class PointTarget(_Kind):
    """A world point (metres) to aim the optical axis through."""

    point: Vec3
    current: Joints | None = None
    kind: ClassVar[str] = "point"

    @classmethod
    def of(cls, point: Sequence[float] | Any, current: Joints | None = None) -> PointTarget:
        """From any 3-vector of metres (a sequence or a numpy array); InputError for anything else."""
        return cls(vec3(point, "point"), current)

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        """:meth:`PanTiltGeometry.solve_point`; ``self.current``, when set, overrides ``current``."""
        return geometry.solve_point(self.point, current=_pick(self.current, current), strict=strict)

    def to_data(self) -> dict[str, Any]:
        return {"point": [float(c) for c in self.point]}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        # From where the optical centre is at (pan, tilt): the camera offset moves it.
        centre = geometry.optical_centre(pan, tilt)
        x, y, z = (float(p) - float(c) for p, c in zip(self.point, centre, strict=True))
        return (x, y, z)

    def describe(self) -> str:
        return "point " + ",".join(f"{c:g}" for c in self.point)


@dataclass(frozen=True)
class JointsTarget(_Kind):
    """Pan and tilt joint angles in radians (no continuity choice: they are what they are). ``deg``: the same in
    degrees as given, if they were (kept as given, for its JSON form)."""

    pan: float
    tilt: float
    current: Joints | None = None
    deg: tuple[float, float] | None = field(default=None, compare=False)  # how it was given (see OrientationTarget)
    kind: ClassVar[str] = "joints"

    @classmethod
    def from_deg(cls, pan: float, tilt: float, current: Joints | None = None) -> JointsTarget:
        """From joint angles in degrees, as a config or a stream gives them."""
        return cls(math.radians(pan), math.radians(tilt), current, (float(pan), float(tilt)))

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        """:meth:`PanTiltGeometry.solve_joints` (clamped onto the limits, or UnreachableTarget if strict)."""
        return geometry.solve_joints(self.pan, self.tilt, strict=strict)

    def degrees(self) -> tuple[float, float]:
        """(pan, tilt) in degrees: as given, or converted."""
        return self.deg if self.deg is not None else (math.degrees(self.pan), math.degrees(self.tilt))

    def to_data(self) -> dict[str, Any]:
        pan, tilt = self.degrees()
        return {"pan_deg": pan, "tilt_deg": tilt}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        x, y, z = geometry.boresight(self.pan, self.tilt)
        return (float(x), float(y), float(z))

    def describe(self) -> str:
        pan, tilt = self.degrees()
        return f"pan {pan:g}° tilt {tilt:g}°"


@dataclass(frozen=True)
class GeoTarget(_Kind):
    """A place on the globe: WGS84 ``lat`` and ``lon`` (radians) and ``height`` (metres) in the datum
    ``altitude`` — ``"ellipsoid"`` (above the WGS84 ellipsoid), ``"msl"`` (above mean sea level: the site's geoid
    separation makes it an ellipsoid height) or ``"relative"`` (above the site's height, as MAVSDK sends an ROI).
    Solved through the geometry's site as a world point (:meth:`PanTiltGeometry.solve_geo`: the camera offset
    applied exactly as for a :class:`PointTarget`). ``deg``: ``(lat, lon)`` in degrees as given, if they were
    (kept for its JSON form). Build one checked with :meth:`of` or :meth:`from_deg`."""

    lat: float
    lon: float
    height: float
    altitude: Altitude = "ellipsoid"
    current: Joints | None = None
    deg: tuple[float, float] | None = field(default=None, compare=False)  # how it was given (see OrientationTarget)
    kind: ClassVar[str] = "geo"

    @classmethod
    def of(
        cls, lat: float, lon: float, height: float, altitude: str = "ellipsoid", current: Joints | None = None
    ) -> GeoTarget:
        """From radians and metres, checked (:func:`~pantilt.kinematics.site.check_place`: InputError for a
        latitude beyond ±π/2, a longitude beyond ±π, NaN, a height out of range, an unknown datum)."""
        lat_f, lon_f, height_f = check_place(lat, lon, height)
        return cls(lat_f, lon_f, height_f, check_altitude(altitude), current)

    @classmethod
    def from_deg(
        cls,
        lat_deg: float,
        lon_deg: float,
        height: float,
        altitude: str = "ellipsoid",
        current: Joints | None = None,
        *,
        what: str = "place",
    ) -> GeoTarget:
        """From degrees and metres, as a config, a stream or the command line gives them, checked (InputError
        naming ``what``: a latitude beyond ±90°, a longitude beyond ±180°, NaN, a height out of range)."""
        lat_f, lon_f, height_f = check_place_deg(lat_deg, lon_deg, height, what=what)
        datum = check_altitude(altitude)
        return cls(math.radians(lat_f), math.radians(lon_f), height_f, datum, current, (lat_f, lon_f))

    def degrees(self) -> tuple[float, float]:
        """(lat, lon) in degrees: as given, or converted."""
        return self.deg if self.deg is not None else (math.degrees(self.lat), math.degrees(self.lon))

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        """:meth:`PanTiltGeometry.solve_geo`; ``self.current``, when set, overrides ``current``."""
        return geometry.solve_geo(
            self.lat, self.lon, self.height, altitude=self.altitude, current=_pick(self.current, current), strict=strict
        )

    def world_point(self, geometry: PanTiltGeometry) -> Vec3:
        """The place in ``geometry``'s world frame (metres): :meth:`PanTiltGeometry.geo_to_world`."""
        x, y, z = geometry.geo_to_world(self.lat, self.lon, self.height, altitude=self.altitude)
        return (float(x), float(y), float(z))

    def to_data(self) -> dict[str, Any]:
        lat, lon = self.degrees()
        data: dict[str, Any] = {"geo": [lat, lon, float(self.height)]}
        if self.altitude != "ellipsoid":
            data["altitude"] = self.altitude
        return data

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        return PointTarget(self.world_point(geometry)).wanted_boresight(geometry, pan, tilt)

    def describe(self) -> str:
        lat, lon = self.degrees()
        # Seven decimals of a degree are 1 cm: the places are shown as given, without float noise.
        return f"geo {round(lat, 7):.10g}°, {round(lon, 7):.10g}°, {round(self.height, 3):.10g} m ({self.altitude})"


@dataclass(frozen=True)
class SolvedTarget(_Kind):
    """A joint target already solved (by a caller that reported its own errors): kept as it is when within the
    limits, else clamped onto them."""

    solution: JointTarget
    current: Joints | None = None
    kind: ClassVar[str] = "solved"

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        pan, tilt = float(self.solution.pan), float(self.solution.tilt)
        if geometry.within_limits(pan, tilt):
            return self.solution
        return geometry.solve_joints(pan, tilt, strict=strict)

    def to_data(self) -> dict[str, Any]:
        return {"pan_deg": self.solution.pan_deg, "tilt_deg": self.solution.tilt_deg}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        x, y, z = geometry.boresight(float(self.solution.pan), float(self.solution.tilt))
        return (float(x), float(y), float(z))

    def describe(self) -> str:
        return f"pan {self.solution.pan_deg:g}° tilt {self.solution.tilt_deg:g}°"


@dataclass(frozen=True)
class PresetTarget(_Kind):
    """A named pose of the rig config: ``{"preset": NAME}`` (or ``{"park": true}`` when ``park``), around the
    target it names. Solving it solves that target; it is never interpolated (a preset is a move)."""

    name: str
    target: Target
    park: bool = False
    current: Joints | None = None
    kind: ClassVar[str] = "preset"

    def solve(self, geometry: PanTiltGeometry, current: object = None, strict: bool = False) -> JointTarget:
        return self.target.solve(geometry, current=_pick(self.current, current), strict=strict)

    def to_data(self) -> dict[str, Any]:
        return {"park": True} if self.park else {"preset": self.name}

    def wanted_boresight(self, geometry: PanTiltGeometry, pan: float, tilt: float) -> Vec3:
        return self.target.wanted_boresight(geometry, pan, tilt)

    def describe(self) -> str:
        return "park" if self.park else f"preset {self.name}"


Target: TypeAlias = (
    OrientationTarget | DirectionTarget | PointTarget | JointsTarget | GeoTarget | SolvedTarget | PresetTarget
)
_TARGET_TYPES = (OrientationTarget, DirectionTarget, PointTarget, JointsTarget, GeoTarget, SolvedTarget, PresetTarget)

#: The keys of the target forms (one form per line; ``altitude`` is part of the geo form), the ones that name a
#: pose of the rig config, and the optional one.
FORM_KEYS = (
    "quat",
    "quat_xyzw",
    "ypr_deg",
    "dir",
    "point",
    "pan_deg",
    "tilt_deg",
    "pan_rad",
    "tilt_rad",
    "geo",
    "altitude",
)
NAMED_KEYS = ("preset", "park")
_OPTIONAL = ("current_deg",)


def as_target(value: object, *, use: str = "aim at") -> Target:
    """Anything the API takes as a target, as a :data:`Target`: a Target itself; a Quaternion (a world
    orientation); a JointTarget (already solved); a ``(pan, tilt)`` pair of radians; an object with a ``target``
    attribute that is a Target (a config Preset); or a mapping in the stream's JSON form. InputError otherwise,
    saying "cannot ``use`` a <type>" and what to give instead."""
    if isinstance(value, _TARGET_TYPES):
        return value
    if isinstance(value, Quaternion):
        return OrientationTarget(value.as_orientation("orientation"))
    named = getattr(value, "target", None)
    if isinstance(named, _TARGET_TYPES):
        return named
    if isinstance(value, Mapping):
        return parse_target(value)
    from pantilt.kinematics import JointTarget

    if isinstance(value, JointTarget):
        return SolvedTarget(value)
    if isinstance(value, tuple | list) and len(value) == 2:
        return JointsTarget(real(value[0], "pan"), real(value[1], "tilt"))
    raise InputError(
        f"cannot {use} a {type(value).__name__}: give a Quaternion, a JointTarget, a (pan, tilt) pair in radians, "
        "a Preset, a pantilt.targets Target or a mapping like {'quat': [w, x, y, z]}"
    )


def _number(value: Any, where: str) -> float:
    # The JSON types only (bool is an int in Python: refused); then the shared check, which refuses NaN and
    # Infinity (json accepts both) and integers beyond the float range (JSON has no limit).
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where} must be a number, got {_shown(value)}")
    return real(value, where)


def _shown(value: Any) -> str:
    """``value`` as JSON for a message, shortened (it may hold a huge list, or an integer of 4000 digits)."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        return describe(value)
    return text if len(text) <= 60 else text[:59] + "…"


def _numbers(value: Any, key: str, count: int, meaning: str) -> list[float]:
    if not isinstance(value, list):
        raise InputError(f'"{key}" must be a list of {count} numbers ({meaning}), got {_shown(value)}')
    if len(value) != count:
        raise InputError(f'"{key}" must have {count} numbers ({meaning}), got {len(value)}')
    return [_number(v, f'"{key}"[{i}]') for i, v in enumerate(value)]


def _nonzero(values: Sequence[float], key: str, what: str) -> None:
    if not math.hypot(*values) > 1e-12:
        raise InputError(f'"{key}" is a zero {what}: it gives no {"rotation" if what == "quaternion" else "direction"}')


def _named(
    data: Mapping[str, Any], presets: Mapping[str, Target] | None, park: Target | None, source: str | None
) -> PresetTarget:
    which = "preset" if "preset" in data else "park"
    others = [k for k in data if k != which and k not in _OPTIONAL]
    if others:
        raise InputError(f"{which} cannot be combined with {others[0]!r}: give one target per line")
    if which == "park":
        if data["park"] is not True:
            raise InputError('park takes true: {"park": true}')
        if park is None:
            raise InputError("park needs the rig's config: there is no park pose here")
        inner = park.target if isinstance(park, PresetTarget) else park
        return PresetTarget(park.name if isinstance(park, PresetTarget) else "park", inner, park=True)
    name = data["preset"]
    if presets is None:
        raise InputError("a preset needs the rig's config: there are no presets here")
    if not isinstance(name, str) or name not in presets:
        known = ", ".join(presets) or "none defined"
        where = f" in {source}" if source else ""
        raise InputError(f"no preset {json.dumps(name)}{where} (presets: {known})")
    found = presets[name]
    return found if isinstance(found, PresetTarget) else PresetTarget(name, found)


def parse_target(
    data: Mapping[str, Any],
    *,
    presets: Mapping[str, Target] | None = None,
    park: Target | None = None,
    source: str | None = None,
) -> Target:
    """A :data:`Target` from a decoded JSON object (see the module documentation for the keys).

    ``presets`` (name → Target) and ``park`` (the park pose) let ``{"preset": NAME}`` and ``{"park": true}``
    through; without them those keys are refused as needing the rig's config. ``source``: where the presets come
    from (a config file), for the message about an unknown one."""
    if not isinstance(data, Mapping):
        raise InputError(f"a target must be a JSON object, got {_shown(data)}")
    named = presets is not None or park is not None
    allowed = set(FORM_KEYS) | set(_OPTIONAL) | (set(NAMED_KEYS) if named else set())
    unknown = sorted(set(data) - allowed)
    if unknown and any(k in data for k in DETECTION_KEYS):
        raise InputError(
            "a detection (pixel, bbox or lost) is not a target by itself: it is read with the camera's intrinsics "
            "(parse_stream_line) and followed by a tracker (pantilt track)"
        )
    if unknown:
        raise InputError(
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(json.dumps(k) for k in unknown)}; "
            f"expected one of {', '.join(FORM_KEYS[:5])}, pan_deg+tilt_deg, pan_rad+tilt_rad, geo (with altitude)"
            + (", preset or park" if named else "")
            + ", and optionally current_deg"
        )
    current: Joints | None = None
    if "current_deg" in data:
        p, t = _numbers(data["current_deg"], "current_deg", 2, "pan, tilt in degrees")
        current = (math.radians(p), math.radians(t))
    if named and any(k in data for k in NAMED_KEYS):
        return _named(data, presets, park, source)
    forms = [k for k in ("quat", "quat_xyzw", "ypr_deg", "dir", "point", "geo") if k in data]
    joints = [k for k in ("pan_deg", "tilt_deg", "pan_rad", "tilt_rad") if k in data]
    given = forms + (["joint angles"] if joints else [])
    if len(given) != 1:
        if not given:
            if "altitude" in data:
                raise InputError('"altitude" goes with "geo": {"geo": [lat_deg, lon_deg, h_m], "altitude": "msl"}')
            raise InputError(
                "no target: give one of quat, quat_xyzw, ypr_deg, dir, point, pan_deg+tilt_deg, pan_rad+tilt_rad "
                "or geo" + (", preset or park" if named else "")
            )
        raise InputError(f"more than one target form ({', '.join(given)}): give exactly one")
    if "altitude" in data and forms != ["geo"]:
        raise InputError(f'"altitude" goes with "geo", not with {given[0]}')
    if joints:
        if set(joints) == {"pan_deg", "tilt_deg"}:
            pan, tilt = _number(data["pan_deg"], '"pan_deg"'), _number(data["tilt_deg"], '"tilt_deg"')
            return JointsTarget.from_deg(pan, tilt, current)
        if set(joints) == {"pan_rad", "tilt_rad"}:
            pan, tilt = _number(data["pan_rad"], '"pan_rad"'), _number(data["tilt_rad"], '"tilt_rad"')
            return JointsTarget(pan, tilt, current)
        raise InputError(f"joint angles need pan_deg with tilt_deg, or pan_rad with tilt_rad; got {', '.join(joints)}")
    key = forms[0]
    if key == "quat":
        w, x, y, z = _numbers(data[key], key, 4, "w, x, y, z, scalar first")
        _nonzero((w, x, y, z), key, "quaternion")
        return OrientationTarget(Quaternion(w, x, y, z).as_orientation(f'"{key}"'), current)
    if key == "quat_xyzw":
        x, y, z, w = _numbers(data[key], key, 4, "x, y, z, w, scalar last")
        _nonzero((w, x, y, z), key, "quaternion")
        return OrientationTarget(Quaternion.from_xyzw(x, y, z, w).as_orientation(f'"{key}"'), current)
    if key == "ypr_deg":
        yaw, pitch, roll = _numbers(data[key], key, 3, "yaw, pitch, roll in degrees")
        return OrientationTarget.from_ypr_deg(yaw, pitch, roll, current)
    if key == "dir":
        vx, vy, vz = _numbers(data[key], key, 3, "x, y, z")
        _nonzero((vx, vy, vz), key, "vector")
        return DirectionTarget((vx, vy, vz), current)
    if key == "geo":
        lat, lon, height = _numbers(data[key], key, 3, "latitude, longitude in degrees, height in metres")
        altitude = data.get("altitude", "ellipsoid")
        if altitude not in ALTITUDES:
            raise InputError(
                f'"altitude" must be one of {", ".join(json.dumps(a) for a in ALTITUDES)} (the datum of the '
                f"height), got {_shown(altitude)}"
            )
        return GeoTarget.from_deg(lat, lon, height, altitude, current, what='"geo"')
    px, py, pz = _numbers(data[key], key, 3, "x, y, z in metres")
    return PointTarget((px, py, pz), current)


def parse_target_line(
    line: str, *, presets: Mapping[str, Target] | None = None, park: Target | None = None, source: str | None = None
) -> Target:
    """A :data:`Target` from one JSON line (the keyword arguments as :func:`parse_target`); InputError (a
    ValueError) naming the problem otherwise."""
    if not isinstance(line, str):
        raise InputError(f"a target line must be a str, got {type(line).__name__}")
    return parse_target(decode_line(line), presets=presets, park=park, source=source)


def parse_stream_line(
    line: str,
    *,
    camera: Intrinsics | None = None,
    presets: Mapping[str, Target] | None = None,
    park: Target | None = None,
    source: str | None = None,
) -> Target | Detection:
    """Any stream line: a :class:`~pantilt.vision.detection.Detection` when it holds ``pixel``, ``bbox`` or
    ``lost`` (checked on ``camera``, the rig's intrinsics; None: such a line is refused as needing ``[camera]``),
    else a :data:`Target` as :func:`parse_target_line` reads it. InputError naming the problem."""
    if not isinstance(line, str):
        raise InputError(f"a stream line must be a str, got {type(line).__name__}")
    data = decode_line(line)
    if any(k in data for k in DETECTION_KEYS):
        return parse_detection(data, camera)
    return parse_target(data, presets=presets, park=park, source=source)


def target_lines(lines: Iterable[str]) -> Iterator[tuple[int, str]]:
    """``(line number, text)`` of every line of a JSON-lines stream that holds a target: numbered from 1 as the
    input counts them, blank lines and lines starting with ``#`` (comments) skipped. The one rule of ``solve
    --stdin``, ``track``, ``sim`` and ``play``: one answer per target line, none for the others."""
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if text and not text.startswith("#"):
            yield number, text


def decode_line(line: str) -> dict[str, Any]:
    """One JSON-lines line as a JSON object; InputError naming the problem (not JSON, nested too deeply, a number
    with too many digits, not an object). NaN and Infinity decode (the numbers' own check refuses them)."""
    text = line.strip()
    if not text:
        raise InputError("empty line: no target")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at column {exc.colno})") from None
    except RecursionError:
        raise InputError("not valid JSON (nested too deeply)") from None
    except ValueError:  # an integer literal beyond Python's int-to-str digit limit (4300 by default)
        raise InputError(
            f"a number in it has more digits than the {sys.get_int_max_str_digits()} Python reads"
        ) from None
    if not isinstance(data, dict):
        raise InputError(f"a target must be a JSON object {{...}}, got {text[:40]}")
    return data


def solve_target(
    geometry: PanTiltGeometry, target: Target, current: object = None, strict: bool = False
) -> JointTarget:
    """Solve any :data:`Target` on ``geometry``, moving from ``target.current`` if it has one, else from
    ``current`` (a ``(pan, tilt)`` pair in radians or a JointTarget; default (0, 0))."""
    if not isinstance(target, _TARGET_TYPES):
        raise InputError(f"not a target: {type(target).__name__}")
    return target.solve(geometry, current=current, strict=strict)
