"""The image tracker: detections in, a predicted world target out, followed by the live loop through ``set_path``.

A detection's pixel is a ray seen from where the camera *was* when the frame was captured: through the pose at
the capture time (the loop's pose history, interpolated) it becomes a world direction — or, with ``range_m``, a
world point, parallax exact. An **alpha-beta filter with constant velocity** in world space smooths and predicts
it:

- a direction is a unit vector ``d`` and an angular velocity ``ω`` (rad/s, a world vector at right angles to
  ``d``): the prediction turns ``d`` about ``ω`` (no azimuth/elevation, so nothing is singular at the zenith,
  and a crossing above the rig is as smooth as one at the horizon); a measurement ``z`` corrects it by the
  rotation ``r`` from the prediction to ``z``: ``d ← rot(α r) d``, ``ω ← ω + β r / Δt``;
- a point is a position and a velocity (m, m/s), the same law, linear.

Constant velocity on the sphere is a great circle: an object on a great circle (a crossing at the horizon, any
straight line far away seen through the centre) is predicted exactly; one turning about the vertical above the
horizon moves on a small circle, which the filter trails by a bias growing with the curvature and the
prediction — 0.014° at 5° up and 20 °/s, 0.1 s ahead (tests/test_vision.py), below one servo tick.

The target asked of the loop at clock time ``t`` (:meth:`Tracker.__call__`, the ``set_path`` function) is the
estimate predicted to ``t + lead_s``: the filter's state is at the last capture time, so the prediction covers
the detection latency (capture to now) by itself, and ``lead_s`` is the loop's actuation lag (goal written to
servo there). There is **no integrator**: a stale frame is only an old measurement, it winds nothing up.

**Lost.** No detection followed for ``lost_after_s`` (or a ``{"lost": true}`` line): the prediction stops, and the
rig holds where it was at that moment; after ``hold_s`` more, ``on_lost`` takes over (None: keep holding; a
target, such as a preset's pose: go there). The next detection starts the filter afresh (no stale velocity).

**Which object.** Detections carry an optional ``id``: the tracker follows the first id it sees and ignores the
others (:attr:`Observation.followed` False) until that one is lost; then the next id seen is followed.

Times in seconds of the controller's clock, angles in radians, lengths in metres.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, TypeAlias

from pantilt.errors import InputError
from pantilt.targets import DirectionTarget, PointTarget
from pantilt.vision.detection import Detection, world_aim

if TYPE_CHECKING:
    from pantilt.config import RigConfig
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.targets import Target
    from pantilt.vision.intrinsics import Intrinsics

__all__ = [
    "DEFAULT_ALPHA",
    "Observation",
    "PoseLike",
    "Tracker",
    "TrackerState",
    "aim_target",
    "describe_observation",
    "kalata_beta",
]

Vec3: TypeAlias = tuple[float, float, float]
TrackerState = Literal["waiting", "tracking", "holding", "lost"]

#: The position gain of the alpha-beta filter (0 … 1]: how much of a measurement's innovation is taken at once.
#: 0.6 at 15 detections a second keeps a 1 px noise below 0.05° while following a 20 °/s crossing within a frame
#: (tools/benchmarks/vision.py measures it).
DEFAULT_ALPHA = 0.6
#: A capture time this far past "now" (s) is the clocks' rounding, not the future.
_FUTURE_SLACK_S = 1e-6


def kalata_beta(alpha: float) -> float:
    """The velocity gain that goes with ``alpha`` for a constant-velocity target with white acceleration noise
    (Kalata, 1984: the steady state of the Kalman filter of that model): ``β = 2 (2 − α) − 4 √(1 − α)``."""
    return 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)


class PoseLike(Protocol):
    """What the tracker needs of a pose at capture (the controller's :class:`~pantilt.controller.loop.Pose`)."""

    @property
    def pan(self) -> float: ...

    @property
    def tilt(self) -> float: ...


@dataclass(frozen=True)
class Observation:
    """What :meth:`Tracker.observe` made of a detection: its capture ``time`` (s), the ``kind`` of aim
    (``"dir"``, ``"point"``; None for a lost line), the measured world ``vector`` (a unit direction, or a point in
    metres), whether the tracker ``followed`` it (False: another object's id, or a frame older than
    ``lost_after_s``, which says nothing about where the object is now), the ``id`` followed, and the tracker's
    ``state`` after it."""

    time: float
    kind: Literal["dir", "point"] | None
    vector: Vec3 | None
    followed: bool
    id: str | int | None
    state: TrackerState


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _scale(a: Vec3, s: float) -> Vec3:
    return (a[0] * s, a[1] * s, a[2] * s)


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _unit(a: Vec3) -> Vec3:
    return _scale(a, 1.0 / math.sqrt(_dot(a, a)))


def _rotate(v: Vec3, rotvec: Vec3) -> Vec3:
    """``v`` turned by the rotation vector ``rotvec`` (axis × angle, rad): Rodrigues' formula."""
    angle = math.sqrt(_dot(rotvec, rotvec))
    if angle < 1e-15:
        return v
    k = _scale(rotvec, 1.0 / angle)
    c, s = math.cos(angle), math.sin(angle)
    return _add(_add(_scale(v, c), _scale(_cross(k, v), s)), _scale(k, _dot(k, v) * (1.0 - c)))


def _rotation_between(a: Vec3, b: Vec3) -> Vec3:
    """The rotation vector of the shortest turn from unit ``a`` to unit ``b`` (at right angles to both)."""
    axis = _cross(a, b)
    sin = math.sqrt(_dot(axis, axis))
    angle = math.atan2(sin, _dot(a, b))
    if sin < 1e-15:
        return (0.0, 0.0, 0.0)  # the same direction (an exact reversal cannot come from one frame to the next)
    return _scale(axis, angle / sin)


class Tracker:
    """Follows detections of one object (see the module). ``geometry`` and ``intrinsics``: the rig's and its
    camera's; ``pose_at(t)``: the rig's pose at clock time ``t`` (``PanTiltController.pose_at``; InputError for a
    time outside its history). ``lost_after_s``, ``hold_s``: the ``[tracking]`` times; ``on_lost``: the target
    taken after the hold (None: hold). ``lead_s``: the actuation lag predicted over (s). ``alpha``, ``beta``:
    the filter's gains (``beta`` None: :func:`kalata_beta`); ``predict`` False follows the last measurement as
    it is (no filter, no lead: what a tracker without a model of time does, for comparison)."""

    def __init__(
        self,
        geometry: PanTiltGeometry,
        intrinsics: Intrinsics,
        pose_at: Callable[[float], PoseLike],
        *,
        lost_after_s: float = 0.5,
        hold_s: float = 2.0,
        on_lost: Target | None = None,
        lead_s: float = 0.0,
        alpha: float = DEFAULT_ALPHA,
        beta: float | None = None,
        predict: bool = True,
    ) -> None:
        for name, value in (("lost_after_s", lost_after_s), ("hold_s", hold_s), ("lead_s", lead_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
        if not 0.0 < alpha <= 1.0:
            raise InputError(f"alpha must be within 0 … 1 (0 excluded), got {alpha!r}")
        self.geometry = geometry
        self.intrinsics = intrinsics
        self._pose_at = pose_at
        self.lost_after_s = float(lost_after_s)
        self.hold_s = float(hold_s)
        self.on_lost = on_lost
        self.predict = bool(predict)
        self.lead_s = float(lead_s) if predict else 0.0
        self.alpha = float(alpha) if predict else 1.0
        self.beta = (kalata_beta(self.alpha) if beta is None else float(beta)) if predict else 0.0
        if not 0.0 <= self.beta < 2.0:
            raise InputError(f"beta must be within 0 … 2, got {self.beta!r}")
        self._kind: Literal["dir", "point"] | None = None
        self._x: Vec3 = (1.0, 0.0, 0.0)  # a unit direction, or a point (m)
        self._v: Vec3 = (0.0, 0.0, 0.0)  # an angular velocity (rad/s), or a velocity (m/s)
        self._time = -math.inf  # capture time of the last detection followed
        self._lost_at: float | None = None  # when a lost line came (None: none since the last detection)
        self._id: str | int | None = None
        self.detections = 0  # detections followed
        # observe() runs in the caller's thread, __call__ in the loop's: the filter's state changes as one.
        self._lock = threading.Lock()

    @classmethod
    def of_config(
        cls,
        config: RigConfig,
        geometry: PanTiltGeometry,
        pose_at: Callable[[float], PoseLike],
        *,
        lead_s: float,
        **gains: Any,
    ) -> Tracker:
        """The tracker of a rig config on ``geometry`` (the rig's): its ``[camera]`` intrinsics and ``[tracking]``
        (``on_lost`` a preset's name: that preset's target). ``lead_s``: the loop's actuation lag (about one
        control period); ``gains``: ``alpha``, ``beta``, ``predict`` as the constructor takes them. InputError
        without ``[camera]``."""
        if config.camera is None:
            raise InputError("following pixels needs the camera's intrinsics: add a [camera] table to the config")
        tracking = config.tracking
        on_lost = None if tracking.on_lost == "hold" else config.presets[tracking.on_lost].target
        return cls(
            geometry,
            config.camera.intrinsics,
            pose_at,
            lost_after_s=tracking.lost_after_s,
            hold_s=tracking.hold_s,
            on_lost=on_lost,
            lead_s=lead_s,
            **gains,
        )

    # ------------------------------------------------------------------ the state

    def _lost_time(self) -> float:
        """When the object is (or will be) lost: the lost line's time, or ``lost_after_s`` after the last one."""
        return self._lost_at if self._lost_at is not None else self._time + self.lost_after_s

    def state(self, t: float) -> TrackerState:
        """``"waiting"`` (no detection yet), ``"tracking"``, ``"holding"`` (lost, within ``hold_s``) or ``"lost"``
        (after it: ``on_lost`` has the rig) at clock time ``t``."""
        if self._kind is None:
            return "waiting"
        lost = self._lost_time()
        if t < lost:
            return "tracking"
        return "holding" if t < lost + self.hold_s else "lost"

    @property
    def followed_id(self) -> str | int | None:
        """The id of the object followed (None: detections without ids, or none yet)."""
        return self._id

    def estimate(self, t: float) -> Vec3:
        """The filter's estimate predicted to clock time ``t`` (constant velocity from the last detection): a unit
        world direction, or a world point (m). InputError before any detection."""
        if self._kind is None:
            raise InputError("no detection yet: the tracker has nothing to predict")
        dt = t - self._time
        if self._kind == "dir":
            return _unit(_rotate(self._x, _scale(self._v, dt)))
        return _add(self._x, _scale(self._v, dt))

    def _target(self, vector: Vec3) -> Target:
        return DirectionTarget(vector) if self._kind == "dir" else PointTarget(vector)

    def __call__(self, t: float) -> Target:
        """The target the loop follows at clock time ``t`` (the ``set_path`` function): the prediction to
        ``t + lead_s`` while tracking; the prediction at the moment it was lost while holding; then ``on_lost``
        (or still that hold). InputError before any detection."""
        with self._lock:
            state = self.state(t)
            if state == "lost" and self.on_lost is not None:
                return self.on_lost
            if state == "tracking":
                return self._target(self.estimate(t + self.lead_s))
            return self._target(self.estimate(self._lost_time() + self.lead_s))

    # ------------------------------------------------------------------ detections

    def observe(self, detection: Detection, now: float) -> Observation:
        """Take one detection at clock time ``now`` (s). InputError naming the key for a capture time in the future,
        before the last detection followed, or outside the pose history — and nothing changes."""
        with self._lock:
            return self._observe(detection, now)

    def _observe(self, detection: Detection, now: float) -> Observation:
        capture = detection.capture_time(now)
        key = '"t"' if detection.t is not None else '"age_s"'
        if capture > now + _FUTURE_SLACK_S:
            raise InputError(f"{key}: the capture time {capture:.3f} s is in the future (now is {now:.3f} s)")
        lost_now = self._kind is not None and self.state(now) != "tracking"
        ident = detection.id
        if ident is not None and self._id is not None and ident != self._id and not lost_now:
            return Observation(capture, None, None, False, self._id, self.state(now))
        if self._kind is not None and not lost_now and capture < self._time:
            raise InputError(
                f"{key}: the capture time {capture:.3f} s is before the last detection's ({self._time:.3f} s): "
                "detections must come in the order of their frames"
            )
        if detection.lost:
            if self._kind is not None and not lost_now:
                self._lost_at = max(capture, self._time)
            return Observation(capture, None, None, True, self._id, self.state(now))
        if detection.seen_at is not None:
            pan, tilt = detection.seen_at
        else:
            try:
                pose = self._pose_at(capture)
            except InputError as exc:
                given = f"{detection.age_s:g} s ago, at {capture:.3f} s" if detection.t is None else f"{capture:.3f} s"
                raise InputError(f"{key}: captured {given}: {exc}") from None
            pan, tilt = pose.pan, pose.tilt
        if now - capture > self.lost_after_s:
            # A frame older than the time an object counts as lost says nothing about where it is now.
            return Observation(capture, None, None, False, self._id, self.state(now))
        kind, vector = world_aim(detection, self.intrinsics, self.geometry, pan, tilt)
        if ident is not None:
            self._id = ident
        self._update(kind, vector, capture, fresh=lost_now or self._kind != kind)
        self.detections += 1
        return Observation(capture, kind, vector, True, self._id, self.state(now))

    def _update(self, kind: Literal["dir", "point"], z: Vec3, time: float, fresh: bool) -> None:
        self._lost_at = None
        dt = time - self._time
        if fresh or self._kind is None or not dt > 0.0:
            if fresh or self._kind is None:
                self._kind, self._x, self._v = kind, z, (0.0, 0.0, 0.0)
            else:  # a second detection of the same frame: the mean of the two, no velocity information
                self._x = _unit(_add(self._x, z)) if kind == "dir" else _scale(_add(self._x, z), 0.5)
            self._time = max(time, self._time)
            return
        predicted = self.estimate(time)
        a, b = self.alpha, self.beta
        if kind == "dir":
            r = _rotation_between(predicted, z)
            x = _unit(_rotate(predicted, _scale(r, a)))
            v = _add(self._v, _scale(r, b / dt))
            v = _add(v, _scale(x, -_dot(v, x)))  # a spin about the line of sight moves nothing: kept out
        else:
            r = (z[0] - predicted[0], z[1] - predicted[1], z[2] - predicted[2])
            x = _add(predicted, _scale(r, a))
            v = _add(self._v, _scale(r, b / dt))
        self._x, self._v, self._time = x, v, time


def aim_target(
    detection: Detection, intrinsics: Intrinsics, geometry: PanTiltGeometry, pan: float, tilt: float
) -> DirectionTarget | PointTarget:
    """The target one detection asks for, seen with the rig at ``(pan, tilt)`` (radians; ``pantilt solve
    --pixel ... --seen-at``): a world direction, or with ``range_m`` the world point (parallax exact)."""
    kind, vector = world_aim(detection, intrinsics, geometry, pan, tilt)
    return DirectionTarget(vector) if kind == "dir" else PointTarget(vector)


def describe_observation(observation: Observation) -> dict[str, Any]:
    """An observation's JSON form for an answer line (degrees for a direction's azimuth/elevation are left to the
    caller; the world vector is given as it is)."""
    data: dict[str, Any] = {
        "capture_t": observation.time,
        "tracking": observation.state,
        "followed": observation.followed,
    }
    if observation.kind is not None and observation.vector is not None:
        data["seen_" + observation.kind] = list(observation.vector)
    if observation.id is not None:
        data["id"] = observation.id
    return data
