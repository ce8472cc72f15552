"""The scalar geometry of one rig: a single target (orientation, direction, point, joint angles) solved into one
:class:`JointTarget`, and the forward kinematics (orientation, boresight, optical centre) back.

The conventions, the choice between solutions and the limits rule are those of the package documentation
(:mod:`pantilt.kinematics`). Radians and metres throughout. The solvers share one core:

* :meth:`PanTiltGeometry._solve_orientation`: a world quaternion → its base-frame boresight and roll;
* :meth:`PanTiltGeometry._solve_boresight`: a base-frame boresight → the reachable pose nearest the current one
  (unflipped or flipped branch, pan copy, zenith), or the nearest reachable pointing
  (:meth:`PanTiltGeometry._nearest_pointing`, in closed form per limit edge);
* :meth:`PanTiltGeometry.solve_point` adds the offsets (the look-at, in closed form when a pose can do it);
* :meth:`PanTiltGeometry.solve_geo` maps a place on the globe into the world frame through the rig's
  :class:`~pantilt.kinematics.site.Site` and solves it as a world point.

Two modules build on this one, imported when first needed: :mod:`pantilt.kinematics.batch` solves a sequence
of orientations with the same rules, vectorised, and calls ``_solve_orientation`` for the rows it hands to the
scalar code; :mod:`pantilt.kinematics.look_at` finds the nearest pointing of a look-at no pose can do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from math import atan2, cos, floor, sin, sqrt
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt

from pantilt._validate import describe, real, vec3
from pantilt.errors import InputError, UnreachableTarget
from pantilt.quaternion import Quaternion

if TYPE_CHECKING:
    from pantilt.kinematics.batch import JointTrajectory
    from pantilt.kinematics.site import Altitude, Site

__all__ = [
    "FAR_POINT",
    "LIMIT_TOLERANCE",
    "MAX_PAN_LIMIT",
    "POINT_TOLERANCE",
    "ZENITH_TOLERANCE",
    "JointTarget",
    "PanTiltGeometry",
]

FloatArray = npt.NDArray[np.float64]

#: A solution this far (radians) beyond a limit counts as reachable and is put on the limit.
LIMIT_TOLERANCE: Final = 1e-10
#: ``hypot(d_x, d_y) ≤ ZENITH_TOLERANCE·|d_z|`` is the zenith or nadir, where pan is kept (≈ 1e-9 rad).
ZENITH_TOLERANCE: Final = 1e-9
#: Pan limits beyond this magnitude (radians, about 16 000 turns) are refused: angles would lose precision.
MAX_PAN_LIMIT: Final = 1e5
#: Distances (metres) at or below this count as zero: a point this close to the optical centre has no direction.
POINT_TOLERANCE: Final = 1e-9
#: A point farther than this (metres, from ``position``) is aimed at as the direction to it: the offsets (of a
#: metre at most on a real rig) change the aim there by under 1e-12 rad, and any finite point is solved without
#: its squares overflowing. (1e12 m is 7 astronomical units.)
FAR_POINT: Final = 1e12

_PI: Final = math.pi
_TAU: Final = math.tau
_INV_TAU: Final = 1.0 / math.tau
_HALF_PI: Final = 0.5 * math.pi

# Near-ties are settled by rules, so that float rounding (1e-15) never decides, and solve_many agrees with solve:
#: Nearest-pointing candidates whose angles differ by at most this (radians) are equally near: the smaller move wins.
_ANGLE_TIE: Final = 1e-12
#: Branch moves within this (radians) of each other are equal: the unflipped branch wins.
_MOVE_TIE: Final = 1e-9
#: ``floor(turns + _HALF_TURN_UP)`` rounds to the nearest whole turn, copies within 1e-9 turn of equidistant going up.
_HALF_TURN_UP: Final = 0.5 + 1e-9

#: A point within this fraction of its distance (at least 1 m) from the pan axis counts as on it: the current pan
#: is kept (as at the zenith), and the look-at's error is the small angle that costs.
_ON_PAN_AXIS: Final = 1e-12
#: Within ~1e-6 rad of vertical the roll residual comes from the twist formula (the Euler roll loses digits there).
_NEAR_VERTICAL: Final = 1e-6
#: With the usual limits, an unflipped pan beyond ±this is on (or a hair off) the ±π limits, which are copies.
_NEAR_PI: Final = math.pi - 1e-9
#: A quaternion with ``|q|²`` at or below this is zero: not a rotation.
_MIN_NORM2: Final = 1e-24
#: At or above this ``|q|²`` the squares in the formulas would overflow: such a quaternion is rescaled first.
_MAX_NORM2: Final = 1e100

# How a pose was found: the label the scalar core returns (and solve_many keeps per row).
_UNFLIPPED: Final = 0  # the boresight decomposition (pan, tilt)
_FLIPPED: Final = 1  # the other solution (pan + π, π − tilt): tilted past vertical
_VERTICAL: Final = 2  # zenith or nadir: pan undefined, the current pan kept
_CLAMPED: Final = 3  # beyond the limits: the nearest reachable pointing


# --------------------------------------------------------------------------------------- the result


@dataclass(frozen=True)
class JointTarget:
    """One solved pose. ``pan``, ``tilt``: joint angles (radians), within the geometry's limits.

    ``roll_residual``: the roll about the boresight (radians, (−π, π]) that two axes cannot do.
    ``pointing_error``: the true angle (radians) between the requested and the achieved boresight (for a
    look-at, at the optical centre, towards the point): 0 for an exact solution, at most about 1e-9 rad for a
    reachable one put on a limit or kept at the zenith's pan, more when clamped; never less than the truth.
    ``clamped``: True when the target was beyond the limits and this is the nearest reachable pointing.
    """

    pan: float
    tilt: float
    roll_residual: float = 0.0
    pointing_error: float = 0.0
    clamped: bool = False

    @property
    def pan_deg(self) -> float:
        """``pan`` in degrees."""
        return math.degrees(self.pan)

    @property
    def tilt_deg(self) -> float:
        """``tilt`` in degrees."""
        return math.degrees(self.tilt)

    def joints(self) -> tuple[float, float]:
        """``(pan, tilt)`` in radians."""
        return (self.pan, self.tilt)


# --------------------------------------------------------------------------------------- small helpers


def _limit_pair(value: Any, what: str) -> tuple[float, float]:
    """A ``(low, high)`` pair of finite radians with ``low ≤ high``, or InputError naming ``what``."""
    if isinstance(value, str | bytes):
        raise InputError(f"{what} must be a (low, high) pair in radians, got {describe(value)}")
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{what} must be a (low, high) pair in radians, got {describe(value)}") from None
    if len(items) != 2:
        raise InputError(f"{what} must be a (low, high) pair in radians, got {len(items)} values")
    low = real(items[0], f"{what} low")
    high = real(items[1], f"{what} high")
    if low > high:
        raise InputError(f"{what} low {low!r} is above high {high!r} (radians)")
    return low, high


def _scaled3(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A finite non-zero vector divided by its largest ``|component|``: the same direction, with squares and
    norms that cannot overflow."""
    largest = max(abs(x), abs(y), abs(z))
    return x / largest, y / largest, z / largest


def _wrap(angle: float) -> float:
    """``angle`` (radians) wrapped to (−π, π]."""
    wrapped = math.remainder(angle, _TAU)
    return _PI if wrapped == -_PI else wrapped


def _angle_between(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    """The angle (radians) between two non-zero 3-vectors, accurate for tiny and near-π angles
    (``atan2(|a × b|, a·b)``)."""
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    return atan2(sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz)


def _twist(qw: float, qx: float, qy: float, qz: float, pan: float, tilt: float) -> float:
    """The roll residual of the base-frame orientation ``q`` at ``(pan, tilt)``: the twist about camera x of
    ``(qz(pan) ⊗ qy(−tilt))⁻¹ ⊗ q`` (swing-twist decomposition, ``2·atan2(x, w)``), in (−π, π]."""
    c1 = cos(0.5 * pan)
    s1 = sin(0.5 * pan)
    c2 = cos(0.5 * tilt)
    s2 = sin(0.5 * tilt)
    # forward(pan, tilt) without a mount: qz(pan) ⊗ qy(−tilt).
    fw = c1 * c2
    fx = s1 * s2
    fy = -c1 * s2
    fz = s1 * c2
    # The w and x components of forward⁻¹ ⊗ q.
    w = fw * qw + fx * qx + fy * qy + fz * qz
    x = fw * qx - fx * qw - fy * qz + fz * qy
    roll = 2.0 * atan2(x, w)
    if roll > _PI:
        roll -= _TAU
    elif roll <= -_PI:
        roll += _TAU
    return roll


# --------------------------------------------------------------------------------------- the geometry


class PanTiltGeometry:
    """The kinematics of one pan-tilt rig: limits, mount, offsets; solve targets into joint angles and back.

    Keyword-only; angles in radians, lengths in metres:

    * ``pan_limits``: ``(low, high)``, any finite span (more than a turn for multi-turn or slip-ring rigs),
      ``|limit| ≤ 1e5``.
    * ``tilt_limits``: ``(low, high)`` within [−π, π] (past vertical allows the flipped solution).
    * ``mount``: ``q_world_base`` as a :class:`~pantilt.quaternion.Quaternion` (normalized here); a ceiling
      mount is ``Quaternion.from_axis_angle((1, 0, 0), π)``.
    * ``camera_offset``: the optical centre from the tilt axis point, camera frame.
    * ``position``: the base origin (on the pan axis) in the world.
    * ``tilt_axis_offset``: the tilt axis point from the base origin, in the pan-turned frame (rigs whose tilt
      axis does not cross the pan axis).
    * ``site``: where the world frame sits on the globe (a :class:`~pantilt.kinematics.site.Site`), for places
      given as latitude, longitude and height; None (the default) when the rig has no site.

    See the package documentation for the conventions, the choice between solutions and the limits.
    Instances are immutable and safe to share between threads.
    """

    # The private attributes are read by kinematics.batch as well (the same rig, vectorised).
    __slots__ = (
        "_camera_offset",
        "_flip_possible",
        "_limits",
        "_mount",
        "_mount_inverse",
        "_mount_is_identity",
        "_mount_matrix",
        "_mount_wxyz",
        "_no_offset",
        "_one_solution",
        "_pan_full_turn",
        "_position",
        "_reachable",
        "_site",
        "_tilt_axis_offset",
    )

    def __init__(
        self,
        *,
        pan_limits: Sequence[float] = (-math.pi, math.pi),
        tilt_limits: Sequence[float] = (-0.5 * math.pi, 0.5 * math.pi),
        mount: Quaternion = Quaternion.identity(),  # noqa: B008 - an immutable value
        camera_offset: Sequence[float] = (0.0, 0.0, 0.0),
        position: Sequence[float] = (0.0, 0.0, 0.0),
        tilt_axis_offset: Sequence[float] = (0.0, 0.0, 0.0),
        site: Site | None = None,
    ) -> None:
        plo, phi = _limit_pair(pan_limits, "pan_limits")
        if max(abs(plo), abs(phi)) > MAX_PAN_LIMIT:
            raise InputError(
                f"pan_limits ({plo!r}, {phi!r}) rad go beyond ±{MAX_PAN_LIMIT:g} rad: angles that large lose precision"
            )
        tlo, thi = _limit_pair(tilt_limits, "tilt_limits")
        # 1e-12 of slack: radians(±180°) is exactly ±π, but a computed value may be off by rounding.
        if tlo < -_PI - 1e-12 or thi > _PI + 1e-12:
            raise InputError(
                f"tilt_limits ({tlo!r}, {thi!r}) rad must lie within [-π, π] (tilt is an elevation; a tilt "
                "beyond ±π is the same pointing as one within)"
            )
        tlo = max(tlo, -_PI)
        thi = min(thi, _PI)
        if not isinstance(mount, Quaternion):
            raise InputError(f"mount must be a Quaternion (q_world_base, scalar first), got {type(mount).__name__}")
        tol = LIMIT_TOLERANCE
        #: (pan low, pan high, tilt low, tilt high), radians.
        self._limits = (plo, phi, tlo, thi)
        #: The limits widened by LIMIT_TOLERANCE: a solution within them is reachable (and put on the limit).
        self._reachable = (plo - tol, phi + tol, tlo - tol, thi + tol)
        #: Pan spans a whole turn: every azimuth has a pan copy within the limits.
        self._pan_full_turn = phi - plo >= _TAU - 2.0 * tol
        #: Can the flipped solution (tilt past vertical) be within the tilt limits for a non-vertical target?
        past_vertical = _HALF_PI + 0.5 * ZENITH_TOLERANCE
        self._flip_possible = thi + tol > past_vertical or tlo - tol < -past_vertical
        #: The usual ±π pan and ±π/2 tilt: every target has one solution, the boresight decomposition.
        self._one_solution = max(abs(plo + _PI), abs(phi - _PI), abs(tlo + _HALF_PI), abs(thi - _HALF_PI)) <= tol
        unit = mount.normalized()
        mw, mx, my, mz = unit.as_wxyz()
        self._mount = unit
        self._mount_wxyz = (mw, mx, my, mz)
        self._mount_inverse = (mw, -mx, -my, -mz)  # unit: q_base = mount⁻¹ ⊗ q_world
        self._mount_is_identity = mx == 0.0 and my == 0.0 and mz == 0.0
        self._mount_matrix = tuple(tuple(float(v) for v in row) for row in unit.to_matrix())
        self._camera_offset = vec3(camera_offset, "camera_offset")
        self._position = vec3(position, "position")
        self._tilt_axis_offset = vec3(tilt_axis_offset, "tilt_axis_offset")
        self._no_offset = self._camera_offset == (0.0, 0.0, 0.0) and self._tilt_axis_offset == (0.0, 0.0, 0.0)
        if site is not None:
            from pantilt.kinematics.site import Site  # pymap3d loads only for a rig with a site

            if not isinstance(site, Site):
                raise InputError(f"site must be a pantilt.kinematics.site.Site, got {type(site).__name__}")
        self._site = site

    # ----------------------------------------------------------------------------------- properties

    @property
    def pan_limits(self) -> tuple[float, float]:
        """``(low, high)`` pan limits in radians."""
        return self._limits[0], self._limits[1]

    @property
    def tilt_limits(self) -> tuple[float, float]:
        """``(low, high)`` tilt limits in radians, within [−π, π]."""
        return self._limits[2], self._limits[3]

    @property
    def mount(self) -> Quaternion:
        """``q_world_base``, unit."""
        return self._mount

    @property
    def camera_offset(self) -> tuple[float, float, float]:
        """The optical centre from the tilt axis point, camera frame, metres."""
        return self._camera_offset

    @property
    def position(self) -> tuple[float, float, float]:
        """The base origin in the world, metres."""
        return self._position

    @property
    def tilt_axis_offset(self) -> tuple[float, float, float]:
        """The tilt axis point from the base origin, pan-turned frame, metres."""
        return self._tilt_axis_offset

    @property
    def site(self) -> Site | None:
        """Where the world frame sits on the globe, or None."""
        return self._site

    def __repr__(self) -> str:
        site = f", site={self._site!r}" if self._site is not None else ""
        return (
            f"PanTiltGeometry(pan_limits={self.pan_limits!r}, tilt_limits={self.tilt_limits!r}, "
            f"mount={self._mount!r}, camera_offset={self._camera_offset!r}, position={self._position!r}, "
            f"tilt_axis_offset={self._tilt_axis_offset!r}{site})"
        )

    def with_mount(self, mount: Quaternion) -> PanTiltGeometry:
        """This rig with another mount (``q_world_base``), everything else the same: a rig on a vehicle, whose
        base turns with it."""
        plo, phi, tlo, thi = self._limits
        return PanTiltGeometry(
            pan_limits=(plo, phi),
            tilt_limits=(tlo, thi),
            mount=mount,
            camera_offset=self._camera_offset,
            position=self._position,
            tilt_axis_offset=self._tilt_axis_offset,
            site=self._site,
        )

    def within_limits(self, pan: float, tilt: float) -> bool:
        """True when ``(pan, tilt)`` (radians) is within the limits (``LIMIT_TOLERANCE`` of slack)."""
        plo, phi, tlo, thi = self._reachable
        return plo <= pan <= phi and tlo <= tilt <= thi

    def _clamp_pan(self, pan: float) -> float:
        plo, phi = self._limits[0], self._limits[1]
        return plo if pan < plo else (phi if pan > phi else pan)

    def _clamp_tilt(self, tilt: float) -> float:
        tlo, thi = self._limits[2], self._limits[3]
        return tlo if tilt < tlo else (thi if tilt > thi else tilt)

    # ----------------------------------------------------------------------------------- forward

    def forward(self, pan: float, tilt: float) -> Quaternion:
        """The camera orientation in the world at joint angles ``(pan, tilt)`` (radians, any values):
        ``mount ⊗ qz(pan) ⊗ qy(−tilt)``, a unit quaternion."""
        p = real(pan, "pan")
        t = real(tilt, "tilt")
        c1 = cos(0.5 * p)
        s1 = sin(0.5 * p)
        c2 = cos(0.5 * t)
        s2 = sin(0.5 * t)
        fw, fx, fy, fz = c1 * c2, s1 * s2, -c1 * s2, s1 * c2
        if self._mount_is_identity:
            return Quaternion(fw, fx, fy, fz)
        aw, ax, ay, az = self._mount_wxyz
        return Quaternion(
            aw * fw - ax * fx - ay * fy - az * fz,
            aw * fx + ax * fw + ay * fz - az * fy,
            aw * fy + ay * fw + az * fx - ax * fz,
            aw * fz + az * fw + ax * fy - ay * fx,
        )

    def boresight(self, pan: float, tilt: float) -> FloatArray:
        """The unit boresight (camera x) in the world at ``(pan, tilt)`` (radians)."""
        p = real(pan, "pan")
        t = real(tilt, "tilt")
        ct = cos(t)
        return np.array(self._world_from_base(ct * cos(p), ct * sin(p), sin(t)))

    def optical_centre(self, pan: float, tilt: float) -> FloatArray:
        """The optical centre in the world (metres) at ``(pan, tilt)`` (radians)."""
        p = real(pan, "pan")
        t = real(tilt, "tilt")
        wx, wy, wz = self._world_from_base(*self._optical_centre_in_base(p, t))
        ox, oy, oz = self._position
        return np.array((ox + wx, oy + wy, oz + wz))

    def _world_from_base(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """A base-frame vector in the world frame: ``R(mount)·v``."""
        r = self._mount_matrix
        return (
            r[0][0] * x + r[0][1] * y + r[0][2] * z,
            r[1][0] * x + r[1][1] * y + r[1][2] * z,
            r[2][0] * x + r[2][1] * y + r[2][2] * z,
        )

    def _base_from_world(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """A world-frame vector in the base frame: ``R(mount)ᵀ·v``."""
        r = self._mount_matrix
        return (
            r[0][0] * x + r[1][0] * y + r[2][0] * z,
            r[0][1] * x + r[1][1] * y + r[2][1] * z,
            r[0][2] * x + r[1][2] * y + r[2][2] * z,
        )

    def _optical_centre_in_base(self, pan: float, tilt: float) -> tuple[float, float, float]:
        """The optical centre relative to the base origin, base frame (metres):
        ``Rz(pan)·(tilt_axis_offset + Ry(−tilt)·camera_offset)``."""
        cx, cy, cz = self._camera_offset
        sx, sy, sz = self._tilt_axis_offset
        ct, st = cos(tilt), sin(tilt)
        vx = sx + ct * cx - st * cz
        vy = sy + cy
        vz = sz + st * cx + ct * cz
        cp, sp = cos(pan), sin(pan)
        return (cp * vx - sp * vy, sp * vx + cp * vy, vz)

    # ----------------------------------------------------------------------------------- inverse

    def _current(self, current: object) -> tuple[float, float]:
        """The pose to move from: ``None`` → (0, 0); a JointTarget, or a ``(pan, tilt)`` pair in radians."""
        if current is None:
            return (0.0, 0.0)
        if type(current) is tuple and len(current) == 2:  # the usual form first: this runs on every solve
            pan, tilt = current
            return (real(pan, "current pan"), real(tilt, "current tilt"))
        if isinstance(current, JointTarget):
            return (current.pan, current.tilt)
        if isinstance(current, str | bytes):
            raise InputError(f"current must be a (pan, tilt) pair in radians or a JointTarget, got {describe(current)}")
        try:
            items = list(current)  # type: ignore[call-overload]
        except TypeError:
            raise InputError(
                f"current must be a (pan, tilt) pair in radians or a JointTarget, got {describe(current)}"
            ) from None
        if len(items) != 2:
            raise InputError(f"current must be a (pan, tilt) pair in radians, got {len(items)} values")
        return (real(items[0], "current pan"), real(items[1], "current tilt"))

    def solve(self, orientation: Quaternion, current: object = None, strict: bool = False) -> JointTarget:
        """Joint angles for a world-frame camera orientation (a :class:`Quaternion`, any non-zero norm).

        ``current``: the pose to move from, a ``(pan, tilt)`` pair in radians or a JointTarget (default
        (0, 0)). Returns the solution nearest to it within the limits (package documentation), with the roll
        residual; an unreachable orientation gives the nearest reachable pointing, ``clamped=True``, or with
        ``strict=True`` raises UnreachableTarget (carrying ``pointing_error``).
        """
        if not isinstance(orientation, Quaternion):
            raise InputError(
                f"orientation must be a Quaternion (scalar first), got {type(orientation).__name__}; "
                "for scalar-last data use Quaternion.from_xyzw"
            )
        start_pan, start_tilt = self._current(current)
        qw, qx, qy, qz = orientation.as_wxyz()
        norm2 = qw * qw + qx * qx + qy * qy + qz * qz
        if not norm2 > _MIN_NORM2:
            raise InputError(f"orientation {orientation!r} has zero norm: it is not a rotation")
        if not norm2 < _MAX_NORM2:
            # The squares of |q|² below would overflow: the same rotation, normalized safely.
            return self.solve(orientation.normalized(), current, strict)
        pan, tilt, roll, error, label = self._solve_orientation(qw, qx, qy, qz, start_pan, start_tilt)
        if label == _CLAMPED and strict:
            raise self._unreachable("orientation", error)
        return JointTarget(pan, tilt, roll, error, label == _CLAMPED)

    def _solve_orientation(
        self, qw: float, qx: float, qy: float, qz: float, start_pan: float, start_tilt: float
    ) -> tuple[float, float, float, float, int]:
        """A world orientation (scalar first, ``1e-24 < |q|² < 1e100``) solved from ``(start_pan, start_tilt)``:
        ``(pan, tilt, roll_residual, pointing_error, label)``. Plain float arithmetic: this is the hot path of
        :meth:`solve` and of the rows solve_many hands to the scalar code."""
        if not self._mount_is_identity:
            a, b, c, d = self._mount_inverse  # q ← mount⁻¹ ⊗ q: the orientation in the base frame
            qw, qx, qy, qz = (
                a * qw - b * qx - c * qy - d * qz,
                a * qx + b * qw + c * qz - d * qy,
                a * qy + c * qw + d * qx - b * qz,
                a * qz + d * qw + b * qy - c * qx,
            )
        ww, xx, yy, zz = qw * qw, qx * qx, qy * qy, qz * qz
        norm2 = ww + xx + yy + zz
        # The boresight d = R(q)·x̂ times |q|² (no division needed: only its direction matters).
        dx = ww + xx - yy - zz
        dy = 2.0 * (qx * qy + qw * qz)
        dz = 2.0 * (qx * qz - qw * qy)
        horizontal2 = dx * dx + dy * dy
        # More than ~1e-6 rad off vertical (|d| = |q|²): the Euler roll is exact there.
        off_vertical = horizontal2 > (_NEAR_VERTICAL * norm2) ** 2
        if off_vertical and self._one_solution:
            # ±π pan, ±π/2 tilt: the decomposition is the only solution, there is nothing to choose (unless
            # the pan is on ±π, where both limits are copies and the current pan decides).
            pan = atan2(dy, dx)
            if abs(pan) > _NEAR_PI:
                pan = self._solve_boresight(dx, dy, dz, start_pan, start_tilt)[0]
            exact_tilt = atan2(dz, sqrt(horizontal2))
            tilt = self._clamp_tilt(exact_tilt)
            error = 0.0 if tilt == exact_tilt else self._boresight_error(pan, tilt, dx, dy, dz)
            return pan, tilt, atan2(2.0 * (qy * qz + qw * qx), ww - xx - yy + zz), error, _UNFLIPPED
        pan, tilt, error, label = self._solve_boresight(dx, dy, dz, start_pan, start_tilt)
        if label <= _FLIPPED and off_vertical:
            # An exact solution: the residual is the Euler roll (± π on the flipped branch).
            roll = atan2(2.0 * (qy * qz + qw * qx), ww - xx - yy + zz)
            if label == _FLIPPED:
                roll = roll - _PI if roll > 0.0 else roll + _PI
        else:
            roll = _twist(qw, qx, qy, qz, pan, tilt)
        return pan, tilt, roll, error, label

    def solve_direction(
        self, vector: Sequence[float] | npt.ArrayLike, current: object = None, strict: bool = False
    ) -> JointTarget:
        """Joint angles that point the boresight along a world-frame direction (any non-zero length).

        The roll residual is 0 (a direction asks for no roll). ``current`` and ``strict`` as in :meth:`solve`.
        """
        vx, vy, vz = vec3(vector, "direction")
        length = math.hypot(vx, vy, vz)
        if not length > 1e-12:
            raise InputError(f"direction ({vx!r}, {vy!r}, {vz!r}) has zero length: it gives no direction")
        if length == math.inf:  # finite components, a length beyond the float range: scale by the largest first
            vx, vy, vz = _scaled3(vx, vy, vz)
            length = math.hypot(vx, vy, vz)
        start_pan, start_tilt = self._current(current)
        dx, dy, dz = self._base_from_world(vx / length, vy / length, vz / length)
        return self._direction_target("direction", dx, dy, dz, start_pan, start_tilt, strict)

    def _direction_target(
        self, what: str, dx: float, dy: float, dz: float, start_pan: float, start_tilt: float, strict: bool
    ) -> JointTarget:
        """The JointTarget of a base-frame boresight (no roll asked), or UnreachableTarget naming ``what``."""
        pan, tilt, error, label = self._solve_boresight(dx, dy, dz, start_pan, start_tilt)
        if label == _CLAMPED and strict:
            raise self._unreachable(what, error)
        return JointTarget(pan, tilt, 0.0, error, label == _CLAMPED)

    def solve_joints(self, pan: float, tilt: float, strict: bool = False) -> JointTarget:
        """Joint angles given directly (radians), limited: outside the limits they are clamped onto them,
        with ``clamped=True`` and the angle between the asked and the achieved boresight (or, with
        ``strict=True``, UnreachableTarget)."""
        p = real(pan, "pan")
        t = real(tilt, "tilt")
        pan_on = self._clamp_pan(p)
        tilt_on = self._clamp_tilt(t)
        asked = cos(t)
        error = 0.0
        if pan_on != p or tilt_on != t:
            error = self._boresight_error(pan_on, tilt_on, asked * cos(p), asked * sin(p), sin(t))
        if self.within_limits(p, t):  # a hair beyond a limit: put on it (the error says by how much)
            return JointTarget(pan_on, tilt_on, 0.0, error, False)
        if strict:
            raise self._unreachable("joint target", error)
        return JointTarget(pan_on, tilt_on, 0.0, error, True)

    def _unreachable(self, what: str, error: float) -> UnreachableTarget:
        plo, phi, tlo, thi = self._limits
        return UnreachableTarget(
            f"the {what} is beyond the limits (pan {math.degrees(plo):.3f}..{math.degrees(phi):.3f}°,"
            f" tilt {math.degrees(tlo):.3f}..{math.degrees(thi):.3f}°): the nearest reachable "
            f"pointing is {math.degrees(error):.4f}° away",
            pointing_error=error,
        )

    # ----------------------------------------------------------------------------------- the core

    def _pan_copy(self, pan: float, ref: float) -> float | None:
        """The copy ``pan + 2πk`` within the pan limits (± LIMIT_TOLERANCE) nearest to ``ref`` (a pan within
        the limits), or None when no copy is within them. Equidistant copies: the higher."""
        plo, phi = self._reachable[0], self._reachable[1]
        turns = floor((ref - pan) * _INV_TAU + _HALF_TURN_UP)
        copy = pan + _TAU * turns
        if copy > phi:
            copy = pan + _TAU * (turns - 1)
            if copy < plo:
                return None
        elif copy < plo:
            copy = pan + _TAU * (turns + 1)
            if copy > phi:
                return None
        return copy

    def _solve_boresight(
        self, dx: float, dy: float, dz: float, start_pan: float, start_tilt: float
    ) -> tuple[float, float, float, int]:
        """A base-frame boresight ``d`` (any non-zero length) → ``(pan, tilt, pointing_error, label)``: the
        reachable solution with the smallest move from the start pose (ties to the unflipped branch), the
        current pan at the zenith or nadir, else the nearest reachable pointing (label ``_CLAMPED``).

        The error is the true angle between ``d`` and the boresight at the returned pose: 0 for an exact
        solution, at most about 1e-9 rad for one put on a limit from within LIMIT_TOLERANCE or at the zenith
        with the pan kept (within ZENITH_TOLERANCE of vertical), never less than the truth."""
        reach_tlo, reach_thi = self._reachable[2], self._reachable[3]
        ref = self._clamp_pan(start_pan)  # pan copies are sought from the start pan clamped into the limits
        horizontal = sqrt(dx * dx + dy * dy)
        if horizontal <= ZENITH_TOLERANCE * abs(dz):
            vertical = _HALF_PI if dz > 0.0 else -_HALF_PI
            if reach_tlo <= vertical <= reach_thi:
                tilt = self._clamp_tilt(vertical)
                return ref, tilt, self._boresight_error(ref, tilt, dx, dy, dz), _VERTICAL
            return self._nearest_pointing(dx, dy, dz, start_pan, start_tilt)
        pan = atan2(dy, dx)
        tilt = atan2(dz, horizontal)
        best: tuple[float, float, int] | None = None
        best_move = 0.0
        if reach_tlo <= tilt <= reach_thi:
            copy = self._pan_copy(pan, ref)
            if copy is not None:
                best = (copy, tilt, _UNFLIPPED)
                best_move = abs(copy - start_pan) + abs(tilt - start_tilt)
        if self._flip_possible:
            flipped_tilt = _PI - tilt
            if flipped_tilt > reach_thi:
                flipped_tilt = -_PI - tilt
            if reach_tlo <= flipped_tilt <= reach_thi:
                copy = self._pan_copy(pan + _PI, ref)
                if copy is not None and (
                    best is None or abs(copy - start_pan) + abs(flipped_tilt - start_tilt) < best_move - _MOVE_TIE
                ):
                    best = (copy, flipped_tilt, _FLIPPED)
        if best is None:
            return self._nearest_pointing(dx, dy, dz, start_pan, start_tilt)
        pan, tilt, label = best
        pan_on, tilt_on = self._clamp_pan(pan), self._clamp_tilt(tilt)
        if pan_on == pan and tilt_on == tilt:
            return pan, tilt, 0.0, label
        return pan_on, tilt_on, self._boresight_error(pan_on, tilt_on, dx, dy, dz), label

    def _boresight_error(self, pan: float, tilt: float, dx: float, dy: float, dz: float) -> float:
        """The angle (radians) between the boresight at ``(pan, tilt)`` and the base-frame direction ``d``."""
        c = cos(tilt)
        return _angle_between(c * cos(pan), c * sin(pan), sin(tilt), dx, dy, dz)

    def _closest_pan(self, target: float, ref: float) -> float:
        """The pan within the limits circularly nearest to ``target``; among copies, the nearest to ``ref``."""
        copy = self._pan_copy(target, ref)
        if copy is not None:
            return self._clamp_pan(copy)
        lo, hi = self._limits[0], self._limits[1]
        to_lo = abs(math.remainder(lo - target, _TAU))
        to_hi = abs(math.remainder(hi - target, _TAU))
        if to_lo < to_hi or (to_lo == to_hi and abs(lo - ref) <= abs(hi - ref)):
            return lo
        return hi

    def _closest_tilt(self, target: float, ref: float) -> float:
        """The tilt within the limits circularly nearest to ``target``; among copies, the nearest to ``ref``."""
        lo, hi = self._limits[2], self._limits[3]
        best: float | None = None
        for turns in (-1.0, 0.0, 1.0):
            copy = target + _TAU * turns
            if self._reachable[2] <= copy <= self._reachable[3] and (best is None or abs(copy - ref) < abs(best - ref)):
                best = copy
        if best is not None:
            return self._clamp_tilt(best)
        to_lo = abs(math.remainder(lo - target, _TAU))
        to_hi = abs(math.remainder(hi - target, _TAU))
        if to_lo < to_hi or (to_lo == to_hi and abs(lo - ref) <= abs(hi - ref)):
            return lo
        return hi

    def _nearest_pointing(
        self, dx: float, dy: float, dz: float, start_pan: float, start_tilt: float
    ) -> tuple[float, float, float, int]:
        """The reachable pose whose boresight is nearest to ``d`` (base frame): ``(pan, tilt, error, _CLAMPED)``.

        ``d·B(pan, tilt)`` has no interior maximum but exact solutions, so for an unreachable ``d`` the nearest
        pointing is on the boundary of the limit rectangle, where each edge has a closed form: on a tilt edge
        the pan circularly nearest the azimuth of ``d`` (or its opposite, past vertical); on a pan edge (when pan
        spans less than a turn) the tilt maximizing ``a·cos t + b·sin t``. Equally near candidates (within
        1e-12 rad): the smallest move."""
        n = math.hypot(dx, dy, dz)
        ux, uy, uz = dx / n, dy / n, dz / n
        horizontal = math.hypot(ux, uy)
        azimuth = atan2(uy, ux) if horizontal > 0.0 else 0.0
        plo, phi, tlo, thi = self._limits
        pan_ref = self._clamp_pan(start_pan)
        tilt_ref = self._clamp_tilt(start_tilt)
        candidates: list[tuple[float, float]] = []
        for tilt_edge in (tlo, thi) if tlo != thi else (tlo,):
            c = cos(tilt_edge)
            if abs(c) * horizontal <= 1e-15:  # the boresight is vertical, or the target is: every pan is as good
                candidates.append((pan_ref, tilt_edge))
            else:
                candidates.append((self._closest_pan(azimuth if c > 0.0 else azimuth + _PI, pan_ref), tilt_edge))
        if not self._pan_full_turn:
            for pan_edge in (plo, phi) if plo != phi else (plo,):
                along = horizontal * cos(pan_edge - azimuth)  # d in the pan edge's vertical plane: (along, u_z)
                if math.hypot(along, uz) <= 1e-15:
                    candidates.append((pan_edge, tilt_ref))
                else:
                    candidates.append((pan_edge, self._closest_tilt(atan2(uz, along), tilt_ref)))
        best = (0.0, 0.0)
        best_error = math.inf
        best_move = math.inf
        for pan, tilt in candidates:
            error = self._boresight_error(pan, tilt, ux, uy, uz)
            move = abs(pan - start_pan) + abs(tilt - start_tilt)
            if error < best_error - _ANGLE_TIE or (error <= best_error + _ANGLE_TIE and move < best_move):
                best, best_error, best_move = (pan, tilt), min(error, best_error), move
        # The recorded error is that of the chosen pose (a tie may pick one a hair worse).
        pan, tilt = best
        return pan, tilt, self._boresight_error(pan, tilt, ux, uy, uz), _CLAMPED

    # ----------------------------------------------------------------------------------- look-at

    def solve_point(
        self, point: Sequence[float] | npt.ArrayLike, current: object = None, strict: bool = False
    ) -> JointTarget:
        """Joint angles that aim the optical axis through a world point (metres), camera offset included.

        The pointing error of a look-at is the angle, at the optical centre (which the offsets move with pan
        and tilt), between the boresight and the direction to the point. Solved in closed form: the ray from
        the optical centre along the boresight passes through the point (to rounding) whenever a pose within
        the limits can do it; among such poses, the nearest to ``current`` (package documentation).
        Otherwise — the point is beyond the limits, or within the lateral offset of the pan axis — the
        reachable pose with the smallest pointing error (a search with a proven bound, then refined:
        :mod:`pantilt.kinematics.look_at`), with ``clamped=True`` and that error as ``pointing_error``;
        ``strict=True`` raises UnreachableTarget. A point on the pan axis keeps the current pan (the error
        does not depend on it). A point at the optical centre raises InputError. The roll residual is 0. A
        point farther than :data:`FAR_POINT` (1e12 m) from ``position`` is aimed at along the direction from
        ``position`` (the offsets are negligible there), so every finite point is solved.
        """
        px, py, pz = vec3(point, "point")
        start_pan, start_tilt = self._current(current)
        ox, oy, oz = self._position
        rx, ry, rz = px - ox, py - oy, pz - oz
        if not max(abs(rx), abs(ry), abs(rz)) <= FAR_POINT:
            # Far away (or the difference overflowed): the offsets no longer matter, aim along the direction.
            if not max(abs(rx), abs(ry), abs(rz)) < math.inf:
                rx, ry, rz = 0.5 * px - 0.5 * ox, 0.5 * py - 0.5 * oy, 0.5 * pz - 0.5 * oz
            dx, dy, dz = self._base_from_world(*_scaled3(rx, ry, rz))
            return self._direction_target("point", dx, dy, dz, start_pan, start_tilt, strict)
        xb, yb, zb = self._base_from_world(rx, ry, rz)
        if self._no_offset:
            if math.hypot(xb, yb, zb) <= POINT_TOLERANCE:
                raise InputError(
                    f"point {(px, py, pz)!r} is at the optical centre {self._position!r}: "
                    "there is no direction to aim at"
                )
            return self._direction_target("point", xb, yb, zb, start_pan, start_tilt, strict)
        best: tuple[float, float] | None = None
        best_move = math.inf
        ref = self._clamp_pan(start_pan)
        tlo, thi = self._reachable[2], self._reachable[3]
        for pan, tilt in self._look_at_poses(xb, yb, zb, ref):
            copy = self._pan_copy(pan, ref)
            if copy is None:
                continue
            for turns in (0.0, -1.0, 1.0):
                tilt_copy = tilt + _TAU * turns
                if not tlo <= tilt_copy <= thi:
                    continue
                move = abs(copy - start_pan) + abs(tilt_copy - start_tilt)
                if move < best_move:
                    best, best_move = (copy, tilt_copy), move
        if best is not None:
            pan, tilt = self._clamp_pan(best[0]), self._clamp_tilt(best[1])
            error = 0.0
            r = math.hypot(xb, yb)
            if (pan, tilt) != best or 0.0 < r <= _ON_PAN_AXIS * max(1.0, math.hypot(xb, yb, zb)):
                # Put on a limit from a hair beyond it, or aimed at a point a hair off the pan axis as if on
                # it (the pan kept): off by a hair, and the error says how much.
                error = self._look_at_error(pan, tilt, xb, yb, zb)
            return JointTarget(pan, tilt, 0.0, error, False)
        # Imported here: the search builds on this module (and runs only for points no pose can see).
        from pantilt.kinematics.look_at import nearest_look_at

        pan, tilt, error = nearest_look_at(self, xb, yb, zb, start_pan, start_tilt)
        if strict:
            raise self._unreachable("point", error)
        return JointTarget(pan, tilt, 0.0, error, True)

    def _look_at_poses(self, xb: float, yb: float, zb: float, pan_free: float) -> list[tuple[float, float]]:
        """Every ``(pan, tilt)`` (pan any copy, tilt in [−π, π]) whose optical ray passes through the base-frame
        point ``(xb, yb, zb)`` (relative to the base origin), limits ignored; ``pan_free`` is the pan used when
        the point is on the pan axis."""
        cx, cy, cz = self._camera_offset
        sx, sy, sz = self._tilt_axis_offset
        tiny = _ON_PAN_AXIS * max(1.0, math.hypot(xb, yb, zb))
        lateral = sy + cy  # the optical axis always runs this far to the side of the pan axis (pan-turned y)
        r = math.hypot(xb, yb)
        pans: list[tuple[float, float]] = []  # (pan, x of the point from the tilt axis, pan-turned frame)
        if r <= tiny:
            if abs(lateral) > tiny:
                return []
            pans.append((pan_free, -sx))
        else:
            if r < abs(lateral):
                return []
            azimuth = atan2(yb, xb)
            asn = math.asin(max(-1.0, min(1.0, lateral / r)))
            ahead = sqrt(max(r * r - lateral * lateral, 0.0))
            # r·sin(azimuth − pan) = lateral: the ray's plane (camera y = lateral) holds the point.
            pans.append((azimuth - asn, ahead - sx))
            pans.append((azimuth - _PI + asn, -ahead - sx))
        poses: list[tuple[float, float]] = []
        up = zb - sz
        for pan, forward in pans:
            rho = math.hypot(forward, up)  # the point's distance from the tilt axis
            if rho <= tiny or rho < abs(cz):
                continue
            elevation = atan2(up, forward)
            asz = math.asin(max(-1.0, min(1.0, cz / rho)))
            along = sqrt(max(rho * rho - cz * cz, 0.0))
            # ρ·sin(elevation − tilt) = c_z puts the point on the optical axis; ahead when along − c_x > 0.
            for tilt, depth in ((elevation - asz, along), (elevation - _PI + asz, -along)):
                if depth - cx > tiny:
                    poses.append((_wrap(pan), _wrap(tilt)))
        return poses

    def _look_at_error(self, pan: float, tilt: float, xb: float, yb: float, zb: float) -> float:
        """The pointing error (radians) of a look-at at ``(pan, tilt)``: the angle, at the optical centre,
        between the boresight and the direction to the base-frame point ``(xb, yb, zb)`` (from the base
        origin). InputError when the point is at the optical centre (within POINT_TOLERANCE)."""
        cx, cy, cz = self._optical_centre_in_base(pan, tilt)
        vx, vy, vz = xb - cx, yb - cy, zb - cz
        if math.hypot(vx, vy, vz) <= POINT_TOLERANCE:
            raise InputError("the point is at the optical centre (within 1e-9 m): there is no direction to aim at")
        return self._boresight_error(pan, tilt, vx, vy, vz)

    # ----------------------------------------------------------------------------------- places on the globe

    def _require_site(self) -> Site:
        if self._site is None:
            raise InputError(
                "a place on the globe needs the rig's site: add a [site] table to the rig config (lat_deg, "
                "lon_deg, height_m, heading_deg), or give the geometry a Site"
            )
        return self._site

    def _place(self, lat: float, lon: float, h: float, altitude: Altitude) -> tuple[Site, float, float, float]:
        """The site and a place checked (:func:`~pantilt.kinematics.site.check_place`), its height made an
        ellipsoid height."""
        from pantilt.kinematics.site import check_place

        site = self._require_site()
        lat_f, lon_f, h_f = check_place(lat, lon, h)
        height = site.ellipsoid_height(h_f, altitude)
        if height != h_f:
            check_place(lat_f, lon_f, height, what=f"place ({altitude} height {h_f:g} m; above the ellipsoid)")
        return site, lat_f, lon_f, height

    def geo_to_world(self, lat: float, lon: float, h: float, *, altitude: Altitude = "ellipsoid") -> FloatArray:
        """The world point (metres) of a place: WGS84 latitude and longitude in radians, height ``h`` in metres
        in the datum ``altitude`` (``"ellipsoid"``, ``"msl"`` with the site's geoid separation, ``"relative"``:
        above the site's height). InputError for a rig without a site, or a place out of range
        (:func:`~pantilt.kinematics.site.check_place`: a latitude beyond ±π/2, a longitude beyond ±π — refused,
        not wrapped —, NaN, a height beyond −12 km … 1e8 m)."""
        site, lat_f, lon_f, height = self._place(lat, lon, h, altitude)
        return np.array(site.to_world(lat_f, lon_f, height))

    def world_to_geo(self, point: Sequence[float] | npt.ArrayLike) -> tuple[float, float, float]:
        """``(lat, lon, h)`` of a world point (metres): radians, and metres above the WGS84 ellipsoid."""
        return self._require_site().to_geodetic(vec3(point, "point"))

    def aer(self, lat: float, lon: float, h: float, *, altitude: Altitude = "ellipsoid") -> tuple[float, float, float]:
        """Azimuth, elevation and range of a place (as :meth:`geo_to_world`) from the rig (its base origin,
        ``position``): azimuth in radians clockwise from true north in [0, 2π), elevation in radians above the
        local horizontal (the plane normal to the ellipsoid there), slant range in metres. Independent of the
        heading and level, which only say how the rig is turned."""
        site, lat_f, lon_f, height = self._place(lat, lon, h, altitude)
        return site.aer(lat_f, lon_f, height, observer=self._position)

    def solve_geo(
        self,
        lat: float,
        lon: float,
        h: float,
        *,
        altitude: Altitude = "ellipsoid",
        current: object = None,
        strict: bool = False,
    ) -> JointTarget:
        """Joint angles that aim the optical axis through a place on the globe: :meth:`geo_to_world`, then
        :meth:`solve_point` (camera offset and parallax exactly as for a world point; beyond the limits — below
        the horizon past the lowest tilt — the nearest reachable pointing, ``clamped``, or UnreachableTarget with
        ``strict``). A place within 1 mm of the rig's base origin is the rig itself: InputError. Whether the
        Earth is in the way of a place below the horizon is not checked."""
        from pantilt.kinematics.site import MIN_RANGE_M

        point = self.geo_to_world(lat, lon, h, altitude=altitude)
        ox, oy, oz = self._position
        distance = math.hypot(float(point[0]) - ox, float(point[1]) - oy, float(point[2]) - oz)
        if distance < MIN_RANGE_M:
            raise InputError(
                f"the place ({math.degrees(lat):.9g}°, {math.degrees(lon):.9g}°, {h:g} m {altitude}) is the rig's "
                f"own position ({distance:.3g} m away): there is no direction to aim at"
            )
        return self.solve_point(point, current=current, strict=strict)

    # ----------------------------------------------------------------------------------- batch

    def solve_many(self, orientations: npt.ArrayLike, current: object = None) -> JointTrajectory:
        """Solve an ``(N, 4)`` array of scalar-first world orientations as a sequence, vectorised.

        Row i is solved as :meth:`solve` solves it from row i−1's result (row 0 from ``current``, default
        (0, 0)): continuity is carried along the sequence. Unreachable rows are clamped (there is no strict
        mode here; check ``.clamped``). The result equals row-by-row :meth:`solve` up to float rounding
        (1e-12 rad); near-ties are settled the same way in both, so that rounding does not pick different
        solutions. How continuity is carried without a Python loop per row: :mod:`pantilt.kinematics.batch`.
        Input: non-finite values or zero-norm rows raise InputError naming the row. Returns a
        :class:`~pantilt.kinematics.JointTrajectory` (read-only arrays).
        """
        # Imported here: the batch module builds on this one (its scalar rows are solved by this class).
        from pantilt.kinematics.batch import solve_sequence

        return solve_sequence(self, orientations, current)
