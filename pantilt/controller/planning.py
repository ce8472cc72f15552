"""Motion planning, pure: rest-to-rest trapezoids, the synchronised time-based profile, Protocol 1.0 speed
scaling, and the rate limiter that tracking and the live loop put between a target and the goal written.

Units: radians, radians per second, radians per second squared, seconds; register values (ms, Moving Speed
units) only in :class:`MovePlan`. Nothing here touches a bus.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pantilt.errors import InputError
from pantilt.protocol.constants import PROFILE_TIME_MAX_MS

__all__ = [
    "MAX_PROFILE_MS",
    "GoalLimiter",
    "MovePlan",
    "plan_moving_speeds",
    "plan_time_based",
    "trapezoid_time",
]

#: The longest time-based Profile Velocity / Profile Acceleration, in ms (the e-manual's range).
MAX_PROFILE_MS = PROFILE_TIME_MAX_MS


def trapezoid_time(distance: float, max_speed: float, max_accel: float) -> tuple[float, float]:
    """The shortest rest-to-rest move over ``distance`` radians: ``(total time, acceleration time)`` in
    seconds.

    Trapezoidal when the distance allows reaching ``max_speed`` (rad/s) under ``max_accel`` (rad/s²):
    ``T = d/v + v/a`` with acceleration time ``v/a``; triangular otherwise: ``T = 2·sqrt(d/a)``, ``T/2``.
    """
    d = abs(distance)
    if not (max_speed > 0.0 and max_accel > 0.0):
        raise InputError(f"max speed and acceleration must be > 0, got {max_speed} rad/s and {max_accel} rad/s²")
    if d == 0.0:
        return 0.0, 0.0
    if d >= max_speed * max_speed / max_accel:
        return d / max_speed + max_speed / max_accel, max_speed / max_accel
    total = 2.0 * math.sqrt(d / max_accel)
    return total, 0.5 * total


@dataclass(frozen=True, slots=True)
class MovePlan:
    """A synchronised move: both axes take ``duration_s`` seconds.

    Protocol 2.0: ``profile_ms`` is the time-based Profile Velocity (total time, ms) and ``accel_ms`` the
    Profile Acceleration (acceleration time, ms), the same for both axes. Protocol 1.0: ``speeds`` holds each
    axis' Moving Speed register value (``profile_ms``/``accel_ms`` are 0). ``distances`` in radians, per axis.
    """

    duration_s: float
    profile_ms: int
    accel_ms: int
    distances: tuple[float, ...]
    speeds: tuple[int, ...] = ()


def _accel_window(
    total: float, distances: Sequence[float], speeds: Sequence[float], accels: Sequence[float]
) -> tuple[float, float]:
    """The range of acceleration times (s) that keeps every axis within its limits for a move of ``total`` s.

    With the time-based profile an axis covering ``d`` in ``T`` with acceleration time ``ta`` peaks at
    ``d / (T − ta)`` and accelerates at ``d / (ta·(T − ta))``; ``ta ≤ T/2``.
    """
    lo, hi = 0.0, 0.5 * total
    for d, v, a in zip(distances, speeds, accels, strict=True):
        d = abs(d)
        if d == 0.0:
            continue
        hi = min(hi, total - d / v)
        disc = total * total - 4.0 * d / a
        if disc < 0.0:
            return 1.0, 0.0  # too short a time for this axis' acceleration: empty window
        lo = max(lo, 0.5 * (total - math.sqrt(disc)))
    return lo, hi


def plan_time_based(
    distances: Sequence[float],
    max_speeds: Sequence[float],
    max_accels: Sequence[float],
    *,
    duration: float | None = None,
) -> MovePlan:
    """Plan a synchronised time-based-profile move (Protocol 2.0, Drive Mode bit 2).

    ``distances`` (rad), ``max_speeds`` (rad/s) and ``max_accels`` (rad/s², ``math.inf`` for no limit) per
    axis. Both axes get the same total time and acceleration time, in whole milliseconds: the total is the
    shortest for which an acceleration time exists that keeps every axis within its speed and acceleration
    (at least the slowest axis' own shortest trapezoid); the acceleration time is the slowest axis' own where
    it fits, else the nearest that does. Raises InputError when the move would take longer than the profile's
    32.737 s.

    ``duration`` (seconds): a timed move — both axes take exactly that long (to the millisecond), with the
    acceleration time nearest a quarter of it that keeps every axis within its limits; InputError, naming the
    shortest the limits allow, when it is shorter than that.
    """
    if not (len(distances) == len(max_speeds) == len(max_accels)):
        raise InputError("distances, max_speeds and max_accels must have one entry per axis")
    for v, a in zip(max_speeds, max_accels, strict=True):
        if not (math.isfinite(v) and v > 0.0 and a > 0.0):
            raise InputError(f"max speed must be finite and > 0 and acceleration > 0, got {v} rad/s, {a} rad/s²")
    times = [trapezoid_time(d, v, a) for d, v, a in zip(distances, max_speeds, max_accels, strict=True)]
    total, accel = max(times)
    dist = tuple(float(d) for d in distances)
    if total == 0.0:
        return MovePlan(0.0, 0, 0, dist)

    # An axis that moves under a finite acceleration limit needs some acceleration time.
    least = 1 if any(d and math.isfinite(a) for d, a in zip(distances, max_accels, strict=True)) else 0

    def window(total_ms: int) -> tuple[int, int]:
        lo, hi = _accel_window(total_ms / 1000.0, distances, max_speeds, max_accels)
        # The rounding tolerance (1 µs) is far below what a 1 ms register step can express.
        lo_ms = max(least, math.ceil(lo * 1000.0 - 1e-6))
        return lo_ms, min(math.floor(hi * 1000.0 + 1e-6), total_ms // 2)

    def fits(total_ms: int) -> bool:
        lo, hi = window(total_ms)
        return lo <= hi

    too_long = InputError(
        f"the move needs {total:.1f} s or more, longer than the servo profile's {MAX_PROFILE_MS / 1000:.3f} s: "
        "raise the joint's max speed or acceleration in the rig config"
    )
    if duration is not None:
        return _timed(duration, total, dist, window)
    first = max(2, math.ceil(total * 1000.0 - 1e-6))
    if first > MAX_PROFILE_MS:
        raise too_long
    best = first
    if not fits(first):
        # The window of acceleration times only widens as the total grows: gallop, then bisect, for the
        # shortest total with a whole millisecond in it.
        low, step = first, 1
        high = min(first + step, MAX_PROFILE_MS)
        while not fits(high):
            if high == MAX_PROFILE_MS:
                raise too_long
            low, step = high, step * 2
            high = min(low + step, MAX_PROFILE_MS)
        while high - low > 1:
            middle = (low + high) // 2
            if fits(middle):
                high = middle
            else:
                low = middle
        best = high
    lo_ms, hi_ms = window(best)
    accel_ms = min(max(round(accel * 1000.0), lo_ms), hi_ms)
    return MovePlan(best / 1000.0, best, accel_ms, dist)


def _check_duration(duration: float) -> float:
    if isinstance(duration, bool) or not isinstance(duration, int | float) or not math.isfinite(duration):
        raise InputError(f"duration must be a finite number of seconds > 0, got {duration!r}")
    if not 0.0 < duration <= MAX_PROFILE_MS / 1000.0:
        raise InputError(
            f"duration must be > 0 s and at most {MAX_PROFILE_MS / 1000:.3f} s (the servo profile's longest), "
            f"got {duration:g}: leave it out for the fastest move the limits allow"
        )
    return float(duration)


def _timed(
    duration: float, shortest: float, distances: tuple[float, ...], window: Callable[[int], tuple[int, int]]
) -> MovePlan:
    """A time-based plan of exactly ``duration`` s (see :func:`plan_time_based`)."""
    duration = _check_duration(duration)
    total_ms = max(2, round(duration * 1000.0))
    lo_ms, hi_ms = window(total_ms)
    if shortest == 0.0:
        return MovePlan(total_ms / 1000.0, total_ms, total_ms // 4, distances)
    if lo_ms > hi_ms or total_ms / 1000.0 < shortest - 5e-4:
        raise InputError(
            f"a move of {duration:g} s is shorter than the speed and acceleration limits allow: the shortest is "
            f"{math.ceil(shortest * 1000.0) / 1000.0:.3f} s (raise max_speed_dps or max_accel_dps2, or take longer)"
        )
    accel_ms = min(max(total_ms // 4, lo_ms), hi_ms)
    return MovePlan(total_ms / 1000.0, total_ms, accel_ms, distances)


def plan_moving_speeds(
    distances: Sequence[float],
    max_speeds: Sequence[float],
    units: Sequence[float],
    *,
    duration: float | None = None,
) -> MovePlan:
    """Plan a synchronised Protocol 1.0 move: a Moving Speed register value per axis.

    ``distances`` (rad), ``max_speeds`` (rad/s, at the servo shaft) and ``units`` (rad/s per register unit, at
    the shaft) per axis. The time is that of the slowest axis at its max speed (or ``duration`` seconds, when at
    least that); every axis gets the speed that covers its distance in that time, rounded to a register unit, at
    least 1 (0 would mean "no speed control") and never above its max speed.
    """
    if not (len(distances) == len(max_speeds) == len(units)):
        raise InputError("distances, max_speeds and units must have one entry per axis")
    caps = []
    for v, u in zip(max_speeds, units, strict=True):
        cap = math.floor(v / u + 1e-9)
        if cap < 1:
            raise InputError(f"max speed {v} rad/s is below one Moving Speed unit ({u} rad/s)")
        caps.append(min(cap, 1023))
    total = max(abs(d) / (cap * u) for d, cap, u in zip(distances, caps, units, strict=True))
    dist = tuple(float(d) for d in distances)
    if duration is not None:
        duration = _check_duration(duration)
        if duration < total - 5e-4:
            raise InputError(
                f"a move of {duration:g} s is shorter than the speed limits allow: the shortest is {total:.3f} s "
                "(raise max_speed_dps, or take longer)"
            )
        total = duration
    if total == 0.0:
        return MovePlan(0.0, 0, 0, dist, tuple(caps))
    speeds = tuple(
        min(cap, max(1, round(abs(d) / total / u))) for d, cap, u in zip(distances, caps, units, strict=True)
    )
    return MovePlan(total, 0, 0, dist, speeds)


class GoalLimiter:
    """Limits a stream of goals for one axis to a max speed and acceleration (radians, seconds).

    The commanded goal follows the target with a velocity that changes by at most ``max_accel·dt`` per step and
    never exceeds ``max_speed``. It feeds the target's own velocity forward (so a target moving within the
    limits is followed without lag) and closes the remaining gap no faster than it can brake to a stop
    (``sqrt(2·a·gap)``) and without stepping past it (``gap / dt``). A jump in the targets thus becomes a
    limited move. The result is kept within ``limits``.
    """

    __slots__ = ("accel", "high", "low", "position", "speed", "target", "velocity")

    def __init__(self, position: float, max_speed: float, max_accel: float, limits: tuple[float, float]) -> None:
        self.position = position
        self.target = position
        self.velocity = 0.0
        self.speed = max_speed
        self.accel = max_accel
        self.low, self.high = limits

    def reset(self, position: float, velocity: float = 0.0) -> None:
        """Start again at ``position`` (rad) moving at ``velocity`` (rad/s): after a servo was rebooted (at rest),
        or when the live loop takes over from a planned move (where and how fast the rig is)."""
        self.position = position
        self.target = position
        self.velocity = min(max(velocity, -self.speed), self.speed)

    def step_rate(self, rate: float, dt: float) -> float:
        """The next goal, ``dt`` s on, moving at ``rate`` rad/s: the velocity changes by at most ``max_accel·dt``,
        never beyond ``max_speed``, and slows in time to stop at a limit instead of running into it."""
        if dt <= 0.0:
            return self.position
        speed, accel = self.speed, self.accel
        desired = min(max(rate, -speed), speed)
        # Toward a limit: no faster than a stop at max deceleration in steps of dt allows from here. Braking by
        # a·dt a step from v covers (v²/a + v·dt)/2 before rest, so v = (√(a²dt² + 8·a·room) − a·dt)/2 stops
        # exactly at the limit (the continuous √(2·a·room) would overshoot it and stop with a jolt).
        room = max(self.high - self.position if desired > 0.0 else self.position - self.low, 0.0)
        if accel < math.inf:
            step = accel * dt
            brake = 0.5 * (math.sqrt(step * step + 8.0 * accel * room) - step)
            desired = min(max(desired, -brake), brake)
        else:
            desired = min(max(desired, -room / dt), room / dt)
        position = self._advance(desired, dt)
        self.target = position
        return position

    def step(self, target: float, dt: float) -> float:
        """The next goal, ``dt`` seconds after the previous one, toward ``target``."""
        if dt <= 0.0:
            self.target = target
            return self.position
        speed = self.speed
        feed = min(max((target - self.target) / dt, -speed), speed)
        self.target = target
        gap = target - self.position - feed * dt
        close = abs(gap) / dt
        if self.accel < math.inf:  # (with no acceleration limit, inf·0 would be NaN)
            close = min(math.sqrt(2.0 * self.accel * abs(gap)), close)
        desired = min(max(feed + math.copysign(close, gap), -speed), speed)
        return self._advance(desired, dt)

    def _advance(self, desired: float, dt: float) -> float:
        """Move ``dt`` s on at the velocity nearest ``desired`` (rad/s) that a change of at most ``max_accel·dt``
        reaches, stopping at a limit rather than passing it; the new goal (rad)."""
        dv = self.accel * dt
        velocity = min(max(desired, self.velocity - dv), self.velocity + dv)
        position = self.position + velocity * dt
        if position < self.low:
            position, velocity = self.low, 0.0
        elif position > self.high:
            position, velocity = self.high, 0.0
        self.position = position
        self.velocity = velocity
        return position


