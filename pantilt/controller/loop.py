"""The live control loop: it holds the latest setpoint and moves the rig toward it, cycle after cycle.

A **setpoint** is what the rig should do now: follow a target (any kind of :mod:`pantilt.targets`, solved with
continuity, and again when the geometry moves under it: a new mount), follow a path (a function of time asked for
the target every cycle: a predicted object, a keyframed move, a vehicle-compensated pointing), turn at a pair of
angular rates (rad/s), or hold (a planned move or a stop has the servos; the loop writes no goal). Setpoints arrive
from any thread and take effect at the next cycle.

One **cycle**: the goal for this instant (the target's solution, or the rates integrated), limited to each axis'
max speed and acceleration by a :class:`~pantilt.controller.planning.GoalLimiter`, goes out in one Sync Write (with
the short tracking profile, so successive goals blend); then one read of the state, with the health checks, goes
into a short **history** of poses on the controller's clock, from which :meth:`ControlLoop.pose_at` interpolates the
orientation at a past instant (a camera frame's capture time, say).

A **deadman** guards the rates: a rate setpoint older than ``control.setpoint_timeout_s`` decays to zero within the
acceleration limit, so a client that vanished does not leave the rig turning. Position setpoints are held.

**Who runs it.** On a clock that runs by itself (real time, an accelerated emulator) a background thread runs the
cycles at ``control.rate_hz`` (never faster than the wire carries a cycle), starting on the first setpoint; on a
:class:`~pantilt.clock.ManualClock` nothing runs by itself, so the caller runs the cycles (:meth:`run_for`,
``track()``), and every test is exact. Either way there is one owner of the bus at a time: a cycle holds the bus
lock from its goal to its state read, and so does any other exchange of the controller.

Angles in radians, rates in rad/s, times in seconds of the controller's clock.
"""

from __future__ import annotations

import bisect
import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from pantilt.clock import ManualClock
from pantilt.controller.planning import GoalLimiter
from pantilt.errors import (
    CommunicationError,
    HardwareAlert,
    InputError,
    PantiltError,
    PortError,
)
from pantilt.targets import as_target

if TYPE_CHECKING:
    from pantilt.controller.facade import PanTiltController
    from pantilt.controller.results import RigState
    from pantilt.kinematics import JointTarget
    from pantilt.quaternion import Quaternion
    from pantilt.targets import Target

__all__ = ["ControlLoop", "Cycle", "Pose", "Setpoint", "TargetPath"]

log = logging.getLogger("pantilt.controller")

#: A gap longer than this many periods without a cycle (a manual clock stepped on, the loop idle) restarts the
#: goal's motion from where the last goal was, at rest: the servos have arrived there meanwhile.
GAP_PERIODS = 2.5
#: Poses kept in the history, in seconds of the clock.
HISTORY_S = 5.0
#: Goals slower than this apart get the profile horizon of one goal a second.
MAX_INTERVAL_S = 1.0


#: A target that moves: called every cycle with the cycle's clock time (s), it returns the target for that instant
#: (anything :func:`~pantilt.targets.as_target` takes).
TargetPath = Callable[[float], object]


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What the loop does now: ``kind`` ``"target"`` (follow ``target``), ``"path"`` (follow ``path(t)``, asked
    anew every cycle), ``"rates"`` (turn at ``rates``, rad/s) or ``"hold"`` (write nothing: the servos keep their
    goal); ``time``: when it was set (clock seconds)."""

    kind: Literal["target", "path", "rates", "hold"]
    time: float
    target: Target | None = None
    rates: tuple[float, float] = (0.0, 0.0)
    path: TargetPath | None = None


@dataclass(frozen=True, slots=True)
class Pose:
    """The rig at one instant: joint angles (rad), joint velocities (rad/s), the camera orientation (world frame,
    unit quaternion) and the clock time (s). ``measured``: read at that instant (False: interpolated)."""

    time: float
    pan: float
    tilt: float
    pan_velocity: float
    tilt_velocity: float
    orientation: Quaternion
    measured: bool = True


@dataclass(frozen=True, slots=True)
class Cycle:
    """One cycle: its number, clock time, the setpoint it followed, the target's solution (target setpoints), the
    goal written (rad; None when holding), the state read (None on a cycle without a read) and, for a cycle that
    failed, its error."""

    index: int
    time: float
    setpoint: Setpoint
    solution: JointTarget | None
    goal: tuple[float, float] | None
    state: RigState | None
    error: BaseException | None = None


class ControlLoop:
    """The live loop of one controller (see the module). Built by the controller; use it through
    :meth:`PanTiltController.set_target`, :meth:`~PanTiltController.set_rates`, :meth:`~PanTiltController.run_for`,
    ``track()`` and :meth:`~PanTiltController.pose_at`."""

    def __init__(self, rig: PanTiltController) -> None:
        self._rig = rig
        pan, tilt = rig._axes
        self._limiters = (
            GoalLimiter(0.0, pan.max_speed, pan.max_accel, pan.limits),
            GoalLimiter(0.0, tilt.max_speed, tilt.max_accel, tilt.limits),
        )
        self._setpoint = Setpoint("hold", 0.0)
        self._lock = threading.Lock()  # guards the setpoint and the results below (not the bus)
        self._changed = threading.Condition(self._lock)
        self._cycles = 0
        self._last: Cycle | None = None
        self._last_time: float | None = None  # clock time of the last goal written
        self._solution: JointTarget | None = None
        self._solved_for: tuple[int, int] | None = None  # (id of the target, id of the geometry) of _solution
        self._history: deque[Pose] = deque()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._fatal: BaseException | None = None
        self.period = 1.0 / float(rig.config.control.rate_hz)
        self._interval = self.period  # the smoothed time between goals (s)
        self.read_every = 1
        self._pending_takeover = False  # the next cycle takes over from a hold
        # The next cycle asks whether the loop was idle (a gap): set when a caller starts running the cycles
        # (track(), run_for()); within one such run the caller paces the cycles, slow or not.
        self._check_gap = True
        self._held_target: object = None  # the target _solution is for (its id is the cache key: keep it alive)
        self._latest: RigState | None = None
        self._observers: tuple[Callable[[Cycle], None], ...] = ()

    # ------------------------------------------------------------------ observers

    def add_observer(self, observer: Callable[[Cycle], None]) -> None:
        """Call ``observer(cycle)`` after every cycle, in the thread that ran it (the loop's own, or the caller of
        ``run_for``/``track()``), once its goal packet is on the wire: for logging, telemetry, measuring. Keep it
        short (it delays the next cycle). An exception from it is logged and does not stop the loop."""
        if not callable(observer):
            raise InputError(f"an observer is a callable taking one Cycle, not {observer!r}")
        self._observers = (*self._observers, observer)

    def remove_observer(self, observer: Callable[[Cycle], None]) -> None:
        """Stop calling ``observer``; InputError when it is not observing."""
        if observer not in self._observers:
            raise InputError(f"{observer!r} is not observing this loop")
        self._observers = tuple(o for o in self._observers if o is not observer)

    # ------------------------------------------------------------------ setpoints (any thread)

    @property
    def setpoint(self) -> Setpoint:
        """The setpoint the next cycle follows."""
        return self._setpoint

    def set(self, setpoint: Setpoint, start: bool = True) -> None:
        """Take ``setpoint`` from the next cycle on; start the thread on a clock that runs by itself (unless
        ``start`` is False: the caller runs the cycles itself, as ``track()`` does)."""
        with self._lock:
            was = self._setpoint.kind
            self._setpoint = setpoint
            if was == "hold" and setpoint.kind != "hold":
                self._pending_takeover = True
        if start and setpoint.kind != "hold":
            self._ensure_running()

    def begin(self) -> None:
        """A caller starts running the cycles (or waiting on them): the next cycle checks for a gap since the
        last goal (longer than :data:`GAP_PERIODS` periods: the servos have stopped there, so the goal's motion
        restarts from rest)."""
        self._check_gap = True

    def hold(self) -> None:
        """Write no more goals: a planned move or a stop has the servos now."""
        with self._lock:
            self._setpoint = Setpoint("hold", self._rig.clock.now())

    @property
    def fatal(self) -> BaseException | None:
        """What stopped the loop (a hardware alert, a lost port, an unexpected error), until cleared; else None."""
        return self._fatal

    def clear_fault(self) -> None:
        """The controller recovered from what stopped the loop: it may run again."""
        self._fatal = None

    # ------------------------------------------------------------------ who runs the cycles

    @property
    def running(self) -> bool:
        """True while the background thread runs the cycles."""
        return self._thread is not None and self._thread.is_alive()

    def _runs_by_itself(self) -> bool:
        return not isinstance(self._rig.clock, ManualClock)

    def _ensure_running(self) -> None:
        if self.running or not self._runs_by_itself():
            return
        self.start()

    def start(self) -> None:
        """Run the cycles in a background thread (no-op when it runs; PantiltError on a manual clock, which only
        its owner steps, or after a fatal error)."""
        if self.running:
            return
        if not self._runs_by_itself():
            raise PantiltError("a loop on a manual clock runs only when its owner steps it: use run_for()")
        if self._fatal is not None:
            raise self._fatal.with_traceback(None)
        self._stop.clear()
        thread = threading.Thread(target=self._run, name="pantilt-loop", daemon=True)
        self._thread = thread
        thread.start()

    def close(self) -> None:
        """End the background thread (after its cycle completes); the loop can be started again."""
        thread = self._thread
        if thread is None:
            return
        self._stop.set()
        with self._changed:
            self._changed.notify_all()
        if thread is not threading.current_thread():
            thread.join()
        self._thread = None

    def _run(self) -> None:
        clock = self._rig.clock
        next_slot = clock.now()
        while not self._stop.is_set():
            now = clock.now()
            if now < next_slot:
                clock.sleep(min(next_slot - now, 0.05))  # short naps: a stop is seen within 50 ms
                continue
            next_slot = max(next_slot + self.period, now)  # no burst of cycles to catch up
            self.cycle()
            if self._fatal is not None:
                return  # the rig holds; every caller gets the error (see _failed)

    # ------------------------------------------------------------------ one cycle

    def cycle(self) -> Cycle:
        """Run one cycle now, in this thread, holding the bus (see the module). A cycle that fails returns with
        its ``error`` (and raises it to the caller when run inline: :meth:`run_for`, ``track()``)."""
        rig = self._rig
        bus = rig._require_bus()
        with bus.lock:
            with self._lock:
                setpoint = self._setpoint
                takeover, self._pending_takeover = self._pending_takeover, False
            now = rig.clock.now()
            try:
                solution, goal = self._goal(setpoint, now, takeover)
                state = self._read(now) if self.read_every and self._cycles % self.read_every == 0 else None
                error = None
            except BaseException as exc:
                solution, goal, state, error = None, None, None, exc
                self._failed(exc, now)
        cycle = Cycle(self._cycles, now, setpoint, solution, goal, state, error)
        with self._changed:
            self._cycles += 1
            self._last = cycle
            self._changed.notify_all()
        for observer in self._observers:
            try:
                observer(cycle)
            except Exception:  # an observer's bug is not the rig's: the loop goes on
                log.exception("a loop observer failed on cycle %d", cycle.index)
        return cycle

    def _goal(
        self, setpoint: Setpoint, now: float, takeover: bool
    ) -> tuple[JointTarget | None, tuple[float, float] | None]:
        rig = self._rig
        if setpoint.kind == "hold":
            rig._family.keep_watchdog(rig._require_bus(), now - rig._require_bus().last_io)
            self._last_time = None
            return None, None
        pan_limiter, tilt_limiter = self._limiters
        bus = rig._require_bus()
        family = rig._family
        last = self._last_time
        dt = self.period if last is None else now - last
        gap = self._check_gap and dt > GAP_PERIODS * max(self.period, self._interval)
        self._check_gap = False
        if takeover or last is None or gap:
            self._take_over(takeover)
            dt = self._interval = self.period
        else:
            # The time between goals, smoothed: the servos' profile spans about two of them, so that successive
            # goals blend (a slow caller of the cycles gets a longer horizon, and the servos never stop between).
            self._interval += 0.25 * (min(dt, MAX_INTERVAL_S) - self._interval)
        family.keep_watchdog(bus, now - bus.last_io)
        update = family.tracking_update(bus, self._interval)
        # A goal never runs further ahead than the servos cover within their profile horizon.
        dt = family.track_step(dt, update)
        solution: JointTarget | None = None
        if setpoint.kind in ("target", "path"):
            solution = self._solve(self._target_of(setpoint, now))
            pan = pan_limiter.step(float(solution.pan), dt)
            tilt = tilt_limiter.step(float(solution.tilt), dt)
        else:
            pan_rate, tilt_rate = setpoint.rates
            if now - setpoint.time > rig.config.control.setpoint_timeout_s:
                pan_rate = tilt_rate = 0.0  # the deadman: a client that stopped talking stops the rig
            pan = pan_limiter.step_rate(pan_rate, dt)
            tilt = tilt_limiter.step_rate(tilt_rate, dt)
        rig._write_loop_goal((pan, tilt), update)
        self._last_time = now
        return solution, (pan, tilt)

    def _take_over(self, from_hold: bool) -> None:
        """The goal's motion starts from where the rig is: after a hold during a planned move or a brake, its
        present position and velocity (read now); else at rest at the last goal (the servos have arrived)."""
        rig = self._rig
        pan_limiter, tilt_limiter = self._limiters
        if from_hold and rig.clock.now() < rig._moving_until:
            # A planned move or a brake is under way: start from where it has the rig now, and how fast.
            state = rig._checked_state(rig._family.track_items, True)
            pan_limiter.reset(state.pan, state.servos["pan"].velocity)
            tilt_limiter.reset(state.tilt, state.servos["tilt"].velocity)
        else:
            pan, tilt = rig._current()
            pan_limiter.reset(pan)
            tilt_limiter.reset(tilt)
        self._solved_for = None
        rig._family.tracking_profile = None

    @staticmethod
    def _target_of(setpoint: Setpoint, now: float) -> Target:
        if setpoint.kind == "target":
            assert setpoint.target is not None
            return setpoint.target
        assert setpoint.path is not None
        # A path's error (an exception in the client's function, a target as_target refuses) is the cycle's: it
        # stops the loop, the rig holds, and every caller gets it (see _failed).
        return as_target(setpoint.path(now), use="path")

    def _solve(self, target: Target) -> JointTarget:
        """The target's solution, with continuity from the last goal; solved again only when the target or the
        geometry changed (a static target costs nothing per cycle, an unreachable look-at no millisecond)."""
        rig = self._rig
        key = (id(target), id(rig.geometry))
        if self._solution is not None and self._solved_for == key:
            return self._solution
        current = (self._limiters[0].position, self._limiters[1].position)
        solution = rig._solve(target, current)
        self._solution, self._solved_for = solution, key
        self._held_target = target
        return solution

    def _read(self, now: float) -> RigState:
        rig = self._rig
        recoveries = sum(a.recoveries for a in rig._axes)
        state = rig._checked_state(rig._family.track_items, True)
        if sum(a.recoveries for a in rig._axes) != recoveries:
            # a servo was rebooted and set up again (reboot_on_alert): carry on from where the rig is
            rig._family.tracking_profile = None
            self._limiters[0].reset(state.pan)
            self._limiters[1].reset(state.tilt)
        self._remember(state)
        return state

    def _failed(self, exc: BaseException, now: float) -> None:
        """A cycle failed. A lost servo or a corrupt packet is the cycle's (its waiters get it; the next cycle tries
        again, so the rig follows again as soon as the servo answers); a hardware alert, a lost port or anything
        unexpected stops the loop: the rig holds, and the error is what every caller gets until it is cleared."""
        if isinstance(exc, CommunicationError):
            return
        if isinstance(exc, HardwareAlert | PortError) or not isinstance(exc, PantiltError):
            self._fatal = exc
            with self._lock:
                self._setpoint = Setpoint("hold", now)

    @property
    def arrived(self) -> bool:
        """Whether the goal has reached the setpoint: a target's solution, at rest (a hold: nothing to reach; rates:
        never, until the deadman or a limit stops them)."""
        setpoint = self._setpoint
        if setpoint.kind == "hold":
            return True
        solution = self._solution
        limiters = self._limiters
        if setpoint.kind == "rates" or solution is None:
            return all(limiter.velocity == 0.0 for limiter in limiters)
        return all(
            limiter.velocity == 0.0 and abs(limiter.position - float(goal)) <= 1e-9
            for limiter, goal in zip(limiters, (solution.pan, solution.tilt), strict=True)
        )

    @property
    def lag_s(self) -> float:
        """About how far (seconds) the servos trail the goals the loop writes: the tracking profile's horizon, two
        intervals between goals. A path that follows a moving frame (a vehicle's attitude) aims that far ahead."""
        return 2.0 * self._interval

    @property
    def last_goal(self) -> tuple[float, tuple[float, float]] | None:
        """When the last goal went out (clock seconds) and what it was (pan, tilt in rad); None while holding
        (a planned move or a stop has the servos) or before any. A cycle whose state read failed after its goal
        went out counts: the goal is on the wire."""
        if self._last_time is None:
            return None
        goal = self._rig.goal
        return None if goal is None else (self._last_time, goal)

    # ------------------------------------------------------------------ waiting for cycles

    @property
    def cycles(self) -> int:
        """How many cycles have run."""
        return self._cycles

    def next_cycle(self, after: int, timeout: float | None = None) -> Cycle:
        """The first cycle numbered ``after`` or later: waited for when the thread runs (``timeout`` real
        seconds, None: as long as it takes), run here otherwise. Raises the cycle's error."""
        found: Cycle | None = None
        if self.running:
            with self._changed:
                while self._cycles <= after and self.running and self._fatal is None:
                    if not self._changed.wait(timeout):
                        raise PantiltError(f"no control cycle within {timeout:g} s: the loop is stuck")
                last = self._last
                if last is not None and last.index >= after:
                    found = last
            if found is None and self._fatal is not None:
                raise self._fatal.with_traceback(None)
        cycle = found if found is not None else self.cycle()
        if cycle.error is not None:
            raise cycle.error.with_traceback(None)
        return cycle

    def run_for(self, seconds: float) -> RigState | None:
        """Let ``seconds`` of the clock pass with the loop running: the thread runs meanwhile, or (a manual
        clock) the cycles run here, one per period. Returns the last state read."""
        clock = self._rig.clock
        end = clock.now() + seconds
        if self._fatal is not None:
            raise self._fatal.with_traceback(None)  # the loop stopped on it: the rig holds until recover()
        self.begin()
        if self.running:
            while (left := end - clock.now()) > 0.0:
                if self._fatal is not None:
                    raise self._fatal.with_traceback(None)
                clock.sleep(min(left, 0.05))
            return self.latest_state()
        state = None
        while clock.now() < end - 1e-12:
            cycle = self.cycle()
            if cycle.error is not None:
                raise cycle.error.with_traceback(None)
            state = cycle.state or state
            # The next cycle one period after this one began (its exchanges took some of the period).
            clock.sleep(min(cycle.time + self.period, end) - clock.now())
        return state if state is not None else self.latest_state()

    # ------------------------------------------------------------------ the history

    def remember(self, state: RigState) -> None:
        """Keep a state read outside the loop's cycles (``state()``, a planned move's wait) in the pose history
        too, so that :meth:`pose_at` covers planned moves as well as the loop's own motion."""
        self._remember(state)

    def _remember(self, state: RigState) -> None:
        pose = Pose(
            state.time_s,
            state.pan,
            state.tilt,
            state.servos["pan"].velocity,
            state.servos["tilt"].velocity,
            state.orientation,
        )
        with self._lock:
            self._latest = state
            history = self._history
            if history and pose.time <= history[-1].time:
                return  # the clock did not move (a manual clock between two reads): one pose per instant
            history.append(pose)
            while history and pose.time - history[0].time > HISTORY_S:
                history.popleft()

    def latest_state(self) -> RigState | None:
        """The last state a cycle read (None before any)."""
        return self._latest

    def history(self) -> list[Pose]:
        """The poses of the last :data:`HISTORY_S` seconds, oldest first (a copy)."""
        with self._lock:
            return list(self._history)

    def pose_at(self, t: float) -> Pose:
        """The rig at clock time ``t`` (s), interpolated between the poses read around it (linearly in the joint
        angles, so the orientation is the forward kinematics of the interpolated joints). InputError for a time
        before the history or after its last pose (beyond one period: the future is not known)."""
        with self._lock:
            poses = list(self._history)
        if not poses:
            raise InputError("no pose history yet: the loop has read no state")
        if not math.isfinite(t):
            raise InputError(f"the time must be a finite number of seconds, got {t!r}")
        first, last = poses[0], poses[-1]
        if t < first.time:
            raise InputError(
                f"{t:.3f} s is older than the pose history ({first.time:.3f} .. {last.time:.3f} s, the last "
                f"{HISTORY_S:g} s of the clock)"
            )
        if t > last.time + self.period:
            raise InputError(f"{t:.3f} s is in the future: the last pose is at {last.time:.3f} s")
        if t >= last.time:
            return last
        times = [p.time for p in poses]
        i = bisect.bisect_right(times, t)
        a, b = poses[i - 1], poses[i]
        if t == a.time:
            return a
        u = (t - a.time) / (b.time - a.time)
        pan = a.pan + u * (b.pan - a.pan)
        tilt = a.tilt + u * (b.tilt - a.tilt)
        return Pose(
            t,
            pan,
            tilt,
            a.pan_velocity + u * (b.pan_velocity - a.pan_velocity),
            a.tilt_velocity + u * (b.tilt_velocity - a.tilt_velocity),
            self._rig.geometry.forward(pan, tilt),
            measured=False,
        )
