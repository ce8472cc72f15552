"""Pan/tilt kinematics: a camera orientation, direction or point decomposed into joint targets, and back.

Modules: :mod:`~pantilt.kinematics.geometry` (:class:`PanTiltGeometry`, the scalar solve of one target, the
forward kinematics, :class:`JointTarget` and the tolerances), :mod:`~pantilt.kinematics.batch` (the vectorised
``PanTiltGeometry.solve_many`` of a sequence, and its :class:`JointTrajectory`),
:mod:`~pantilt.kinematics.look_at` (the nearest pointing of a look-at with offsets that no pose can do),
:mod:`~pantilt.kinematics.site` (:class:`Site`: where the world frame sits on the globe, WGS84 places ↔ world
points through pymap3d, the height datums) and :mod:`~pantilt.kinematics.sighting` (:func:`fit_heading`: the
site's heading and level from sightings of landmarks).
Everything public is importable from here.

Conventions (radians and metres throughout):

* **Frames.** Base frame (the unit as mounted): x forward, y left, z up. Camera body frame: x = boresight,
  y = image left, z = image up; it equals the base frame at pan = tilt = 0. ``mount`` is ``q_world_base`` (how
  the base sits in the world; a ceiling mount is 180° about x): a world target becomes
  ``q_base = mount⁻¹ ⊗ q_world``.
* **Joints.** Pan turns about base +z (positive = camera to the left), tilt is elevation (positive raises the
  boresight): :meth:`PanTiltGeometry.forward` is ``mount ⊗ qz(pan) ⊗ qy(−tilt)``.
* **Decomposition** (boresight method): ``d = R(q_base)·x̂``, ``pan = atan2(d_y, d_x)``,
  ``tilt = atan2(d_z, hypot(d_x, d_y))``, whatever the camera's roll.
* **Roll residual**: what two axes cannot do — the signed angle, in (−π, π], of the twist about the camera x
  axis of ``forward(pan, tilt)⁻¹ ⊗ q`` (swing-twist decomposition, ``2·atan2(x, w)``). For a reachable target
  the swing is the identity, and on the unflipped branch the residual is the requested Euler roll
  (``Quaternion.from_euler(yaw, pitch, roll)`` → pan = yaw, tilt = −pitch, roll residual = roll); on the
  flipped branch it is that roll ± π. Directions and points ask for no roll: their residual is 0.
* **Two solutions**: ``(pan, tilt)`` and the flipped ``(pan + π, π − tilt)`` give the same boresight. Pan may
  take any multiple of 2π within its limits (multi-turn rigs); tilt lies in [−π, π], and the flipped tilt is
  ``π − tilt`` when that is within the tilt limits, else ``−π − tilt`` (so a horizontal target seen over the
  top with both ±π allowed uses +π).

**Choice (continuity).** Among all reachable solutions the one with the smallest joint move from ``current``
(default (0, 0)) is returned. The move metric is the sum ``|Δpan| + |Δtilt|`` in radians (L1; both servos
move at once, and the sum breaks ties between equally long moves of one axis). Ties go to the unflipped
branch, then to the higher pan copy (moves within 1e-9 rad, and copies within 1e-9 turn of equidistant, count
as ties, so that rounding never decides). ``current`` may lie outside the limits; the move is measured from it
as given, and pan copies are sought from it clamped into the limits. At the zenith or nadir
(``hypot(d_x, d_y) ≤ ZENITH_TOLERANCE·|d_z|``, within 1e-9 rad of vertical) pan is undefined: the current pan
(clamped into the limits) is kept, so a pass through the zenith does not spin it.

**Limits.** No result is ever outside ``pan_limits``/``tilt_limits``; a solution within ``LIMIT_TOLERANCE``
beyond a limit counts as reachable and is put on the limit. For an unreachable target the reachable boresight
nearest to it is returned (the smallest angle between boresights) with ``clamped=True`` and that angle as
``pointing_error``; ``strict=True`` raises :class:`~pantilt.errors.UnreachableTarget` instead. The nearest
pointing maximizes ``d·B(pan, tilt)`` over the limit rectangle; its only interior maxima are exact solutions,
so for an unreachable target it lies on the boundary, where each edge has a closed form: on a tilt edge the
pan circularly nearest the target's azimuth (or its opposite, past vertical), on a pan edge (only when pan
spans less than a turn) the tilt maximizing ``a·cos t + b·sin t``. Equal angles (within 1e-12 rad) go to the
smallest move.

**Pointing error.** ``pointing_error`` is always the true angle between the requested boresight and the one at
the returned pose, never less: 0 for an exact solution; for a reachable target put on a limit from within
``LIMIT_TOLERANCE`` beyond it, or kept at the zenith's pan from within ``ZENITH_TOLERANCE`` of vertical, the
small angle that costs (≤ about 1e-9 rad, ``clamped`` stays False); for a clamped target the angle to the nearest
reachable pointing. For a look-at it is measured at the optical centre (below).

**Offsets** (:meth:`PanTiltGeometry.solve_point`, :meth:`PanTiltGeometry.optical_centre`). ``position`` is
the base origin in the world, on the pan axis; ``tilt_axis_offset`` the point of the tilt axis (which runs
along the pan-turned y) from there, in the pan-turned frame; ``camera_offset`` the optical centre from that
point, in the camera frame. Optical centre: ``position + R(mount)·Rz(pan)·(tilt_axis_offset + Ry(−tilt)·
camera_offset)``. The pointing error of a look-at is the angle, at the optical centre (which moves with pan and
tilt), between the boresight and the direction to the point. The look-at is solved in closed form (the lateral
offset fixes pan through an arcsine, the vertical camera offset fixes tilt likewise), so the ray from the
optical centre along the boresight passes through the point to rounding (≪ 1e-9 m at room scale) whenever some
pose can do it — for any point farther than twice the offsets from the axes, except this: the optical axis
always passes the pan axis at the lateral offset ``L = tilt_axis_offset.y + camera_offset.y`` (camera y is the
pan-turned y), so no pose sees a point within ``|L|`` of the pan axis (e.g. straight above the rig). Such a
point, like a point beyond the limits, gets the reachable pose with the smallest pointing error, found by a
search with a proven bound and refined (:mod:`pantilt.kinematics.look_at`; equal errors within 1e-12 rad go to
the smallest move). A point on the pan axis (straight above or below the rig) keeps the current pan, as at the
zenith.
"""

from typing import TYPE_CHECKING, Any

from pantilt.kinematics.geometry import (
    FAR_POINT,
    LIMIT_TOLERANCE,
    MAX_PAN_LIMIT,
    POINT_TOLERANCE,
    ZENITH_TOLERANCE,
    JointTarget,
    PanTiltGeometry,
)
from pantilt.kinematics.site import ALTITUDES, Altitude, Site

if TYPE_CHECKING:
    from pantilt.kinematics.batch import JointTrajectory
    from pantilt.kinematics.sighting import RESIDUAL_BOUND, HeadingFit, Sighting, fit_heading

# Loaded when first asked for: the batch solver and the heading fit are big, and most commands (a solve, an aim)
# need neither; a command's start-up is the price of what it imports.
_LAZY = {
    "JointTrajectory": "pantilt.kinematics.batch",
    "RESIDUAL_BOUND": "pantilt.kinematics.sighting",
    "HeadingFit": "pantilt.kinematics.sighting",
    "Sighting": "pantilt.kinematics.sighting",
    "fit_heading": "pantilt.kinematics.sighting",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'pantilt.kinematics' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "ALTITUDES",
    "FAR_POINT",
    "LIMIT_TOLERANCE",
    "MAX_PAN_LIMIT",
    "POINT_TOLERANCE",
    "RESIDUAL_BOUND",
    "ZENITH_TOLERANCE",
    "Altitude",
    "HeadingFit",
    "JointTarget",
    "JointTrajectory",
    "PanTiltGeometry",
    "Sighting",
    "Site",
    "fit_heading",
]
