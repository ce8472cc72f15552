"""The rig configuration as frozen objects: the bus, the pan and tilt joints, the mount, the camera offset, the site
on the globe, presets, landmarks, tours, safety limits and the control loop.

The objects keep the config's units in their fields — degrees (``_deg``, ``_dps``, ``_dps2``), metres (``_m``),
milliseconds (``_ms``), microseconds (``_us``), hertz, volts, degrees Celsius; ticks only for ``zero_ticks`` — and
give SI values (radians, metres, seconds) through properties and through :meth:`RigConfig.geometry` and
:meth:`JointConfig.joint`. Quaternions are Hamilton, scalar first ``[w, x, y, z]``; Euler angles ``ypr_deg =
[yaw, pitch, roll]`` are intrinsic Z-Y′-X″. The mount orientation is ``q_world_base``; preset orientations and
look-at points are in the world frame, ``pan_deg``/``tilt_deg`` presets are joint angles, ``geo`` presets and
landmarks are places (WGS84 degrees, metres) mapped into the world frame by ``[site]``.

Nothing here reads or checks a file: :mod:`pantilt.config.parse` builds these objects, valid, from TOML.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from pantilt.config.toml_edit import describe_value, format_key, format_value
from pantilt.errors import ConfigError
from pantilt.models import ServoModel, get_model

if TYPE_CHECKING:
    from collections.abc import Mapping

    from pantilt.joint import Joint
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.kinematics.sighting import Sighting
    from pantilt.kinematics.site import Site
    from pantilt.quaternion import Quaternion
    from pantilt.targets import GeoTarget, JointsTarget, OrientationTarget, PointTarget, PresetTarget
    from pantilt.vision.intrinsics import Intrinsics

__all__ = [
    "BUILTIN_SOURCE",
    "NAME_PATTERN",
    "BusConfig",
    "CameraConfig",
    "ControlConfig",
    "JointConfig",
    "Landmark",
    "MavlinkConfig",
    "MountConfig",
    "Preset",
    "PresetKind",
    "RigConfig",
    "SafetyConfig",
    "SiteConfig",
    "Tour",
    "TourDirection",
    "TourOrder",
    "TourStep",
    "TrackingConfig",
]

#: The rule of a ``[presets.NAME]`` and a ``[landmarks.NAME]`` name: letters, digits, ``-`` and ``_``, at most 64,
#: starting with a letter or digit.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")

#: ``RigConfig.source`` of :func:`~pantilt.config.default_config` (the copy of ``config/sim.toml`` shipped in the
#: package).
BUILTIN_SOURCE = "<built-in sim.toml>"

# The defaults of keys a config may leave out (the parser applies them; the dataclasses show them).
_DEFAULT_LATENCY_MS = 16.0  # the FTDI default latency timer: safe for an adapter nobody tuned
_DEFAULT_RETRIES = 2
_DEFAULT_MAX_SPEED_DPS = 90.0
_DEFAULT_MAX_ACCEL_DPS2 = 360.0
_DEFAULT_RATE_HZ = 50.0  # reachable at every baud rate down to 57600 with two servos
_DEFAULT_SETPOINT_TIMEOUT_S = 0.5  # a joystick or a ground station sends rates far more often than this
_DEFAULT_MAX_TEMPERATURE_C = 65.0  # below the servos' own shutdown (AX 70 °C, X series 80 °C)
_DEFAULT_LOST_AFTER_S = 0.5  # several frames of any detector (a 15 fps one misses 7 in a row before this)
_DEFAULT_HOLD_S = 2.0

PresetKind = Literal["joints", "ypr", "quat", "look_at", "geo"]
TourOrder = Literal["sequential", "random"]
TourDirection = Literal["forward", "pingpong"]


@dataclass(frozen=True)
class BusConfig:
    """``[bus]``: where the servos are and how to talk to them.

    ``port`` is a pyserial URL (``/dev/ttyUSB0``, ``COM3``, ``dxlsim://…``, ``socket://host:port``);
    ``baud`` in bit/s; ``protocol`` 1 or 2; ``latency_ms`` the USB adapter's latency (added to every timeout);
    ``timeout_ms`` a fixed per-packet timeout (None: sized from the baud rate and packet length);
    ``return_delay_us`` the Return Delay Time the controller writes (None: leave the servos' setting).
    """

    port: str
    baud: int
    protocol: int
    latency_ms: float = _DEFAULT_LATENCY_MS
    retries: int = _DEFAULT_RETRIES
    timeout_ms: float | None = None
    return_delay_us: int | None = None

    @property
    def latency_s(self) -> float:
        """``latency_ms`` in seconds."""
        return self.latency_ms / 1000.0

    @property
    def timeout_s(self) -> float | None:
        """``timeout_ms`` in seconds (None: sized from the baud rate)."""
        return None if self.timeout_ms is None else self.timeout_ms / 1000.0

    @property
    def is_emulated(self) -> bool:
        """True when the port is the emulator (``dxlsim://``): a dry run, nothing moves."""
        return self.port.lower().startswith("dxlsim://")


@dataclass(frozen=True)
class JointConfig:
    """``[pan]`` or ``[tilt]``: one axis.

    Joint angle = ``direction × (ticks − zero_ticks) × radians_per_tick ÷ gear_ratio`` (CONVENTIONS). Limits
    ``min_deg``/``max_deg`` are joint angles in degrees; speed in °/s and acceleration in °/s² at the joint
    (``max_accel_dps2 = 0``: no acceleration limit, the only choice on servos without an acceleration
    profile).
    ``model`` is the model-file name of the servo (``"xm430_w350"``, ``"ax_12a"``).
    """

    axis: str
    id: int
    model: str
    zero_ticks: int
    direction: int
    min_deg: float
    max_deg: float
    max_speed_dps: float
    max_accel_dps2: float
    gear_ratio: float = 1.0
    multi_turn: bool = False

    @property
    def servo_model(self) -> ServoModel:
        """The :class:`~pantilt.models.ServoModel` of ``model``."""
        return get_model(self.model)

    @property
    def limits_rad(self) -> tuple[float, float]:
        """``(min_deg, max_deg)`` in radians."""
        return (math.radians(self.min_deg), math.radians(self.max_deg))

    @property
    def max_speed_rad_s(self) -> float:
        """``max_speed_dps`` in rad/s."""
        return math.radians(self.max_speed_dps)

    @property
    def max_accel_rad_s2(self) -> float:
        """``max_accel_dps2`` in rad/s² (0: no limit)."""
        return math.radians(self.max_accel_dps2)

    def reach_deg(self) -> tuple[float, float]:
        """The joint angles in degrees the servo reaches with this zero, direction, gear ratio and mode, one
        tick of overhang included each side (limits may go that far: ±180° on the X series, ±150° on the
        AX-12A)."""
        lo, hi = _reach_rad(self.servo_model, self.zero_ticks, self.direction, self.gear_ratio, self.multi_turn)
        return (math.degrees(lo), math.degrees(hi))

    def joint(self) -> Joint:
        """The :class:`~pantilt.joint.Joint` for this axis (radians ↔ ticks)."""
        from pantilt.joint import Joint

        return Joint(
            self.id,
            self.servo_model,
            zero=self.zero_ticks,
            direction=self.direction,
            limits=self.limits_rad,
            gear_ratio=self.gear_ratio,
            multi_turn=self.multi_turn,
        )


@dataclass(frozen=True)
class MountConfig:
    """``[mount]``: how the base sits in the world.

    ``ypr_deg`` (intrinsic Z-Y′-X″, degrees) or ``quat`` (scalar first ``(w, x, y, z)``, normalized), never
    both; neither means upright. ``position_m`` is where the pan and tilt axes meet, in world metres.
    """

    ypr_deg: tuple[float, float, float] | None = None
    quat: tuple[float, float, float, float] | None = None
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def orientation(self) -> Quaternion:
        """``q_world_base`` as a unit :class:`~pantilt.quaternion.Quaternion`."""
        from pantilt.quaternion import Quaternion

        orientation = _orientation(self.quat, self.ypr_deg)
        return Quaternion.identity() if orientation is None else orientation


@dataclass(frozen=True)
class SiteConfig:
    """``[site]``: where the rig stands on the globe and which way it faces (the frames:
    :mod:`pantilt.kinematics.site`).

    ``lat_deg``, ``lon_deg``: WGS84 degrees. The height is given once, in one datum: ``height_m`` above the
    WGS84 ellipsoid, or ``altitude_msl_m`` above mean sea level together with ``geoid_separation_m`` (the geoid
    height N there: h = H + N). ``heading_deg``: the compass heading of world +x (the rig's forward axis with an
    upright mount), clockwise from true north. ``level_deg``: ``(roll, pitch)`` of the world frame from the
    local level (None: level).
    """

    lat_deg: float
    lon_deg: float
    heading_deg: float
    height_m: float | None = None
    altitude_msl_m: float | None = None
    geoid_separation_m: float | None = None
    level_deg: tuple[float, float] | None = None

    @property
    def ellipsoid_height_m(self) -> float:
        """The site's height above the WGS84 ellipsoid, metres (``height_m``, or ``altitude_msl_m +
        geoid_separation_m``)."""
        if self.height_m is not None:
            return self.height_m
        assert self.altitude_msl_m is not None and self.geoid_separation_m is not None  # the parser's rule
        return self.altitude_msl_m + self.geoid_separation_m

    def site(self) -> Site:
        """The :class:`~pantilt.kinematics.site.Site` (degrees, metres above the ellipsoid)."""
        from pantilt.kinematics.site import Site

        return Site(
            self.lat_deg,
            self.lon_deg,
            self.ellipsoid_height_m,
            self.heading_deg,
            self.level_deg if self.level_deg is not None else (0.0, 0.0),
            self.geoid_separation_m,
        )

    def to_data(self) -> dict[str, Any]:
        """The ``[site]`` table as given (degrees, metres)."""
        data: dict[str, Any] = {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg}
        if self.height_m is not None:
            data["height_m"] = self.height_m
        else:
            data["altitude_msl_m"] = self.altitude_msl_m
            data["geoid_separation_m"] = self.geoid_separation_m
        data["heading_deg"] = self.heading_deg
        if self.level_deg is not None:
            data["level_deg"] = list(self.level_deg)
        return data


@dataclass(frozen=True)
class Landmark:
    """``[landmarks.NAME]``: a sighting for the heading calibration — the joint angles ``pan_deg``, ``tilt_deg``
    (degrees) read while the camera looked at the known ``place`` (a :class:`~pantilt.targets.GeoTarget`)."""

    name: str
    place: GeoTarget
    pan_deg: float
    tilt_deg: float

    def to_data(self) -> dict[str, Any]:
        """The ``[landmarks.NAME]`` table: ``geo``, ``altitude`` (always written, so that a new sighting
        replaces every key of an old one), ``pan_deg``, ``tilt_deg``."""
        data = self.place.to_data()
        data["altitude"] = self.place.altitude
        data["pan_deg"] = self.pan_deg
        data["tilt_deg"] = self.tilt_deg
        return data

    def sighting(self, site: Site) -> Sighting:
        """The :class:`~pantilt.kinematics.sighting.Sighting` (radians, the height above the ellipsoid)."""
        from pantilt.kinematics.sighting import Sighting

        height = site.ellipsoid_height(self.place.height, self.place.altitude)
        lat, lon = self.place.lat, self.place.lon
        return Sighting(self.name, lat, lon, height, math.radians(self.pan_deg), math.radians(self.tilt_deg))


@dataclass(frozen=True)
class Preset:
    """A named pose of the rig: a :mod:`pantilt.targets` target — joint angles (a JointsTarget, ``pan_deg`` +
    ``tilt_deg``), a world orientation (an OrientationTarget, ``ypr_deg`` or ``quat`` scalar first), a world
    point to look at (a PointTarget, ``look_at_m``) or a place on the globe (a GeoTarget, ``geo`` with an optional
    ``altitude``). A preset *is* a target: :attr:`target` is what the controller
    moves to, the scenario runner plays and a trace shows; its config form (:meth:`to_data`) is the target's JSON
    form with the config's name for a look-at point."""

    name: str
    pose: JointsTarget | OrientationTarget | PointTarget | GeoTarget

    @property
    def target(self) -> PresetTarget:
        """The preset as a target: a :class:`~pantilt.targets.PresetTarget` named :attr:`name` around its pose."""
        from pantilt.targets import PresetTarget

        return PresetTarget(self.name, self.pose)

    def to_data(self) -> dict[str, Any]:
        """The preset in its config form (the keys of ``[presets.NAME]``: degrees, metres)."""
        data = self.pose.to_data()
        if "point" in data:  # the config's key for a point to look at
            data["look_at_m"] = data.pop("point")
        return data

    @property
    def kind(self) -> PresetKind:
        """``"joints"``, ``"ypr"``, ``"quat"``, ``"look_at"`` or ``"geo"``: which config form the preset has."""
        return _KIND_OF_KEY[next(iter(self.to_data()))]

    @property
    def pan_deg(self) -> float | None:
        """The joint angle of a ``joints`` preset, degrees (else None)."""
        value = self.to_data().get("pan_deg")
        return None if value is None else float(value)

    @property
    def tilt_deg(self) -> float | None:
        """The joint angle of a ``joints`` preset, degrees (else None)."""
        value = self.to_data().get("tilt_deg")
        return None if value is None else float(value)

    @property
    def ypr_deg(self) -> tuple[float, float, float] | None:
        """The Euler angles of a ``ypr`` preset, degrees (else None)."""
        value = self.to_data().get("ypr_deg")
        return None if value is None else (float(value[0]), float(value[1]), float(value[2]))

    @property
    def quat(self) -> tuple[float, float, float, float] | None:
        """The unit quaternion of a ``quat`` preset, scalar first (else None)."""
        value = self.to_data().get("quat")
        return None if value is None else (float(value[0]), float(value[1]), float(value[2]), float(value[3]))

    @property
    def look_at_m(self) -> tuple[float, float, float] | None:
        """The world point of a ``look_at`` preset, metres (else None)."""
        value = self.to_data().get("look_at_m")
        return None if value is None else (float(value[0]), float(value[1]), float(value[2]))

    @property
    def geo(self) -> tuple[float, float, float] | None:
        """The place of a ``geo`` preset: latitude, longitude (degrees), height (metres, in the preset's
        ``altitude`` datum); else None."""
        value = self.to_data().get("geo")
        return None if value is None else (float(value[0]), float(value[1]), float(value[2]))

    def orientation(self) -> Quaternion | None:
        """The world camera orientation of a ``ypr``/``quat`` preset (unit quaternion), else None."""
        orientation = getattr(self.pose, "orientation", None)
        return None if orientation is None else orientation.normalized()

    def joint_angles(
        self, geometry: PanTiltGeometry, current: tuple[float, float] | None = None
    ) -> tuple[float, float]:
        """``(pan, tilt)`` in radians for this preset on ``geometry``; ``current`` (radians) picks the
        solution nearest to it. Raises UnreachableTarget when the geometry cannot reach the preset."""
        solution = self.pose.solve(geometry, current=current, strict=True)
        return (float(solution.pan), float(solution.tilt))


_KIND_OF_KEY: dict[str, PresetKind] = {
    "pan_deg": "joints",
    "ypr_deg": "ypr",
    "quat": "quat",
    "look_at_m": "look_at",
    "geo": "geo",
}


@dataclass(frozen=True)
class TourStep:
    """One stop of a tour: ``target`` — a preset's :class:`~pantilt.targets.PresetTarget` when the step names a
    preset, else the pose it gives inline (in a preset's forms) — then ``dwell_s`` seconds there after arriving,
    and ``speed``: the scale (0 < speed ≤ 1) of the axes' max speed and acceleration for the move there."""

    target: PresetTarget | JointsTarget | OrientationTarget | PointTarget
    dwell_s: float = 0.0
    speed: float = 1.0

    @property
    def preset(self) -> str | None:
        """The name of the preset the step names (None for a pose given inline)."""
        from pantilt.targets import PresetTarget

        return self.target.name if isinstance(self.target, PresetTarget) else None

    def to_data(self) -> dict[str, Any]:
        """The step in its config form: ``preset = NAME`` or the pose's keys, ``dwell_s``, ``speed``."""
        from pantilt.targets import PresetTarget

        target = self.target
        data = {"preset": target.name} if isinstance(target, PresetTarget) else Preset("step", target).to_data()
        return {**data, "dwell_s": self.dwell_s, "speed": self.speed}


@dataclass(frozen=True)
class Tour:
    """``[tours.NAME]``: a preset tour (ONVIF's are the model) — ``steps`` visited in turn, ``repeat`` times
    (None: ``"forever"``, until stopped). ``order``: ``"sequential"`` (as listed) or ``"random"`` (each round in a
    new order, reproducible with ``seed``); ``direction``: ``"forward"`` (every round from the first step to the
    last) or ``"pingpong"`` (rounds alternate: there and back, a turn's step not visited twice in a row)."""

    name: str
    steps: tuple[TourStep, ...]
    repeat: int | None = 1
    order: TourOrder = "sequential"
    seed: int | None = None
    direction: TourDirection = "forward"

    @property
    def forever(self) -> bool:
        """True for ``repeat = "forever"``."""
        return self.repeat is None

    def to_data(self) -> dict[str, Any]:
        """The tour in its config form (the keys of ``[tours.NAME]``), every default explicit."""
        data: dict[str, Any] = {
            "steps": [step.to_data() for step in self.steps],
            "repeat": "forever" if self.repeat is None else self.repeat,
            "order": self.order,
            "direction": self.direction,
        }
        if self.seed is not None:
            data["seed"] = self.seed
        return data


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]``: what happens on exit, the bus watchdog, and the host-side health limits.

    ``on_exit``: ``"hold"`` keeps torque on (the camera stays put), ``"release"`` turns it off.
    ``watchdog_ms``: the servos' Bus Watchdog (0 off), which stops them when the host stops talking.
    ``max_temperature_c``, ``min_voltage_v``, ``max_voltage_v``: the controller stops commanding and reports
    when a servo is outside them (None: no host-side voltage check; the servo's own limits still apply).
    ``reboot_on_alert``: reboot a servo that raised a hardware alert and resume.
    """

    on_exit: Literal["hold", "release"] = "hold"
    watchdog_ms: int = 0
    max_temperature_c: float = _DEFAULT_MAX_TEMPERATURE_C
    min_voltage_v: float | None = None
    max_voltage_v: float | None = None
    reboot_on_alert: bool = False

    @property
    def watchdog_s(self) -> float:
        """``watchdog_ms`` in seconds (0: off)."""
        return self.watchdog_ms / 1000.0


@dataclass(frozen=True)
class ControlConfig:
    """``[control]``: the control loop rate (Hz), the park pose, and the deadman of rate setpoints.

    ``park`` is resolved to a :class:`Preset`; ``park_preset`` is the preset's name when the file named one
    (``park = "home"``), None when it gave a pose inline. ``setpoint_timeout_s``: rate setpoints older than this
    (seconds) decay to zero (the live loop's deadman).
    """

    rate_hz: float
    park: Preset
    park_preset: str | None = None
    setpoint_timeout_s: float = _DEFAULT_SETPOINT_TIMEOUT_S

    @property
    def period_s(self) -> float:
        """One control period in seconds."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class MavlinkConfig:
    """``[mavlink]``: the MAVLink Gimbal Protocol v2 endpoint (``pantilt mavlink``, :mod:`pantilt.mavlink`).

    ``connection``: a pymavlink connection string (``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``, a
    serial device ``/dev/ttyAMA0,921600``); the default sends to a ground station on this host and listens on no
    address. ``system_id``, ``component_id`` (154 = MAV_COMP_ID_GIMBAL), ``gimbal_device_id`` (1..6, an integrated
    gimbal). ``status_rate_hz``: GIMBAL_DEVICE_ATTITUDE_STATUS a second. ``allowed_systems``: the system ids that
    may take control (empty: any). ``signing_key_file``: a file holding the 32-byte MAVLink 2 signing key (raw, or
    64 hex digits), relative to the config file; None: no signing. ``control_timeout_s``: a controlling client
    whose heartbeat is not heard for this long (seconds) loses control.
    """

    connection: str = "udpout:127.0.0.1:14550"
    system_id: int = 1
    component_id: int = 154
    gimbal_device_id: int = 1
    status_rate_hz: float = 10.0
    allowed_systems: tuple[int, ...] = ()
    signing_key_file: str | None = None
    control_timeout_s: float = 3.0

    def to_data(self) -> dict[str, Any]:
        """The ``[mavlink]`` table (every default explicit; the key file only when set)."""
        data: dict[str, Any] = {
            "connection": self.connection,
            "system_id": self.system_id,
            "component_id": self.component_id,
            "gimbal_device_id": self.gimbal_device_id,
            "status_rate_hz": self.status_rate_hz,
            "allowed_systems": list(self.allowed_systems),
            "control_timeout_s": self.control_timeout_s,
        }
        if self.signing_key_file is not None:
            data["signing_key_file"] = self.signing_key_file
        return data


@dataclass(frozen=True)
class CameraConfig:
    """``[camera]``'s intrinsics, as the file gave them: ``width_px``, ``height_px``, ``fx_px``, ``fy_px``,
    ``cx_px``, ``cy_px`` and ``distortion`` (k1, k2, p1, p2, k3: OpenCV's plumb-bob order); or ``hfov_deg`` with
    the size (square pixels, centred, no distortion); or ``intrinsics_file``, the ROS / OpenCV calibration YAML
    (as written, relative to the config's directory). ``intrinsics``: the camera model they make (pixels, in
    :mod:`pantilt.vision.intrinsics`)."""

    intrinsics: Intrinsics
    width_px: int | None = None
    height_px: int | None = None
    fx_px: float | None = None
    fy_px: float | None = None
    cx_px: float | None = None
    cy_px: float | None = None
    distortion: tuple[float, float, float, float, float] | None = None
    hfov_deg: float | None = None
    intrinsics_file: str | None = None

    def to_data(self) -> dict[str, Any]:
        """The keys as given (TOML data)."""
        data: dict[str, Any] = {}
        for key in ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "hfov_deg", "intrinsics_file"):
            value = getattr(self, key)
            if value is not None:
                data[key] = value
        if self.distortion is not None:
            data["distortion"] = list(self.distortion)
        return data


@dataclass(frozen=True)
class TrackingConfig:
    """``[tracking]``: following what the camera sees. ``lost_after_s``: no detection for this long (s) and the
    object is lost: the rig holds; ``hold_s``: how long it holds (s) before ``on_lost`` — ``"hold"`` (keep
    holding) or the name of a preset to go to."""

    lost_after_s: float = _DEFAULT_LOST_AFTER_S
    hold_s: float = _DEFAULT_HOLD_S
    on_lost: str = "hold"

    def to_data(self) -> dict[str, Any]:
        """The table as TOML data (every key)."""
        return {"lost_after_s": self.lost_after_s, "hold_s": self.hold_s, "on_lost": self.on_lost}


@dataclass(frozen=True)
class RigConfig:
    """A whole rig, validated. ``source`` is the file it came from (or :data:`BUILTIN_SOURCE`).

    Do not mutate ``presets``; derive changed configs with :meth:`with_zero_offsets` or
    :func:`dataclasses.replace` followed by :func:`~pantilt.config.parse_config` of :meth:`to_data`.
    """

    bus: BusConfig
    pan: JointConfig
    tilt: JointConfig
    mount: MountConfig
    camera_offset_m: tuple[float, float, float]
    presets: dict[str, Preset]
    safety: SafetyConfig
    control: ControlConfig
    source: str
    site: SiteConfig | None = None
    landmarks: dict[str, Landmark] = field(default_factory=dict)
    tours: dict[str, Tour] = field(default_factory=dict)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    camera: CameraConfig | None = None
    tracking: TrackingConfig = field(default_factory=TrackingConfig)

    @property
    def is_builtin(self) -> bool:
        """True for the built-in simulated rig (:func:`~pantilt.config.default_config`)."""
        return self.source == BUILTIN_SOURCE

    def geometry(self) -> PanTiltGeometry:
        """The :class:`~pantilt.kinematics.PanTiltGeometry` of this rig (radian limits, mount, offsets, site)."""
        from pantilt.kinematics import PanTiltGeometry

        return PanTiltGeometry(
            pan_limits=self.pan.limits_rad,
            tilt_limits=self.tilt.limits_rad,
            mount=self.mount.orientation(),
            camera_offset=self.camera_offset_m,
            position=self.mount.position_m,
            site=self.site.site() if self.site is not None else None,
        )

    def sightings(self) -> list[Sighting]:
        """The ``[landmarks]`` as :class:`~pantilt.kinematics.sighting.Sighting` objects (in the file's order);
        ConfigError without a ``[site]``."""
        if self.site is None:
            raise ConfigError("expected a [site] table: landmarks are places around the site", file=self.source)
        site = self.site.site()
        return [landmark.sighting(site) for landmark in self.landmarks.values()]

    def preset(self, name: str) -> Preset:
        """The preset called ``name``; ConfigError with the close names and the list when there is none."""
        try:
            return self.presets[name]
        except (KeyError, TypeError):
            raise self._unknown("preset", name, self.presets, "none defined") from None

    def tour(self, name: str) -> Tour:
        """The tour called ``name``; ConfigError with the close names and the list when there is none."""
        try:
            return self.tours[name]
        except (KeyError, TypeError):
            raise self._unknown("tour", name, self.tours, "none defined: add a [tours.NAME] table") from None

    def _unknown(self, what: str, name: object, known: Mapping[str, object], none: str) -> ConfigError:
        names = sorted(known)
        close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        listing = ", ".join(names) if names else none
        message = f"unknown {what} {name!r}{hint}; expected one of: {listing}"
        return ConfigError(message, file=self.source, key=f"{what}s")

    def to_data(self) -> dict[str, Any]:
        """The config as plain TOML data (every default explicit); ``parse_config`` of it gives it back."""
        bus: dict[str, Any] = {
            "port": self.bus.port,
            "baud": self.bus.baud,
            "protocol": self.bus.protocol,
            "latency_ms": self.bus.latency_ms,
            "retries": self.bus.retries,
        }
        if self.bus.timeout_ms is not None:
            bus["timeout_ms"] = self.bus.timeout_ms
        if self.bus.return_delay_us is not None:
            bus["return_delay_us"] = self.bus.return_delay_us
        mount: dict[str, Any] = {"position_m": list(self.mount.position_m)}
        if self.mount.quat is not None:
            mount["quat"] = list(self.mount.quat)
        elif self.mount.ypr_deg is not None:
            mount["ypr_deg"] = list(self.mount.ypr_deg)
        safety: dict[str, Any] = {
            "on_exit": self.safety.on_exit,
            "watchdog_ms": self.safety.watchdog_ms,
            "max_temperature_c": self.safety.max_temperature_c,
            "reboot_on_alert": self.safety.reboot_on_alert,
        }
        if self.safety.min_voltage_v is not None:
            safety["min_voltage_v"] = self.safety.min_voltage_v
        if self.safety.max_voltage_v is not None:
            safety["max_voltage_v"] = self.safety.max_voltage_v
        park: Any = self.control.park_preset if self.control.park_preset else self.control.park.to_data()
        data: dict[str, Any] = {
            "bus": bus,
            "pan": _joint_data(self.pan),
            "tilt": _joint_data(self.tilt),
            "mount": mount,
            "camera": {"offset_m": list(self.camera_offset_m), **(self.camera.to_data() if self.camera else {})},
        }
        if self.site is not None:
            data["site"] = self.site.to_data()
        data["presets"] = {name: p.to_data() for name, p in self.presets.items()}
        if self.landmarks:
            data["landmarks"] = {name: landmark.to_data() for name, landmark in self.landmarks.items()}
        data["safety"] = safety
        data["control"] = {
            "rate_hz": self.control.rate_hz,
            "park": park,
            "setpoint_timeout_s": self.control.setpoint_timeout_s,
        }
        if self.tours:
            data["tours"] = {name: tour.to_data() for name, tour in self.tours.items()}
        if self.mavlink != MavlinkConfig():
            data["mavlink"] = self.mavlink.to_data()
        data["tracking"] = self.tracking.to_data()
        return data

    def dump_toml(self) -> str:
        """The config as TOML text, every default explicit (comments of the original are not kept: use
        :func:`~pantilt.config.write_zero_offsets` to change a file in place)."""
        return _dump_toml(self.to_data(), header=f"pantilt rig configuration (from {self.source})")

    def with_zero_offsets(self, pan_ticks: int, tilt_ticks: int) -> RigConfig:
        """This config with new ``zero_ticks`` for pan and tilt, validated again (the limits must still be
        reachable from the new zero). Raises ConfigError naming the key otherwise."""
        from pantilt.config.parse import parse_config

        data = self.to_data()
        data["pan"]["zero_ticks"] = _check_ticks("pan", pan_ticks, self.source)
        data["tilt"]["zero_ticks"] = _check_ticks("tilt", tilt_ticks, self.source)
        return parse_config(data, source=self.source)


def _joint_data(joint: JointConfig) -> dict[str, Any]:
    return {
        "id": joint.id,
        "model": joint.model,
        "zero_ticks": joint.zero_ticks,
        "direction": joint.direction,
        "min_deg": joint.min_deg,
        "max_deg": joint.max_deg,
        "max_speed_dps": joint.max_speed_dps,
        "max_accel_dps2": joint.max_accel_dps2,
        "gear_ratio": joint.gear_ratio,
        "multi_turn": joint.multi_turn,
    }


def _orientation(
    quat: tuple[float, float, float, float] | None, ypr_deg: tuple[float, float, float] | None
) -> Quaternion | None:
    """A unit quaternion from a config's ``quat`` (scalar first) or ``ypr_deg`` (intrinsic Z-Y′-X″), None for
    neither."""
    from pantilt.quaternion import Quaternion

    if quat is not None:
        return Quaternion(*quat).normalized()
    if ypr_deg is not None:
        yaw, pitch, roll = (math.radians(a) for a in ypr_deg)
        return Quaternion.from_euler(yaw, pitch, roll)
    return None


def _check_ticks(axis: str, value: object, source: str) -> int:
    """``value`` as a zero offset for ``axis``: an integer (not a boolean), else ConfigError naming the key."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(
            f"expected an integer number of ticks, got {describe_value(value)}", file=source, key=f"{axis}.zero_ticks"
        )
    return value


# --------------------------------------------------------------------------- the servos' reach


def _tick_range(model: ServoModel, multi_turn: bool) -> tuple[int, int]:
    if multi_turn and model.extended_range is not None:
        return model.extended_range
    return (model.min_position, model.max_position)


def _reach_rad(
    model: ServoModel, zero: int, direction: int, gear_ratio: float, multi_turn: bool
) -> tuple[float, float]:
    """Joint angles (rad) of the tick range's ends with one tick of overhang each side (the servo's
    resolution: ±180° fits a 4096-tick servo, ±150° the AX-12A), as :class:`~pantilt.joint.Joint` allows."""
    low, high = _tick_range(model, multi_turn)
    step = direction * model.radians_per_tick / gear_ratio
    a, b = (low - 1 - zero) * step, (high + 1 - zero) * step
    return (min(a, b), max(a, b))


# --------------------------------------------------------------------------- as TOML


_NAMED_TABLES = (("presets",), ("landmarks",), ("tours",))  # tables of named tables: a [NAME.x] section for each


def _dump_toml(data: Mapping[str, Any], *, header: str) -> str:
    """Config data as TOML text: a section per table, ``[presets.NAME]`` for each preset, ``[landmarks.NAME]``
    for each landmark and ``[tours.NAME]`` for each tour, other nested tables (an inline park pose, a tour's
    steps) written inline."""
    lines = [f"# {header}", ""]

    def table(path: tuple[str, ...], body: Mapping[str, Any]) -> None:
        named = path in _NAMED_TABLES
        scalars = {k: v for k, v in body.items() if not (isinstance(v, dict) and named)}
        if not named or scalars:
            lines.append(f"[{format_key(path)}]")
            lines.extend(f"{format_key((k,))} = {format_value(v)}" for k, v in scalars.items())
            lines.append("")
        if named:
            for name, entry in body.items():
                table((*path, name), entry)

    for name, body in data.items():
        table((name,), body)
    return "\n".join(lines)
