"""Tracking: following a stream of targets, as a thin client of the live loop.

Each target of the stream becomes the loop's setpoint, and one :class:`~pantilt.controller.results.TrackStep`
comes back per target: the cycle that took it (the goal it wrote, the state it read). At most one target is taken per
control period, so a file of targets piped in is played at the control rate, not swallowed at once; and between two
targets the loop keeps following the last one at the control rate, so a slow stream (a target every half second)
moves smoothly instead of crawling one step per target. Who runs the cycles:

- the loop's own thread, when it runs (someone set a target or a rate from elsewhere): the stream feeds it;
- otherwise, on a clock that runs by itself, this generator's thread: a target is written the moment it is taken
  from the caller's iterator (within the pacing). While the caller's iterator keeps this thread waiting (a pipe, a
  socket) for longer than a period, a follower thread runs the cycles on the last target, until it comes back;
- on a :class:`~pantilt.clock.ManualClock`, this thread, one cycle per target: nothing runs by itself.

The public entry point is :meth:`pantilt.controller.PanTiltController.track`.
"""

from __future__ import annotations

import threading
from collections.abc import Generator, Iterator
from typing import TYPE_CHECKING

from pantilt.clock import ManualClock
from pantilt.controller.loop import Cycle, Setpoint
from pantilt.controller.results import TrackStep
from pantilt.targets import as_target

if TYPE_CHECKING:
    from pantilt.controller.facade import PanTiltController
    from pantilt.kinematics import JointTarget

__all__ = ["track"]

_Steps = Generator[tuple[object, "Cycle"], None, None]


class _Follower:
    """Follows the last target at the control rate while the caller's thread waits inside the caller's iterator
    (a pipe, a socket, a slow generator). It only watches until then — a look every period (at least every
    :data:`_LOOK_S`) at whether the caller has been inside ``next()`` for a whole period — so a stream that comes
    fast costs it nothing but those looks: no handoff between threads per target, no added latency."""

    def __init__(self, rig: PanTiltController) -> None:
        self._rig = rig
        self._stop = threading.Event()
        self.waiting_since: float | None = None  # clock time the caller entered next(); None: it is not there
        self._thread = threading.Thread(target=self._run, name="pantilt-track-follow", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        rig, loop = self._rig, self._rig._loop
        clock = rig.clock
        while not self._stop.is_set():
            since = self.waiting_since
            period = loop.period
            if since is None:
                self._stop.wait(max(period, _LOOK_S))
                continue
            written = loop.last_goal
            due = max(since, written[0] if written is not None else since) + period
            now = clock.now()
            if now < due:
                self._stop.wait(min(due - now, _LOOK_S))
                continue
            if self.waiting_since is not since:
                continue  # the caller came back meanwhile: the cycle is its own
            loop.cycle()  # takes the bus; a caller coming back now waits for it (one cycle at most)
            if loop.fatal is not None:
                return  # the rig holds (see ControlLoop._failed); the caller raises it when it comes back

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


_LOOK_S = 0.002  # how often the follower looks at a caller that is not waiting (s): a slow stream's gap is
# seen within a period plus this


def track(
    rig: PanTiltController, targets: Iterator[object], period: float, state_every: int, finish: bool
) -> Iterator[TrackStep]:
    """The generator behind :meth:`PanTiltController.track` (arguments already validated)."""
    rig._ensure_ready()
    loop = rig._loop
    clock = rig.clock
    # Never faster than the wire carries the goals: a backlog in the port's buffers would only add latency.
    saved = (loop.period, loop.read_every)
    loop.period, loop.read_every = max(period, rig._goal_packet_time()), state_every
    loop.begin()
    solution: JointTarget | None = None
    goal: tuple[float, float] | None = None
    steps = _threaded(rig, targets) if loop.running else (
        _stepped(rig, targets) if isinstance(clock, ManualClock) else _driven(rig, targets)
    )
    try:
        for index, (given, cycle) in enumerate(steps):
            assert cycle.solution is not None and cycle.goal is not None
            solution, goal = cycle.solution, cycle.goal
            yield TrackStep(index, given, solution, goal, cycle.time, cycle.state)
    finally:
        steps.close()
        loop.period, loop.read_every = saved
    if finish and solution is not None and goal is not None and not loop.running:
        # Nobody runs the loop after the stream: a goal the limits held back is finished with a planned move.
        pan_axis, tilt_axis = rig._axes
        if (pan_axis.joint.to_ticks(goal[0]), tilt_axis.joint.to_ticks(goal[1])) != (
            pan_axis.joint.to_ticks(float(solution.pan)),
            tilt_axis.joint.to_ticks(float(solution.tilt)),
        ):
            rig._command_move(float(solution.pan), float(solution.tilt))


def _pace(rig: PanTiltController) -> None:
    """Sleep until a period after the last goal (none: no wait). The pacing goes on from a goal a moment ago too:
    a stream restarted after an error keeps its rate."""
    written = rig._loop.last_goal
    if written is not None:
        rig.clock.sleep(written[0] + rig._loop.period - rig.clock.now())


def _setpoint(rig: PanTiltController, given: object, start: bool = False) -> Setpoint:
    """The loop's setpoint for ``given`` (a callable: a path, as :meth:`PanTiltController.set_path` takes, such as
    an image tracker's prediction); ``start``: the loop's thread runs the cycles (else this generator)."""
    if callable(given) and not isinstance(given, type):
        setpoint = Setpoint("path", rig.clock.now(), path=given)
    else:
        setpoint = Setpoint("target", rig.clock.now(), as_target(given, use="track"))
    rig._loop.set(setpoint, start=start)
    return setpoint


def _stepped(rig: PanTiltController, targets: Iterator[object]) -> _Steps:
    """A manual clock: one cycle here per target, each in its slot."""
    loop = rig._loop
    while True:
        _pace(rig)  # the slot first: a target is written the moment it is taken
        try:
            given = next(targets)
        except StopIteration:
            return
        _setpoint(rig, given)
        yield given, loop.next_cycle(loop.cycles)


def _threaded(rig: PanTiltController, targets: Iterator[object]) -> _Steps:
    """The loop's thread runs the cycles: each target waits for the first cycle that took it."""
    loop = rig._loop
    after = loop.cycles
    for given in targets:
        setpoint = _setpoint(rig, given, start=True)
        cycle = loop.next_cycle(after)
        while cycle.setpoint is not setpoint:  # a cycle the thread began before the setpoint came
            cycle = loop.next_cycle(cycle.index + 1)
        after = cycle.index + 1
        yield given, cycle


def _driven(rig: PanTiltController, targets: Iterator[object]) -> _Steps:
    """A real-time clock and no loop thread: the cycles run here, a target's the moment it comes (within the
    one-cycle-a-period pacing); the follower runs the cycles while this thread waits for the next target."""
    loop, clock = rig._loop, rig.clock
    follower: _Follower | None = None
    try:
        while True:
            # At most one cycle a period, paced before the target is taken (a target is written the moment it
            # is taken): the last goal, this thread's or the follower's, sets the slot.
            _pace(rig)
            if follower is not None:
                follower.waiting_since = clock.now()
            try:
                given = next(targets)
            except StopIteration:
                return
            finally:
                if follower is not None:
                    follower.waiting_since = None
            if loop.fatal is not None:
                raise loop.fatal.with_traceback(None)  # the follower's cycle stopped the loop
            _pace(rig)  # the follower may have run a cycle while this thread waited for the target
            _setpoint(rig, given)
            cycle = loop.next_cycle(loop.cycles)
            if follower is None:
                follower = _Follower(rig)  # a target to follow from now on
            yield given, cycle
    finally:
        if follower is not None:
            follower.close()
