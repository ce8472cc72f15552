"""Setpoints in the earth frame: the vehicle's attitude, predicted, and the camera orientation a setpoint means in
the rig's world frame at a given instant.

**The frames.** A setpoint's attitude (FRD) is relative to a *reference* that its flags choose: the earth (NED)
for yaw in the earth frame (``YAW_IN_EARTH_FRAME``, or a legacy sender's ``YAW_LOCK`` without any ``YAW_IN_*``
flag), else the vehicle's heading; pitch and roll relative to the horizon with ``PITCH_LOCK``/``ROLL_LOCK``, else
to the vehicle's body. The rig's world frame is the vehicle's body (FLU): the config's mount is how the rig's base
sits on the vehicle. A rig on a fixed mount is a "vehicle" that never moves, whose attitude comes from the
config's ``[site]`` (its heading and level; without a site the world frame's x is taken to point north).

**Prediction.** The vehicle's attitude (AUTOPILOT_STATE_FOR_GIMBAL_DEVICE or ATTITUDE_QUATERNION) comes with its
angular velocity: the attitude at a cycle's instant is the last one turned on by that velocity for the time since
it was measured (at most :data:`MAX_PREDICT_S`), so the lock does not lag the vehicle by a message interval.

Radians, rad/s, seconds of the controller's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pantilt.mavlink.frames import flip, nwu_to_ned, yaw_of
from pantilt.mavlink.protocol import PITCH_LOCK, ROLL_LOCK, YAW_IN_EARTH_FRAME, YAW_IN_VEHICLE_FRAME, YAW_LOCK
from pantilt.quaternion import Quaternion

__all__ = ["MAX_PREDICT_S", "VehicleAttitude", "earth_yaw", "fixed_attitude", "world_orientation"]

#: The attitude is extrapolated by its angular velocity for at most this long (s) after it was measured.
MAX_PREDICT_S = 0.25
#: No vehicle attitude for this long (s): the vehicle stream is gone, the fixed mount's attitude is used again.
VEHICLE_TIMEOUT_S = 1.0

_Z = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class VehicleAttitude:
    """The vehicle's attitude ``q`` (NED ← FRD body, unit quaternion) measured at clock time ``time`` (s), and
    its angular velocity ``rates`` (rad/s, NED axes)."""

    q: Quaternion
    rates: tuple[float, float, float]
    time: float

    def at(self, t: float) -> Quaternion:
        """The attitude predicted for clock time ``t``: ``exp(ω·dt) ⊗ q`` with dt within 0 … MAX_PREDICT_S."""
        dt = min(max(t - self.time, 0.0), MAX_PREDICT_S)
        wx, wy, wz = self.rates
        speed = math.sqrt(wx * wx + wy * wy + wz * wz)
        if speed * dt < 1e-12:
            return self.q
        turn = Quaternion.from_axis_angle((wx / speed, wy / speed, wz / speed), speed * dt)
        return (turn * self.q).normalized()

    @classmethod
    def from_body_rates(cls, q: Quaternion, body_rates: tuple[float, float, float], time: float) -> VehicleAttitude:
        """From body-axis rates (ATTITUDE_QUATERNION's roll, pitch, yaw speed): turned into NED axes."""
        vx, vy, vz = (float(v) for v in q.rotate(body_rates))
        return cls(q, (vx, vy, vz), time)


def fixed_attitude(rig_site_rotation: Quaternion | None) -> Quaternion:
    """The attitude (NED ← FRD) of a fixed rig's world frame: from the site's ``R_enu_world`` as a quaternion
    (``q_enu_world``), or level and facing north without a site."""
    if rig_site_rotation is None:
        return Quaternion.identity()
    nwu_from_enu = Quaternion.from_axis_angle(_Z, -0.5 * math.pi)  # ENU x (east) is NWU −y
    return nwu_to_ned(nwu_from_enu * rig_site_rotation)


def earth_yaw(flags: int) -> bool:
    """Is the setpoint's yaw relative to north? ``YAW_IN_EARTH_FRAME``; ``YAW_IN_VEHICLE_FRAME`` says no; a legacy
    sender with neither flag means the earth frame by ``YAW_LOCK`` (ArduPilot sends ROLL|PITCH|YAW_LOCK for it)."""
    if flags & YAW_IN_EARTH_FRAME:
        return True
    if flags & YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & YAW_LOCK)


def locked_to_horizon(flags: int) -> bool:
    """Are pitch and roll relative to the horizon (``PITCH_LOCK`` or ``ROLL_LOCK``), not the vehicle's body?"""
    return bool(flags & (PITCH_LOCK | ROLL_LOCK))


def follows_vehicle(flags: int) -> bool:
    """Is the setpoint wholly in the vehicle's body frame (a fixed pointing relative to the rig's base)?"""
    return not earth_yaw(flags) and not locked_to_horizon(flags)


def _reference(vehicle: Quaternion, flags: int) -> Quaternion:
    """The NED attitude the setpoint's quaternion is relative to (see the module)."""
    heading = Quaternion.from_axis_angle(_Z, yaw_of(vehicle))
    if earth_yaw(flags):
        return Quaternion.identity() if locked_to_horizon(flags) else heading.conjugate() * vehicle
    return heading if locked_to_horizon(flags) else vehicle


def world_orientation(setpoint: Quaternion, flags: int, vehicle: Quaternion) -> Quaternion:
    """The camera orientation in the rig's world frame (FLU, the vehicle's body) that the FRD ``setpoint`` with
    ``flags`` means while the vehicle's attitude is ``vehicle`` (NED ← FRD):
    ``flip(vehicle⁻¹ ⊗ reference ⊗ setpoint)``."""
    return flip(vehicle.conjugate() * _reference(vehicle, flags) * setpoint).normalized()
