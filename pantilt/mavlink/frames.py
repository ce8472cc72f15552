"""MAVLink's frames ↔ pantilt's, in one place.

MAVLink is FRD (x forward, y right, z down) for bodies and cameras, NED (north, east, down) for the earth; pantilt
is FLU (x forward, y left, z up) and, for the earth, NWU (north, west, up). Each pair differs by a half turn about
x, so one conjugation maps both: with ``C = qx(π)``, ``q_FLU = C ⊗ q_FRD ⊗ C⁻¹`` and ``q_NWU←FLU = C ⊗ q_NED←FRD ⊗
C⁻¹``, which for a Hamilton quaternion (w, x, y, z) is ``(w, x, −y, −z)`` — its own inverse. Angles: MAVLink yaw
(positive to the right) is −pan, MAVLink pitch (positive up) is +tilt; yaw rate is −pan rate, pitch rate +tilt
rate. Radians and rad/s throughout.

MAVLink's Euler angles (MAVSDK's ``set_angles``) are Z-Y′-X″ in FRD: ``q = qz(yaw) ⊗ qy(pitch) ⊗ qx(roll)``.
"""

from __future__ import annotations

import math

from pantilt.quaternion import Quaternion

__all__ = [
    "angles_from_joints",
    "euler_frd",
    "flip",
    "flu_to_frd",
    "frd_to_flu",
    "joint_rates",
    "joints_from_angles",
    "ned_to_nwu",
    "nwu_to_ned",
    "yaw_of",
]


def flip(q: Quaternion) -> Quaternion:
    """The half-turn-about-x conjugation ``(w, x, −y, −z)``: FRD ↔ FLU and NED ↔ NWU (its own inverse)."""
    w, x, y, z = q.as_wxyz()
    return Quaternion(w, x, -y, -z)


def frd_to_flu(q: Quaternion) -> Quaternion:
    """A MAVLink attitude (FRD, relative to NED or the vehicle's FRD) as pantilt's (FLU, relative to NWU or the
    vehicle's FLU)."""
    return flip(q)


def flu_to_frd(q: Quaternion) -> Quaternion:
    """A pantilt orientation (FLU) as a MAVLink attitude (FRD)."""
    return flip(q)


ned_to_nwu = frd_to_flu  # the same conjugation: an earth-frame attitude (NED←FRD) as NWU←FLU
nwu_to_ned = flu_to_frd


def euler_frd(roll: float, pitch: float, yaw: float) -> Quaternion:
    """MAVLink's Euler angles (radians, FRD, Z-Y′-X″: ``qz(yaw) ⊗ qy(pitch) ⊗ qx(roll)``) as a quaternion."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return Quaternion(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def yaw_of(q: Quaternion) -> float:
    """The yaw (rad) of an FRD attitude relative to NED: the heading of its x axis, positive to the east."""
    w, x, y, z = q.as_wxyz()
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def joints_from_angles(pitch: float, yaw: float) -> tuple[float, float]:
    """MAVLink (pitch, yaw) in radians → pantilt (pan, tilt): pan = −yaw, tilt = pitch."""
    return -yaw, pitch


def angles_from_joints(pan: float, tilt: float) -> tuple[float, float]:
    """pantilt (pan, tilt) in radians → MAVLink (pitch, yaw): pitch = tilt, yaw = −pan."""
    return tilt, -pan


def joint_rates(pitch_rate: float, yaw_rate: float) -> tuple[float, float]:
    """MAVLink (pitch rate, yaw rate) in rad/s → pantilt (pan rate, tilt rate)."""
    return -yaw_rate, pitch_rate
