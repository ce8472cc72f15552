"""Reading a rig config: TOML text → the validated, frozen objects of :mod:`pantilt.config.model`.

Validation happens once, here, before anything reaches the bus: every problem raises
:class:`~pantilt.errors.ConfigError` (a ValueError) whose message names the file, the dotted key (``pan.max_deg``)
and what was expected. Unknown keys get a "did you mean" suggestion. The first problem found is reported, a
table's unknown keys before its values.

A key whose rule stands on its own — a range, a unit, a default — is declared once as a spec (``_LATENCY_MS``,
``_RATE_HZ``, …), and its message is built from it: a change to the rule is a change to one line. The rules that
depend on other keys (a joint's reach on its servo model, zero and gear ratio; a preset on the limits and the
geometry; a ``dxlsim://`` URL on the bus and the joints) are code, next to the specs of their table.

:func:`write_zero_offsets` writes calibrated zeros back into a file, :func:`write_landmark` a sighting and
:func:`write_site_orientation` a fitted heading and level, all through :mod:`pantilt.config.toml_edit`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import importlib.resources
import importlib.util
import math
import os
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pantilt._validate import describe
from pantilt.config.model import (
    _DEFAULT_HOLD_S,
    _DEFAULT_LATENCY_MS,
    _DEFAULT_LOST_AFTER_S,
    _DEFAULT_MAX_ACCEL_DPS2,
    _DEFAULT_MAX_SPEED_DPS,
    _DEFAULT_MAX_TEMPERATURE_C,
    _DEFAULT_RATE_HZ,
    _DEFAULT_RETRIES,
    _DEFAULT_SETPOINT_TIMEOUT_S,
    BUILTIN_SOURCE,
    NAME_PATTERN,
    BusConfig,
    CameraConfig,
    ControlConfig,
    JointConfig,
    Landmark,
    MavlinkConfig,
    MountConfig,
    Preset,
    RigConfig,
    SafetyConfig,
    SiteConfig,
    Tour,
    TourStep,
    TrackingConfig,
    _check_ticks,
    _reach_rad,
    _tick_range,
)
from pantilt.config.toml_edit import (
    KeyPath,
    TomlValue,
    describe_value,
    format_key,
    parse_toml,
    read_text,
    write_values,
)
from pantilt.errors import ConfigError, UnknownModel, WrongType
from pantilt.kinematics.site import ALTITUDES, MAX_LEVEL_DEG, SITE_HEIGHT_LIMITS_M, check_place
from pantilt.models import ServoModel, get_model
from pantilt.protocol.constants import (
    MAX_ID,
    PROFILE_MAX,
    RETURN_DELAY_MAX,
    RETURN_DELAY_UNIT_S,
    WATCHDOG_MAX,
    WATCHDOG_UNIT_S,
)

if TYPE_CHECKING:
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.targets import GeoTarget

__all__ = [
    "default_config",
    "load_config",
    "loads_config",
    "parse_config",
    "write_landmark",
    "write_site_orientation",
    "write_zero_offsets",
]

# --------------------------------------------------------------------------- limits the validation applies

# The register units in the config's own (integer) units: ms and µs.
_WATCHDOG_UNIT_MS = round(WATCHDOG_UNIT_S * 1000)
_WATCHDOG_MAX_MS = WATCHDOG_MAX * _WATCHDOG_UNIT_MS
_RETURN_DELAY_UNIT_US = round(RETURN_DELAY_UNIT_S * 1e6)
_RETURN_DELAY_MAX_US = RETURN_DELAY_MAX * _RETURN_DELAY_UNIT_US
_LIMIT_TOLERANCE_DEG = 1e-9  # float slack when comparing a preset with the limits
_JOINT_SLACK_RAD = 1e-9  # pantilt.joint's tolerance at a limit
_MAX_CAMERA_OFFSET_M = 1.0  # larger is almost certainly millimetres written as metres
_ANGLE_BOUND_DEG = 360.0  # Euler angles in a config: any rotation is within ±360°

_TOP_KEYS = (
    "bus", "pan", "tilt", "mount", "camera", "site", "presets", "landmarks", "tours", "safety", "control",
    "tracking", "mavlink",
)
_BUS_KEYS = ("port", "baud", "protocol", "latency_ms", "retries", "timeout_ms", "return_delay_us")
_JOINT_KEYS = (
    "id",
    "model",
    "zero_ticks",
    "direction",
    "min_deg",
    "max_deg",
    "max_speed_dps",
    "max_accel_dps2",
    "gear_ratio",
    "multi_turn",
)
_MOUNT_KEYS = ("ypr_deg", "quat", "position_m")
_INTRINSICS_KEYS = ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "distortion")
_CAMERA_KEYS = ("offset_m", *_INTRINSICS_KEYS, "hfov_deg", "intrinsics_file")
_TRACKING_KEYS = ("lost_after_s", "hold_s", "on_lost")
_PRESET_KEYS = ("pan_deg", "tilt_deg", "ypr_deg", "quat", "look_at_m", "geo", "altitude")
_SITE_KEYS = ("lat_deg", "lon_deg", "height_m", "altitude_msl_m", "geoid_separation_m", "heading_deg", "level_deg")
_LANDMARK_KEYS = ("geo", "altitude", "pan_deg", "tilt_deg")
_SAFETY_KEYS = (
    "on_exit",
    "watchdog_ms",
    "max_temperature_c",
    "min_voltage_v",
    "max_voltage_v",
    "reboot_on_alert",
)
_CONTROL_KEYS = ("rate_hz", "park", "setpoint_timeout_s")
_MAVLINK_KEYS = (
    "connection",
    "system_id",
    "component_id",
    "gimbal_device_id",
    "status_rate_hz",
    "allowed_systems",
    "signing_key_file",
    "control_timeout_s",
)
_TOUR_KEYS = ("steps", "repeat", "order", "seed", "direction")
_TOUR_STEP_KEYS = ("preset", *_PRESET_KEYS, "dwell_s", "speed")

# pyserial ships these URL handlers; pantilt registers dxlsim:// (its own URL handler package).
_KNOWN_SCHEMES = ("dxlsim", "socket", "rfc2217", "loop", "spy", "alt", "hwgrep", "cp2110")

_REQUIRED: Any = object()  # the default of a key that must be given


# =========================================================================== loading


def load_config(path: str | os.PathLike[str]) -> RigConfig:
    """Read and validate a rig config file (TOML). Every problem — a missing file, a directory, text that is
    not UTF-8, a TOML syntax error (with its line and column), an invalid value — raises ConfigError naming
    the file."""
    if not isinstance(path, str | os.PathLike):
        raise WrongType(
            f"load_config takes the path of a rig config file (a str or a pathlib.Path), got {describe(path)}"
        )
    source = os.fspath(path)
    if not isinstance(source, str):
        raise WrongType(f"load_config takes a text path (str), got the bytes path {describe(source)}: decode it first")
    text = read_text(Path(source), source)
    return loads_config(text, source=source)


def loads_config(text: str, *, source: str = "<string>") -> RigConfig:
    """Validate a rig config given as TOML text; ``source`` names it in error messages."""
    if not isinstance(text, str):
        raise WrongType(f"loads_config takes the TOML text as a str, got {describe(text)}: for a file use load_config")
    return parse_config(parse_toml(text, source), source=source)


@functools.cache
def default_config() -> RigConfig:
    """The built-in simulated rig: two emulated XM430-W350 behind ``dxlsim://`` (the package's copy of
    ``config/sim.toml``). Read once (a RigConfig is immutable): commands ask for it more than once."""
    text = importlib.resources.files("pantilt").joinpath("data/sim.toml").read_text(encoding="utf-8")
    return loads_config(text, source=BUILTIN_SOURCE)


def write_zero_offsets(path: str | os.PathLike[str], pan_ticks: int, tilt_ticks: int) -> RigConfig:
    """Write new ``zero_ticks`` for pan and tilt into the config file at ``path``, keeping the rest of its
    text and comments as they are; return the new config.

    The file is validated first, then the new config (its limits must be reachable from the new zeros); the
    ``zero_ticks = …`` line of ``[pan]`` and ``[tilt]`` is edited in place (its comment kept) or inserted
    after the table's last key. The edited text must read as the file with exactly the new zeros, and is then
    written atomically (a temporary file renamed over the original, a symlink's target kept). Nothing is
    written when anything fails: ConfigError says why (see :func:`~pantilt.config.toml_edit.write_values`).
    """
    source = os.fspath(path)
    zeros: dict[KeyPath, TomlValue] = {
        ("pan", "zero_ticks"): _check_ticks("pan", pan_ticks, source),
        ("tilt", "zero_ticks"): _check_ticks("tilt", tilt_ticks, source),
    }
    return write_values(path, zeros, validate=lambda text: loads_config(text, source=source))


def write_landmark(
    path: str | os.PathLike[str], name: str, place: GeoTarget, pan_deg: float, tilt_deg: float
) -> RigConfig:
    """Write a sighting into the config file at ``path`` as ``[landmarks.NAME]`` — the place (``geo``,
    ``altitude``) and the joint angles read while the camera looked at it (degrees) — keeping the rest of the
    file as it is (the table is added, or its keys replaced); return the new config. The file must have a
    ``[site]``. Validated before and after, written atomically, nothing written on failure (ConfigError), as
    :func:`write_zero_offsets`."""
    source = os.fspath(path)
    _check_name("landmark", name, source)
    landmark = Landmark(name, place, float(pan_deg), float(tilt_deg))
    values: dict[KeyPath, TomlValue] = {("landmarks", name, k): v for k, v in landmark.to_data().items()}
    return write_values(path, values, validate=lambda text: loads_config(text, source=source))


def write_site_orientation(
    path: str | os.PathLike[str], heading_deg: float, level_deg: tuple[float, float] | None = None
) -> RigConfig:
    """Write a fitted ``heading_deg`` (and ``level_deg = [roll, pitch]``, when given) into ``[site]`` of the
    config file at ``path``, keeping the rest of the file as it is; return the new config. As
    :func:`write_zero_offsets`: validated before and after, atomic, nothing written on failure."""
    source = os.fspath(path)
    values: dict[KeyPath, TomlValue] = {("site", "heading_deg"): float(heading_deg)}
    if level_deg is not None:
        values[("site", "level_deg")] = [float(level_deg[0]), float(level_deg[1])]
    return write_values(path, values, validate=lambda text: loads_config(text, source=source))


# =========================================================================== messages


def _num(value: float) -> str:
    """A number for a message: integers without a fraction, others with up to 6 significant digits."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:.6g}"


def _bound(value: float) -> str:
    """A reach bound for a message, to 3 decimals (finer than a tick, so the number shown is within reach)."""
    return _num(round(value, 3))


def _suggest(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    if not close:
        close = difflib.get_close_matches(word.lower(), list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


# =========================================================================== key specs and the table reader


@dataclass(frozen=True)
class _Range:
    """The rule of a numeric key: ``lo`` to ``hi`` (``lo`` excluded when ``lo_open``; both infinite: any finite
    number) and the value an absent key takes (``_REQUIRED``: it must be given).

    The expectation its messages state is built from the rule: ``what``, `` in {unit}``, the range (`` from lo to
    hi`` or ``, greater than lo and at most hi``) and ``note`` — ``"a latency in ms from 0 to 255"`` — unless
    ``text`` gives it whole (for rules with more to say than a range).
    """

    key: str
    lo: float
    hi: float
    what: str
    unit: str = ""
    note: str = ""
    default: Any = _REQUIRED
    lo_open: bool = False
    text: str = ""

    @property
    def expect(self) -> str:
        if self.text:
            return self.text
        unit = f" in {self.unit}" if self.unit else ""
        if math.isinf(self.lo) and math.isinf(self.hi):
            span = ""
        elif self.lo_open:
            span = f", greater than {_num(self.lo)} and at most {_num(self.hi)}"
        else:
            span = f" from {_num(self.lo)} to {_num(self.hi)}"
        note = f" {self.note}" if self.note else ""
        return f"{self.what}{unit}{span}{note}"


@dataclass(frozen=True)
class _Number(_Range):
    """A key that takes any number (an integer or a float) in its range."""


@dataclass(frozen=True)
class _Integer(_Range):
    """A key that takes an integer (a float is refused) in its range, a multiple of ``step``."""

    step: int = 1


# The keys whose rule needs nothing but itself. (The rules of pan/tilt's other keys depend on the servo model.)
_SERVO_ID = _Integer("id", 0, MAX_ID, "a servo ID, an integer")
_GEAR_RATIO = _Number("gear_ratio", 0.01, 100.0, "a number", note="(servo turns per joint turn)", default=1.0)
_PROTOCOL = _Integer("protocol", 1, 2, "", text="1 or 2 (the Dynamixel protocol)")  # default: the models'
_BAUD = _Integer("baud", 1, 10_000_000, "", text="a baud rate in bit/s, such as 57600 or 1000000")
_LATENCY_MS = _Number("latency_ms", 0.0, 255.0, "a latency", "ms", default=_DEFAULT_LATENCY_MS)
_RETRIES = _Integer("retries", 0, 10, "a retry count", default=_DEFAULT_RETRIES)
_TIMEOUT_MS = _Number("timeout_ms", 0.0, 10_000.0, "a timeout", "ms", lo_open=True)  # optional
_RETURN_DELAY_US = _Integer(  # optional
    "return_delay_us",
    0,
    _RETURN_DELAY_MAX_US,
    "an even number of µs",
    note=f"(Return Delay Time is in {_RETURN_DELAY_UNIT_US} µs units)",
    step=_RETURN_DELAY_UNIT_US,
)
_WATCHDOG_MS = _Integer(
    "watchdog_ms",
    0,
    _WATCHDOG_MAX_MS,
    "",
    default=0,
    step=_WATCHDOG_UNIT_MS,
    text=f"0 (off) or a multiple of {_WATCHDOG_UNIT_MS} ms up to {_WATCHDOG_MAX_MS} (the Bus Watchdog's unit)",
)
_MAX_TEMPERATURE_C = _Number(
    "max_temperature_c", 20.0, 100.0, "a temperature", "°C", default=_DEFAULT_MAX_TEMPERATURE_C
)
_MIN_VOLTAGE_V = _Number("min_voltage_v", 0.0, 30.0, "a voltage", "V", lo_open=True)  # optional
_MAX_VOLTAGE_V = dataclasses.replace(_MIN_VOLTAGE_V, key="max_voltage_v")  # optional
_RATE_HZ = _Number("rate_hz", 1.0, 1000.0, "a rate", "Hz", default=_DEFAULT_RATE_HZ)
# The deadman of rate setpoints: a client that stops sending rates for this long stops the rig.
_SETPOINT_TIMEOUT_S = _Number(
    "setpoint_timeout_s", 0.0, 60.0, "a time", "s", lo_open=True, default=_DEFAULT_SETPOINT_TIMEOUT_S
)
_IMAGE_SIZE_PX = _Integer("width_px", 1, 100_000, "an image size in pixels, an integer")
_FOCAL_PX = _Number("fx_px", 0.0, 1e6, "a focal length", "pixels", lo_open=True)
_PRINCIPAL_PX = _Number(
    "cx_px", -1e6, 1e6, "a principal point", "pixels", note="(OpenCV's: from the top-left pixel's centre)"
)
_HFOV_DEG = _Number(
    "hfov_deg", 0.0, 180.0, "a horizontal field of view", "degrees", lo_open=True, note="(edge to edge)"
)
_LOST_AFTER_S = _Number("lost_after_s", 0.0, 60.0, "a time", "s", lo_open=True, default=_DEFAULT_LOST_AFTER_S)
_HOLD_S = _Number("hold_s", 0.0, 3600.0, "a time", "s", default=_DEFAULT_HOLD_S)
_LAT_DEG = _Number("lat_deg", -90.0, 90.0, "a latitude", "degrees", note="(WGS84, north positive)")
_LON_DEG = _Number(
    "lon_deg", -180.0, 180.0, "a longitude", "degrees", note="(WGS84, east positive; not wrapped: 190 is -170)"
)
_SITE_HEIGHT_M = _Number(
    "height_m", SITE_HEIGHT_LIMITS_M[0], SITE_HEIGHT_LIMITS_M[1], "a height above the WGS84 ellipsoid", "metres"
)
_ALTITUDE_MSL_M = dataclasses.replace(_SITE_HEIGHT_M, key="altitude_msl_m", what="an altitude above mean sea level")
_GEOID_SEPARATION_M = _Number(
    "geoid_separation_m",
    -150.0,
    150.0,
    "the geoid height N at the site",
    "metres",
    note="(height above the ellipsoid = altitude_msl_m + N)",
)
_HEADING_DEG = _Number(
    "heading_deg",
    -360.0,
    360.0,
    "a compass heading",
    "degrees",
    note="(of the rig's forward axis, clockwise from true north)",
)


class _Table:
    """One TOML table being read: type and range checks that name the dotted key and the expectation."""

    def __init__(
        self,
        data: object,
        path: tuple[str, ...],
        source: str,
        allowed: Sequence[str],
        *,
        what: str,
        label: str | None = None,
    ) -> None:
        self.path = path
        self.source = source
        self.label = label  # the dotted key as messages show it, when the path alone cannot say it (steps[2])
        if not isinstance(data, dict):
            raise ConfigError(
                f"expected a table ({what}), got {describe_value(data)}", file=source, key=label or format_key(path)
            )
        self.data: dict[str, Any] = data
        for key in data:
            if key not in allowed:
                raise self.fail(key, f"unknown key{_suggest(str(key), allowed)}; expected one of: {', '.join(allowed)}")

    def key(self, name: str | None = None) -> str:
        if self.label is not None:
            return self.label if name is None else f"{self.label}.{format_key((name,))}"
        return format_key((*self.path, name) if name is not None else self.path)

    def fail(self, name: str | None, message: str) -> ConfigError:
        return ConfigError(message, file=self.source, key=self.key(name) or None)

    def has(self, name: str) -> bool:
        return name in self.data

    def value(self, name: str, default: Any, expect: str) -> Any:
        """The raw value of ``name``; ``default`` when it is absent (``_REQUIRED``: "missing; expected …")."""
        value = self.data.get(name, _REQUIRED)
        if value is _REQUIRED:
            if default is _REQUIRED:
                raise self.fail(name, f"missing; expected {expect}")
            return default
        return value

    def integer(self, spec: _Integer) -> int:
        expect = spec.expect
        if spec.key not in self.data and spec.default is not _REQUIRED:
            return int(spec.default)
        value = self.value(spec.key, spec.default, expect)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(spec.key, f"expected {expect}, got {describe_value(value)}")
        if not spec.lo <= value <= spec.hi or (spec.lo_open and value <= spec.lo):
            raise self.fail(spec.key, f"expected {expect}, got {describe(value)}")
        if value % spec.step:
            raise self.fail(spec.key, f"expected {expect}, got {value}")
        return value

    def number(self, spec: _Number) -> float:
        expect = spec.expect
        if spec.key not in self.data and spec.default is not _REQUIRED:
            return float(spec.default)
        value = self.value(spec.key, spec.default, expect)
        return _check_number(value, spec.lo, spec.hi, spec.lo_open, expect, lambda m: self.fail(spec.key, m))

    def boolean(self, name: str, *, default: Any = _REQUIRED) -> bool:
        value = self.value(name, default, "true or false")
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {describe_value(value)}")
        return value

    def string(self, name: str, *, default: Any = _REQUIRED, expect: str = "a string") -> str:
        value = self.value(name, default, expect)
        if not isinstance(value, str):
            raise self.fail(name, f"expected {expect}, got {describe_value(value)}")
        return value

    def choice(self, name: str, choices: Sequence[str], *, default: Any = _REQUIRED) -> str:
        expect = "one of " + ", ".join(f'"{c}"' for c in choices)
        value = self.string(name, default=default, expect=expect)
        if value not in choices:
            raise self.fail(name, f"expected {expect}, got {value!r}{_suggest(value, choices)}")
        return value

    def vector(
        self,
        name: str,
        size: int,
        *,
        lo: float = -math.inf,
        hi: float = math.inf,
        what: str = "numbers",
    ) -> tuple[float, ...]:
        bounds = "" if math.isinf(lo) and math.isinf(hi) else f" from {_num(lo)} to {_num(hi)}"
        expect = f"an array of {size} finite {what}{bounds}"
        value = self.value(name, _REQUIRED, expect)
        if not isinstance(value, list):
            raise self.fail(name, f"expected {expect}, got {describe_value(value)}")
        if len(value) != size:
            raise self.fail(name, f"expected {expect}, got {describe_value(value)}")
        out: list[float] = []
        for index, element in enumerate(value):

            def fail(message: str, index: int = index) -> ConfigError:
                return self.fail(name, f"element {index}: {message}")

            out.append(_check_number(element, lo, hi, False, expect, fail))
        return tuple(out)


def _check_number(
    value: object, lo: float, hi: float, lo_open: bool, expect: str, fail: Callable[[str], ConfigError]
) -> float:
    if not _is_number(value):
        raise fail(f"expected {expect}, got {describe_value(value)}")
    assert isinstance(value, int | float)
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float range
        raise fail(f"expected {expect}, got {describe(value)}") from None
    if not math.isfinite(number):
        finite = "" if "finite" in expect else " (finite)"
        raise fail(f"expected {expect}{finite}, got {_num(number)}")
    if number < lo or number > hi or (lo_open and number <= lo):
        raise fail(f"expected {expect}, got {_num(number)}")
    return number


_MAV_SYSTEM_ID = _Integer("system_id", 1, 255, "a MAVLink system id", default=1)
_MAV_COMPONENT_ID = _Integer(
    "component_id", 1, 255, "a MAVLink component id", note="(154 = MAV_COMP_ID_GIMBAL, 171..175 = GIMBAL2..6)",
    default=154,
)
_MAV_DEVICE_ID = _Integer("gimbal_device_id", 1, 6, "a gimbal device id", note="(an integrated gimbal)", default=1)
_MAV_STATUS_RATE_HZ = _Number("status_rate_hz", 0.0, 100.0, "a rate", "Hz", lo_open=True, default=10.0)
_MAV_CONTROL_TIMEOUT_S = _Number("control_timeout_s", 0.0, 60.0, "a timeout", "s", lo_open=True, default=3.0)


# =========================================================================== parsing


def parse_config(data: Mapping[str, Any], *, source: str) -> RigConfig:
    """Validate TOML data (as :func:`tomllib.loads` returns it) into a :class:`RigConfig`.

    ``source`` names the file in every error message. Raises ConfigError for the first problem found, unknown
    keys of a table before its values.
    """
    from pantilt.targets import JointsTarget

    top = _Table(dict(data) if isinstance(data, Mapping) else data, (), source, _TOP_KEYS, what="a rig config")
    for required in ("bus", "pan", "tilt"):
        if not top.has(required):
            raise ConfigError(f"missing table [{required}]; expected a [{required}] table", file=source, key=required)

    pan = _parse_joint(top.data["pan"], "pan", source)
    tilt = _parse_joint(top.data["tilt"], "tilt", source)
    bus = _parse_bus(top.data["bus"], source, pan, tilt)
    mount, camera_offset = _parse_mount(top.data.get("mount", {}), top.data.get("camera", {}), source)
    camera = _parse_camera(top.data.get("camera", {}), source)
    safety = _parse_safety(top.data.get("safety", {}), source, pan, tilt)
    control_table = _Table(top.data.get("control", {}), ("control",), source, _CONTROL_KEYS, what="the control loop")
    rate_hz = control_table.number(_RATE_HZ)
    setpoint_timeout_s = control_table.number(_SETPOINT_TIMEOUT_S)
    if safety.watchdog_ms and safety.watchdog_ms < 2 * 1000.0 / rate_hz:
        raise ConfigError(
            f"expected 0 (off) or at least two control periods ({_num(2 * 1000.0 / rate_hz)} ms at "
            f"control.rate_hz = {_num(rate_hz)}), got {safety.watchdog_ms}: the watchdog would expire "
            "between cycles",
            file=source,
            key="safety.watchdog_ms",
        )

    site = _parse_site(top.data["site"], source) if top.has("site") else None

    partial = RigConfig(
        bus=bus,
        pan=pan,
        tilt=tilt,
        mount=mount,
        camera_offset_m=camera_offset,
        presets={},
        safety=safety,
        control=ControlConfig(
            rate_hz=rate_hz,
            park=Preset("park", JointsTarget.from_deg(0.0, 0.0)),
            setpoint_timeout_s=setpoint_timeout_s,
        ),
        source=source,
        site=site,
    )
    geometry = _make_geometry(partial)
    presets = _parse_presets(top.data.get("presets", {}), source, partial, geometry)
    park, park_name = _parse_park(control_table, presets, partial, geometry)
    landmarks = _parse_landmarks(top.data["landmarks"], source, partial) if top.has("landmarks") else {}
    tours = _parse_tours(top.data.get("tours", {}), source, partial, presets, geometry)
    mavlink = _parse_mavlink(top.data["mavlink"], source) if top.has("mavlink") else MavlinkConfig()
    tracking = _parse_tracking(top.data.get("tracking", {}), source, presets)
    return dataclasses.replace(
        partial,
        camera=camera,
        tracking=tracking,
        presets=presets,
        control=ControlConfig(
            rate_hz=rate_hz, park=park, park_preset=park_name, setpoint_timeout_s=setpoint_timeout_s
        ),
        landmarks=landmarks,
        tours=tours,
        mavlink=mavlink,
    )


def _make_geometry(config: RigConfig) -> PanTiltGeometry:
    try:
        return config.geometry()
    except ValueError as exc:  # InputError from the kinematics: the message says what
        raise ConfigError(f"the rig geometry is not valid: {exc}", file=config.source) from None


# --------------------------------------------------------------------------- [pan] / [tilt]


def _limit_fits(
    model: ServoModel,
    zero: int,
    direction: int,
    gear_ratio: float,
    multi_turn: bool,
    angle_deg: float,
    upper: bool,
) -> bool:
    """Whether a joint limit is within the servo's reach, judged in ticks exactly as Joint judges it: the
    limit's tick (rounded inwards, with Joint's 1e-9 rad slack) may overhang the tick range by one tick."""
    low, high = _tick_range(model, multi_turn)
    step = direction * model.radians_per_tick / gear_ratio
    offset = math.radians(angle_deg) / step
    slack = 0.5 * _JOINT_SLACK_RAD / abs(step)
    # The upper joint limit is the upper tick end when the direction is +1, the lower one when it is -1.
    if upper == (step > 0):
        return math.floor(offset + slack) + zero <= high + 1
    return math.ceil(offset - slack) + zero >= low - 1


def _parse_joint(data: object, axis: str, source: str) -> JointConfig:
    table = _Table(data, (axis,), source, _JOINT_KEYS, what=f"the {axis} joint")
    servo_id = table.integer(_SERVO_ID)
    model_expect = 'a servo model name ("xm430-w350", "ax-12a") or model number'
    raw_model = table.value("model", _REQUIRED, model_expect)
    if isinstance(raw_model, bool) or not isinstance(raw_model, str | int):
        raise table.fail("model", f"expected {model_expect}, got {describe_value(raw_model)}")
    try:
        model = get_model(raw_model)
    except ValueError as exc:  # UnknownModel (an InputError); also int() of odd digit strings
        raise table.fail("model", str(exc)) from None  # "unknown servo model 'x'; did you mean ..."

    multi_turn = table.boolean("multi_turn", default=False)
    if multi_turn and model.extended_range is None:
        raise table.fail(
            "multi_turn",
            f"expected false: {model.name} has no extended (multi-turn) position mode",
        )
    low_ticks, high_ticks = _tick_range(model, multi_turn)
    mode = "extended position mode" if multi_turn else "position mode"
    zero = table.integer(
        _Integer(
            "zero_ticks",
            low_ticks,
            high_ticks,
            "an integer",
            note=f"(ticks of {model.name} in {mode})",
            default=model.zero_position,
        )
    )
    direction = table.value("direction", 1, "1 or -1")
    if isinstance(direction, bool) or not isinstance(direction, int) or direction not in (1, -1):
        raise table.fail("direction", f"expected 1 or -1, got {describe_value(direction)}")
    gear_ratio = table.number(_GEAR_RATIO)

    if axis == "tilt":
        limit = _Number("", -180.0, 180.0, "a finite number", note="degrees (an elevation)")
    else:
        limit = _Number("", -math.inf, math.inf, "a finite number", "degrees")
    min_deg = table.number(dataclasses.replace(limit, key="min_deg"))
    max_deg = table.number(dataclasses.replace(limit, key="max_deg"))
    if not min_deg < max_deg:
        raise table.fail("min_deg", f"expected less than {axis}.max_deg ({_num(max_deg)}), got {_num(min_deg)}")
    lo_rad, hi_rad = _reach_rad(model, zero, direction, gear_ratio, multi_turn)
    how = (
        f"the reach of {model.name} in {mode} with zero_ticks {zero}, direction {direction}, "
        f"gear_ratio {_num(gear_ratio)}"
    )
    if not _limit_fits(model, zero, direction, gear_ratio, multi_turn, min_deg, upper=False):
        raise table.fail("min_deg", f"expected at least {_bound(math.degrees(lo_rad))} ({how}), got {_num(min_deg)}")
    if not _limit_fits(model, zero, direction, gear_ratio, multi_turn, max_deg, upper=True):
        raise table.fail("max_deg", f"expected at most {_bound(math.degrees(hi_rad))} ({how}), got {_num(max_deg)}")

    # Speed and acceleration at the joint: the servo's figures divided by the gear ratio. The lower bounds are
    # one register unit: less would round to 0, which the servos read as "no limit".
    speed_hi = math.degrees(model.max_speed) / gear_ratio
    speed_lo = math.degrees(model.velocity_unit) / gear_ratio if model.velocity_unit else 0.0
    max_speed = table.number(
        _Number(
            "max_speed_dps",
            speed_lo,
            speed_hi,
            "",
            lo_open=not speed_lo,
            default=max(speed_lo, min(_DEFAULT_MAX_SPEED_DPS, speed_hi)),
            text=(
                f"a speed in °/s from {_num(speed_lo) if speed_lo else '0 (exclusive)'} to {_num(speed_hi)} "
                f"({model.name}'s {'one velocity unit to its ' if speed_lo else ''}no-load speed at the joint)"
            ),
        )
    )
    if model.acceleration_unit is None:
        no_accel = f"0 (no limit): {model.name} has no acceleration profile"
        max_accel = table.number(_Number("max_accel_dps2", 0.0, 0.0, "", default=0.0, text=no_accel))
    else:
        accel_lo = math.degrees(model.acceleration_unit) / gear_ratio
        accel_hi = accel_lo * PROFILE_MAX
        accel = _Number(
            "max_accel_dps2",
            0.0,
            accel_hi,
            "",
            default=min(max(accel_lo, _DEFAULT_MAX_ACCEL_DPS2), accel_hi),
            text=(
                f"0 (no limit) or an acceleration in °/s² from {_num(accel_lo)} to {_num(accel_hi)} "
                f"(one to {PROFILE_MAX} Profile Acceleration units of {model.name} at the joint)"
            ),
        )
        max_accel = table.number(accel)
        if 0.0 < max_accel < accel_lo:
            raise table.fail("max_accel_dps2", f"expected {accel.expect}, got {_num(max_accel)}")

    config = JointConfig(
        axis=axis,
        id=servo_id,
        model=model.name,
        zero_ticks=zero,
        direction=direction,
        min_deg=min_deg,
        max_deg=max_deg,
        max_speed_dps=max_speed,
        max_accel_dps2=max_accel,
        gear_ratio=gear_ratio,
        multi_turn=multi_turn,
    )
    try:  # the joint layer's own check: it must agree with the one above
        config.joint()
    except ValueError as exc:
        raise table.fail(None, f"the joint refuses this calibration: {exc}") from None
    return config


# --------------------------------------------------------------------------- [bus]


def _parse_bus(data: object, source: str, pan: JointConfig, tilt: JointConfig) -> BusConfig:
    table = _Table(data, ("bus",), source, _BUS_KEYS, what="the servo bus")
    port_expect = "a serial device (/dev/ttyUSB0, COM3) or a pyserial URL (dxlsim://…, socket://host:port)"
    port = table.string("port", expect=port_expect)
    if not port or port != port.strip() or any(ord(c) < 32 or ord(c) == 127 for c in port):
        raise table.fail("port", f"expected {port_expect}, got {describe_value(port)}")
    scheme_match = re.match(r"([A-Za-z][A-Za-z0-9+.-]*)://", port)
    if scheme_match and not _scheme_known(scheme_match.group(1).lower()):
        scheme = scheme_match.group(1)
        raise table.fail(
            "port",
            f"unknown URL scheme {scheme!r}{_suggest(scheme.lower(), _KNOWN_SCHEMES)}; expected {port_expect}",
        )

    pan_model, tilt_model = pan.servo_model, tilt.servo_model
    if pan_model.protocol != tilt_model.protocol:
        raise ConfigError(
            f"expected a Protocol {pan_model.protocol}.0 model like pan.model ({pan_model.name}): both "
            f"servos share one bus, and {tilt_model.name} speaks Protocol {tilt_model.protocol}.0",
            file=source,
            key="tilt.model",
        )
    model_protocol = pan_model.protocol
    protocol = table.integer(dataclasses.replace(_PROTOCOL, default=model_protocol))
    if protocol != model_protocol:
        if model_protocol == 1:
            reason = f"{pan_model.name} speaks Protocol 1.0 only"
        else:
            # X-series servos can be switched to Protocol 1.0 (Protocol Type item), but that protocol has no
            # Sync Read, which the control loop depends on: not supported.
            reason = (
                f"{pan_model.name} runs Protocol 2.0 here (pantilt does not drive Protocol 2.0 servos "
                "switched to Protocol 1.0: it has no Sync Read)"
            )
        raise table.fail("protocol", f"expected {model_protocol}: {reason}, got {protocol}")

    baud = table.integer(_BAUD)
    for joint, model in (("pan", pan_model), ("tilt", tilt_model)):
        try:
            model.baud_index(baud)
        except ValueError:
            raise table.fail(
                "baud",
                f"expected a baud rate {model.name} ({joint}.model) supports: {model.describe_baud_rates()}; "
                f"got {baud}",
            ) from None

    if pan.id == tilt.id:
        raise ConfigError(
            f"expected an ID other than pan.id ({pan.id}): two servos on one bus need distinct IDs, got {tilt.id}",
            file=source,
            key="tilt.id",
        )

    config = BusConfig(
        port=port,
        baud=baud,
        protocol=protocol,
        latency_ms=table.number(_LATENCY_MS),
        retries=table.integer(_RETRIES),
        timeout_ms=table.number(_TIMEOUT_MS) if table.has("timeout_ms") else None,
        return_delay_us=table.integer(_RETURN_DELAY_US) if table.has("return_delay_us") else None,
    )
    if config.is_emulated:
        _check_emulated_port(config, pan, tilt, table)
    return config


def _scheme_known(scheme: str) -> bool:
    if scheme in _KNOWN_SCHEMES:
        return True
    if not re.fullmatch(r"[a-z][a-z0-9_]*", scheme):
        return False  # not a module name: pyserial could not load a handler for it either
    import serial

    for package in serial.protocol_handler_packages:
        try:
            if importlib.util.find_spec(f"{package}.protocol_{scheme}") is not None:
                return True
        except (ImportError, ValueError):
            continue
    return False


def _check_emulated_port(bus: BusConfig, pan: JointConfig, tilt: JointConfig, table: _Table) -> None:
    """Read a ``dxlsim://`` URL as the emulator reads it when the port opens — every option and value — then
    cross-check the ids, models, baud and protocol it states with the config. (Options the URL leaves out take
    the emulator's defaults, which are not held against the config: the connect check reports a mismatch.)"""
    # The emulator sits below the port, not beside the config: imported only for a dxlsim:// port.
    from pantilt.sim.network import parse_ids
    from pantilt.sim.urlhandler.protocol_dxlsim import parse_url

    refusal = _emulator_refusal(bus.port, bus.baud)
    if refusal is not None:
        raise table.fail("port", f"expected a dxlsim:// URL the emulator accepts: {refusal}")
    options = parse_url(bus.port)
    baud = _stated(options, "baud")
    if baud is not None and baud != bus.baud:
        raise table.fail(
            "port",
            f"expected the emulated servos' baud (baud={options['baud']} in the URL) to equal bus.baud "
            f"({bus.baud}): a port at another rate hears silence",
        )
    protocol = _stated(options, "protocol")
    if protocol is not None and protocol != bus.protocol:
        raise table.fail(
            "port",
            f"expected protocol={bus.protocol} in the URL like bus.protocol, got protocol={options['protocol']}",
        )
    if "ids" not in options:
        return
    try:  # ids without a model of their own get the URL's model=, or none to compare ("")
        emulated = parse_ids(options["ids"], options.get("model", ""))
    except ValueError as exc:
        raise table.fail("port", f"expected a dxlsim:// URL the emulator accepts: {exc}") from None
    for joint in (pan, tilt):
        if joint.id not in emulated:
            raise table.fail(
                "port",
                f"expected the emulated ids ({', '.join(map(str, sorted(emulated)))}) to include "
                f"{joint.axis}.id {joint.id}",
            )
        name = emulated[joint.id]
        if not name:
            continue
        try:
            model = get_model(name)
        except ValueError:
            continue  # the emulator reports its own unknown model
        if model.number != joint.servo_model.number:
            raise table.fail(
                "port",
                f"expected the emulated servo {joint.id} to be {joint.model} like {joint.axis}.model, got {model.name}",
            )


@functools.lru_cache(maxsize=64)
def _emulator_refusal(port: str, baud: int) -> str | None:
    """Why the emulator refuses the ``dxlsim://`` URL ``port`` opened at ``baud`` bit/s (None: it accepts it),
    found by building the network the URL describes, as opening the port does: an unknown or repeated option
    (the message lists the options), a malformed value. A model pantilt has no control table for is left to the
    port, which names it.

    Cached: configs are loaded often (every command, every test) and the answer depends on the arguments only.
    """
    from pantilt.sim.urlhandler.protocol_dxlsim import network_from_url

    try:
        network_from_url(port, port_baud=baud)
    except UnknownModel:
        return None
    except ValueError as exc:  # InputError, by the emulator's contract
        return str(exc)
    return None


def _stated(options: Mapping[str, str], name: str) -> int | None:
    """The integer option ``name`` of a dxlsim:// URL the emulator accepted, None when the URL leaves it out."""
    try:
        return int(options[name]) if name in options else None
    except ValueError:  # only when the emulator stopped at an unknown model before reading it
        return None


# --------------------------------------------------------------------------- [mount], [camera]


def _parse_quat(table: _Table, name: str) -> tuple[float, float, float, float]:
    from pantilt.quaternion import UNIT_NORM_TOLERANCE as _QUAT_NORM_TOLERANCE  # the one rule for every entry

    quat = table.vector(name, 4, what="numbers [w, x, y, z] (scalar first)")
    norm = math.sqrt(sum(c * c for c in quat))
    if not abs(norm - 1.0) <= _QUAT_NORM_TOLERANCE:
        raise table.fail(
            name,
            f"expected a unit quaternion [w, x, y, z] (norm within {_QUAT_NORM_TOLERANCE} of 1), got norm {_num(norm)}",
        )
    w, x, y, z = (c / norm for c in quat)
    return (w, x, y, z)


def _parse_ypr(table: _Table, name: str) -> tuple[float, float, float]:
    yaw, pitch, roll = table.vector(
        name, 3, lo=-_ANGLE_BOUND_DEG, hi=_ANGLE_BOUND_DEG, what="angles in degrees [yaw, pitch, roll]"
    )
    return (yaw, pitch, roll)


def _parse_point(table: _Table, name: str) -> tuple[float, float, float]:
    x, y, z = table.vector(name, 3, what="coordinates in metres [x, y, z]")
    return (x, y, z)


def _parse_mount(
    mount_data: object, camera_data: object, source: str
) -> tuple[MountConfig, tuple[float, float, float]]:
    table = _Table(mount_data, ("mount",), source, _MOUNT_KEYS, what="the mount")
    if table.has("ypr_deg") and table.has("quat"):
        raise table.fail("quat", "expected either mount.ypr_deg or mount.quat, not both")
    ypr = _parse_ypr(table, "ypr_deg") if table.has("ypr_deg") else None
    quat = _parse_quat(table, "quat") if table.has("quat") else None
    position = _parse_point(table, "position_m") if table.has("position_m") else (0.0, 0.0, 0.0)
    camera = _Table(camera_data, ("camera",), source, _CAMERA_KEYS, what="the camera")
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    if camera.has("offset_m"):
        offset = _parse_point(camera, "offset_m")
        length = math.sqrt(sum(c * c for c in offset))
        if length > _MAX_CAMERA_OFFSET_M:
            raise camera.fail(
                "offset_m",
                f"expected an offset of at most {_num(_MAX_CAMERA_OFFSET_M)} m from the axes' intersection "
                f"(metres, not millimetres), got {_num(length)} m",
            )
    return MountConfig(ypr_deg=ypr, quat=quat, position_m=position), offset


def _parse_camera(data: object, source: str) -> CameraConfig | None:
    """``[camera]``'s intrinsics (the offset is :func:`_parse_mount`'s): one of the three ways, or none."""
    from pantilt.errors import InputError
    from pantilt.vision.intrinsics import Intrinsics, read_calibration_yaml

    table = _Table(data, ("camera",), source, _CAMERA_KEYS, what="the camera")
    given = [k for k in _CAMERA_KEYS[1:] if table.has(k)]
    if not given:
        return None
    if table.has("intrinsics_file"):
        if len(given) > 1:
            raise table.fail(given[1] if given[0] == "intrinsics_file" else given[0],
                             "expected either camera.intrinsics_file or the intrinsics as keys, not both")
        name = table.string("intrinsics_file", expect="the path of a camera calibration YAML (ROS / OpenCV)")
        path = Path(name)
        if not path.is_absolute() and not source.startswith("<"):
            path = Path(source).parent / path  # relative to the config's directory, not to where pantilt runs
        try:
            intrinsics = read_calibration_yaml(path)
        except InputError as exc:
            raise table.fail("intrinsics_file", str(exc)) from None
        return CameraConfig(intrinsics, intrinsics_file=name)
    width = table.integer(_IMAGE_SIZE_PX)
    height = table.integer(dataclasses.replace(_IMAGE_SIZE_PX, key="height_px"))
    if table.has("hfov_deg"):
        others = [k for k in given if k not in ("width_px", "height_px", "hfov_deg")]
        if others:
            raise table.fail(others[0], "expected either camera.hfov_deg (square pixels, centred, no distortion) "
                             "or fx_px, fy_px, cx_px, cy_px, not both")
        hfov = table.number(_HFOV_DEG)
        return CameraConfig(Intrinsics.from_hfov(width, height, math.radians(hfov)), width_px=width,
                            height_px=height, hfov_deg=hfov)
    fx = table.number(_FOCAL_PX)
    fy = table.number(dataclasses.replace(_FOCAL_PX, key="fy_px"))
    cx = table.number(_PRINCIPAL_PX)
    cy = table.number(dataclasses.replace(_PRINCIPAL_PX, key="cy_px"))
    k1, k2, p1, p2, k3 = (
        table.vector("distortion", 5, what="coefficients [k1, k2, p1, p2, k3] (OpenCV's plumb-bob order)")
        if table.has("distortion") else (0.0, 0.0, 0.0, 0.0, 0.0)
    )
    try:
        intrinsics = Intrinsics(width, height, fx, fy, cx, cy, (k1, k2, p1, p2, k3))
    except InputError as exc:
        text = str(exc)
        key = next((k for k, word in (("cx_px", "point cx"), ("cy_px", "point cy")) if word in text), "distortion")
        raise table.fail(key, f"expected intrinsics that describe the image: {exc}") from None
    return CameraConfig(intrinsics, width, height, fx, fy, cx, cy,
                        (k1, k2, p1, p2, k3) if table.has("distortion") else None)


def _parse_tracking(data: object, source: str, presets: Mapping[str, Preset]) -> TrackingConfig:
    table = _Table(data, ("tracking",), source, _TRACKING_KEYS, what="following what the camera sees")
    lost_after = table.number(_LOST_AFTER_S)
    hold = table.number(_HOLD_S)
    names = ", ".join(f'"{n}"' for n in presets)
    expect = '"hold" or the name of a preset' + (f" ({names})" if names else " (none defined)")
    on_lost = table.string("on_lost", default="hold", expect=expect)
    if on_lost != "hold" and on_lost not in presets:
        raise table.fail("on_lost", f"expected {expect}, got {on_lost!r}{_suggest(on_lost, list(presets))}")
    return TrackingConfig(lost_after_s=lost_after, hold_s=hold, on_lost=on_lost)


# --------------------------------------------------------------------------- [site], places, [landmarks]


def _parse_site(data: object, source: str) -> SiteConfig:
    """``[site]``: the place (its height in exactly one datum) and the orientation. A missing or ambiguous datum
    is refused naming the key."""
    table = _Table(data, ("site",), source, _SITE_KEYS, what="the rig's site on the globe")
    lat = table.number(_LAT_DEG)
    lon = table.number(_LON_DEG)
    datum_expect = (
        "a height above the WGS84 ellipsoid in metres (height_m), or altitude_msl_m with geoid_separation_m "
        "(above mean sea level, and the geoid height N there)"
    )
    height = msl = separation = None
    if table.has("height_m") and table.has("altitude_msl_m"):
        raise table.fail(
            "altitude_msl_m",
            "expected either site.height_m (above the WGS84 ellipsoid) or site.altitude_msl_m (above mean sea "
            "level), not both: one height, in one datum",
        )
    if table.has("height_m"):
        if table.has("geoid_separation_m"):
            raise table.fail(
                "geoid_separation_m",
                "expected only with site.altitude_msl_m (it turns an altitude above mean sea level into a height "
                "above the ellipsoid); with site.height_m leave it out, or give altitude_msl_m instead",
            )
        height = table.number(_SITE_HEIGHT_M)
    elif table.has("altitude_msl_m"):
        msl = table.number(_ALTITUDE_MSL_M)
        if not table.has("geoid_separation_m"):
            raise table.fail(
                "geoid_separation_m",
                f"missing; expected {_GEOID_SEPARATION_M.expect}: site.altitude_msl_m is above mean sea level, "
                "and the geoid separation says where that is on the ellipsoid (both or neither)",
            )
        separation = table.number(_GEOID_SEPARATION_M)
        if not SITE_HEIGHT_LIMITS_M[0] <= msl + separation <= SITE_HEIGHT_LIMITS_M[1]:
            raise table.fail("altitude_msl_m", f"expected {_ALTITUDE_MSL_M.expect} with the geoid separation")
    elif table.has("geoid_separation_m"):
        raise table.fail(
            "altitude_msl_m", "missing; expected site.altitude_msl_m with site.geoid_separation_m (both or neither)"
        )
    else:
        raise table.fail("height_m", f"missing; expected {datum_expect}")
    heading = table.number(_HEADING_DEG)
    level: tuple[float, float] | None = None
    if table.has("level_deg"):
        roll, pitch = table.vector(
            "level_deg", 2, lo=-MAX_LEVEL_DEG, hi=MAX_LEVEL_DEG, what="angles in degrees [roll, pitch]"
        )
        level = (roll, pitch)
    config = SiteConfig(lat, lon, heading, height, msl, separation, level)
    try:  # the kinematics' own check: it must agree with the one above
        config.site()
    except ValueError as exc:
        raise table.fail(None, f"the site is not valid: {exc}") from None
    return config


def _parse_place(table: _Table, site: SiteConfig | None) -> GeoTarget:
    """``geo = [lat_deg, lon_deg, h_m]`` with an optional ``altitude`` (the datum) in ``table``, as a
    GeoTarget: ConfigError naming the key for a value out of range, a datum the site cannot give (``"msl"``
    without a geoid separation), or no ``[site]`` at all."""
    from pantilt.targets import GeoTarget

    lat, lon, height = table.vector(
        "geo", 3, what="numbers [latitude, longitude in degrees (WGS84), height in metres]"
    )
    altitude = table.choice("altitude", ALTITUDES, default="ellipsoid")
    if site is None:
        raise table.fail(
            "geo",
            "expected a [site] table in the file: a place on the globe needs the rig's site (lat_deg, lon_deg, "
            "height_m, heading_deg)",
        )
    try:
        place = GeoTarget.from_deg(lat, lon, height, altitude)
        ellipsoid = site.site().ellipsoid_height(place.height, place.altitude)
        check_place(place.lat, place.lon, ellipsoid, what=f"the place ({altitude} height as an ellipsoid height)")
    except ValueError as exc:
        raise table.fail("geo" if altitude != "msl" else "altitude", f"expected a place on the globe: {exc}") from None
    return place


def _check_name(kind: str, name: object, source: str) -> None:
    """``name`` as the name of a ``[presets.NAME]``, ``[landmarks.NAME]`` or ``[tours.NAME]`` table (``kind``:
    "preset", "landmark" or "tour"), else ConfigError naming the table."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ConfigError(
            f"expected a {kind} name of letters, digits, '-' and '_' (at most 64, starting with a letter or digit), "
            f"got {name!r}",
            file=source,
            key=format_key((f"{kind}s", str(name))),
        )


def _named_tables(data: object, kind: str, source: str, keys: Sequence[str]) -> Iterator[tuple[str, _Table]]:
    """Each ``[{kind}s.NAME]`` table of ``data`` (the ``presets``, ``landmarks`` or ``tours`` table) with its name
    checked."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"expected a table of named {kind}s ([{kind}s.NAME]), got {describe_value(data)}",
            file=source,
            key=f"{kind}s",
        )
    for name, body in data.items():
        _check_name(kind, name, source)
        yield name, _Table(body, (f"{kind}s", name), source, keys, what=f"{kind} {name!r}")


def _parse_landmarks(data: object, source: str, config: RigConfig) -> dict[str, Landmark]:
    landmarks: dict[str, Landmark] = {}
    for name, table in _named_tables(data, "landmark", source, _LANDMARK_KEYS):
        place = _parse_place(table, config.site)
        pan = table.number(_Number("pan_deg", -math.inf, math.inf, "a finite number", "degrees", note="(pan sighted)"))
        tilt = table.number(_Number("tilt_deg", -180.0, 180.0, "a number", "degrees", note="(tilt sighted)"))
        landmarks[name] = Landmark(name, place, pan, tilt)
    return landmarks


# --------------------------------------------------------------------------- [safety]


def _parse_safety(data: object, source: str, pan: JointConfig, tilt: JointConfig) -> SafetyConfig:
    table = _Table(data, ("safety",), source, _SAFETY_KEYS, what="safety settings")
    on_exit = table.choice("on_exit", ("hold", "release"), default="hold")
    watchdog = table.integer(_WATCHDOG_MS)
    if watchdog:
        for joint in (pan, tilt):
            if not joint.servo_model.has("Bus Watchdog"):
                raise table.fail(
                    "watchdog_ms",
                    f"expected 0: {joint.model} ({joint.axis}.model) has no Bus Watchdog, got {watchdog}",
                )
    temperature = table.number(_MAX_TEMPERATURE_C)
    min_v = table.number(_MIN_VOLTAGE_V) if table.has("min_voltage_v") else None
    max_v = table.number(_MAX_VOLTAGE_V) if table.has("max_voltage_v") else None
    if min_v is not None and max_v is not None and not min_v < max_v:
        raise table.fail("min_voltage_v", f"expected less than safety.max_voltage_v ({_num(max_v)}), got {_num(min_v)}")
    reboot = table.boolean("reboot_on_alert", default=False)
    if reboot:
        for joint in (pan, tilt):
            if joint.servo_model.protocol == 1:
                raise table.fail(
                    "reboot_on_alert",
                    f"expected false: {joint.model} ({joint.axis}.model) speaks Protocol 1.0, which has no "
                    "Reboot instruction",
                )
    return SafetyConfig(
        on_exit="hold" if on_exit == "hold" else "release",
        watchdog_ms=watchdog,
        max_temperature_c=temperature,
        min_voltage_v=min_v,
        max_voltage_v=max_v,
        reboot_on_alert=reboot,
    )


# --------------------------------------------------------------------------- [mavlink]

_CONNECTION_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:", "/", "COM")


def _parse_mavlink(data: object, source: str) -> MavlinkConfig:
    table = _Table(data, ("mavlink",), source, _MAVLINK_KEYS, what="the MAVLink gimbal endpoint")
    expect = "a pymavlink connection string (udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or a serial device)"
    connection = table.string("connection", default=MavlinkConfig.connection, expect=expect)
    if not connection.startswith(_CONNECTION_PREFIXES):
        raise table.fail("connection", f"expected {expect}, got {connection!r}")
    systems: tuple[int, ...] = ()
    if table.has("allowed_systems"):
        what = "an array of MAVLink system ids (integers from 1 to 255)"
        value = table.data["allowed_systems"]
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 255 for v in value
        ):
            raise table.fail("allowed_systems", f"expected {what}, got {describe_value(value)}")
        systems = tuple(value)
    key_file = table.string("signing_key_file", expect="a file name") if table.has("signing_key_file") else None
    if key_file is not None and not key_file.strip():
        raise table.fail("signing_key_file", "expected a file name, got an empty string")
    return MavlinkConfig(
        connection=connection,
        system_id=table.integer(_MAV_SYSTEM_ID),
        component_id=table.integer(_MAV_COMPONENT_ID),
        gimbal_device_id=table.integer(_MAV_DEVICE_ID),
        status_rate_hz=table.number(_MAV_STATUS_RATE_HZ),
        allowed_systems=systems,
        signing_key_file=key_file,
        control_timeout_s=table.number(_MAV_CONTROL_TIMEOUT_S),
    )


# --------------------------------------------------------------------------- [presets], park


def _parse_preset(table: _Table, name: str, config: RigConfig, geometry: PanTiltGeometry) -> Preset:
    from pantilt.quaternion import Quaternion
    from pantilt.targets import JointsTarget, OrientationTarget, PointTarget
    forms = []
    if table.has("pan_deg") or table.has("tilt_deg"):
        forms.append("pan_deg + tilt_deg")
    forms += [key for key in ("ypr_deg", "quat", "look_at_m", "geo") if table.has(key)]
    one_of = "exactly one of pan_deg + tilt_deg, ypr_deg, quat, look_at_m, geo"
    if not forms:
        raise table.fail(None, f"expected {one_of}; got none")
    if len(forms) > 1:
        raise table.fail(None, f"expected {one_of}; got {' and '.join(forms)}")
    form = forms[0]
    if table.has("altitude") and form != "geo":
        raise table.fail("altitude", f"expected only with geo (the datum of a place's height), not with {form}")
    if form == "pan_deg + tilt_deg":
        angles = []
        for key, joint in (("pan_deg", config.pan), ("tilt_deg", config.tilt)):
            expect = (
                f"a joint angle in degrees within {joint.axis}.min_deg..max_deg "
                f"({_num(joint.min_deg)} to {_num(joint.max_deg)})"
            )
            if not table.has(key):
                raise table.fail(key, f"missing; expected {expect} (pan_deg and tilt_deg go together)")
            value = table.number(_Number(key, -math.inf, math.inf, "", text=expect))
            if not joint.min_deg - _LIMIT_TOLERANCE_DEG <= value <= joint.max_deg + _LIMIT_TOLERANCE_DEG:
                raise table.fail(key, f"expected {expect}, got {_num(value)}")
            angles.append(value)
        return Preset(name, JointsTarget.from_deg(angles[0], angles[1]))
    if form == "ypr_deg":
        preset = Preset(name, OrientationTarget.from_ypr_deg(*_parse_ypr(table, "ypr_deg")))
    elif form == "quat":
        preset = Preset(name, OrientationTarget(Quaternion(*_parse_quat(table, "quat"))))
    elif form == "geo":
        preset = Preset(name, _parse_place(table, config.site))
    else:
        preset = Preset(name, PointTarget(_parse_point(table, "look_at_m")))
    try:
        preset.joint_angles(geometry)
    except ValueError as exc:  # UnreachableTarget, or a point at the optical centre (a place at the rig)
        raise table.fail(form, f"expected a pose the rig can reach within its limits: {exc}") from None
    return preset


def _parse_presets(data: object, source: str, config: RigConfig, geometry: PanTiltGeometry) -> dict[str, Preset]:
    presets: dict[str, Preset] = {}
    for name, table in _named_tables(data, "preset", source, _PRESET_KEYS):
        presets[name] = _parse_preset(table, name, config, geometry)
    return presets


def _unknown_preset(name: str, presets: Mapping[str, Preset]) -> str:
    names = ", ".join(sorted(presets)) or "none defined"
    return f"unknown preset {name!r}{_suggest(name, sorted(presets))}; expected one of: {names}"


def _parse_park(
    control: _Table, presets: dict[str, Preset], config: RigConfig, geometry: PanTiltGeometry
) -> tuple[Preset, str | None]:
    from pantilt.targets import JointsTarget
    if not control.has("park"):
        if "home" in presets:
            return presets["home"], "home"
        default = Preset("park", JointsTarget.from_deg(0.0, 0.0))
        for joint in (config.pan, config.tilt):
            if not joint.min_deg <= 0.0 <= joint.max_deg:
                raise control.fail(
                    "park",
                    "missing; expected a preset name or a pose: the default park pose (pan 0°, tilt 0°) "
                    f"is outside {joint.axis}.min_deg..max_deg "
                    f"({_num(joint.min_deg)} to {_num(joint.max_deg)})",
                )
        return default, None
    value = control.data["park"]
    if isinstance(value, str):
        if value not in presets:
            raise control.fail("park", _unknown_preset(value, presets))
        return presets[value], value
    if isinstance(value, dict):
        table = _Table(value, ("control", "park"), control.source, _PRESET_KEYS, what="the park pose")
        return _parse_preset(table, "park", config, geometry), None
    raise control.fail(
        "park", f"expected a preset name or a pose table (pan_deg/tilt_deg, ...), got {describe_value(value)}"
    )


# --------------------------------------------------------------------------- [tours.NAME]

_MAX_TOUR_STEPS = 1000
_MAX_REPEAT = 1_000_000
_MAX_DWELL_S = 3600.0  # as a script's hold_s
_SEED_MAX = 2**63 - 1
_DWELL_S = _Number("dwell_s", 0.0, _MAX_DWELL_S, "a time", "s", note="(the dwell after arriving)", default=0.0)
_SPEED = _Number(
    "speed",
    0.0,
    1.0,
    "",
    lo_open=True,
    default=1.0,
    text="a scale of the axes' max speed and acceleration, greater than 0 and at most 1",
)
_SEED = _Integer("seed", 0, _SEED_MAX, "an integer", note="(the random order's seed)")
_SAME_POSE_RAD = 1e-6


def _parse_tours(
    data: object, source: str, config: RigConfig, presets: Mapping[str, Preset], geometry: PanTiltGeometry
) -> dict[str, Tour]:
    return {
        name: _parse_tour(table, name, config, presets, geometry)
        for name, table in _named_tables(data, "tour", source, _TOUR_KEYS)
    }


def _parse_tour(
    table: _Table, name: str, config: RigConfig, presets: Mapping[str, Preset], geometry: PanTiltGeometry
) -> Tour:
    expect = "an array of steps, such as [{ preset = \"door\", dwell_s = 2.0 }, { pan_deg = 30, tilt_deg = 0 }]"
    raw = table.value("steps", _REQUIRED, expect)
    if not isinstance(raw, list):
        raise table.fail("steps", f"expected {expect}, got {describe_value(raw)}")
    if not 1 <= len(raw) <= _MAX_TOUR_STEPS:
        raise table.fail("steps", f"expected {expect}: 1 to {_MAX_TOUR_STEPS} steps, got {len(raw)}")
    steps = tuple(
        _parse_tour_step(item, f"{table.key()}.steps[{i}]", table, config, presets, geometry)
        for i, item in enumerate(raw)
    )

    repeat: int | None = 1
    if table.has("repeat"):
        value = table.data["repeat"]
        repeat_expect = f'a count of rounds from 1 to {_MAX_REPEAT}, or "forever"'
        if value == "forever":
            repeat = None
        elif isinstance(value, bool) or not isinstance(value, int):
            raise table.fail("repeat", f"expected {repeat_expect}, got {describe_value(value)}")
        elif not 1 <= value <= _MAX_REPEAT:
            raise table.fail("repeat", f"expected {repeat_expect}, got {describe(value)}")
        else:
            repeat = value
    order = table.choice("order", ("sequential", "random"), default="sequential")
    seed = table.integer(_SEED) if table.has("seed") else None
    if seed is not None and order != "random":
        raise table.fail("seed", f'expected no seed: a seed orders the steps of order = "random", not "{order}"')
    direction = table.choice("direction", ("forward", "pingpong"), default="forward")
    if direction == "pingpong" and order == "random":
        raise table.fail(
            "direction",
            'expected "forward" with order = "random": a random order has no way back to retrace, got "pingpong"',
        )
    if repeat is None:
        _check_forever(table, steps, geometry)
    return Tour(
        name=name,
        steps=steps,
        repeat=repeat,
        order="random" if order == "random" else "sequential",
        seed=seed,
        direction="pingpong" if direction == "pingpong" else "forward",
    )


def _parse_tour_step(
    item: object,
    label: str,
    tour: _Table,
    config: RigConfig,
    presets: Mapping[str, Preset],
    geometry: PanTiltGeometry,
) -> TourStep:
    table = _Table(item, tour.path, tour.source, _TOUR_STEP_KEYS, what="a tour step", label=label)
    poses = [k for k in _PRESET_KEYS if table.has(k)]
    forms = "pan_deg + tilt_deg, ypr_deg, quat or look_at_m"
    if table.has("preset"):
        if poses:
            raise table.fail(poses[0], f"expected either preset or a pose ({forms}) in a step, not both")
        name = table.string("preset", expect="the name of a preset ([presets.NAME])")
        if name not in presets:
            raise table.fail("preset", _unknown_preset(name, presets))
        target: Any = presets[name].target
    elif not poses:
        raise table.fail(None, f'expected preset = "NAME" or a pose ({forms}); got neither')
    else:
        target = _parse_preset(table, "step", config, geometry).pose
    return TourStep(target=target, dwell_s=table.number(_DWELL_S), speed=table.number(_SPEED))


def _check_forever(table: _Table, steps: Sequence[TourStep], geometry: PanTiltGeometry) -> None:
    """What ``repeat = "forever"`` refuses: a tour that would never rest (every dwell 0: the rig would run from
    stop to stop without a pause, and a zero-length loop would spin the host), and one that goes nowhere (every
    step the same pose: it would repeat a move of length zero until stopped)."""
    if all(step.dwell_s == 0.0 for step in steps):
        raise table.fail(
            "repeat",
            'expected a count of rounds: "forever" with every step\'s dwell_s 0 would never rest, the rig running '
            "from stop to stop until stopped; give the steps a dwell_s",
        )
    poses = []
    current: tuple[float, float] | None = None
    for step in steps:
        solution = step.target.solve(geometry, current=current)
        current = (float(solution.pan), float(solution.tilt))
        poses.append(current)
    first = poses[0]
    if all(abs(p[0] - first[0]) <= _SAME_POSE_RAD and abs(p[1] - first[1]) <= _SAME_POSE_RAD for p in poses):
        raise table.fail(
            "repeat",
            'expected a count of rounds: "forever" over steps that are all one pose goes nowhere; give the tour two '
            "different poses, or use pantilt preset NAME",
        )
