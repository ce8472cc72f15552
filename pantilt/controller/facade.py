"""PanTiltController: the one object a program holds to aim a pan-tilt rig.

The facade composes the rooms of :mod:`pantilt.controller` and the layers below and adds none of their
knowledge: a target (any kind of :mod:`pantilt.targets`) goes through :class:`~pantilt.kinematics.PanTiltGeometry`
(mount, continuity, limits; always clamped into them), then through each axis' :class:`~pantilt.joint.Joint`
(radians → ticks; it refuses an angle outside its limits, so no goal outside them is ever written), then onto the
bus through the servo family's strategy (:mod:`~pantilt.controller.families`: X series on Protocol 2.0, AX on
1.0), every exchange a signal-safe critical section (:class:`~pantilt.controller.signals.GuardedBus`). Health
(:mod:`~pantilt.controller.health`) is checked on every state read; the live loop (setpoints, rates, the deadman,
the pose history) lives in :mod:`~pantilt.controller.loop`, tracking, its client, in
:mod:`~pantilt.controller.tracking`; pure planning in :mod:`~pantilt.controller.planning`.

Units: radians, radians per second, seconds in the API; ticks only in the bus traffic. Time comes from the
controller's :class:`~pantilt.clock.Clock` (``time.monotonic`` by default; the emulator's clock in a dry run).

Decisions worth knowing (the README and docs/architecture.md repeat them):

- **Synchronised moves**: both axes get the same total time, so they start and arrive together (the X-series
  time-based profile; AX Moving Speed scaled per axis). Profile and goal go out in one Sync Write.
- **Drive Mode is an EEPROM item**: changing it needs torque off, which would drop a loaded tilt axis. So it is
  written once, at connect, and tracking runs in the same mode with a short profile horizon, the controller itself
  limiting every goal to the axes' max speed and acceleration.
- **Direction lives in the Joint**, never in the servo's reverse bit, and Homing Offset is written 0: the
  calibration is in the rig config alone, so a servo swapped in from another rig behaves the same.
- **EEPROM items are written only when they differ**: EEPROM cells wear out.
- **The Bus Watchdog** (``safety.watchdog_ms``, X series) stops the servos if the host stops talking; it is
  re-armed before the next goal after an idle spell.
- **Signals**: :meth:`PanTiltController.signal_guard` turns SIGINT and SIGTERM into a stop and the configured
  exit behaviour; a signal arriving during a bus exchange takes effect once the exchange is complete.

Threads: the setpoint methods (:meth:`~PanTiltController.set_target`, :meth:`~PanTiltController.set_joints`,
:meth:`~PanTiltController.set_rates`) and :meth:`~PanTiltController.pose_at` may be called from any thread (a
MAVLink endpoint, a tracker, a GUI); every bus exchange holds the bus's lock, so the loop's thread and a command
never interleave on the wire. Connecting, closing and configuring belong to the thread that owns the controller,
and signal handling (:meth:`~PanTiltController.signal_guard`) to the main thread.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import pantilt.controller.health as health
from pantilt._validate import describe, real
from pantilt.clock import Clock, MonotonicClock, as_clock, clock_name
from pantilt.controller.families import Axis, ProfileUpdate, ServoFamily, family_for
from pantilt.controller.loop import ControlLoop, Pose, Setpoint
from pantilt.controller.results import MoveResult, RigState, ServoState, TrackStep
from pantilt.controller.signals import SIGNAL_NAMES, GuardedBus, SignalState, install
from pantilt.controller.tracking import track
from pantilt.errors import (
    BusError,
    CommunicationError,
    HardwareAlert,
    InputError,
    PantiltError,
    ServoMismatch,
    Timeout,
    WrongType,
)
from pantilt.quaternion import Quaternion
from pantilt.targets import (
    DirectionTarget,
    GeoTarget,
    JointsTarget,
    OrientationTarget,
    PointTarget,
    Target,
    as_target,
)

if TYPE_CHECKING:
    from pantilt.bus import Bus
    from pantilt.config import RigConfig
    from pantilt.controller.planning import MovePlan
    from pantilt.errors import HardwareErrorStatus
    from pantilt.kinematics import JointTarget, PanTiltGeometry

__all__ = ["PanTiltController"]

log = logging.getLogger("pantilt.controller")

_POLL_S = 0.005
_ARRIVAL_TOLERANCE = math.radians(0.5)


class PanTiltController:
    """Aims a two-servo pan-tilt rig: synchronised moves, target tracking, health watching, safe shutdown.

    ``PanTiltController(config, bus=None, clock=None)``: ``config`` a validated
    :class:`~pantilt.config.RigConfig`; ``bus`` an open :class:`~pantilt.bus.Bus` to use (a MockBus in tests)
    or None to open a DynamixelBus on ``config.bus`` at :meth:`connect`; the controller owns the bus either
    way and closes it in :meth:`close`. ``clock`` a :class:`pantilt.clock.Clock` (``now()`` and ``sleep()``;
    a ManualClock is stepped instead of sleeping, an accelerated RealClock sleeps less; an object with only
    ``now()`` is accepted too); None: the emulator's clock in a dry run, else ``time.monotonic``.

    Angles in radians, world frame for orientations, directions and points (docs/conventions.md). Every command
    that moves returns a :class:`MoveResult` and, with ``wait=True``, returns after both axes are in position.
    Use as a context manager: ``with PanTiltController(cfg) as rig: rig.aim_ypr(0.3, 0.1, 0)``.
    """

    def __init__(self, config: RigConfig, *, bus: Bus | None = None, clock: Clock | None = None) -> None:
        from pantilt.config import RigConfig

        if not isinstance(config, RigConfig):
            raise WrongType(
                f"config must be a RigConfig (pantilt.config.load_config(path) or default_config()), got "
                f"{type(config).__name__}: for a file use PanTiltController.from_config_file(path)"
            )
        self._config = config
        self._geometry: PanTiltGeometry = config.geometry()
        self._clock: Clock = as_clock(clock) if clock is not None else MonotonicClock()
        self._clock_name = clock_name(self._clock)
        self._clock_given = clock is not None
        self._signals = SignalState()
        self._given_bus = bus
        self._bus: GuardedBus | None = None
        protocol = config.bus.protocol
        axes = []
        for name, jc in (("pan", config.pan), ("tilt", config.tilt)):
            joint = jc.joint()
            accel = jc.max_accel_rad_s2
            axes.append(
                Axis(
                    name=name,
                    servo_id=jc.id,
                    joint=joint,
                    model=joint.model,
                    max_speed=jc.max_speed_rad_s,
                    max_accel=accel if accel > 0.0 else math.inf,
                    limits=joint.limits,
                    multi_turn=jc.multi_turn,
                )
            )
            if joint.model.protocol != protocol:
                raise InputError(
                    f"{name}: {joint.model.name} speaks Protocol {joint.model.protocol}.0 but bus.protocol is "
                    f"{protocol}"
                )
        self._axes: tuple[Axis, ...] = tuple(axes)
        self._ids: tuple[int, ...] = tuple(a.servo_id for a in axes)
        self._pan_axis, self._tilt_axis = axes
        self._family: ServoFamily = family_for(protocol, self._axes, config)
        self._state_requests = [(a.servo_id, n) for a in axes for n in self._family.state_items]
        self._track_requests = [(a.servo_id, n) for a in axes for n in self._family.track_items]
        self._loop = ControlLoop(self)
        self._connected = False
        self._closed = False
        self._goal: tuple[float, float] | None = None  # last commanded (pan, tilt), rad
        self._goal_ticks: dict[int, int] = {}
        self._plan: MovePlan | None = None
        self._move_goal: tuple[float, float] | None = None  # the goal of the move under way (to resume it)
        self._fault: HardwareAlert | None = None
        self._connect_report: tuple[str, ...] = ()
        self._moving_until = -math.inf  # clock time until which a planned move or a brake may still run

    # ------------------------------------------------------------------ construction helpers and properties

    @classmethod
    def from_config_file(
        cls, path: str | Path, *, bus: Bus | None = None, clock: Clock | None = None
    ) -> PanTiltController:
        """A controller for the rig config file at ``path`` (validated first; ConfigError names the
        problem)."""
        from pantilt.config import load_config

        return cls(load_config(path), bus=bus, clock=clock)

    @classmethod
    def simulated(cls, *, clock: Clock | None = None) -> PanTiltController:
        """A controller for the built-in simulated rig (``config/sim.toml``: two XM430-W350 on
        ``dxlsim://``)."""
        from pantilt.config import default_config

        return cls(default_config(), clock=clock)

    @property
    def config(self) -> RigConfig:
        """The rig configuration."""
        return self._config

    @property
    def geometry(self) -> PanTiltGeometry:
        """The rig's kinematics (limits, mount, camera offset)."""
        return self._geometry

    @property
    def bus(self) -> Bus | None:
        """The bus (None before :meth:`connect` when the controller opens its own, and after :meth:`close`)."""
        if self._bus is not None:
            return self._bus.bus
        return None if self._closed else self._given_bus

    @property
    def clock(self) -> Clock:
        """The clock the controller times waits, tracking and the watchdog with."""
        return self._clock

    @property
    def dry_run(self) -> bool:
        """True when the port is the emulator (``dxlsim://``): nothing physical moves."""
        return self._config.bus.is_emulated

    @property
    def connected(self) -> bool:
        """True between a successful :meth:`connect` and :meth:`close`."""
        return self._connected

    @property
    def fault(self) -> HardwareAlert | None:
        """The alert that stopped the controller commanding, until :meth:`recover` clears it (else None)."""
        return self._fault

    @property
    def connect_report(self) -> tuple[str, ...]:
        """What :meth:`connect` found on the servos, in words: a Bus Watchdog that had expired (and was cleared),
        torque that was off (a power-up or a reboot), a servo left moving (braked to rest), ... (empty: nothing
        to say). Each line is also logged."""
        return self._connect_report

    @property
    def goal(self) -> tuple[float, float] | None:
        """The last commanded (pan, tilt) in radians, or None before the first command."""
        return self._goal

    @property
    def servo_firmware(self) -> dict[str, int | None]:
        """The firmware version each servo reported at connect, by axis name."""
        return {a.name: a.firmware for a in self._axes}

    @property
    def time_based(self) -> bool:
        """True when moves use the time-based profile (Protocol 2.0 firmware v42 and later on both servos)."""
        return self._connected and bool(getattr(self._family, "time_based", False))

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("connected" if self._connected else "not connected")
        return f"<PanTiltController {self._config.bus.port!r} {state}>"

    def __enter__(self) -> PanTiltController:
        if not self._connected:
            self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None and self._connected and self._fault is None:
            self._stop_quietly()  # an error ends the session: stop where the rig is, then the exit behaviour
        self.close()

    # ------------------------------------------------------------------ the bus

    def _require_bus(self) -> GuardedBus:
        bus = self._bus
        if bus is None or self._closed:
            raise PantiltError("the controller is not connected: call connect() first")
        return bus

    def _open_bus(self) -> Bus:
        from pantilt.bus import DynamixelBus

        cfg = self._config.bus
        kwargs: dict[str, Any] = {
            "baudrate": cfg.baud,
            "protocol": cfg.protocol,
            "latency_ms": cfg.latency_ms,
            "retries": cfg.retries,
        }
        if cfg.timeout_ms is not None:
            kwargs["timeout_ms"] = cfg.timeout_ms
        return DynamixelBus(cfg.port, **kwargs)

    def _adopt_emulator_clock(self, bus: Bus) -> None:
        """In a dry run, time waits and tracking with the emulator's clock (it may run accelerated)."""
        if self._clock_given:
            return
        clock = bus.clock
        if clock is not None:
            self._clock = as_clock(clock)
            self._clock_name = clock_name(self._clock)

    def _port_name(self) -> str:
        if self._bus is not None:
            return self._bus.port_name
        return self._config.bus.port

    def _goal_packet_time(self) -> float:
        """Seconds one Sync Write of both goals takes on the wire (10 bits per byte at the bus's baud rate)."""
        size = self._family.goal_packet_bytes(len(self._ids))
        try:
            baud = float(self._require_bus().baudrate)
        except (AttributeError, PantiltError):
            return 0.0
        return 10.0 * size / baud if baud > 0 else 0.0

    # ------------------------------------------------------------------ connect and per-servo setup

    def connect(self, *, torque: bool | None = True) -> PanTiltController:
        """Open the bus, check both servos against the config, set them up and turn torque on. Returns self.

        Both servos are pinged first; a model number other than the config's raises ServoMismatch (naming the
        id, the expected and the found model) before anything is written, as does firmware without the
        features the controller relies on (X series: Drive Mode, firmware 38 or later; before firmware 42,
        which brings the time-based profile, moves fall back to scaled velocity-based profiles, with a
        warning). Then, per servo: torque off → operating mode (3 position; 4 extended for a multi-turn joint)
        → Homing Offset 0 → position limits (mode 3; AX: angle limits) → Return Delay Time (when
        ``bus.return_delay_us`` is set) → Drive Mode (time-based profile, not reversed) → profile → goal =
        present position (so nothing jumps) → Bus Watchdog → torque on. EEPROM items are written only when they
        differ. A failure closes a bus the controller opened and leaves the controller unconnected.

        ``torque``: True (default) turns torque on at the end; False leaves it off (to turn the rig by hand,
        or read it for a calibration without it moving); None leaves each servo as it was found.
        """
        if self._closed:
            raise PantiltError("the controller is closed; make a new one")
        if self._connected:
            return self
        opened = self._given_bus is None
        raw_bus = self._given_bus if self._given_bus is not None else self._open_bus()
        self._adopt_emulator_clock(raw_bus)
        bus = self._bus = GuardedBus(raw_bus, self._signals, self._clock)
        try:
            for axis in self._axes:
                self._identify(bus, axis)
            self._family.connected()
            report: list[str] = []
            for axis in self._axes:
                report += self._setup_servo(axis, torque=torque)
            for line in report:
                # torque off is what every rig released on exit shows: worth knowing, not a warning
                log.log(logging.INFO if "torque was off" in line else logging.WARNING, "connect: %s", line)
            self._connect_report = tuple(report)
        except BaseException:
            if opened:
                with contextlib.suppress(Exception):
                    raw_bus.close()
                self._bus = None
            raise
        self._connected = True
        self._fault = None
        pan, tilt = self._read_positions()
        inside = (self._pan_axis.joint.clamp(pan), self._tilt_axis.joint.clamp(tilt))
        self._goal = (pan, tilt)
        if inside != (pan, tilt) and torque is not False:
            # Torque on holds a servo where it is, even outside the limits: bring it in with a planned move.
            self._command_move(*inside)
        else:
            self._goal = inside
        return self

    def _identify(self, bus: GuardedBus, axis: Axis) -> None:
        """Ping the servo and check it is the configured model, with firmware the family can drive."""
        info = bus.identify(axis.servo_id)
        number, name, firmware = int(info.model_number), info.model, info.firmware
        expected = axis.model
        if number != expected.number:
            found = f"{name} (model number {number})" if name else f"model number {number}, unknown to pantilt"
            raise ServoMismatch(
                f"the config says {axis.name} is a {expected.name} (model number {expected.number}), but the servo "
                f"at id {axis.servo_id} is a {found}: fix {axis.name}.model or {axis.name}.id in "
                f"{self._config.source}",
                port=bus.port_name,
                servo_id=axis.servo_id,
                instruction="ping",
            )
        if firmware is None and expected.has("Firmware Version"):
            firmware = int(bus.read(axis.servo_id, "Firmware Version"))
        axis.firmware = firmware
        self._family.check_servo(bus, axis, firmware)

    def _setup_servo(self, axis: Axis, *, torque: bool | None = True) -> list[str]:
        """Set one servo up from whatever state it is in (connect, and after a reboot): a Bus Watchdog left on or
        expired is cleared, a servo left moving is braked to rest, EEPROM items are written only where they differ
        (torque off only then), the goal holds it where it is; torque on afterwards if ``torque`` (None: as found).
        Returns what it found, in words."""
        bus = self._require_bus()
        family = self._family
        found = family.inspect(bus, axis)
        findings = family.findings(axis, found)
        family.clear_watchdog(bus, axis, found)
        if found.torque_on and found.moving:
            brake_s = family.stop_found(bus, axis, found)
            deadline = self._clock.now() + 2.0 * brake_s + 1.0
            while family.is_moving(bus, axis) and self._clock.now() < deadline:
                self._clock.sleep(_POLL_S)
        wanted = found.torque_on if torque is None else torque
        self._goal_ticks[axis.servo_id] = family.setup(bus, axis, found, torque=wanted)
        return findings

    # ------------------------------------------------------------------ reading

    def _read_positions(self) -> tuple[float, float]:
        """Present (pan, tilt) in radians: one sync read."""
        raw = self._require_bus().sync_read("Present Position", self._ids)
        pan, tilt = self._axes
        return pan.joint.to_radians(raw[pan.servo_id]), tilt.joint.to_radians(raw[tilt.servo_id])

    def state(self, *, check_health: bool = True) -> RigState:
        """Read the rig in one exchange (a Bulk Read of each servo's contiguous state registers; Protocol 1.0:
        one read per servo) and return a :class:`RigState`.

        With ``check_health`` (the default) a servo's hardware alert, or a temperature or input voltage
        outside ``[safety]``, stops the motion and raises (HardwareAlert; with ``safety.reboot_on_alert`` a
        hardware alert is first answered by rebooting the servo and setting it up again, at most three times per
        servo until :meth:`recover`, and the alert is raised only if that fails). Without it the state is only
        read (a servo in alert still raises HardwareAlert: it answers every read with the alert). A lost bus
        raises Timeout or NoSuchServo after the bus's retries.
        """
        loop = self._loop
        if loop.running:
            # The loop owns the bus and reads the state every cycle: its latest read, with the health checks it
            # ran (the full block on demand would cost the loop a cycle).
            latest = loop.latest_state()
            if latest is not None and self._clock.now() - latest.time_s <= 2.5 * loop.period:
                return latest
        state = self._checked_state(self._family.state_items, check_health)
        loop.remember(state)  # a read between the loop's cycles (a planned move's wait) is history too
        return state

    def _checked_state(self, items: Sequence[str], check_health: bool) -> RigState:
        requests = self._state_requests if items is self._family.state_items else self._track_requests
        while True:
            try:
                rig = self._read_state(requests)
                if check_health:
                    alert = health.limit_exceeded(rig, self._config.safety, self._port_name())
                    if alert is not None:
                        self._fault = alert
                        self._stop_quietly()
                        raise alert
                return rig
            except HardwareAlert as alert:
                if not check_health:
                    raise
                self._handle_alert(alert)  # raises unless the servo was rebooted and set up again

    def _read_state(self, requests: list[tuple[int, str]]) -> RigState:
        raw = self._require_bus().bulk_read(requests)
        family = self._family
        pan_axis, tilt_axis = self._axes
        pan = family.decode(pan_axis, raw, self._goal_ticks.get(pan_axis.servo_id))
        tilt = family.decode(tilt_axis, raw, self._goal_ticks.get(tilt_axis.servo_id))
        servos: dict[str, ServoState] = {"pan": pan, "tilt": tilt}
        return RigState(
            pan=pan.position,
            tilt=tilt.position,
            goal_pan=pan.goal,
            goal_tilt=tilt.goal,
            orientation=self._geometry.forward(pan.position, tilt.position),
            moving=pan.moving or tilt.moving,
            temperature_c={"pan": pan.temperature_c, "tilt": tilt.temperature_c},
            voltage_v={"pan": pan.voltage_v, "tilt": tilt.voltage_v},
            hardware_error={"pan": pan.hardware_error, "tilt": tilt.hardware_error},
            servos=servos,
            time_s=self._clock.now(),
            dry_run=self.dry_run,
            clock=self._clock_name,
        )

    def present_ticks(self) -> dict[str, int]:
        """The raw Present Position register of each servo, by axis name (for a calibration: these become the
        zero offsets). One sync read."""
        raw = self._require_bus().sync_read("Present Position", self._ids)
        return {a.name: int(raw[a.servo_id]) for a in self._axes}

    def torque(self) -> dict[str, bool]:
        """Whether each servo's torque is on, by axis name (one sync read of Torque Enable)."""
        raw = self._require_bus().sync_read("Torque Enable", self._ids)
        return {a.name: bool(raw[a.servo_id]) for a in self._axes}

    def hardware_errors(self) -> dict[str, HardwareErrorStatus]:
        """Each servo's Hardware Error Status, by axis name (Protocol 1.0: the error bits of a status packet).

        Readable even while a servo is in alert (the one item the bus never refuses for an alert).
        """
        bus = self._require_bus()
        return {axis.name: self._family.hardware_error(bus, axis) for axis in self._axes}

    # ------------------------------------------------------------------ health

    def _handle_alert(self, alert: HardwareAlert) -> None:
        """A servo raised a hardware alert: stop commanding; reboot and resume if configured, else raise."""
        self._fault = alert
        self._stop_quietly(skip=alert.servo_id)
        axis = next((a for a in self._axes if a.servo_id == alert.servo_id), None)
        if axis is None or not health.should_reboot(alert, axis, self._family, self._config.safety):
            raise alert
        axis.recoveries += 1
        log.warning("%s; rebooting servo %d (%s) and resuming (reboot_on_alert)", alert, axis.servo_id, axis.name)
        try:
            self._reboot_and_setup(axis)
        except BusError as exc:
            raise alert from exc
        self._fault = None

    def _reboot_and_setup(self, axis: Axis) -> None:
        bus = self._require_bus()
        axis.needs_setup = True  # until the set-up completes: a reboot leaves torque off and RAM at defaults
        bus.reboot(axis.servo_id)
        deadline = self._clock.now() + health.REBOOT_TIMEOUT_S
        while True:
            self._clock.sleep(health.REBOOT_POLL_S)
            try:
                bus.ping(axis.servo_id)
                break
            except CommunicationError:
                if self._clock.now() > deadline:
                    raise
        self._setup_servo(axis)
        axis.needs_setup = False

    def recover(self) -> None:
        """Clear a fault: reboot every servo in alert (Protocol 2.0), set it up again, and accept commands
        again.

        For a host-side limit (temperature, voltage) it checks the limits again instead; the fault stays while
        they are exceeded. Protocol 1.0 servos have no Reboot: power-cycle them, then call this.
        """
        self._require_bus()
        fault = self._fault
        if self._family.can_reboot:
            for name, status in self.hardware_errors().items():
                axis = next(a for a in self._axes if a.name == name)
                if status:
                    self._reboot_and_setup(axis)
                elif axis.needs_setup:  # rebooted before, but its set-up failed: finish it
                    self._setup_servo(axis)
                    axis.needs_setup = False
        else:
            for axis in self._axes:
                self._setup_servo(axis)
        self._fault = None
        self._loop.clear_fault()
        for axis in self._axes:
            axis.recoveries = 0
        try:
            self.state()
        except HardwareAlert:
            if fault is not None and self._fault is None:
                self._fault = fault
            raise

    def _ensure_ready(self) -> GuardedBus:
        bus = self._require_bus()
        if not self._connected:
            raise PantiltError("the controller is not connected: call connect() first")
        if self._fault is not None:
            # the same alert again (servo, cause, fix) until recover(); without the old traceback piling up
            raise self._fault.with_traceback(None)
        return bus

    # ------------------------------------------------------------------ moves

    def _current(self) -> tuple[float, float]:
        """Where continuity starts: the last commanded goal (or the present position before any)."""
        if self._goal is not None:
            return self._goal
        return self._read_positions()

    def move_to(
        self,
        target: object,
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
        speed: float = 1.0,
    ) -> MoveResult:
        """One synchronised move to any target (a :mod:`pantilt.targets` Target, a Quaternion, a config Preset,
        a ``(pan, tilt)`` pair in radians, a JointTarget, or a mapping in the stream's JSON form), solved with
        continuity from the last goal. Beyond the limits the nearest reachable pointing is taken (``clamped``),
        or with ``strict`` UnreachableTarget is raised and nothing moves. ``duration``: a timed move — both axes
        arrive together in exactly that many seconds (InputError, with the shortest possible, when the speed and
        acceleration limits cannot; nothing moves). ``speed``: a scale (0 < speed ≤ 1) of the axes' max speed and
        acceleration for this move (a tour's slow step). The live loop holds while a planned move runs."""
        self._ensure_ready()
        if wait:
            _check_timeout(timeout)  # a bad timeout is refused before anything moves
        if duration is not None:
            duration = _finite(duration, "duration", "a finite number of seconds > 0")
        scale = _finite(speed, "speed", "a finite number within 0 < speed <= 1")
        if not 0.0 < scale <= 1.0:
            raise InputError(f"speed must be a scale of the max speed within 0 < speed <= 1, got {speed!r}")
        solution = as_target(target).solve(self._geometry, current=self._current(), strict=strict)
        plan = self._command_move(float(solution.pan), float(solution.tilt), duration, scale)
        state = self.wait(timeout) if wait else None
        return MoveResult(solution, plan, state)

    # ------------------------------------------------------------------ the live loop

    @property
    def loop(self) -> ControlLoop:
        """The live control loop (its setpoint, cycles, history; see :mod:`pantilt.controller.loop`)."""
        return self._loop

    def set_target(self, target: object) -> None:
        """Follow ``target`` (any kind :meth:`move_to` takes) from the next control cycle on, at the control rate
        and within the speed and acceleration limits, until another setpoint replaces it; safe from any thread.
        The target is solved now, so one that cannot be (a look-at at the optical centre) is an InputError and
        nothing changes. On a real-time clock the loop starts by itself; on a manual clock run it with
        :meth:`run_for`."""
        self._ensure_ready()
        resolved = as_target(target)
        resolved.solve(self._geometry, current=self._current())  # refused now, not in a cycle
        self._loop.set(Setpoint("target", self._clock.now(), resolved))

    def set_path(self, path: Callable[[float], object]) -> None:
        """Follow a target that moves: from the next cycle on, every cycle asks ``path(t)`` for the target at its
        clock time ``t`` (s; anything :meth:`move_to` takes) and follows it within the speed and acceleration
        limits, until another setpoint replaces it; safe from any thread. ``path`` runs in the loop's thread,
        once a cycle: keep it quick. It is asked once now, so a path that fails at once is an error here and
        nothing changes; an error it raises later stops the loop (the rig holds) and is what every caller of the
        loop gets until :meth:`recover`."""
        self._ensure_ready()
        if not callable(path):
            raise WrongType(
                f"set_path takes a function of the clock time (s) returning a target, not {describe(path)}"
            )
        now = self._clock.now()
        as_target(path(now), use="follow").solve(self._geometry, current=self._current())  # refused now
        self._loop.set(Setpoint("path", now, path=path))

    def set_joints(self, pan: float, tilt: float) -> None:
        """:meth:`set_target` at joint angles (radians), clamped to the limits."""
        self.set_target(JointsTarget(_radians(pan, "pan"), _radians(tilt, "tilt")))

    def set_rates(self, pan_rate: float, tilt_rate: float) -> None:
        """Turn at ``pan_rate``, ``tilt_rate`` (rad/s, joint space; positive pan turns left, positive tilt raises)
        from the next cycle on, accelerating within the limits and slowing in time to stop at a joint limit; safe
        from any thread. A deadman: rates not renewed within ``control.setpoint_timeout_s`` decay to zero. A rate
        beyond the axis' max speed is an InputError naming the limit (nothing changes)."""
        self._ensure_ready()
        rates = []
        for value, axis, what in ((pan_rate, self._pan_axis, "pan_rate"), (tilt_rate, self._tilt_axis, "tilt_rate")):
            rate = _finite(value, what, "a finite number of rad/s")
            if abs(rate) > axis.max_speed * (1.0 + 1e-9):
                raise InputError(
                    f"{what} {math.degrees(rate):g}°/s is beyond {axis.name}.max_speed_dps "
                    f"({math.degrees(axis.max_speed):g}°/s): give a rate within ±{math.degrees(axis.max_speed):g}°/s"
                )
            rates.append(rate)
        self._loop.set(Setpoint("rates", self._clock.now(), rates=(rates[0], rates[1])))

    def run_for(self, seconds: float) -> RigState | None:
        """Let ``seconds`` of the controller's clock pass with the live loop running: in its thread (this one
        waits), or on a manual clock here, one cycle per period. Returns the last state read."""
        self._ensure_ready()
        span = _finite(seconds, "seconds", "a finite number of seconds >= 0")
        if span < 0.0:
            raise InputError(f"seconds must be >= 0, got {seconds!r}")
        return self._loop.run_for(span)

    def pose_at(self, t: float) -> Pose:
        """The rig at clock time ``t`` (seconds): joint angles and velocities and the camera orientation,
        interpolated from the loop's pose history (the last few seconds). InputError for a time outside it."""
        return self._loop.pose_at(_finite(t, "t", "a finite number of seconds"))

    def aim(
        self,
        orientation: Quaternion,
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Turn the camera to a world-frame orientation (unit quaternion, scalar first; roll that two axes
        cannot do is reported as ``roll_residual``). Beyond the limits the nearest reachable pointing is taken
        (``clamped``), or with ``strict`` UnreachableTarget is raised and nothing moves."""
        if not isinstance(orientation, Quaternion):
            raise InputError(
                f"orientation must be a pantilt.Quaternion, got {type(orientation).__name__}: build one with "
                "Quaternion(w, x, y, z) (scalar first) or Quaternion.from_euler(yaw, pitch, roll)"
            )
        target = OrientationTarget(orientation.as_orientation("orientation"))
        return self.move_to(target, wait=wait, strict=strict, timeout=timeout, duration=duration)

    def aim_ypr(
        self,
        yaw: float,
        pitch: float,
        roll: float = 0.0,
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """:meth:`aim` at intrinsic Z-Y′-X″ Euler angles in radians (world frame)."""
        return self.aim(
            Quaternion.from_euler(yaw, pitch, roll), wait=wait, strict=strict, timeout=timeout, duration=duration
        )

    def point(
        self,
        direction: Sequence[float],
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Point the boresight along a world-frame direction vector (any non-zero length)."""
        return self.move_to(DirectionTarget.of(direction), wait=wait, strict=strict, timeout=timeout, duration=duration)

    def look_at(
        self,
        point: Sequence[float],
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Aim the optical axis through a world point (metres), the camera offset included."""
        return self.move_to(PointTarget.of(point), wait=wait, strict=strict, timeout=timeout, duration=duration)

    def look_at_geo(
        self,
        lat: float,
        lon: float,
        h: float,
        *,
        altitude: str = "ellipsoid",
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Aim the optical axis through a place on the globe: WGS84 latitude and longitude in radians, height
        ``h`` in metres in the datum ``altitude`` — ``"ellipsoid"`` (above the WGS84 ellipsoid), ``"msl"`` (above
        mean sea level, with the site's geoid separation) or ``"relative"`` (above the site's height, as MAVSDK
        sends an ROI). Needs the config's ``[site]``; solved as a world point, the camera offset included. A bad
        place (a latitude beyond ±π/2, a longitude beyond ±π, NaN, the rig's own position) raises InputError and
        nothing moves."""
        return self.move_to(
            GeoTarget.of(lat, lon, h, altitude), wait=wait, strict=strict, timeout=timeout, duration=duration
        )

    def move_joints(
        self,
        pan: float,
        tilt: float,
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Move to joint angles (radians). Beyond a limit the angle is clamped to it (``clamped``), or with
        ``strict`` UnreachableTarget is raised and nothing moves."""
        target = JointsTarget(_radians(pan, "pan"), _radians(tilt, "tilt"))
        return self.move_to(target, wait=wait, strict=strict, timeout=timeout, duration=duration)

    def nudge(
        self,
        dpan: float = 0.0,
        dtilt: float = 0.0,
        *,
        wait: bool = False,
        strict: bool = False,
        timeout: float | None = None,
        duration: float | None = None,
    ) -> MoveResult:
        """Move by ``dpan``, ``dtilt`` radians from the last goal (the present position before any goal),
        clamped to the limits like :meth:`move_joints`; ``duration`` as for :meth:`move_to`."""
        self._ensure_ready()
        dpan, dtilt = _radians(dpan, "dpan"), _radians(dtilt, "dtilt")
        pan, tilt = self._current()
        target = JointsTarget(pan + dpan, tilt + dtilt)
        return self.move_to(target, wait=wait, strict=strict, timeout=timeout, duration=duration)

    def goto_preset(
        self, name: str, *, wait: bool = False, timeout: float | None = None, duration: float | None = None
    ) -> MoveResult:
        """Move to the preset ``name`` of the config (joint angles, an orientation or a look-at point);
        ``duration`` as for :meth:`move_to`. An unknown name raises ConfigError listing the presets; nothing
        moves."""
        self._ensure_ready()
        return self.move_to(self._config.preset(name), wait=wait, strict=True, timeout=timeout, duration=duration)

    def park(self, *, timeout: float | None = None) -> MoveResult:
        """Go to the configured park pose (``control.park``) and wait until both axes are there."""
        self._ensure_ready()
        return self.move_to(self._config.control.park, wait=True, strict=True, timeout=timeout)

    def _command_move(self, pan: float, tilt: float, duration: float | None = None, speed: float = 1.0) -> MovePlan:
        """One synchronised move to (pan, tilt) radians, within the limits (the Joint refuses otherwise), taking
        ``duration`` seconds (None: the shortest the limits allow) at ``speed`` × the axes' max speed and
        acceleration. The live loop holds meanwhile."""
        bus = self._ensure_ready()
        with bus.lock:
            self._loop.hold()
            return self._planned_move(bus, pan, tilt, duration, speed)

    def _planned_move(
        self, bus: GuardedBus, pan: float, tilt: float, duration: float | None, speed: float
    ) -> MovePlan:
        pan_axis, tilt_axis = self._axes
        # Converted first: an angle outside the limits raises here, before anything is written.
        goal = {
            pan_axis.servo_id: pan_axis.joint.to_ticks(pan),
            tilt_axis.servo_id: tilt_axis.joint.to_ticks(tilt),
        }
        self._family.keep_watchdog(bus, self._clock.now() - bus.last_io)
        here = self._read_positions()
        plan = self._family.move(
            bus, [abs(pan - here[0]), abs(tilt - here[1])], goal, duration=duration, speed=speed
        )
        self._moving_until = self._clock.now() + plan.duration_s + 2.0 * self._loop.period
        self._goal = (pan, tilt)
        self._goal_ticks = goal
        self._plan = plan
        self._move_goal = (pan, tilt)
        return plan

    def _goal_written(self, goal: tuple[float, float], ticks: dict[int, int]) -> None:
        """A tracking goal went out: it is the goal now (and the move to resume after a reboot)."""
        self._goal = self._move_goal = goal
        self._goal_ticks = ticks

    def _write_loop_goal(self, goal: tuple[float, float], update: ProfileUpdate | None) -> None:
        """A control cycle's goal (rad, within the limits): Goal Position of both servos in one Sync Write, with
        the tracking profile ``update`` in the same packet when it must change."""
        pan_axis, tilt_axis = self._axes
        ticks = {
            pan_axis.servo_id: pan_axis.joint.to_ticks(goal[0]),
            tilt_axis.servo_id: tilt_axis.joint.to_ticks(goal[1]),
        }
        self._family.write_track_goal(self._require_bus(), ticks, update)
        self._goal_written(goal, ticks)
        self._plan = None

    def _solve(self, target: object, current: tuple[float, float]) -> JointTarget:
        """Any target → a JointTarget within the limits, continuity from ``current``."""
        return as_target(target, use="track").solve(self._geometry, current=current)

    # ------------------------------------------------------------------ waiting, stopping, torque

    def wait(self, timeout: float | None = None, *, tolerance: float = _ARRIVAL_TOLERANCE) -> RigState:
        """Return the state once both servos are in position: not moving and within ``tolerance`` radians of
        the goal. Raises pantilt.errors.Timeout (a TimeoutError) when that takes longer than ``timeout``
        seconds (None: twice the planned move time plus one second). Health is checked on every read."""
        self._ensure_ready()
        planned = self._plan.duration_s if self._plan is not None else 0.0
        given = _check_timeout(timeout)
        limit = 2.0 * planned + 1.0 if given is None else given
        deadline = self._clock.now() + limit
        resent = False
        loop = self._loop
        while True:
            recoveries = sum(a.recoveries for a in self._axes)
            rig = self._poll_state()
            planned = loop.setpoint.kind == "hold"  # a planned move has the servos (not the loop's goals)
            if planned and sum(a.recoveries for a in self._axes) != recoveries and self._move_goal is not None:
                # A servo was rebooted and set up again (reboot_on_alert): resume the move.
                self._command_move(*self._move_goal)
                deadline = self._clock.now() + limit
                continue
            if self._arrived(rig, tolerance) and loop.arrived:  # the servos at the goal, the goal at the setpoint
                self._moving_until = -math.inf  # arrived: nothing under way for the loop to take over from
                return rig
            if planned and not resent and not rig.moving and self._goal_differs(rig):
                # A Sync Write has no status packet: a goal that did not land is seen here, and sent again.
                resent = True
                self._command_move(*(self._goal or (rig.pan, rig.tilt)))
                continue
            now = self._clock.now()
            if now >= deadline:
                raise self._arrival_timeout(rig, limit)
            if not loop.running:
                # nobody else runs the cycles: the loop's setpoint gets its cycles here, a planned move its polls
                pace = _POLL_S if loop.setpoint.kind == "hold" else loop.period
                self._clock.sleep(min(pace, max(0.0, deadline - now)))

    def _poll_state(self) -> RigState:
        """A fresh state: the next cycle's read while the loop runs (this thread waits for it); a cycle run here
        when the loop has a setpoint to follow but no thread (a manual clock); else a read."""
        loop = self._loop
        if loop.running or loop.setpoint.kind != "hold":
            while True:
                cycle = loop.next_cycle(loop.cycles, timeout=5.0)
                if cycle.state is not None:
                    return cycle.state
                if not loop.running:
                    return self.state()
        return self.state()

    def _arrived(self, rig: RigState, tolerance: float) -> bool:
        if rig.moving:
            return False
        goal = self._goal
        if goal is None:
            return True
        return abs(rig.pan - goal[0]) <= tolerance and abs(rig.tilt - goal[1]) <= tolerance

    def _goal_differs(self, rig: RigState) -> bool:
        for axis in self._axes:
            want = self._goal_ticks.get(axis.servo_id)
            have = axis.joint.to_ticks(axis.joint.clamp(rig.servos[axis.name].goal))
            if want is not None and abs(want - have) > 1:
                return True
        return False

    def _arrival_timeout(self, rig: RigState, limit: float) -> Timeout:
        goal = self._goal or (rig.pan, rig.tilt)
        late = [
            (s, g)
            for s, g in zip(rig.servos.values(), goal, strict=True)
            if s.moving or abs(s.position - g) > _ARRIVAL_TOLERANCE
        ]
        described = "; ".join(
            f"{s.axis} (servo {s.servo_id}) at {math.degrees(s.position):.2f}°, goal {math.degrees(g):.2f}°"
            + (", moving" if s.moving else "")
            for s, g in late
        )
        return Timeout(
            f"not in position after {limit:.2f} s: {described or 'still moving'}; check for an obstruction or a "
            "load the servo cannot hold, or give more time",
            port=self._port_name(),
            servo_id=late[0][0].servo_id if late else None,
            instruction="wait for in-position",
        )

    def stop(self) -> None:
        """Stop the motion now, braking at each axis' max acceleration: the goal becomes the point where the
        brake ends (the present position when at rest). One read, then one Sync Write of the profile and the
        goal together."""
        bus = self._require_bus()
        with bus.lock:
            self._loop.hold()
            self._brake(self._axes)
        self._plan = None
        self._move_goal = None

    def _brake(self, axes: Sequence[Axis]) -> None:
        """Stop ``axes`` where a brake at max deceleration from their present velocity ends (within the limits)."""
        if not axes:
            return
        stops, silent = self._family.brake(self._require_bus(), axes)
        fastest = max(a.max_speed / a.max_accel if math.isfinite(a.max_accel) else 0.0 for a in axes)
        self._moving_until = self._clock.now() + fastest + 2.0 * self._loop.period  # a brake takes at most v/a
        for axis in axes:
            stop_at = stops.get(axis.servo_id)
            if stop_at is None:
                continue
            self._goal_ticks[axis.servo_id] = axis.joint.to_ticks(stop_at)
            if self._goal is not None:
                pan, tilt = self._goal
                self._goal = (stop_at, tilt) if axis is self._pan_axis else (pan, stop_at)
        if silent:
            raise next(iter(silent.values()))  # every servo that answered is braked: say which one did not

    def _stop_quietly(self, skip: int | None = None) -> None:
        """Best-effort stop after an alert or a signal: brake every servo (but ``skip``, the one in alert). Not
        after the port itself failed: that error is the one to report, and another attempt would only repeat it."""
        if self._bus is None or self._closed or self._bus.lost:
            return
        self._loop.hold()
        with self._signals.stopping():
            try:
                self._brake([a for a in self._axes if a.servo_id != skip])
            except PantiltError as exc:
                log.warning("could not stop the motion: %s", exc)

    def set_torque(self, on: bool) -> None:
        """Torque on (the servos hold their goal; the goal is first set to the present position so nothing
        jumps) or off (the rig can be turned by hand)."""
        bus = self._require_bus()
        if not isinstance(on, bool):
            raise InputError(f"set_torque takes True or False, not {on!r}")
        self._family.keep_watchdog(bus, self._clock.now() - bus.last_io)
        if on:
            here = self._read_positions()
            pan_axis, tilt_axis = self._axes
            pan, tilt = pan_axis.joint.clamp(here[0]), tilt_axis.joint.clamp(here[1])
            goal = {
                pan_axis.servo_id: pan_axis.joint.to_ticks(pan),
                tilt_axis.servo_id: tilt_axis.joint.to_ticks(tilt),
            }
            bus.sync_write("Goal Position", goal)
            self._goal = (pan, tilt)
            self._goal_ticks = goal
        for axis in self._axes:
            bus.write(axis.servo_id, "Torque Enable", 1 if on else 0)

    # ------------------------------------------------------------------ tracking

    def track(
        self,
        targets: Iterable[object],
        *,
        rate_hz: float | None = None,
        state_every: int = 1,
        finish: bool = True,
    ) -> Iterator[TrackStep]:
        """Follow a stream of targets; a generator yielding one :class:`TrackStep` per target.

        A target is any kind :func:`pantilt.targets.as_target` takes: a :mod:`pantilt.targets` Target (what
        ``parse_target_line`` gives for a stream line), a Quaternion (world orientation), a JointTarget or a
        ``(pan, tilt)`` pair (joint radians), a config Preset, or a mapping in the stream's JSON form
        (``{"quat": [w, x, y, z]}``, ``{"dir": [...]}``, ...), or a function of the clock time returning one (a
        path, as :meth:`set_path` takes, asked every cycle until the next item: an image tracker's prediction).
        Each is solved with continuity from the previous
        one (a target crossing ±180° turns the short way; a target's own ``current`` overrides that), and its goal
        goes out in one Sync Write of Goal Position, at most ``rate_hz`` times a second (default
        ``control.rate_hz``; a slower stream is followed as it comes) and never faster than the wire carries those
        packets. The goal written is limited to each axis' max speed and acceleration, so a jump in the stream
        becomes a smooth move; the servos' profile, set once, spans about two periods so that successive goals
        blend.

        ``state_every``: read the state (one Bulk Read, with the health checks) after every N-th goal; 1 (the
        default) watches health on every step, 0 never reads (fastest, but no health watch while tracking). The
        read is a shorter block than :meth:`state`'s (Protocol 2.0: Present Velocity to Present Temperature,
        19 bytes a servo): the step's ``goal`` is the one just written and ``moving`` means a non-zero velocity.
        ``finish``: when the stream ends with the goal held back by the limits, move to the last target.
        A hardware alert stops the tracking (HardwareAlert), or with ``safety.reboot_on_alert`` the servo is
        rebooted and the tracking goes on.
        """
        if isinstance(state_every, bool) or not isinstance(state_every, int) or state_every < 0:
            raise InputError(f"state_every must be an integer >= 0, got {state_every!r}")
        rate = _finite(self._config.control.rate_hz if rate_hz is None else rate_hz, "rate_hz", "a finite number > 0")
        if not rate > 0.0:
            raise InputError(f"rate_hz must be a finite number > 0, got {rate_hz!r}")
        try:
            stream = iter(targets)
        except TypeError:
            raise WrongType(
                f"track() takes an iterable of targets (a list, a generator, a file of JSON lines parsed with "
                f"pantilt.targets.parse_target_line), got {type(targets).__name__}"
            ) from None
        return track(self, stream, 1.0 / rate, state_every, finish)

    # ------------------------------------------------------------------ signals, exit, close

    @contextlib.contextmanager
    def signal_guard(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[PanTiltController]:
        """Within the block, SIGINT and SIGTERM stop the motion (goal = present position) and apply the
        configured exit behaviour (``safety.on_exit``: hold torque or release it); then SIGINT goes on as
        KeyboardInterrupt and SIGTERM as SystemExit(143). A signal arriving in the middle of a bus transaction
        takes effect once the transaction is complete. The previous handlers are restored on leaving the
        block. Main thread only (Python delivers signals there).
        """
        with install(self._signals, signals, self._emergency_stop):
            yield self

    def _emergency_stop(self, signum: int) -> None:
        name = SIGNAL_NAMES.get(signum, f"signal {signum}")
        if self._bus is None or self._closed or not self._connected:
            return
        log.warning("%s: stopping the motion and applying on_exit = %s", name, self._config.safety.on_exit)
        with self._signals.stopping():
            self._stop_quietly()
            self._apply_exit_behaviour()

    def _apply_exit_behaviour(self) -> None:
        """``safety.on_exit``: "hold" keeps torque on, "release" turns it off. A watchdog is disarmed either
        way, so a held rig does not end in a watchdog error."""
        bus = self._bus
        if bus is None or self._closed or not self._connected or bus.lost:
            return
        errors: list[str] = []
        for axis in self._axes:
            try:
                self._family.disarm_watchdog(bus, axis)
                if self._config.safety.on_exit == "release":
                    bus.write(axis.servo_id, "Torque Enable", 0)
            except PantiltError as exc:
                errors.append(str(exc))
        if errors:
            log.warning("on exit: %s", "; ".join(errors))

    def close(self) -> None:
        """Apply the exit behaviour (``safety.on_exit``) and close the bus. Safe to call more than once;
        errors on the way out are logged, and the bus is closed regardless."""
        if self._closed:
            return
        try:
            self._loop.close()  # after its cycle: the bus is the controller's alone from here
            if self._connected:
                with self._signals.stopping():
                    self._apply_exit_behaviour()
        finally:
            self._connected = False
            self._closed = True
            guarded, self._bus = self._bus, None
            raw = guarded.bus if guarded is not None else self._given_bus
            self._given_bus = None
            if raw is not None:
                try:
                    raw.close()
                except PantiltError as exc:
                    log.warning("closing the bus: %s", exc)


# --------------------------------------------------------------------------- helpers


def _check_timeout(timeout: float | None) -> float | None:
    """A wait's timeout in seconds: None, or a finite number >= 0 (InputError otherwise)."""
    if timeout is None:
        return None
    meaning = "a finite number of seconds >= 0"
    value = _finite(timeout, "timeout", meaning)
    if not value >= 0.0:
        raise InputError(f"timeout must be {meaning}, got {timeout!r}")
    return value


def _radians(value: object, what: str) -> float:
    """A finite angle in radians as a float (numpy scalars welcome), or InputError naming ``what``."""
    return _finite(value, what, "a finite number of radians")


def _finite(value: object, what: str, meaning: str) -> float:
    """:func:`pantilt._validate.real` (no bool, str, NaN, inf, or integer beyond the float range: its size is
    shown), with the controller's message "``what`` must be ``meaning``, got ..."."""
    try:
        return real(value, what)
    except InputError:
        raise InputError(f"{what} must be {meaning}, got {describe(value)}") from None


_TARGET_HINT = Target  # the Target union, for readers of move_to()
