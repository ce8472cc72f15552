"""The MAVLink Gimbal Protocol v2 endpoint: one integrated component, gimbal manager and gimbal device, around a
:class:`~pantilt.controller.PanTiltController`.

Out: HEARTBEAT (``MAV_TYPE_GIMBAL``) at 1 Hz; GIMBAL_MANAGER_STATUS at 5 Hz and on every change (flags, who has
control); GIMBAL_DEVICE_ATTITUDE_STATUS at ``status_rate_hz`` from the present position (vehicle frame), with
failure flags from the servos' health; GIMBAL_MANAGER_INFORMATION and GIMBAL_DEVICE_INFORMATION on request; a
COMMAND_ACK for every command addressed to this component.

In: GIMBAL_MANAGER_SET_ATTITUDE, _SET_PITCHYAW, _SET_MANUAL_CONTROL, GIMBAL_DEVICE_SET_ATTITUDE (the autopilot as
manager, legacy flags too), the commands DO_GIMBAL_MANAGER_PITCHYAW, _CONFIGURE, DO_SET_ROI_LOCATION, _ROI_NONE,
REQUEST_MESSAGE and SET_MESSAGE_INTERVAL (COMMAND_LONG or COMMAND_INT), AUTOPILOT_STATE_FOR_GIMBAL_DEVICE and
ATTITUDE_QUATERNION (the vehicle's attitude, for the earth-frame lock), HEARTBEAT (who is alive).

This module checks what comes in (addressed here, a known device id, a sender in control, values in range) and
answers; :mod:`pantilt.mavlink.setpoints` turns what passes into controller setpoints: angles into targets (or a
path, for a pointing held in the earth frame while the vehicle turns), rates into rate setpoints, so the live loop's
deadman stops a client whose stream stopped (rates a command gave are renewed while their sender's heartbeat is
heard). The controller clamps every
goal into the limits; the attitude status says where the rig is and flags an axis at its limit. Nothing a client
sends raises out of the endpoint: a malformed or out-of-range message is ignored and counted (:class:`EndpointStats`),
a refused command gets its MAV_RESULT.

**Timing** is on the controller's clock: on a clock that runs by itself, :meth:`GimbalEndpoint.start` starts a
thread that reads the connection and sends what is due (and starts the live loop, so the state is read even while
the rig holds); on a :class:`~pantilt.clock.ManualClock` nothing runs by itself: :meth:`GimbalEndpoint.run_for`
runs the loop's cycles and the endpoint's work in turn, and :meth:`GimbalEndpoint.poll` handles what has arrived.
"""

from __future__ import annotations

import ipaddress
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, ClassVar

import pantilt.mavlink.frames as frames
from pantilt.clock import ManualClock
from pantilt.errors import InputError, PantiltError
from pantilt.mavlink.earth import VEHICLE_TIMEOUT_S, VehicleAttitude
from pantilt.mavlink.protocol import (
    DEVICE_ATTITUDE_STATUS,
    DEVICE_INFORMATION,
    HEARTBEAT,
    MANAGER_INFORMATION,
    MANAGER_STATUS,
    YAW_IN_EARTH_FRAME,
    YAW_IN_VEHICLE_FRAME,
    Arbiter,
    EndpointStats,
    Refused,
    Source,
    capability_flags,
    failure_flags,
    load_mavutil,
)
from pantilt.mavlink.setpoints import Setpoints, unit_quaternion
from pantilt.targets import GeoTarget, JointsTarget

if TYPE_CHECKING:
    from pantilt.config import MavlinkConfig
    from pantilt.controller import PanTiltController

__all__ = ["GimbalEndpoint"]

log = logging.getLogger("pantilt.mavlink")

HEARTBEAT_PERIOD_S = 1.0
MANAGER_STATUS_PERIOD_S = 0.2  # 5 Hz, as the service page suggests
#: Messages handled per poll at most, so a flood cannot starve the timers.
MAX_MESSAGES_PER_POLL = 200

#: A periodic message this close (s) before its instant counts as due (clock times are sums of periods).
_SLACK_S = 1e-9


class GimbalEndpoint:
    """The rig as a MAVLink gimbal (see the module). ``GimbalEndpoint(rig, config=None, *, connection=None,
    system_id=None, component_id=None, gimbal_device_id=None)``: ``rig`` a connected controller; ``config`` the
    ``[mavlink]`` settings (None: the rig config's); the keywords override them. Use as a context manager
    (``with GimbalEndpoint(rig) as gimbal: ...``) or :meth:`start` / :meth:`stop`. Thread-safe toward the
    controller: it only calls the controller's public setpoint API."""

    def __init__(
        self,
        rig: PanTiltController,
        config: MavlinkConfig | None = None,
        *,
        connection: str | None = None,
        system_id: int | None = None,
        component_id: int | None = None,
        gimbal_device_id: int | None = None,
    ) -> None:
        settings = config if config is not None else rig.config.mavlink
        self.rig = rig
        self.settings = settings
        self.connection_string = connection if connection is not None else settings.connection
        self.system_id = _id(system_id, settings.system_id, "system_id", 1, 255)
        self.component_id = _id(component_id, settings.component_id, "component_id", 1, 255)
        self.device_id = _id(gimbal_device_id, settings.gimbal_device_id, "gimbal_device_id", 1, 6)
        self.stats = EndpointStats()
        self.arbiter = Arbiter(settings.allowed_systems)
        self._mavutil: Any = None
        self._m: Any = None  # the dialect module (mavutil.mavlink)
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._clock = rig.clock
        self._boot = 0.0
        self._heard: dict[Source, float] = {}
        self._next: dict[str, float] = {}  # when each periodic message is due next (clock s)
        self._origin: dict[str, float] = {}  # the instant its schedule counts periods from
        self._periods = {
            "heartbeat": HEARTBEAT_PERIOD_S,
            "manager_status": MANAGER_STATUS_PERIOD_S,
            "attitude_status": 1.0 / settings.status_rate_hz,
        }
        self._status_dirty = True
        self._gimbal_state_at = -math.inf  # when the last AUTOPILOT_STATE_FOR_GIMBAL_DEVICE came (clock s)
        self.setpoints = Setpoints(rig, self._heard, settings.control_timeout_s, self._flags_changed)
        self._signing_key = _signing_key(settings, rig.config.source)

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> GimbalEndpoint:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """True between :meth:`start` and :meth:`stop`."""
        return self._conn is not None

    def start(self) -> GimbalEndpoint:
        """Open the connection, send the first heartbeat and, on a clock that runs by itself, start the thread
        (and the controller's live loop). InputError when pymavlink is missing or the connection string is
        refused."""
        if self._conn is not None:
            return self
        if not self.rig.connected:
            raise PantiltError("the controller is not connected: call connect() before starting the endpoint")
        mavutil = load_mavutil()
        self._mavutil, self._m = mavutil, mavutil.mavlink
        try:
            conn = mavutil.mavlink_connection(
                self.connection_string,
                source_system=self.system_id,
                source_component=self.component_id,
                autoreconnect=True,
            )
        except (OSError, ValueError) as exc:
            raise InputError(
                f"cannot open the MAVLink connection {self.connection_string!r}: {exc} (a pymavlink connection "
                "string: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or a serial device)"
            ) from None
        _bind_loopback(conn, self.connection_string)
        if self._signing_key is not None:
            conn.setup_signing(self._signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self._conn = conn
        now = self._clock.now()
        self._boot = now
        self._next = dict.fromkeys(self._periods, now)
        self._origin = dict.fromkeys(self._periods, now)
        self._service(now)
        if not isinstance(self._clock, ManualClock):
            self.rig.loop.start()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="pantilt-mavlink", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """End the thread, stop rates this endpoint set (the rig holds where it is), close the connection. Safe to
        call more than once."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join()
        if self._conn is None:
            return
        self.setpoints.stop()
        conn, self._conn = self._conn, None
        try:
            conn.close()
        except OSError as exc:
            log.warning("closing the MAVLink connection: %s", exc)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll(timeout=0.01)
            except Exception:  # never let the thread die: count it and go on
                log.exception("the MAVLink endpoint's poll failed")
                self.stats.ignored["internal error"] += 1
                time.sleep(0.01)

    # ------------------------------------------------------------------ running it

    def poll(self, timeout: float = 0.0) -> int:
        """Handle the messages that have arrived (waiting up to ``timeout`` real seconds for the first), then send
        what is due on the controller's clock. Returns how many messages were handled."""
        conn = self._require()
        handled = 0
        if timeout > 0.0:
            conn.select(timeout)
        while handled < MAX_MESSAGES_PER_POLL:
            try:
                msg = conn.recv_msg()
            except Exception as exc:  # pymavlink raises on a broken link or a malformed packet: count it
                self.stats.dropped[f"receive error: {type(exc).__name__}"] += 1
                break
            if msg is None:
                break
            handled += 1
            self._handle(msg)
        self._service(self._clock.now())
        return handled

    def run_for(self, seconds: float) -> None:
        """Let ``seconds`` of the controller's clock pass with the endpoint working: on a manual clock, the live
        loop's cycles run here, one per period, with the endpoint's messages and timers handled before each (and
        once more at the end); on another clock, this waits while the threads work."""
        self._require()
        clock = self._clock
        end = clock.now() + seconds
        if not isinstance(clock, ManualClock):
            while clock.now() < end:
                clock.sleep(min(end - clock.now(), 0.05))
            return
        loop = self.rig.loop
        loop.begin()
        while clock.now() < end - 1e-12:
            self.poll()
            cycle = loop.cycle()
            if cycle.error is not None:
                log.debug("cycle %d: %s", cycle.index, cycle.error)
            clock.sleep(max(min(cycle.time + loop.period, end) - clock.now(), 0.0))
        self.poll()

    def _require(self) -> Any:
        if self._conn is None:
            raise PantiltError("the MAVLink endpoint is not started: call start() (or use it in a with block)")
        return self._conn

    # ------------------------------------------------------------------ what it reports

    @property
    def control(self) -> tuple[Source | None, Source | None]:
        """The primary and secondary controllers, ``(sysid, compid)`` or None."""
        return self.arbiter.primary, self.arbiter.secondary

    @property
    def roll_residual(self) -> float:
        """The roll (rad) of the last attitude setpoint that two axes cannot do (0 for a pure pointing)."""
        return self.setpoints.roll_residual

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The (host, port) the connection's socket is bound to (UDP and TCP; None for a serial port, or before
        :meth:`start`)."""
        port = getattr(self._conn, "port", None)
        try:
            host, number = port.getsockname()[:2]  # type: ignore[union-attr]
        except (AttributeError, OSError):
            return None
        return str(host), int(number)

    @property
    def vehicle(self) -> VehicleAttitude | None:
        """The vehicle's last attitude heard (None before any)."""
        return self.setpoints.vehicle

    def _flags_changed(self) -> None:
        self._status_dirty = True

    def _time_boot_ms(self, now: float) -> int:
        return int(max(now - self._boot, 0.0) * 1000.0) & 0xFFFFFFFF

    def _service(self, now: float) -> None:
        """Send what is due; expire silent controllers; renew a command's rates; release a retracted rig."""
        gone = self.arbiter.expire(self._heard, now, self.settings.control_timeout_s)
        for source in gone:
            log.info("control lost by %d/%d: no heartbeat for %g s", *source, self.settings.control_timeout_s)
            self.stats.applied["control lost (silent)"] += 1
            self._status_dirty = True
        if gone:
            self.setpoints.drop_rates_of(self.control)
        self.setpoints.service(now)
        for name, period in self._periods.items():
            due = self._next[name]
            if name == "manager_status" and self._status_dirty:
                due = now
            if period <= 0.0 or now < due - _SLACK_S:
                continue
            self._send_periodic(name, now)
            # The next one a whole number of periods from the schedule's origin: no drift, and no burst to
            # catch up after a stall (a slow host, a manual clock stepped far).
            origin = self._origin[name]
            self._next[name] = origin + (math.floor((now - origin) / period + 1e-6) + 1) * period

    def _send_periodic(self, name: str, now: float) -> None:
        if name == "heartbeat":
            self._send_heartbeat()
        elif name == "manager_status":
            self._send_manager_status(now)
        else:
            self._send_attitude_status(now)

    def _send(self, name: str, *args: Any) -> None:
        try:
            getattr(self._conn.mav, f"{name}_send")(*args)
            self.stats.sent[name.upper()] += 1
        except Exception as exc:  # a link that is down (no peer yet on udpout, a serial port unplugged)
            self.stats.dropped[f"send error: {type(exc).__name__}"] += 1

    def _send_heartbeat(self) -> None:
        m = self._m
        state = m.MAV_STATE_CRITICAL if (self.rig.fault or self.rig.loop.fatal) else m.MAV_STATE_ACTIVE
        self._send("heartbeat", m.MAV_TYPE_GIMBAL, m.MAV_AUTOPILOT_INVALID, 0, 0, state)

    def _send_manager_status(self, now: float) -> None:
        self._status_dirty = False
        primary = self.arbiter.primary or (0, 0)
        secondary = self.arbiter.secondary or (0, 0)
        self._send(
            "gimbal_manager_status",
            self._time_boot_ms(now),
            self.setpoints.flags,
            self.device_id,
            primary[0],
            primary[1],
            secondary[0],
            secondary[1],
        )

    def _send_attitude_status(self, now: float) -> None:
        state = self.rig.loop.latest_state()
        m = self._m
        failures = failure_flags(self.rig, state, now, m, self.setpoints.clamped)
        nan = math.nan
        if state is None:
            q = [nan, nan, nan, nan]
            rates = (nan, nan, nan)
        else:
            q = list(frames.flu_to_frd(state.orientation).as_wxyz())
            pan_rate, tilt_rate = state.servos["pan"].velocity, state.servos["tilt"].velocity
            rates = (0.0, tilt_rate, -pan_rate)
        flags = (self.setpoints.flags & ~(YAW_IN_EARTH_FRAME | YAW_IN_VEHICLE_FRAME)) | YAW_IN_VEHICLE_FRAME
        self._send(
            "gimbal_device_attitude_status",
            0,
            0,
            self._time_boot_ms(now),
            flags,
            q,
            rates[0],
            rates[1],
            rates[2],
            failures,
            nan,
            nan,
            self.device_id,
        )

    def _send_manager_information(self, now: float) -> None:
        cap = capability_flags(self.rig, self._m)
        self._send(
            "gimbal_manager_information", self._time_boot_ms(now), cap, self.device_id, *self._limit_fields()
        )

    def _send_device_information(self, now: float) -> None:
        config = self.rig.config
        model = f"{config.pan.model}/{config.tilt.model}"[:32]
        cap = capability_flags(self.rig, self._m)
        names = (b"pantilt", model.encode(), b"dry run" if self.rig.dry_run else b"")
        versions = (0, 0, 0)  # firmware, hardware, uid: a rig of two servos has none of its own
        custom_cap = 0
        limits = self._limit_fields()
        self._send(
            "gimbal_device_information", self._time_boot_ms(now), *names, *versions, cap & 0xFFFF, custom_cap,
            *limits, self.device_id, cap,
        )  # fmt: skip

    def _limit_fields(self) -> tuple[float, float, float, float, float, float]:
        """(roll min, max, pitch min, max, yaw min, max) as the information messages give them: no roll axis."""
        yaw_min, yaw_max, pitch_min, pitch_max = self._limits()
        return 0.0, 0.0, pitch_min, pitch_max, yaw_min, yaw_max

    def _limits(self) -> tuple[float, float, float, float]:
        """(yaw min, yaw max, pitch min, pitch max) in radians, MAVLink's sense (yaw = −pan)."""
        plo, phi = self.rig.geometry.pan_limits
        tlo, thi = self.rig.geometry.tilt_limits
        return -phi, -plo, tlo, thi

    # ------------------------------------------------------------------ messages in

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self.stats.dropped["bad signature" if "signature" in reason.lower() else "bad data"] += 1
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self.system_id, self.component_id):
            return  # our own message, echoed by a link that hears itself
        handler = self._handlers.get(kind)
        # Counted by name for the messages it knows; the rest together (the counts' keys stay a small set).
        self.stats.received[kind if handler is not None else "other"] += 1
        if handler is None:
            return
        now = self._clock.now()
        try:
            handler(self, msg, source, now)
        except Refused as refused:
            self.stats.ignored[refused.reason] += 1
        except Exception as exc:  # nothing a client sends may raise out of the loop
            log.warning("%s from %d/%d: %s", kind, *source, exc)
            self.stats.ignored[f"failed: {type(exc).__name__}"] += 1

    def _for_us(self, msg: Any) -> None:
        system, component = msg.target_system, msg.target_component
        if system not in (0, self.system_id) or component not in (0, self.component_id):
            raise Refused("not for this component")

    def _check_device(self, device: float) -> None:
        if not math.isfinite(device) or int(device) not in (0, self.device_id, self.component_id):
            raise Refused("unknown gimbal device id")

    def _check_control(self, source: Source) -> None:
        if not self.arbiter.may_drive(source):
            raise Refused("not in control" if self.arbiter.is_allowed(source[0]) else "system not allowed")

    def _on_heartbeat(self, msg: Any, source: Source, now: float) -> None:
        self._heard[source] = now

    def _on_set_attitude(self, msg: Any, source: Source, now: float) -> None:
        self._for_us(msg)
        self._check_device(msg.gimbal_device_id)
        self._check_control(source)
        self.setpoints.attitude(msg.flags, msg.q, msg.angular_velocity_y, msg.angular_velocity_z, source)
        self.stats.applied[msg.get_type()] += 1

    def _on_device_set_attitude(self, msg: Any, source: Source, now: float) -> None:
        self._for_us(msg)
        self._check_control(source)
        self.setpoints.attitude(msg.flags, msg.q, msg.angular_velocity_y, msg.angular_velocity_z, source)
        self.stats.applied[msg.get_type()] += 1

    def _on_set_pitchyaw(self, msg: Any, source: Source, now: float) -> None:
        self._for_us(msg)
        self._check_device(msg.gimbal_device_id)
        self._check_control(source)
        self.setpoints.pitch_yaw(msg.flags, msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, source)
        self.stats.applied[msg.get_type()] += 1

    def _on_manual_control(self, msg: Any, source: Source, now: float) -> None:
        self._for_us(msg)
        self._check_device(msg.gimbal_device_id)
        self._check_control(source)
        values = (msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate)
        if any(math.isfinite(v) and abs(v) > 1.0 + 1e-6 for v in values):
            raise Refused("manual control beyond -1..1")
        yaw_min, yaw_max, pitch_min, pitch_max = self._limits()
        pan_axis, tilt_axis = self.rig.config.pan, self.rig.config.tilt

        def scale(v: float, lo: float, hi: float) -> float:
            return lo + 0.5 * (v + 1.0) * (hi - lo) if math.isfinite(v) else math.nan

        pitch = scale(msg.pitch, pitch_min, pitch_max)
        yaw = scale(msg.yaw, yaw_min, yaw_max)
        pitch_rate = msg.pitch_rate * tilt_axis.max_speed_rad_s if math.isfinite(msg.pitch_rate) else math.nan
        yaw_rate = msg.yaw_rate * pan_axis.max_speed_rad_s if math.isfinite(msg.yaw_rate) else math.nan
        self.setpoints.pitch_yaw(msg.flags, pitch, yaw, pitch_rate, yaw_rate, source)
        self.stats.applied[msg.get_type()] += 1

    def _on_vehicle_state(self, msg: Any, source: Source, now: float) -> None:
        self._for_us(msg)
        if not self.arbiter.is_allowed(source[0]):
            raise Refused("system not allowed")
        q = unit_quaternion(msg.q)
        if q is None:
            raise Refused("vehicle attitude not a unit quaternion")
        rate_z = msg.angular_velocity_z if math.isfinite(msg.angular_velocity_z) else 0.0
        delay = msg.q_estimated_delay_us * 1e-6 if 0 <= msg.q_estimated_delay_us < 1_000_000 else 0.0
        self.setpoints.vehicle = VehicleAttitude(q, (0.0, 0.0, rate_z), now - delay)
        self._gimbal_state_at = now
        self.stats.applied[msg.get_type()] += 1

    def _on_attitude_quaternion(self, msg: Any, source: Source, now: float) -> None:
        if not self.arbiter.is_allowed(source[0]):
            raise Refused("system not allowed")
        if source[1] != self._m.MAV_COMP_ID_AUTOPILOT1:
            raise Refused("attitude not from an autopilot")
        if now - self._gimbal_state_at < VEHICLE_TIMEOUT_S:
            return  # AUTOPILOT_STATE_FOR_GIMBAL_DEVICE is streaming: it is the one meant for a gimbal
        q = unit_quaternion((msg.q1, msg.q2, msg.q3, msg.q4))
        body = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if q is None or not all(math.isfinite(v) for v in body):
            raise Refused("vehicle attitude malformed")
        self.setpoints.vehicle = VehicleAttitude.from_body_rates(q, body, now)
        self.stats.applied[msg.get_type()] += 1

    def _on_command(self, msg: Any, source: Source, now: float) -> None:
        is_int = msg.get_type() == "COMMAND_INT"
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, self.component_id):
            raise Refused("not for this component")
        handler = self._commands.get(msg.command)
        if handler is None:
            if msg.target_component == 0:
                raise Refused("broadcast command not for a gimbal")
            self._ack(msg, source, "MAV_RESULT_UNSUPPORTED")
            log.debug("unsupported command %d from %d/%d", msg.command, *source)
            raise Refused("unsupported command")
        try:
            after = handler(self, msg, source, now, is_int)
        except Refused as refused:
            self._ack(msg, source, refused.result)
            raise
        except Exception as exc:  # the rig refused (a fault), or the message was malformed: answer, count
            self._ack(msg, source, "MAV_RESULT_FAILED")
            raise Refused(f"failed: {type(exc).__name__}") from None
        self._ack(msg, source, "MAV_RESULT_ACCEPTED")
        self.stats.applied[f"command {msg.command}"] += 1
        if after is not None:
            after()

    def _ack(self, msg: Any, source: Source, result: str) -> None:
        self.stats.acks[result] += 1
        self._send("command_ack", msg.command, getattr(self._m, result), 0, 0, source[0], source[1])

    # ------------------------------------------------------------------ commands

    def _cmd_pitchyaw(self, msg: Any, source: Source, now: float, is_int: bool) -> None:
        pitch, yaw, pitch_rate, yaw_rate = (float(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4))
        flags_param = msg.x if is_int else msg.param5  # COMMAND_INT carries params 5..7 as x, y, z
        flags = int(flags_param) if math.isfinite(flags_param) else 0
        device = msg.z if is_int else msg.param7
        self._check_device(device)
        self._check_control(source)
        self.setpoints.pitch_yaw(
            flags,
            math.radians(pitch),
            math.radians(yaw),
            math.radians(pitch_rate),
            math.radians(yaw_rate),
            source,
            from_command=True,
        )

    def _cmd_configure(self, msg: Any, source: Source, now: float, is_int: bool) -> None:
        device = msg.z if is_int else msg.param7
        self._check_device(device)
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        before = self.control
        if not self.arbiter.configure(source, params, now):
            raise Refused("control refused" if self.arbiter.is_allowed(source[0]) else "system not allowed")
        self._heard.setdefault(source, now)
        if self.control != before:
            self._status_dirty = True
            self.setpoints.drop_rates_of(self.control)

    def _cmd_roi_location(self, msg: Any, source: Source, now: float, is_int: bool) -> None:
        self._check_device(msg.param1)
        self._check_control(source)
        if self.rig.config.site is None:
            raise Refused("ROI without a [site] in the rig config")
        if is_int:
            lat, lon, height = msg.x * 1e-7, msg.y * 1e-7, float(msg.z)
            altitude = _ROI_FRAMES.get(msg.frame)
            if altitude is None:
                raise Refused("ROI frame not supported", "MAV_RESULT_UNSUPPORTED")
        else:
            lat, lon, height = float(msg.param5), float(msg.param6), float(msg.param7)
            altitude = "msl"  # COMMAND_LONG has no frame: the global frame, above mean sea level
        try:
            target = GeoTarget.from_deg(lat, lon, height, altitude, what="ROI")
        except InputError:
            raise Refused("ROI location out of range") from None
        self.setpoints.target(target, source)

    def _cmd_roi_none(self, msg: Any, source: Source, now: float, is_int: bool) -> None:
        self._check_device(msg.param1)
        self._check_control(source)
        state = self.rig.loop.latest_state()
        pan, tilt = (state.pan, state.tilt) if state is not None else (self.rig.goal or (0.0, 0.0))
        self.setpoints.target(JointsTarget(pan, tilt), source)

    def _cmd_request_message(self, msg: Any, source: Source, now: float, is_int: bool) -> Callable[[], None]:
        wanted = int(msg.param1) if math.isfinite(msg.param1) else -1
        senders: dict[int, Callable[[float], None]] = {
            HEARTBEAT: lambda _now: self._send_heartbeat(),
            MANAGER_INFORMATION: self._send_manager_information,
            MANAGER_STATUS: self._send_manager_status,
            DEVICE_INFORMATION: self._send_device_information,
            DEVICE_ATTITUDE_STATUS: self._send_attitude_status,
        }
        send = senders.get(wanted)
        if send is None:
            log.debug("REQUEST_MESSAGE %d: not provided", wanted)
            raise Refused("message not provided", "MAV_RESULT_UNSUPPORTED")
        return lambda: send(now)  # after the ACK

    def _cmd_message_interval(self, msg: Any, source: Source, now: float, is_int: bool) -> None:
        wanted = int(msg.param1) if math.isfinite(msg.param1) else -1
        names = {DEVICE_ATTITUDE_STATUS: "attitude_status", MANAGER_STATUS: "manager_status"}
        name = names.get(wanted)
        if name is None:
            log.debug("SET_MESSAGE_INTERVAL %d: not provided", wanted)
            raise Refused("no interval for that message", "MAV_RESULT_UNSUPPORTED")
        interval = float(msg.param2)
        if interval == -1.0:
            self._periods[name] = 0.0
        elif interval == 0.0:
            defaults = {"attitude_status": 1.0 / self.settings.status_rate_hz, "manager_status": 0.2}
            self._periods[name] = defaults[name]
        elif math.isfinite(interval) and 1000.0 <= interval <= 100e6:  # 1 kHz .. one every 100 s
            self._periods[name] = interval * 1e-6
        else:
            raise Refused("message interval out of range")
        self._next[name] = self._origin[name] = now

    _handlers: ClassVar[dict[str, Callable[[GimbalEndpoint, Any, Source, float], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "GIMBAL_MANAGER_SET_ATTITUDE": _on_set_attitude,
        "GIMBAL_MANAGER_SET_PITCHYAW": _on_set_pitchyaw,
        "GIMBAL_MANAGER_SET_MANUAL_CONTROL": _on_manual_control,
        "GIMBAL_DEVICE_SET_ATTITUDE": _on_device_set_attitude,
        "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE": _on_vehicle_state,
        "ATTITUDE_QUATERNION": _on_attitude_quaternion,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
    }
    _commands: ClassVar[dict[int, Callable[[GimbalEndpoint, Any, Source, float, bool], Callable[[], None] | None]]] = {
        1000: _cmd_pitchyaw,  # MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
        1001: _cmd_configure,  # MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
        195: _cmd_roi_location,  # MAV_CMD_DO_SET_ROI_LOCATION
        197: _cmd_roi_none,  # MAV_CMD_DO_SET_ROI_NONE
        512: _cmd_request_message,  # MAV_CMD_REQUEST_MESSAGE
        511: _cmd_message_interval,  # MAV_CMD_SET_MESSAGE_INTERVAL
    }


#: DO_SET_ROI_LOCATION's altitude frames (COMMAND_INT): MAV_FRAME_GLOBAL(_INT) above mean sea level,
#: MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT) above home (the site: MAVSDK's), MAV_FRAME_GLOBAL_TERRAIN_ALT(_INT) above the
#: ground there — with no terrain model, the ground is taken to be at the site's height (flat ground: relative).
_ROI_FRAMES = {0: "msl", 5: "msl", 3: "relative", 6: "relative", 10: "relative", 11: "relative"}


def _bind_loopback(conn: Any, connection: str) -> None:
    """A ``udpout`` socket sending to this host listens on loopback only: unbound, the first send would bind it to
    every interface (0.0.0.0), and anyone on the network could reach the port it got."""
    if not connection.startswith("udpout:"):
        return
    host = connection[len("udpout:") :].rsplit(":", 1)[0]
    try:
        loopback = ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return
    if loopback:
        conn.port.bind(("127.0.0.1", 0))


def _id(value: int | None, default: int, what: str, lo: int, hi: int) -> int:
    chosen = default if value is None else value
    if isinstance(chosen, bool) or not isinstance(chosen, int) or not lo <= chosen <= hi:
        raise InputError(f"{what} must be an integer from {lo} to {hi}, got {chosen!r}")
    return chosen


def _signing_key(settings: MavlinkConfig, source: str) -> bytes | None:
    """The 32-byte signing key from ``signing_key_file`` (relative to the config file): the raw bytes, or 64 hex
    digits. InputError naming the file otherwise."""
    name = settings.signing_key_file
    if name is None:
        return None
    path = Path(name).expanduser()
    if not path.is_absolute() and source and not source.startswith("<"):
        path = Path(source).expanduser().resolve().parent / path
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"mavlink.signing_key_file: cannot read {path}: {exc.strerror or exc}") from None
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise InputError(
        f"mavlink.signing_key_file: {path} holds {len(data)} bytes; expected a 32-byte key (raw, or as 64 hex digits)"
    )
