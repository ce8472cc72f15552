"""A catalogue of bad inputs: one table, walked case by case, across the API, the CLI, the config and the stream.

Each :class:`Case` names a bad input, how to give it (a call into the API, or a command line), the exact kind of
error expected (an exception class, or the CLI's exit status) and a fragment of the message, which must name the
problem. And for each one, that nothing was written:

- API cases that have a bus run against a :class:`~pantilt.bus.MockBus` (a connected controller, or a bare bus):
  its transaction log must show no write after the bad call. A config case is also handed to
  ``PanTiltController.from_config_file`` with a MockBus: a bad config must not reach the bus at all.
- CLI cases run ``pantilt.cli.main`` in this process, on the built-in simulated rig or a config file. Every
  emulated network the command opens is captured, and so is every byte the host sends: the command must exit
  before moving (no Goal Position command and both servos still where they started).

Exit statuses: 2 for bad input (arguments, config, script lines, unreachable targets with ``--strict``); 1 for a
port that cannot be opened or a servo that is not what the config says (the environment, not the command line);
1 for ``track`` and ``solve --stdin`` when a line was bad: that line gets an ``{"error": ...}`` line on stdout
and the stream goes on to its end.
"""

from __future__ import annotations

import io
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import pantilt.sim.urlhandler.protocol_dxlsim as dxlsim_handler
from pantilt.bus import MockBus
from pantilt.bus.dynamixel import DynamixelBus
from pantilt.clock import ManualClock
from pantilt.config import default_config, load_config, loads_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.errors import (
    ConfigError,
    InputError,
    JointLimitError,
    NoSuchServo,
    PortError,
    ServoMismatch,
    UnknownItem,
    UnknownModel,
    UnreachableTarget,
    WrongType,
)
from pantilt.joint import Joint
from pantilt.kinematics import PanTiltGeometry, Sighting, Site, fit_heading
from pantilt.models import get_model
from pantilt.protocol import Framer, Instruction, InstructionPacket
from pantilt.quaternion import Quaternion
from pantilt.sim.network import SimNetwork, build_network
from pantilt.sim.servo import SimServo
from pantilt.targets import GeoTarget, OrientationTarget, PointTarget, parse_target_line

REPO = Path(__file__).resolve().parent.parent
SIM_TOML = (REPO / "pantilt" / "data" / "sim.toml").read_text(encoding="utf-8")


# =========================================================================== helpers: configs


def edit_toml(text: str, section: str, key: str, value: str | None) -> str:
    """``text`` with ``key`` of ``[section]`` set to the TOML literal ``value`` (added if absent; removed for
    None). Only the simple layout of the example configs is handled: one ``key = value`` per line."""
    lines = text.splitlines()
    header = f"[{section}]"
    start = lines.index(header)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    for i in range(start + 1, end):
        if re.match(rf"{re.escape(key)}\s*=", lines[i]):
            if value is None:
                del lines[i]
            else:
                lines[i] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    if value is not None:
        lines.insert(start + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def sim_with(*edits: tuple[str, str, str | None]) -> str:
    text = SIM_TOML
    for section, key, value in edits:
        text = edit_toml(text, section, key, value)
    return text


# =========================================================================== the context a case runs in


@dataclass
class Ctx:
    """What a case may use: a temp directory, a MockBus rig (made on demand), config files."""

    tmp: Path
    _bus: MockBus | None = None
    _rig: PanTiltController | None = None
    opened: list[PanTiltController] = field(default_factory=list)

    def mock_bus(self, models: Sequence[str] = ("xm430-w350", "xm430-w350"), firmware: int | None = 46) -> MockBus:
        """A MockBus of servos 1 and 2 (the bus the case is checked against)."""
        if self._bus is None:
            clock = ManualClock()
            servos = [
                SimServo(get_model(m), i, clock=clock, firmware=None if "ax" in m else firmware)
                for i, m in zip((1, 2), models, strict=True)
            ]
            self._bus = MockBus(servos, clock=clock, advance_s=0.0005)
        return self._bus

    @property
    def bus(self) -> MockBus | None:
        return self._bus

    def rig(self, toml: str | None = None) -> PanTiltController:
        """A controller connected to a MockBus (the built-in rig, or the config ``toml``); the log is cleared."""
        if self._rig is None:
            config = loads_config(toml, source="<case>") if toml is not None else default_config()
            bus = self.mock_bus()
            self._rig = PanTiltController(config, bus=bus, clock=bus.clock)
            self._rig.connect()
            self.opened.append(self._rig)
            bus.clear_transactions()
        return self._rig

    def config_file(self, text: str | bytes, name: str = "rig.toml") -> str:
        path = self.tmp / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        return str(path)


@dataclass(frozen=True)
class Case:
    """One bad input. ``call`` runs it through the API (``ctx -> anything``) or ``argv`` through the CLI
    (``ctx -> argv``); ``expect`` is the exception class (API) or the exit status (CLI); ``message`` a fragment
    of the error message (a regular expression). ``stdin``: what a CLI command reads. ``requires``: a module that
    must exist (the case is skipped otherwise). ``out``: where the CLI's message goes. ``allowed_writes``: items
    the case may write before it fails (none but for tracking, see TRACK_PROFILE). ``bug``: a known bug of
    another module that makes the case fail today (with ``bug_raises``): the case is marked ``xfail(strict=True)``
    with it, so that the fix shows up as XPASS."""

    id: str
    expect: type[BaseException] | int
    message: str
    call: Callable[[Ctx], object] | None = None
    argv: Callable[[Ctx], list[str]] | None = None
    stdin: str | None = None
    requires: str | None = None
    out: str = "stderr"
    allowed_writes: tuple[str, ...] = ()
    bug: str | None = None
    bug_raises: type[BaseException] = OverflowError


def argv(*args: str) -> Callable[[Ctx], list[str]]:
    return lambda ctx: list(args)


def with_config(command: Sequence[str], text: str | bytes | Callable[[Ctx], str]) -> Callable[[Ctx], list[str]]:
    """``pantilt COMMAND... --config FILE`` where FILE holds ``text`` (or is the path ``text(ctx)`` returns)."""

    def build(ctx: Ctx) -> list[str]:
        path = text(ctx) if callable(text) else ctx.config_file(text)
        return [*command, "--config", path]

    return build


def config_load(text: str | bytes) -> Callable[[Ctx], object]:
    """Load ``text`` as a config file, handing the controller a MockBus that must never be touched."""

    def run(ctx: Ctx) -> object:
        path = ctx.config_file(text)
        return PanTiltController.from_config_file(path, bus=ctx.mock_bus())

    return run


def _tight_geometry() -> PanTiltGeometry:
    return PanTiltGeometry(pan_limits=(-0.5, 0.5), tilt_limits=(-0.3, 0.3), camera_offset=(0.03, 0.0, 0.02))


# track() writes the tracking profile (Profile Acceleration and Velocity: no motion) before it takes the first
# target, so a stream whose first target is bad has written those two items, never a goal.
TRACK_PROFILE = ("Profile Acceleration", "Profile Velocity")

NARROW = sim_with(("tilt", "min_deg", "-30.0"), ("tilt", "max_deg", "30.0"), ("presets.up", "tilt_deg", "30.0"))

# Places on the globe (issue 13). sim.toml's example site and its height above the ellipsoid (MSL 46 + N 45.9);
# a place 1 km north of it and 1000 m down is at elevation −45°, below NARROW's tilt limit.
SITE_DEG = (51.477806, -0.001472, 91.9)
SITE_RAD = (math.radians(SITE_DEG[0]), math.radians(SITE_DEG[1]))
BELOW = (math.radians(51.486799), math.radians(-0.001472), SITE_DEG[2] - 1000.0)
NO_SITE = SIM_TOML[: SIM_TOML.index("[site]")] + SIM_TOML[SIM_TOML.index("[presets.home]") :]
# The built-in rig without its [camera] table (the table ends where the next one begins).
_CAM = SIM_TOML.index("[camera]")
NO_CAMERA = SIM_TOML[:_CAM] + SIM_TOML[SIM_TOML.index("\n[", _CAM) + 1 :]


def _sited() -> PanTiltGeometry:
    return default_config().geometry()

# =========================================================================== the catalogue

CASES: list[Case] = [
    # ---------------------------------------------------------------- quaternions and kinematics (no bus)
    Case("api-nan-quaternion", InputError, r"component w is nan", call=lambda c: Quaternion(math.nan, 0, 0, 0)),
    Case("api-inf-quaternion", InputError, r"not finite", call=lambda c: Quaternion(1, math.inf, 0, 0)),
    Case("api-zero-quaternion", InputError, r"zero norm",
         call=lambda c: PanTiltGeometry().solve(Quaternion(0, 0, 0, 0))),
    Case("api-axis-of-zeros", InputError, r"axis has zero length",
         call=lambda c: Quaternion.from_axis_angle((0, 0, 0), 1.0)),
    Case("api-reflection-matrix", InputError, r"reflection",
         call=lambda c: Quaternion.from_matrix(np.diag([1.0, 1.0, -1.0]))),
    Case("api-non-orthogonal-matrix", InputError, r"not orthogonal",
         call=lambda c: Quaternion.from_matrix(2.0 * np.eye(3))),
    Case("api-scalar-last-tuple", InputError, r"from_xyzw",
         call=lambda c: PanTiltGeometry().solve((0.0, 0.0, 0.0, 1.0))),  # type: ignore[arg-type]
    Case("api-zero-direction", InputError, r"zero length",
         call=lambda c: PanTiltGeometry().solve_direction((0.0, 0.0, 0.0))),
    Case("api-point-at-optical-centre", InputError, r"optical centre",
         call=lambda c: _tight_geometry().solve_point(_tight_geometry().optical_centre(0.0, 0.0))),
    Case("api-strict-unreachable", UnreachableTarget, r"beyond the limits.*nearest reachable",
         call=lambda c: _tight_geometry().solve_direction((0.0, 0.0, 1.0), strict=True)),
    Case("api-nan-current", InputError, r"current pan is nan",
         call=lambda c: PanTiltGeometry().solve(Quaternion(1, 0, 0, 0), current=(math.nan, 0.0))),
    Case("api-solve-many-wrong-shape", InputError, r"shape \(N, 4\)",
         call=lambda c: PanTiltGeometry().solve_many(np.zeros((3, 3)))),
    Case("api-solve-many-nan-row", InputError, r"row 1 holds a non-finite",
         call=lambda c: PanTiltGeometry().solve_many([[1, 0, 0, 0], [math.nan, 0, 0, 0]])),
    Case("api-tilt-limits-beyond-pi", InputError, r"tilt_limits .* within \[-π, π\]",
         call=lambda c: PanTiltGeometry(tilt_limits=(-4.0, 4.0))),
    # ---------------------------------------------------------------- places on the globe (no bus)
    Case("api-geo-latitude-beyond-90", InputError, r"latitude 90\.5° is beyond ±90°",
         call=lambda c: GeoTarget.from_deg(90.5, 0.0, 0.0)),
    Case("api-geo-longitude-not-wrapped", InputError, r"longitude 180\.5° is beyond ±180°.*not wrapped",
         call=lambda c: GeoTarget.from_deg(0.0, 180.5, 0.0)),
    Case("api-geo-degrees-given-as-radians", InputError, r"latitude 47 rad .* beyond ±π/2.*radians here",
         call=lambda c: _sited().solve_geo(47.0, 8.0, 0.0)),
    Case("api-geo-nan", InputError, r"place longitude is nan", call=lambda c: _sited().solve_geo(0.9, math.nan, 0.0)),
    Case("api-geo-huge-height", InputError, r"height 1e\+10 m is outside -12000 … 1e\+08 m",
         call=lambda c: _sited().solve_geo(0.9, 0.0, 1e10)),
    Case("api-geo-at-the-site", InputError, r"is the rig's own position",
         call=lambda c: _sited().solve_geo(*SITE_RAD, 0.0, altitude="relative")),
    Case("api-geo-without-a-site", InputError, r"needs the rig's site",
         call=lambda c: PanTiltGeometry().solve_geo(0.9, 0.0, 0.0)),
    Case("api-geo-msl-without-separation", InputError, r"\"msl\" height needs the site's geoid separation",
         call=lambda c: PanTiltGeometry(site=Site(47.0, 8.0, 400.0, 0.0)).solve_geo(0.82, 0.14, 500.0, altitude="msl")),
    Case("api-geo-unknown-datum", InputError, r"altitude must be one of 'ellipsoid', 'msl', 'relative'",
         call=lambda c: GeoTarget.of(0.9, 0.0, 0.0, "agl")),
    Case("api-geo-strict-below-the-tilt-limit", UnreachableTarget, r"beyond the limits",
         call=lambda c: loads_config(NARROW).geometry().solve_geo(*BELOW, strict=True)),
    Case("api-site-latitude", InputError, r"site latitude 91° is beyond ±90°",
         call=lambda c: Site(91.0, 0.0, 0.0, 0.0)),
    Case("api-fit-one-sighting", InputError, r"at least two sightings",
         call=lambda c: fit_heading(_sited(), [Sighting("a", 0.9, 0.0, 0.0, 0.0, 0.0)])),
    # ---------------------------------------------------------------- models, joints, the bus
    Case("api-unknown-model", UnknownModel, r"unknown servo model 'xm999-w999'",
         call=lambda c: get_model("xm999-w999")),
    Case("api-unknown-model-number", UnknownModel, r"no servo model has model number 99999",
         call=lambda c: get_model(99999)),
    Case("api-bad-item-name", UnknownItem, r"no control-table item 'Goal Positoin'.*did you mean 'Goal Position'",
         call=lambda c: c.mock_bus().write(1, "Goal Positoin", 100)),
    Case("api-value-out-of-item-range", InputError, r"does not fit item 'Goal Position'",
         call=lambda c: c.mock_bus().write(1, "Goal Position", 10**10)),
    Case("api-write-read-only-item", InputError, r"'Present Position' is read-only",
         call=lambda c: c.mock_bus().write(1, "Present Position", 0)),
    Case("api-sync-write-read-only-item", InputError, r"'Present Temperature' is read-only",
         call=lambda c: c.mock_bus().sync_write("Present Temperature", {1: 20, 2: 20})),
    Case("api-servo-id-out-of-range", InputError, r"servo id 300 is out of range",
         call=lambda c: c.mock_bus().write(300, "LED", 1)),
    Case("api-duplicate-ids-in-sync-read", InputError, r"servo id\(s\) \[1\] given more than once",
         call=lambda c: c.mock_bus().sync_read("Present Position", [1, 2, 1])),
    Case("api-joint-goal-beyond-limits", JointLimitError, r"outside the joint limits",
         call=lambda c: Joint(1, "xm430-w350", limits=(-1.0, 1.0)).to_ticks(1.5)),
    Case("api-joint-nan-goal", InputError, r"goal angle is NaN",
         call=lambda c: Joint(1, "xm430-w350").to_ticks(math.nan)),
    Case("api-joint-limits-beyond-servo", InputError, r"servo reaches 0 ~ 4095",
         call=lambda c: Joint(1, "xm430-w350", limits=(-4.0, 4.0))),
    # ---------------------------------------------------------------- ports
    Case("api-port-does-not-exist", PortError, r"no such serial device",
         call=lambda c: DynamixelBus(str(c.tmp / "ttyNOPE0"), baudrate=1_000_000)),
    Case("api-port-is-a-directory", PortError, r"is a directory",
         call=lambda c: DynamixelBus(str(c.tmp), baudrate=1_000_000)),
    Case("api-baud-rate-zero", InputError, r"baudrate must be a positive integer",
         call=lambda c: DynamixelBus("dxlsim://?ids=1,2", baudrate=0)),
    Case("api-unsupported-baud-rate", InputError, r"does not support 12345 bps",
         call=lambda c: DynamixelBus("dxlsim://?ids=1,2&baud=12345", baudrate=12345)),
    Case("api-unknown-dxlsim-option", InputError, r"has no option 'bogus'",
         call=lambda c: DynamixelBus("dxlsim://?ids=1,2&bogus=1", baudrate=1_000_000)),
    Case("api-dxlsim-duplicate-ids", InputError, r"servo id 1 is given twice",
         call=lambda c: build_network("1,1", clock=ManualClock())),
    Case("api-dxlsim-bad-fault", InputError, r"probability must be within 0..1",
         call=lambda c: DynamixelBus("dxlsim://?faults=drop:2", baudrate=1_000_000)),
    Case("api-unknown-url-scheme", PortError, r"protocol 'nope' not known",
         call=lambda c: DynamixelBus("nope://x", baudrate=1_000_000)),
    # ---------------------------------------------------------------- the controller on a MockBus
    Case("api-controller-nan-joint", InputError, r"pan must be a finite number",
         call=lambda c: c.rig().move_joints(math.nan, 0.0)),
    Case("api-controller-inf-nudge", InputError, r"dtilt must be a finite number",
         call=lambda c: c.rig().nudge(0.0, math.inf)),
    Case("api-controller-strict-unreachable", UnreachableTarget, r"beyond the limits",
         call=lambda c: c.rig(NARROW).aim_ypr(0.0, -1.2, 0.0, strict=True)),
    Case("api-controller-zero-direction", InputError, r"zero length", call=lambda c: c.rig().point((0, 0, 0))),
    Case("api-controller-point-at-optical-centre", InputError, r"optical centre",
         call=lambda c: c.rig().look_at(tuple(c.rig().geometry.optical_centre(*c.rig().goal)))),
    Case("api-controller-unknown-preset", ConfigError, r"nope",
         call=lambda c: c.rig().goto_preset("nope")),
    Case("api-controller-look-at-geo-latitude", InputError, r"latitude .* beyond ±π/2",
         call=lambda c: c.rig().look_at_geo(math.radians(95.0), 0.0, 0.0)),
    Case("api-controller-look-at-geo-at-the-site", InputError, r"is the rig's own position",
         call=lambda c: c.rig().look_at_geo(*SITE_RAD, 46.0, altitude="msl")),
    Case("api-controller-look-at-geo-strict-below", UnreachableTarget, r"beyond the limits",
         call=lambda c: c.rig(NARROW).look_at_geo(*BELOW, strict=True)),
    Case("api-controller-look-at-geo-no-site", InputError, r"needs the rig's site",
         call=lambda c: c.rig(NO_SITE).look_at_geo(0.9, 0.0, 0.0)),
    Case("api-controller-nan-wait-timeout", InputError, r"timeout must be a finite number",
         call=lambda c: c.rig().wait(timeout=math.nan)),
    Case("api-controller-track-zero-rate", InputError, r"rate_hz must be a finite number > 0",
         call=lambda c: c.rig().track([Quaternion(1, 0, 0, 0)], rate_hz=0.0)),
    Case("api-controller-track-nan-quat", InputError, r"quat.*(nan|finite)",
         call=lambda c: list(c.rig().track([{"quat": [math.nan, 0, 0, 0]}])), allowed_writes=TRACK_PROFILE),
    Case("api-controller-track-unknown-object", InputError, r"cannot track a bytes",
         call=lambda c: list(c.rig().track([b"\x00"])), allowed_writes=TRACK_PROFILE),
    # ---------------------------------------------------------------- the live loop (issue 12)
    Case("api-loop-rates-1e9", InputError, r"pan_rate 5\.72958e\+10°/s is beyond pan\.max_speed_dps \(120°/s\)",
         call=lambda c: c.rig().set_rates(1e9, 0.0)),
    Case("api-loop-rates-nan", InputError, r"pan_rate must be a finite number of rad/s, got nan",
         call=lambda c: c.rig().set_rates(math.nan, 0.0)),
    Case("api-loop-rates-minus-inf", InputError, r"tilt_rate must be a finite number of rad/s, got -inf",
         call=lambda c: c.rig().set_rates(0.0, -math.inf)),
    Case("api-loop-joints-nan", InputError, r"pan must be a finite number of radians, got nan",
         call=lambda c: c.rig().set_joints(math.nan, 0.0)),
    Case("api-loop-target-a-word", InputError, r"cannot aim at a str: give a Quaternion",
         call=lambda c: c.rig().set_target("north")),
    Case("api-loop-target-at-the-optical-centre", InputError, r"optical centre",
         call=lambda c: c.rig().set_target(PointTarget(tuple(c.rig().geometry.optical_centre(0.0, 0.0))))),
    Case("api-loop-path-not-callable", WrongType, r"set_path takes a function of the clock time",
         call=lambda c: c.rig().set_path(3)),  # type: ignore[arg-type]
    Case("api-loop-path-returns-a-word", InputError, r"cannot follow a str",
         call=lambda c: c.rig().set_path(lambda t: "north")),
    Case("api-loop-pose-at-nan", InputError, r"t must be a finite number of seconds, got nan",
         call=lambda c: c.rig().pose_at(math.nan)),
    Case("api-loop-pose-before-any-state", InputError, r"no pose history yet",
         call=lambda c: c.rig().pose_at(0.0)),
    Case("api-loop-run-for-negative", InputError, r"seconds must be >= 0, got -1",
         call=lambda c: c.rig().run_for(-1.0)),
    Case("api-loop-duration-too-short", InputError, r"a move of 0\.01 s is shorter than .* the shortest is",
         call=lambda c: c.rig().aim(Quaternion.from_euler(3.0, 0.5, 0.0), duration=0.01)),
    Case("api-loop-duration-zero", InputError, r"duration must be > 0 s and at most 32\.737 s",
         call=lambda c: c.rig().nudge(0.1, 0.0, duration=0.0)),
    Case("api-loop-duration-nan", InputError, r"duration must be a finite number of seconds > 0, got nan",
         call=lambda c: c.rig().aim(Quaternion.from_euler(1.0, 0.5, 0.0), duration=math.nan)),
    Case("api-loop-observer-not-callable", InputError, r"an observer is a callable taking one Cycle",
         call=lambda c: c.rig().loop.add_observer("print")),  # type: ignore[arg-type]
    Case("api-mismatched-model-at-connect", ServoMismatch, r"config says tilt is a xm430_w350.*xl430_w250",
         call=lambda c: PanTiltController(default_config(), bus=c.mock_bus(("xm430-w350", "xl430-w250"))).connect()),
    Case("api-firmware-too-old-at-connect", ServoMismatch, r"firmware is v30",
         call=lambda c: PanTiltController(default_config(), bus=c.mock_bus(firmware=30)).connect()),
    Case("api-servo-missing-at-connect", NoSuchServo, r"servo 3, ping: no servo answers",
         call=lambda c: PanTiltController(
             loads_config(edit_toml(SIM_TOML.replace("ids=1,2", "ids=1,3"), "tilt", "id", "3")),
             bus=c.mock_bus()).connect()),
    # ---------------------------------------------------------------- config files (never reach the bus)
    Case("config-unknown-key-typo", ConfigError, r"pan\.max_degs: unknown key \(did you mean 'max_deg'\?\)",
         call=config_load(sim_with(("pan", "max_degs", "170.0")))),
    Case("config-wrong-type", ConfigError, r"bus\.baud: expected a baud rate .*got a string \('fast'\)",
         call=config_load(sim_with(("bus", "baud", '"fast"')))),
    Case("config-duplicate-ids", ConfigError, r"tilt\.id: expected an ID other than pan\.id \(1\)",
         call=config_load(sim_with(("tilt", "id", "1")))),
    Case("config-limits-beyond-servo", ConfigError,
         r"pan\.max_deg: expected at most 180\b.*reach of xm430_w350.*got 200",
         call=config_load(sim_with(("pan", "max_deg", "200.0")))),
    Case("config-unknown-model", ConfigError, r"pan\.model: unknown servo model",
         call=config_load(sim_with(("pan", "model", '"xm999-w999"')))),
    Case("config-unsupported-baud-rate", ConfigError, r"bus\.baud: expected a baud rate xm430_w350 .* supports",
         call=config_load(sim_with(("bus", "baud", "12345")))),
    Case("config-nan-limit", ConfigError, r"tilt\.min_deg: expected a finite number .*got nan",
         call=config_load(sim_with(("tilt", "min_deg", "nan")))),
    Case("config-non-unit-quaternion", ConfigError, r"mount\.quat: expected a unit quaternion",
         call=config_load(sim_with(("mount", "ypr_deg", None), ("mount", "quat", "[2.0, 0.0, 0.0, 0.0]")))),
    Case("config-toml-syntax-error", ConfigError, r"TOML syntax error: .*at line 13",
         call=config_load(SIM_TOML.replace("baud = 1000000", "baud = = 1000000"))),
    Case("config-not-utf8", ConfigError, r"not UTF-8",
         call=config_load(SIM_TOML.encode() + b"\n# \xff\xfe\n")),
    Case("config-file-missing", ConfigError, r"no such file",
         call=lambda c: load_config(c.tmp / "missing.toml")),
    Case("config-file-is-a-directory", ConfigError, r"is a directory", call=lambda c: load_config(c.tmp)),
    Case("config-unknown-url-scheme", ConfigError, r"bus\.port: unknown URL scheme 'dxlsimm'",
         call=config_load(SIM_TOML.replace('"dxlsim://', '"dxlsimm://'))),
    Case("config-emulated-ids-miss-a-joint", ConfigError, r"to include tilt\.id 2",
         call=config_load(SIM_TOML.replace("ids=1,2", "ids=1,3"))),
    Case("config-park-unknown-preset", ConfigError, r"control\.park: unknown preset 'hme' \(did you mean 'home'\?\)",
         call=config_load(sim_with(("control", "park", '"hme"')))),
    Case("config-preset-beyond-limits", ConfigError, r"presets\.up\.tilt_deg: expected a joint angle",
         call=config_load(sim_with(("presets.up", "tilt_deg", "120.0")))),
    Case("config-mixed-protocols", ConfigError, r"tilt\.model: expected a Protocol 2\.0 model",
         call=config_load(sim_with(("tilt", "model", '"ax-12a"'), ("tilt", "zero_ticks", "512"),
                                   ("tilt", "max_accel_dps2", "0")))),
    Case("config-site-missing-datum", ConfigError, r"site\.height_m: missing; expected a height above the WGS84",
         call=config_load(sim_with(("site", "altitude_msl_m", None), ("site", "geoid_separation_m", None)))),
    Case("config-site-ambiguous-datum", ConfigError, r"site\.altitude_msl_m: expected either site\.height_m",
         call=config_load(sim_with(("site", "height_m", "91.9")))),
    Case("config-site-msl-without-separation", ConfigError, r"site\.geoid_separation_m: missing",
         call=config_load(sim_with(("site", "geoid_separation_m", None)))),
    Case("config-site-missing-heading", ConfigError, r"site\.heading_deg: missing; expected a compass heading",
         call=config_load(sim_with(("site", "heading_deg", None)))),
    Case("config-site-longitude-beyond", ConfigError, r"site\.lon_deg: expected a longitude .* got 190",
         call=config_load(sim_with(("site", "lon_deg", "190.0")))),
    Case("config-geo-preset-without-site", ConfigError, r"presets\.far\.geo: expected a \[site\] table",
         call=config_load(NO_SITE + "\n[presets.far]\ngeo = [51.5, 0.0, 40.0]\n")),
    Case("config-geo-preset-below-the-limits", ConfigError, r"presets\.down\.geo: expected a pose the rig can reach",
         call=config_load(NARROW + "\n[presets.down]\ngeo = [51.486799, -0.001472, -908.1]\n")),
    Case("config-landmark-without-joints", ConfigError, r"landmarks\.gate\.pan_deg: missing",
         call=config_load(SIM_TOML + "\n[landmarks.gate]\ngeo = [51.48, 0.0, 40.0]\n")),
    # ---------------------------------------------------------------- tours (issue 12)
    Case("config-tour-unknown-preset", ConfigError,
         r"tours\.night\.steps\[0\]\.preset: unknown preset 'doorr'; expected one of: home, left, right, up",
         call=config_load(SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "doorr" }]\n')),
    Case("config-tour-zero-dwell-forever", ConfigError,
         r'tours\.night\.repeat: expected a count of rounds: "forever" with every step\'s dwell_s 0 would never rest',
         call=config_load(SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "home", dwell_s = 0 },'
                          ' { preset = "left" }]\nrepeat = "forever"\n')),
    Case("config-tour-nan-dwell", ConfigError, r"tours\.night\.steps\[0\]\.dwell_s: .* got nan",
         call=config_load(SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "home", dwell_s = nan }]\n')),
    Case("config-tour-no-steps", ConfigError, r"tours\.night\.steps: .* 1 to 1000 steps, got 0",
         call=config_load(SIM_TOML + "\n[tours.night]\nsteps = []\n")),
    Case("config-tour-step-beyond-the-limits", ConfigError,
         r"tours\.night\.steps\[0\]\.tilt_deg: expected a joint angle in degrees within tilt\.min_deg\.\.max_deg",
         call=config_load(SIM_TOML + "\n[tours.night]\nsteps = [{ pan_deg = 10, tilt_deg = 100 }]\n")),
    Case("config-tour-zero-speed", ConfigError, r"tours\.night\.steps\[0\]\.speed: .* greater than 0",
         call=config_load(SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "home", speed = 0 }]\n')),
    Case("config-tour-repeat-zero", ConfigError, r"tours\.night\.repeat: expected a count of rounds from 1",
         call=config_load(SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "home" }]\nrepeat = 0\n')),
    Case("config-missing-table", ConfigError, r"missing table \[tilt\]",
         call=config_load(SIM_TOML.split("[tilt]")[0] + "[mount]\n")),
    # ---------------------------------------------------------------- the stream parser
    Case("stream-malformed-json", InputError, r"not valid JSON",
         call=lambda c: _parse('{"quat": [1, 0, 0, 0]'), requires="pantilt.targets"),
    Case("stream-wrong-length-quat", InputError, r'"quat" must have 4 numbers',
         call=lambda c: _parse('{"quat": [1, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-nan-in-quat", InputError, r'"quat"\[0\] is nan',
         call=lambda c: _parse('{"quat": [NaN, 0, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-zero-quaternion", InputError, r"zero quaternion",
         call=lambda c: _parse('{"quat": [0, 0, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-boolean-number", InputError, r'"dir"\[1\] must be a number',
         call=lambda c: _parse('{"dir": [1, true, 0]}'), requires="pantilt.targets"),
    Case("stream-unknown-key", InputError, r'unknown key "qaut"',
         call=lambda c: _parse('{"qaut": [1, 0, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-two-forms", InputError, r"more than one target form",
         call=lambda c: _parse('{"dir": [1, 0, 0], "point": [1, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-not-an-object", InputError, r"must be a JSON object",
         call=lambda c: _parse("[1, 0, 0, 0]"), requires="pantilt.targets"),
    Case("stream-geo-latitude", InputError, r'"geo" latitude 91° is beyond ±90°',
         call=lambda c: _parse('{"geo": [91, 0, 0]}'), requires="pantilt.targets"),
    Case("stream-geo-wrong-length", InputError, r'"geo" must have 3 numbers',
         call=lambda c: _parse('{"geo": [51.5, 0]}'), requires="pantilt.targets"),
    Case("stream-geo-unknown-datum", InputError, r'"altitude" must be one of "ellipsoid", "msl", "relative"',
         call=lambda c: _parse('{"geo": [51.5, 0, 0], "altitude": "agl"}'), requires="pantilt.targets"),
    Case("stream-altitude-without-geo", InputError, r'"altitude" goes with "geo"',
         call=lambda c: _parse('{"altitude": "msl"}'), requires="pantilt.targets"),
    # ---------------------------------------------------------------- targets in the image (issue 14)
    Case("stream-pixel-far-outside", InputError, r'"pixel" \(5000, 100\) is outside the 1280×720 image',
         call=lambda c: _parse_image('{"pixel": [5000, 100]}')),
    Case("stream-pixel-nan", InputError, r'"pixel"\[0\] is nan \(not finite\)',
         call=lambda c: _parse_image('{"pixel": [NaN, 3]}')),
    Case("stream-pixel-wrong-length", InputError, r'"pixel" must be a list of 2 numbers',
         call=lambda c: _parse_image('{"pixel": [640]}')),
    Case("stream-bbox-negative-width", InputError, r'"bbox" must have a width and a height > 0 .* got -5 × 20',
         call=lambda c: _parse_image('{"bbox": [10, 10, -5, 20]}')),
    Case("stream-bbox-anchor-beyond", InputError, r'"anchor" must be fractions of the box from 0 to 1',
         call=lambda c: _parse_image('{"bbox": [10, 10, 5, 20], "anchor": [2, 0.5]}')),
    Case("stream-pixel-age-negative", InputError, r'"age_s" must be >= 0 .* a frame from the future',
         call=lambda c: _parse_image('{"pixel": [640, 360], "age_s": -1}')),
    Case("stream-pixel-t-and-age", InputError, r'give the capture time as "t" or as "age_s", not both',
         call=lambda c: _parse_image('{"pixel": [640, 360], "age_s": 0.1, "t": 3}')),
    Case("stream-pixel-negative-range", InputError, r'"range_m" must be a distance in metres, > 0',
         call=lambda c: _parse_image('{"pixel": [640, 360], "range_m": -1}')),
    Case("stream-pixel-id-a-list", InputError, r'"id" must be a string or an integer',
         call=lambda c: _parse_image('{"pixel": [640, 360], "id": [1]}')),
    Case("stream-pixel-without-camera", InputError, r'a "pixel" line needs the camera\'s intrinsics: add a \[camera\]',
         call=lambda c: _parse_image('{"pixel": [640, 360]}', camera=False)),
    Case("stream-huge-integer", InputError, r'"dir"\[0\] is too large for a float',
         call=lambda c: _parse('{"dir": [1' + "0" * 400 + ", 0, 0]}"), requires="pantilt.targets"),
    Case("api-controller-huge-integer-joint", InputError, r"pan must be a finite number",
         call=lambda c: c.rig().move_joints(10**400, 0.0)),
    # ---------------------------------------------------------------- the CLI on the simulated rig
    Case("cli-nan-quaternion", 2, r"--quat: 'nan' is not a finite number",
         argv=argv("aim", "--quat", "nan", "0", "0", "0")),
    Case("cli-zero-quaternion", 2, r"zero quaternion", argv=argv("aim", "--quat", "0", "0", "0", "0")),
    Case("cli-wrong-count", 2, r"--ypr: expected 3 arguments", argv=argv("aim", "--ypr", "10", "20")),
    Case("cli-pan-without-tilt", 2, r"--pan needs --tilt", argv=argv("aim", "--pan", "10")),
    Case("cli-not-a-number", 2, r"'x' is not a number", argv=argv("aim", "--pan", "0", "--tilt", "x")),
    Case("cli-zero-direction", 2, r"zero vector has no direction", argv=argv("point", "0", "0", "0")),
    Case("cli-inf-point", 2, r"'inf' is not a finite number", argv=argv("look-at", "1", "inf", "0")),
    Case("cli-point-at-optical-centre", 2, r"optical centre", argv=argv("look-at", "0.03", "0", "0.02")),
    Case("cli-strict-unreachable", 2, r"beyond the limits",
         argv=argv("aim", "--pan", "0", "--tilt", "120", "--strict")),
    Case("cli-unknown-preset", 2, r"no preset 'nope'.*home", argv=argv("preset", "nope")),
    Case("cli-config-missing", 2, r"no such file", argv=lambda c: ["status", "--config", str(c.tmp / "none.toml")]),
    Case("cli-config-typo", 2, r"did you mean 'max_deg'",
         argv=with_config(["status"], sim_with(("pan", "max_degs", "1")))),
    Case("cli-config-wrong-type", 2, r"tilt\.id: expected a servo ID",
         argv=with_config(["aim", "--pan", "10", "--tilt", "0"], sim_with(("tilt", "id", '"two"')))),
    Case("cli-config-port-is-a-directory", 1, r"is a directory",
         argv=with_config(["status"], lambda c: c.config_file(sim_with(("bus", "port", f'"{c.tmp}"'))))),
    Case("cli-mismatched-model-at-connect", 1, r"config says tilt is a xl430_w250",
         argv=with_config(["aim", "--pan", "10", "--tilt", "0"], sim_with(
             ("bus", "port", '"dxlsim://?ids=1,2&baud=1000000&firmware=46"'), ("tilt", "model", '"xl430-w250"'),
             ("tilt", "max_speed_dps", "100.0")))),
    Case("cli-bad-timeout", 2, r"argument --timeout: 'soon' is not a number", argv=argv("park", "--timeout", "soon")),
    Case("cli-nan-timeout", 2, r"argument --timeout: 'nan' must be a finite number",
         argv=argv("park", "--timeout", "nan")),
    Case("cli-track-zero-rate", 2, r"--rate", argv=argv("track", "--rate", "0"), stdin=""),
    Case("cli-track-malformed-json", 1, r'"line": 1, "error": "line 1: not valid JSON', argv=argv("track", "--json"),
         stdin='{"dir": [1, 0\n', out="stdout"),
    Case("cli-track-wrong-length-quat", 1, r'line 2: \\"quat\\" must have 4 numbers', argv=argv("track", "--json"),
         stdin='\n{"quat": [1, 0, 0]}\n', out="stdout"),
    Case("cli-track-nan", 1, r'line 1: \\"ypr_deg\\"\[2\] is nan', argv=argv("track", "--json"),
         stdin='{"ypr_deg": [0, 0, NaN]}\n', out="stdout"),
    Case("cli-sim-bad-script-line", 2, r"line 2: .*\"dir\" is a zero vector", argv=argv("sim", "-", "--fast"),
         stdin='{"pan_deg": 10, "tilt_deg": 0}\n{"dir": [0, 0, 0]}\n'),
    Case("cli-sim-unknown-preset", 2, r'no preset "nope"', argv=argv("sim", "-", "--fast"),
         stdin='{"preset": "nope"}\n'),
    # ---------------------------------------------------------------- jog, scripts and tours (issue 12)
    Case("cli-jog-rate-1e9", 2, r"pan\.max_speed_dps", argv=argv("jog", "--pan-rate", "1e9", "--for", "1")),
    Case("cli-jog-rate-nan", 2, r"finite", argv=argv("jog", "--pan-rate", "nan", "--for", "1")),
    Case("cli-jog-rate-minus-inf", 2, r"finite", argv=argv("jog", "--tilt-rate=-inf", "--for", "1")),
    Case("cli-jog-for-negative", 2, r"--for", argv=argv("jog", "--pan-rate", "10", "--for", "-1")),
    Case("cli-nudge-nan", 2, r"finite|not a number", argv=argv("nudge", "--pan", "nan")),
    Case("cli-play-keyframes-too-fast", 2, r"lines 2-3 \(t_s 0 to 0\.5\): the path needs pan at 270\.0°/s",
         argv=argv("play", "-"),
         stdin='{"pan_deg": 90, "tilt_deg": 0}\n{"pan_deg": 0, "tilt_deg": 0, "t_s": 0}\n'
               '{"pan_deg": 90, "tilt_deg": 0, "t_s": 0.5}\n'),
    Case("cli-play-move-too-slow-to-time", 2, r"line 1: the move needs 833\.5 s or more, longer than the servo prof",
         argv=argv("play", "-"), stdin='{"pan_deg": 10, "tilt_deg": 0, "speed": 0.0001}\n'),
    Case("cli-play-zero-speed", 2, r"line 1: speed must be a scale of the max speed within 0 < speed <= 1, got 0",
         argv=argv("play", "-"), stdin='{"pan_deg": 10, "tilt_deg": 0, "speed": 0}\n'),
    Case("cli-play-keyframe-times-not-increasing", 2, r"line 2: t_s 0 is not after 0 \(line 1\)",
         argv=argv("play", "-"),
         stdin='{"pan_deg": 10, "tilt_deg": 0, "t_s": 0}\n{"pan_deg": 20, "tilt_deg": 0, "t_s": 0}\n'),
    Case("cli-tour-unknown", 2, r"tours: unknown tour 'night'; expected one of: patrol", argv=argv("tour", "night")),
    Case("cli-tour-unknown-preset-in-config", 2, r"tours\.night\.steps\[0\]\.preset: unknown preset 'doorr'",
         argv=with_config(["tour", "night"], SIM_TOML + '\n[tours.night]\nsteps = [{ preset = "doorr" }]\n')),
    Case("cli-track-huge-integer", 1, r'"line": 1, "error": "line 1: .*dir', argv=argv("track", "--json"),
         stdin='{"dir": [1' + "0" * 400 + ", 0, 0]}\n", out="stdout"),
    Case("cli-look-at-geo-latitude", 2, r"--geo latitude 95° is beyond ±90°",
         argv=argv("look-at", "--geo", "95", "0", "0")),
    Case("cli-look-at-geo-nan", 2, r"--geo: 'nan' is not a finite number",
         argv=argv("look-at", "--geo", "51.5", "nan", "0")),
    Case("cli-look-at-geo-at-the-site", 2, r"is the rig's own position",
         argv=argv("look-at", "--geo", "51.477806", "-0.001472", "0", "--altitude", "relative")),
    Case("cli-look-at-geo-and-xyz", 2, r"X Y Z or --geo LAT LON H, not both",
         argv=argv("look-at", "1", "2", "3", "--geo", "51.5", "0", "0")),
    Case("cli-look-at-geo-strict-below", 2, r"beyond the limits",
         argv=with_config(["look-at", "--geo", "51.486799", "-0.001472", "-1000", "--altitude", "relative",
                           "--strict"], NARROW)),
    Case("cli-look-at-geo-no-site", 2, r"needs the rig's site",
         argv=with_config(["look-at", "--geo", "51.5", "0", "40"], NO_SITE)),
    Case("cli-track-geo-longitude", 1, r'line 1: \\"geo\\" longitude 200\\u00b0 is beyond',
         argv=argv("track", "--json"), stdin='{"geo": [51.5, 200, 0]}\n', out="stdout"),
    Case("cli-track-pixel-future-capture", 1, r'line 1: \\"t\\": the capture time 1000000000\.000 s is in the futu',
         argv=argv("track", "--json"), stdin='{"pixel": [640, 360], "t": 1e9}\n', out="stdout"),
    Case("cli-track-pixel-older-than-the-history", 1, r'line 1: \\"age_s\\": captured 99 s ago.*older than the pose',
         argv=argv("track", "--json"), stdin='{"pixel": [640, 360], "age_s": 99}\n', out="stdout"),
    Case("cli-track-pixel-far-outside", 1, r'line 1: \\"pixel\\" \(5000, 100\) is outside the 1280',
         argv=argv("track", "--json"), stdin='{"pixel": [5000, 100]}\n', out="stdout"),
    Case("cli-track-bbox-negative", 1, r'line 1: \\"bbox\\" must have a width and a height > 0',
         argv=argv("track", "--json"), stdin='{"bbox": [10, 10, 5, -20]}\n', out="stdout"),
    Case("cli-track-pixel-without-camera", 1, r'line 1: a \\"pixel\\" line needs the camera',
         argv=with_config(["track", "--json"], NO_CAMERA), stdin='{"pixel": [640, 360]}\n', out="stdout"),
    Case("cli-solve-pixel-far-outside", 2, r"--pixel \(5000, 0\) is outside the 1280×720 image",
         argv=argv("solve", "--pixel", "5000", "0", "--seen-at", "0", "0")),
    Case("cli-solve-pixel-without-seen-at", 2, r"--pixel and --seen-at go together",
         argv=argv("solve", "--pixel", "100", "100")),
    Case("cli-solve-pixel-seen-at-nan", 2, r"--seen-at: 'nan' is not a finite number",
         argv=argv("solve", "--pixel", "100", "100", "--seen-at", "0", "nan")),
    Case("cli-solve-pixel-without-camera", 2, r"--pixel needs the camera's intrinsics",
         argv=with_config(["solve", "--pixel", "100", "100", "--seen-at", "0", "0"], NO_CAMERA)),
    Case("cli-calibrate-landmark-without-site", 2, r"has no \[site\]",
         argv=with_config(["calibrate", "--landmark", "gate", "51.5", "0", "40", "--yes"], NO_SITE)),
    Case("cli-calibrate-solve-heading-no-sightings", 2, r"at least two sightings",
         argv=with_config(["calibrate", "--solve-heading", "--yes"], SIM_TOML)),
    # ---------------------------------------------------------------- the CLI: solve (nothing to move)
    Case("cli-solve-nan", 2, r"--quat: 'nan' is not a finite number",
         argv=argv("solve", "--quat", "nan", "0", "0", "0"),
         requires="pantilt.cli.solve"),
    Case("cli-solve-zero-quaternion", 2, r"--quat: a zero quaternion", argv=argv("solve", "--quat", "0", "0", "0", "0"),
         requires="pantilt.cli.solve"),
    Case("cli-solve-zero-direction", 2, r"--dir: a zero vector gives no direction",
         argv=argv("solve", "--dir", "0", "0", "0"), requires="pantilt.cli.solve"),
    Case("cli-solve-nan-current", 2, r"--current: 'nan' is not a finite number",
         argv=argv("solve", "--dir", "1", "0", "0", "--current", "nan", "0"), requires="pantilt.cli.solve"),
    Case("cli-solve-config-typo", 2, r"did you mean 'max_deg'", requires="pantilt.cli.solve",
         argv=with_config(["solve", "--dir", "1", "0", "0"], sim_with(("tilt", "max_degs", "1")))),
    Case("cli-solve-stdin-bad-lines", 1,
         r'"line": 1, "error": "line 1: not valid JSON.*\n.*"line": 2, .*line 2: \\"quat\\" must have 4 numbers',
         argv=argv("solve", "--stdin"), stdin='oops\n{"quat": [1, 0, 0]}\n', out="stdout",
         requires="pantilt.cli.solve"),
    Case("cli-solve-stdin-huge-integer", 1, r'"line": 1, "error": "line 1: .*dir', argv=argv("solve", "--stdin"),
         stdin='{"dir": [1' + "0" * 400 + ", 0, 0]}\n", out="stdout", requires="pantilt.cli.solve"),
    Case("cli-solve-geo-huge-height", 2, r"--geo height 1e\+09 m is outside",
         argv=argv("solve", "--geo", "51.5", "0", "1e9"), requires="pantilt.cli.solve"),
    Case("cli-solve-altitude-without-geo", 2, r"--altitude goes with --geo",
         argv=argv("solve", "--dir", "1", "0", "0", "--altitude", "msl"), requires="pantilt.cli.solve"),
    # ---------------------------------------------------------------- the CLI: scan and emulate
    Case("cli-scan-unknown-dxlsim-option", 2, r"has no option 'bogus'",
         argv=argv("scan", "--port", "dxlsim://?bogus=1", "--baud", "1000000")),
    Case("cli-scan-port-does-not-exist", 1, r"no such serial device",
         argv=lambda c: ["scan", "--port", str(c.tmp / "ttyNOPE0"), "--baud", "57600"]),
    Case("cli-scan-port-is-a-directory", 1, r"is a directory",
         argv=lambda c: ["scan", "--port", str(c.tmp), "--baud", "57600"]),
    Case("cli-scan-ids-out-of-range", 2, r"not within 0-252",
         argv=argv("scan", "--port", "dxlsim://", "--ids", "1-300")),
    Case("cli-scan-negative-baud", 2, r"positive bits per second",
         argv=argv("scan", "--port", "dxlsim://", "--baud", "-5")),
    Case("cli-emulate-unsupported-baud", 2, r"does not support 12345 bps", argv=argv("emulate", "--baud", "12345")),
    Case("cli-emulate-unknown-model", 2, r"unknown servo model 'nope'", argv=argv("emulate", "--model", "nope")),
    Case("cli-emulate-duplicate-ids", 2, r"servo id 1 is given twice", argv=argv("emulate", "--ids", "1,1")),
    Case("cli-emulate-bad-fault", 2, r"probability must be within 0..1", argv=argv("emulate", "--faults", "drop:2")),
    Case("cli-emulate-firmware-beyond-a-byte", 2, r"firmware must be an integer 0 ~ 255",
         argv=argv("emulate", "--firmware", "300")),
]


def _parse(line: str) -> object:
    from pantilt.targets import parse_target_line

    return parse_target_line(line)


def _parse_image(line: str, camera: bool = True) -> object:
    """A stream line read as ``track`` reads it on the built-in rig (its 1280×720 camera), or on a rig without
    ``[camera]``."""
    from pantilt.targets import parse_stream_line

    return parse_stream_line(line, camera=default_config().camera.intrinsics if camera else None)


# =========================================================================== recording the emulated wire


@dataclass
class Wire:
    """Every emulated network a CLI command opened, where its servos started, and every byte the host sent."""

    networks: list[SimNetwork] = field(default_factory=list)
    start: list[dict[int, tuple[int, int]]] = field(default_factory=list)
    sent: list[tuple[SimNetwork, bytes]] = field(default_factory=list)

    def goal_commands(self) -> list[str]:
        """Instructions that would move a servo: a Goal Position (Write, Reg Write, Sync Write; any Bulk Write)
        other than where the servo started. Holding there is not a move: connect writes goal = present, and a
        command that fails inside the controller's ``with`` block stops the rig, at rest, where it is."""
        found = []
        for net, start in zip(self.networks, self.start, strict=True):
            goal_address = {s.id: s.model.item("Goal Position").address for s in net.servos}
            framer = Framer(2)
            framer.feed(b"".join(data for n, data in self.sent if n is net))
            for frame in framer:
                packet = frame.packet
                if not frame.intact or not isinstance(packet, InstructionPacket):
                    continue
                p = packet.params
                if packet.instruction == Instruction.SYNC_WRITE and len(p) >= 4:
                    address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
                    for k in range(4, len(p) - length, length + 1):
                        sid, data = p[k], p[k + 1 : k + 1 + length]
                        offset = goal_address.get(sid, -1) - address
                        if 0 <= offset <= length - 4:
                            value = int.from_bytes(data[offset : offset + 4], "little", signed=True)
                            if value != start.get(sid, (None,))[0]:
                                found.append(f"sync write goal {value} to servo {sid}")
                elif packet.instruction == Instruction.BULK_WRITE:
                    found.append(f"BULK_WRITE {p.hex(' ')}")
                elif packet.instruction in (Instruction.WRITE, Instruction.REG_WRITE) and len(p) >= 6:
                    address = p[0] | p[1] << 8
                    if address == goal_address.get(packet.id):
                        value = int.from_bytes(p[2:6], "little", signed=True)
                        if packet.id in start and value != start[packet.id][0]:
                            found.append(f"goal {value} to servo {packet.id}")
        return found

    def moved(self) -> list[str]:
        out = []
        for net, start in zip(self.networks, self.start, strict=True):
            for servo in net.servos:
                present = servo.value("Present Position")
                if servo.id in start and abs(present - start[servo.id][0]) > 1:
                    out.append(f"servo {servo.id} moved from {start[servo.id][0]} to {present}")
        return out


@pytest.fixture
def wire(monkeypatch: pytest.MonkeyPatch) -> Wire:
    record = Wire()
    original_network = dxlsim_handler.network_from_url
    original_write = SimNetwork.write

    def network_from_url(url: str, *, port_baud: int | None = None) -> SimNetwork:
        net = original_network(url, port_baud=port_baud)
        record.networks.append(net)
        record.start.append(
            {s.id: (s.value("Present Position"), s.value("Goal Position")) for s in net.servos}
        )
        return net

    def write(self: SimNetwork, data: bytes | bytearray | memoryview) -> int:
        record.sent.append((self, bytes(data)))
        return original_write(self, data)

    monkeypatch.setattr(dxlsim_handler, "network_from_url", network_from_url)
    monkeypatch.setattr(SimNetwork, "write", write)
    return record


def run_cli(args: list[str], stdin: str | None, monkeypatch: pytest.MonkeyPatch) -> int:
    from pantilt.cli import main

    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    try:
        return main(args)
    except SystemExit as exc:  # argparse and UsageError exit through parser.exit()
        return int(exc.code) if isinstance(exc.code, int) else 1


# =========================================================================== the walk


def test_the_catalogue_has_at_least_30_cases_across_the_api_cli_config_and_stream() -> None:
    ids = [case.id for case in CASES]
    assert len(ids) == len(set(ids)), "case ids must be unique"
    assert len(CASES) >= 30
    kinds = [case.id.split("-", 1)[0] for case in CASES]
    assert set(kinds) == {"api", "config", "stream", "cli"}
    assert all(kinds.count(kind) >= 5 for kind in set(kinds))
    for case in CASES:
        assert (case.call is None) != (case.argv is None), case.id
        assert isinstance(case.expect, int) == (case.argv is not None), case.id


def _cases(kind: str) -> list[Any]:
    out = []
    for case in CASES:
        if (case.argv is not None) != (kind == "cli"):
            continue
        marks = [pytest.mark.xfail(strict=True, raises=case.bug_raises, reason=case.bug)] if case.bug else []
        out.append(pytest.param(case, id=case.id, marks=marks))
    return out


@pytest.mark.parametrize("case", _cases("api"))
def test_bad_input_through_the_api(case: Case, tmp_path: Path) -> None:
    if case.requires:
        pytest.importorskip(case.requires)
    assert case.call is not None and isinstance(case.expect, type)
    ctx = Ctx(tmp_path)
    try:
        with pytest.raises(case.expect) as info:
            case.call(ctx)
        # the exact kind: the class the catalogue names, not merely one of its subclasses or bases
        assert type(info.value) is case.expect, f"{case.id}: {type(info.value).__name__}: {info.value}"
        assert re.search(case.message, str(info.value)), f"{case.id}: {info.value!s}"
        if ctx.bus is not None:
            if case.id.startswith("config-"):
                assert ctx.bus.transactions == [], "a bad config reached the bus"
            else:
                assert not ctx.bus.writes(item="Goal Position")
                unexpected = [t for t in ctx.bus.writes() if t.item not in case.allowed_writes]
                assert unexpected == [], f"{case.id}: written on bad input: {unexpected}"
    finally:
        for rig in ctx.opened:
            rig.close()
        if ctx.bus is not None:
            ctx.bus.close()  # also the bus of a rig whose connect failed in the case


@pytest.mark.parametrize("case", _cases("cli"))
def test_bad_input_through_the_cli(
    case: Case, tmp_path: Path, wire: Wire, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    if case.requires:
        pytest.importorskip(case.requires)
    assert case.argv is not None and isinstance(case.expect, int)
    ctx = Ctx(tmp_path)
    status = run_cli(case.argv(ctx), case.stdin, monkeypatch)
    captured = capsys.readouterr()
    text = captured.out if case.out == "stdout" else captured.err
    assert "Traceback" not in captured.err, captured.err
    assert status == case.expect, f"{case.id}: exit {status}\nstdout: {captured.out}\nstderr: {captured.err}"
    assert re.search(case.message, text), f"{case.id}: message not found in {case.out}:\n{text}"
    if case.out == "stderr":
        # the error is on stderr; stdout carries no state line (nothing was done)
        assert '"pan_deg"' not in captured.out and "pan " not in captured.out, captured.out
        assert "Traceback" not in captured.err
    else:
        # a track stream: every line out is an error line, and the stream went on to its end
        lines = [line for line in captured.out.splitlines() if line.strip()]
        # (each names its input line, as a good line would: {"line": N, "error": ...})
        assert lines and all(re.match(r'\{"line": \d+, "error": ', line) for line in lines), captured.out
    # exited before moving: no goal went out on the emulated wire, and no servo moved
    assert wire.goal_commands() == [], f"{case.id}: goal commands on the wire: {wire.goal_commands()}"
    assert wire.moved() == [], f"{case.id}: {wire.moved()}"


def test_the_wire_record_sees_a_move(tmp_path: Path, wire: Wire, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    # The check above must be able to fail: a good command moves, and the record shows it.
    status = run_cli(["aim", "--pan", "5", "--tilt", "0", "--json"], None, monkeypatch)
    capsys.readouterr()
    assert status == 0
    assert wire.networks and wire.goal_commands() and wire.moved()


def test_the_mock_bus_check_sees_a_write(tmp_path: Path) -> None:
    # Likewise for the API cases: a good call writes, and assert_no_writes catches it.
    ctx = Ctx(tmp_path)
    rig = ctx.rig()
    try:
        rig.move_joints(0.1, 0.0)
        with pytest.raises(AssertionError):
            ctx.mock_bus().assert_no_writes()
        assert ctx.mock_bus().writes(item="Goal Position")
    finally:
        rig.close()


def test_track_goes_on_after_a_bad_line(
    wire: Wire, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The other half of the stream rule: the bad line is reported, and the next good line is still followed.
    status = run_cli(["track", "--json"], 'oops\n{"pan_deg": 5, "tilt_deg": 0}\n', monkeypatch)
    out = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert status == 1
    assert out[0].startswith('{"line": 1, "error": "line 1: not valid JSON')
    steps = [json.loads(line) for line in out[1:]]
    assert steps and steps[-1]["index"] == 0 and steps[-1]["target_pan_deg"] == pytest.approx(5.0)
    assert {step["line"] for step in steps} == {2}  # good lines carry the same numbering as bad ones
    assert wire.goal_commands()  # and the rig went there (the goal ramps up; the end of the stream finishes it)


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: PanTiltController.simulated().track(None), "track() takes an iterable of targets"),  # type: ignore[arg-type]
        (lambda: PanTiltController.from_config_file(123), "path of a rig config file"),  # type: ignore[arg-type]
        (lambda: load_config(b"config/sim.toml"), "path of a rig config file"),  # type: ignore[arg-type]
        (lambda: loads_config(b"[bus]"), "TOML text as a str"),  # type: ignore[arg-type]
        (lambda: PanTiltController("config/sim.toml"), "config must be a RigConfig"),  # type: ignore[arg-type]
        (lambda: Quaternion.from_xyzw(None), "from_xyzw takes x, y, z, w"),  # type: ignore[arg-type]
    ],
    ids=["track-None", "from_config_file-int", "load_config-bytes", "loads_config-bytes", "controller-str",
         "from_xyzw-None"],
)
def test_a_wrong_type_through_the_api_is_a_pantilt_error_and_a_type_error(call: Any, words: str) -> None:
    # issue 11: these raised bare TypeError/AttributeError; they name the argument and what it takes
    with pytest.raises(WrongType) as info:
        call()
    assert isinstance(info.value, TypeError) and isinstance(info.value, InputError)
    assert words in str(info.value)


def test_from_xyzw_with_three_components_says_it_needs_four() -> None:
    with pytest.raises(InputError, match=r"from_xyzw takes 4 components x, y, z, w .* got 3"):
        Quaternion.from_xyzw([1, 2, 3])
    assert Quaternion.from_xyzw([0, 0, 0, 1]) == Quaternion.from_xyzw(0, 0, 0, 1) == Quaternion(1, 0, 0, 0)


# issue 11: one quaternion norm rule at every entry. Today the CLI took 1e-8 0 0 0 while the config refused a norm
# 0.01 from 1: now every entry takes a unit quaternion within 0.01 (normalized) and refuses anything else alike.
NEAR_UNIT = [1.005, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("quat", [[1e-8, 0, 0, 0], [2, 0, 0, 0], [0.5, 0.5, 0.5, 0.0]], ids=["tiny", "two", "0.866"])
def test_one_quaternion_norm_rule_at_every_entry(quat: list[float], tmp_path: Path) -> None:
    from pantilt.cli import main

    words = "unit quaternion"
    argv_quat = [str(c) for c in quat]
    for argv in (["solve", "--quat", *argv_quat], ["aim", "--quat", *argv_quat]):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
    with pytest.raises(InputError, match=words):
        parse_target_line(json.dumps({"quat": quat}))
    with pytest.raises(InputError, match=words):
        parse_target_line(json.dumps({"quat_xyzw": [*quat[1:], quat[0]]}))
    with pytest.raises(InputError, match=words):
        PanTiltController.simulated().aim(Quaternion(*quat))  # refused before connecting: nothing moves
    text = (REPO / "config" / "sim.toml").read_text(encoding="utf-8") + f"\n[presets.q]\nquat = {quat}\n"
    with pytest.raises(ConfigError, match="unit quaternion"):
        loads_config(text, source="<case>")


def test_a_quaternion_rounded_near_unit_is_taken_everywhere(capsys: pytest.CaptureFixture[str]) -> None:
    from pantilt.cli import main

    assert main(["solve", "--quat", *map(str, NEAR_UNIT), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pan_deg"] == pytest.approx(0.0)
    target = parse_target_line(json.dumps({"quat": NEAR_UNIT}))
    assert isinstance(target, OrientationTarget) and target.orientation.norm() == pytest.approx(1.0)
    text = (REPO / "config" / "sim.toml").read_text(encoding="utf-8") + f"\n[presets.q]\nquat = {NEAR_UNIT}\n"
    assert loads_config(text, source="<case>").presets["q"].quat == pytest.approx((1.0, 0.0, 0.0, 0.0))


# =========================================================================== the MAVLink endpoint (issue 15)
#
# A message is not a call that raises: a bad one is refused with the right MAV_RESULT (a command) or ignored and
# counted by reason (``GimbalEndpoint.stats``), never an exception out of the endpoint. Each case sends one bad
# message from a ground station on 127.0.0.1 (in control of the gimbal unless the case says otherwise) to the
# endpoint around the built-in rig on a MockBus and a manual clock, runs 0.2 s of the clock, and asserts the exact
# count (and the acknowledgement), that the setpoint did not change and that no goal was written.

NAN = math.nan


@dataclass(frozen=True)
class MavCase:
    """``send(sender, m)`` sends the bad message with pymavlink's ``MAVLink`` sender (``m``: the dialect module);
    ``counter``/``reason``: the stats entry it must add exactly one to; ``ack``: the COMMAND_ACK result expected
    (None: no command); ``sender``: which system sends it (``"gcs"``, in control; ``"other"``, a second ground
    station that is not; ``"raw"``: bytes written on the link); ``signing``: signing on at the endpoint."""

    id: str
    counter: str
    reason: str
    send: Callable[[Any, Any], None]
    ack: str | None = None
    sender: str = "gcs"
    signing: bool = False


def _cmd(command: str, *params: float) -> Callable[[Any, Any], None]:
    def send(s: Any, m: Any) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        s.command_long_send(1, 154, getattr(m, command), 0, *p)

    return send


def _cmd_int(command: str, frame: int, x: int, y: int, z: float) -> Callable[[Any, Any], None]:
    return lambda s, m: s.command_int_send(1, 154, frame, getattr(m, command), 0, 0, 0, 0, 0, 0, x, y, z)


MAV_CASES = [
    MavCase("mav-nan-quaternion-and-rates", "ignored", "nothing set (all NaN)",
            lambda s, m: s.gimbal_manager_set_attitude_send(1, 154, 0, 0, [NAN] * 4, NAN, NAN, NAN)),
    MavCase("mav-zero-quaternion", "ignored", "quaternion not of unit length",
            lambda s, m: s.gimbal_manager_set_attitude_send(1, 154, 0, 0, [0.0] * 4, NAN, NAN, NAN)),
    MavCase("mav-huge-quaternion", "ignored", "quaternion not of unit length",
            lambda s, m: s.gimbal_manager_set_attitude_send(1, 154, 0, 0, [1e6, 0, 0, 0], NAN, NAN, NAN)),
    MavCase("mav-half-nan-quaternion", "ignored", "quaternion partly not a number",
            lambda s, m: s.gimbal_manager_set_attitude_send(1, 154, 0, 0, [1.0, NAN, 0, 0], NAN, NAN, NAN)),
    MavCase("mav-pitchyaw-all-nan", "ignored", "nothing set (all NaN)",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, NAN, NAN, NAN, NAN)),
    MavCase("mav-rates-1e9", "ignored", "rate beyond the max speed",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, NAN, NAN, 1e9, 0.0)),
    MavCase("mav-attitude-rates-1e9", "ignored", "rate beyond the max speed",
            lambda s, m: s.gimbal_manager_set_attitude_send(1, 154, 0, 0, [NAN] * 4, NAN, NAN, -1e9)),
    MavCase("mav-unknown-device-id", "ignored", "unknown gimbal device id",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 154, 0, 9, 0.1, 0.2, NAN, NAN)),
    MavCase("mav-for-another-component", "ignored", "not for this component",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 99, 0, 0, 0.1, 0.2, NAN, NAN)),
    MavCase("mav-manual-control-beyond-one", "ignored", "manual control beyond -1..1",
            lambda s, m: s.gimbal_manager_set_manual_control_send(1, 154, 0, 0, 5.0, 0.0, NAN, NAN)),
    MavCase("mav-setpoint-from-a-client-without-control", "ignored", "not in control",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, 0.1, 0.2, NAN, NAN), sender="other"),
    MavCase("mav-command-from-a-client-without-control", "ignored", "not in control",
            _cmd("MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", -10.0, 20.0, NAN, NAN, 0, 0), ack="MAV_RESULT_DENIED",
            sender="other"),
    MavCase("mav-unsupported-command", "ignored", "unsupported command", _cmd("MAV_CMD_DO_MOUNT_CONTROL", 1, 2, 3),
            ack="MAV_RESULT_UNSUPPORTED"),
    MavCase("mav-roi-latitude-91", "ignored", "ROI location out of range",
            _cmd_int("MAV_CMD_DO_SET_ROI_LOCATION", 3, 910_000_000, 0, 10.0), ack="MAV_RESULT_DENIED"),
    MavCase("mav-vehicle-attitude-zero-quaternion", "ignored", "vehicle attitude not a unit quaternion",
            lambda s, m: s.autopilot_state_for_gimbal_device_send(1, 154, 0, [0.0] * 4, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
    MavCase("mav-request-an-unknown-message", "ignored", "message not provided",
            _cmd("MAV_CMD_REQUEST_MESSAGE", 9999), ack="MAV_RESULT_UNSUPPORTED"),
    MavCase("mav-message-interval-negative", "ignored", "message interval out of range",
            _cmd("MAV_CMD_SET_MESSAGE_INTERVAL", 285, -5.0), ack="MAV_RESULT_DENIED"),
    MavCase("mav-unsigned-with-signing-on", "dropped", "bad signature",
            lambda s, m: s.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, 0.1, 0.2, NAN, NAN), signing=True),
    MavCase("mav-garbage-bytes", "dropped", "bad data",
            lambda s, m: s.file.write(b"\xfd\x09\x00\x00\x07\xff\xbe\x1b\x01\x00" + bytes(range(9)) + b"\x00\x00"),
            sender="raw"),
]


@pytest.mark.parametrize("case", MAV_CASES, ids=[c.id for c in MAV_CASES])
def test_bad_mavlink_message_is_counted_or_refused_and_nothing_moves(case: MavCase, tmp_path: Path) -> None:
    pytest.importorskip("pymavlink")
    from pantilt.mavlink import GimbalEndpoint, load_mavutil

    mavutil = load_mavutil()
    m = mavutil.mavlink
    tree = default_config().to_data()
    key = bytes(range(32))
    if case.signing:
        (tmp_path / "key").write_text(key.hex())
        tree["mavlink"] = {"signing_key_file": str(tmp_path / "key")}
    ctx = Ctx(tmp_path)
    bus = ctx.mock_bus()
    rig = PanTiltController(parse_config(tree, source="<case>"), bus=bus, clock=bus.clock)
    link = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    endpoint = None
    try:
        rig.connect()
        endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{link.port.getsockname()[1]}")
        endpoint.start()
        while link.recv_match(blocking=False) is not None:
            pass  # the endpoint's first heartbeat: now the link knows where the endpoint is
        assert link.clients, "no heartbeat from the endpoint at start"
        gcs = m.MAVLink(link, srcSystem=255, srcComponent=190)
        other = m.MAVLink(link, srcSystem=250, srcComponent=190)
        if case.signing:
            gcs.signing.secret_key = None  # (unsigned: the endpoint has the key, the client does not)
        else:
            gcs.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
            gcs.command_long_send(1, 154, m.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -2, -2, -2, -2, 0, 0, 0)
            endpoint.run_for(0.05)
            assert endpoint.control[0] == (255, 190), "the ground station did not get control"
        bus.clear_transactions()
        before = dict(getattr(endpoint.stats, case.counter))
        setpoint = rig.loop.setpoint
        case.send({"gcs": gcs, "other": other, "raw": gcs}[case.sender], m)
        endpoint.run_for(0.2)
        after = dict(getattr(endpoint.stats, case.counter))
        assert after.get(case.reason, 0) - before.get(case.reason, 0) == 1, (case.id, before, after)
        assert rig.loop.setpoint is setpoint  # the setpoint did not change
        assert not bus.writes(item="Goal Position"), bus.writes(item="Goal Position")
        assert "internal error" not in endpoint.stats.ignored
        acks = []
        while (msg := link.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
            acks.append((msg.target_system, m.enums["MAV_RESULT"][msg.result].name))
        sender_id = 250 if case.sender == "other" else 255
        mine = [result for target, result in acks if target == sender_id and result != "MAV_RESULT_ACCEPTED"]
        assert mine == ([case.ack] if case.ack else []), acks
    finally:
        if endpoint is not None:
            endpoint.stop()
        rig.close()
        link.close()
        bus.close()


def test_the_catalogue_grows_by_at_least_40_cases_across_this_rounds_surfaces() -> None:
    # Places, the live loop, tours, jog, scripts, images (the main table) and MAVLink messages (the table above).
    new = ("geo", "site", "landmark", "loop", "tour", "jog", "nudge", "play", "pixel", "bbox", "mav")
    ours = [c.id for c in CASES if any(word in c.id for word in new)] + [c.id for c in MAV_CASES]
    assert len(ours) >= 40, ours
    assert all(any(c.id.startswith(f"{kind}-") for c in CASES if "pixel" in c.id) for kind in ("stream", "cli"))
    assert len(MAV_CASES) >= 15
