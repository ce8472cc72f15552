"""The Gimbal Protocol v2 side of the endpoint, without I/O: pymavlink loaded with its MAVLink 2 dialect, the ids and
flags the endpoint uses, who is in control (:class:`Arbiter`), what the rig can do (capability flags) and what is
wrong with it (failure flags), and the counts of what came in (:class:`EndpointStats`).

Message ids, flags and results are pymavlink's (``common.xml``); the numbers are repeated here only where the
endpoint must know them before pymavlink is loaded.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pantilt.errors import (
    CommunicationError,
    HardwareAlert,
    HardwareErrorStatus,
    InputError,
    PortError,
)

if TYPE_CHECKING:
    from pantilt.controller import PanTiltController, RigState

__all__ = [
    "Arbiter",
    "EndpointStats",
    "Refused",
    "Source",
    "capability_flags",
    "failure_flags",
    "load_mavutil",
]

#: Message ids (common.xml) the endpoint answers REQUEST_MESSAGE and SET_MESSAGE_INTERVAL for.
HEARTBEAT = 0
MANAGER_INFORMATION = 280
MANAGER_STATUS = 281
DEVICE_INFORMATION = 283
DEVICE_ATTITUDE_STATUS = 285

#: GIMBAL_MANAGER_FLAGS / GIMBAL_DEVICE_FLAGS (the same bits in both).
RETRACT = 1
NEUTRAL = 2
ROLL_LOCK = 4
PITCH_LOCK = 8
YAW_LOCK = 16
YAW_IN_VEHICLE_FRAME = 32
YAW_IN_EARTH_FRAME = 64

#: CONFIGURE's special values (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, params 1..4).
LEAVE_UNCHANGED = -1
SET_SENDER = -2
RELEASE = -3

#: An attitude this far or closer (radians) to a joint limit counts as at the limit in the failure flags.
AT_LIMIT_RAD = math.radians(0.25)


def load_mavutil() -> Any:
    """pymavlink's ``mavutil`` with the MAVLink 2 ``common`` dialect (set here: messages above id 255 need it, and
    no environment variable is asked of the user). InputError saying how to install pymavlink when it is
    missing."""
    os.environ["MAVLINK20"] = "1"  # read by mavutil.set_dialect: the v2.0 dialect modules
    try:
        from pymavlink import mavutil
    except ImportError as exc:
        raise InputError(
            f"the MAVLink endpoint needs pymavlink ({exc}): pip install 'pantilt[mavlink]'"
        ) from None
    mavutil.set_dialect("common")
    return mavutil


Source = tuple[int, int]  # (system id, component id)


class Refused(Exception):
    """A message or command not acted on: ``reason`` is what the counts say (a short fixed phrase, never a value
    the client sent), ``result`` the MAV_RESULT name a command is answered with."""

    def __init__(self, reason: str, result: str = "MAV_RESULT_DENIED") -> None:
        super().__init__(reason)
        self.reason = reason
        self.result = result


class Arbiter:
    """Who controls the gimbal: a primary and a secondary client, each ``(sysid, compid)`` or None, as
    ``MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE`` sets them. ``allowed``: the system ids that may take control (empty:
    any). Setpoints are taken from the clients in control, or from any allowed client while nobody is."""

    def __init__(self, allowed: tuple[int, ...] = ()) -> None:
        self.allowed = frozenset(allowed)
        self.primary: Source | None = None
        self.secondary: Source | None = None
        self._since: dict[Source, float] = {}  # when each controller took control (clock s)

    def is_allowed(self, sysid: int) -> bool:
        """May this system take control (and, while nobody has it, give setpoints)?"""
        return not self.allowed or sysid in self.allowed

    def may_drive(self, source: Source) -> bool:
        """Are setpoints from ``source`` taken now?"""
        if not self.is_allowed(source[0]):
            return False
        if self.primary is None and self.secondary is None:
            return True
        return source in (self.primary, self.secondary)

    def configure(self, source: Source, params: tuple[float, float, float, float], now: float) -> bool:
        """Apply CONFIGURE's four params (primary sysid, compid, secondary sysid, compid: an id, −1 leave
        unchanged, −2 the sender, −3 release if the sender has it) from ``source``. False (and nothing changes)
        when the sender or a named system may not take control, or a value is not one of those."""
        if not self.is_allowed(source[0]):
            return False
        slots = [self.primary, self.secondary]
        for index, (sys_value, comp_value) in enumerate(((params[0], params[1]), (params[2], params[3]))):
            if not (math.isfinite(sys_value) and math.isfinite(comp_value)):
                return False
            sysid, compid = int(sys_value), int(comp_value)
            if sysid == LEAVE_UNCHANGED:
                continue
            if sysid == SET_SENDER:
                slots[index] = source
            elif sysid == RELEASE:
                if slots[index] == source:
                    slots[index] = None
            elif 0 < sysid <= 255 and 0 <= compid <= 255:
                if not self.is_allowed(sysid):
                    return False
                slots[index] = (sysid, compid)
            elif sysid == 0:
                slots[index] = None
            else:
                return False
        for slot in slots:
            if slot is not None and slot not in (self.primary, self.secondary):
                self._since[slot] = now
        self.primary, self.secondary = slots
        return True

    def expire(self, heard: dict[Source, float], now: float, timeout: float) -> list[Source]:
        """Release the controllers not heard from (their last heartbeat in ``heard``, else since they took control)
        for longer than ``timeout`` seconds; the released ones."""
        gone = []
        for slot in ("primary", "secondary"):
            source: Source | None = getattr(self, slot)
            if source is None:
                continue
            last = max(heard.get(source, -math.inf), self._since.get(source, -math.inf))
            if now - last > timeout:
                setattr(self, slot, None)
                gone.append(source)
        return gone


def capability_flags(rig: PanTiltController, mavlink: Any) -> int:
    """GIMBAL_MANAGER_CAP_FLAGS of the rig (the device's are the same bits, within 16): pitch and yaw axes, yaw
    follow and lock, pitch follow and lock, neutral, retract (the park pose), infinite yaw for a multi-turn pan
    of a whole turn or more, yaw in the earth frame, and pointing at a global location when the config has a
    ``[site]``."""
    m = mavlink
    flags = (
        m.GIMBAL_MANAGER_CAP_FLAGS_HAS_RETRACT
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_FOLLOW
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
        | m.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
        | m.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
    )
    low, high = rig.geometry.pan_limits
    if rig.config.pan.multi_turn and high - low >= 2.0 * math.pi:
        flags |= m.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_INFINITE_YAW
    if rig.config.site is not None:
        flags |= m.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL
    return int(flags)


_MOTOR = HardwareErrorStatus.OVERHEATING | HardwareErrorStatus.OVERLOAD | HardwareErrorStatus.ELECTRICAL_SHOCK


def failure_flags(
    rig: PanTiltController, state: RigState | None, now: float, mavlink: Any, clamped: tuple[bool, bool]
) -> int:
    """GIMBAL_DEVICE_ERROR_FLAGS from the servos' health: a hardware alert or a host-side limit (motor: overheating,
    overload, electrical shock; power: input voltage; encoder), a lost port or a state older than half a second
    (communication), another error that stopped the loop (software), and an axis at its limit or a setpoint
    clamped into the limits (``clamped``: pan, tilt)."""
    m = mavlink
    flags = 0
    fatal = rig.loop.fatal
    alert = rig.fault if rig.fault is not None else fatal if isinstance(fatal, HardwareAlert) else None
    if alert is not None:
        status = alert.status
        if status & _MOTOR or not status:
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
        if status & HardwareErrorStatus.INPUT_VOLTAGE:
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_POWER_ERROR
        if status & HardwareErrorStatus.MOTOR_ENCODER:
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_ENCODER_ERROR
    elif isinstance(fatal, PortError | CommunicationError):
        flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR
    elif fatal is not None:
        flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_SOFTWARE_ERROR
    if state is None or now - state.time_s > max(0.5, 5.0 * rig.loop.period):
        flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR
    if state is not None:
        safety = rig.config.safety
        if any(t > safety.max_temperature_c for t in state.temperature_c.values()):
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
        low, high = safety.min_voltage_v, safety.max_voltage_v
        if any((low is not None and v < low) or (high is not None and v > high) for v in state.voltage_v.values()):
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_POWER_ERROR
        geometry = rig.geometry
        plo, phi = geometry.pan_limits
        tlo, thi = geometry.tilt_limits
        pan_span_whole = phi - plo >= 2.0 * math.pi
        if clamped[0] or (not pan_span_whole and min(state.pan - plo, phi - state.pan) <= AT_LIMIT_RAD):
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_AT_YAW_LIMIT
        if clamped[1] or min(state.tilt - tlo, thi - state.tilt) <= AT_LIMIT_RAD:
            flags |= m.GIMBAL_DEVICE_ERROR_FLAGS_AT_PITCH_LIMIT
    return int(flags)


@dataclass
class EndpointStats:
    """What the endpoint received and did, counted (read it from any thread; it is updated by the endpoint's).

    ``received``: messages by type; ``applied``: setpoints and commands that took effect, by type; ``ignored``:
    messages not acted on, by reason (not in control, not for this gimbal, malformed, out of range, …);
    ``dropped``: what never became a message (``bad signature`` — unsigned or wrongly signed while signing is on
    —, ``bad data``); ``acks``: COMMAND_ACKs sent, by result name; ``sent``: messages sent, by type."""

    received: Counter[str] = field(default_factory=Counter)
    applied: Counter[str] = field(default_factory=Counter)
    ignored: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    acks: Counter[str] = field(default_factory=Counter)
    sent: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, dict[str, int]]:
        """The counts as plain dicts (JSON-ready)."""
        return {
            name: dict(getattr(self, name)) for name in ("received", "applied", "ignored", "dropped", "acks", "sent")
        }

    def summary(self) -> str:
        """One line a person reads at exit: totals, and the reasons for what was ignored or dropped."""
        parts = [
            f"received {sum(self.received.values())}",
            f"applied {sum(self.applied.values())}",
            f"sent {sum(self.sent.values())}",
        ]
        for name in ("ignored", "dropped"):
            counts: Counter[str] = getattr(self, name)
            if counts:
                reasons = ", ".join(f"{reason} {n}" for reason, n in counts.most_common())
                parts.append(f"{name} {sum(counts.values())} ({reasons})")
            else:
                parts.append(f"{name} 0")
        return "; ".join(parts)
