"""The runner: plays a planned script (or a tour) on any connected controller, sampling its state.

The runner does not know or care which rig it drives: it takes a connected
:class:`~pantilt.controller.PanTiltController`, times everything with the controller's clock (real, accelerated,
or a manual clock stepped as fast as the code runs), and hands every sample, every progress line and every arrival
to the caller (the CLI writes the trace, prints, and runs ``--on-arrive``). ``pantilt sim`` is ``pantilt play`` on
the emulated rig.

A move is one planned, synchronised move (``move_to``), sampled until it has arrived (the controller's
``wait()``), then its hold. A tracked section is a move to its first keyframe, then its planned joint-space path
(:mod:`pantilt.scenario.paths`) sampled at the control period and fed to ``track()`` as joint targets.

While a move runs, and while a section is tracked, the rig's state is sampled once per control period into
:class:`Sample` rows: goal and present joint angles and the pointing error (the angle between the boresight the
target asks for and the present one). Angles in the rows are degrees, time is seconds of the controller's clock
since the run began.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pantilt.errors import InputError
from pantilt.scenario.script import Move, Planned, PlannedSection, Script, Section, Step, plan
from pantilt.targets import DirectionTarget, JointsTarget, PointTarget, PresetTarget, SolvedTarget, Target

if TYPE_CHECKING:
    from pantilt.controller import MoveResult, PanTiltController, RigState
    from pantilt.kinematics import PanTiltGeometry
    from pantilt.scenario.paths import PathSample

__all__ = ["ARRIVAL_TOLERANCE_DEG", "PROGRESS_EVERY_S", "Arrival", "Runner", "Sample", "Summary"]

#: A tracked section or a hold longer than this says how far it has got, every so many seconds of the clock.
PROGRESS_EVERY_S = 10.0
#: The controller's wait() tolerance, in degrees: a move has arrived within it.
ARRIVAL_TOLERANCE_DEG = 0.5
#: On a vehicle, the pointing error counts from this long (s) after the rig first came within the tolerance.
SETTLE_S = 0.5


@dataclass(frozen=True, slots=True)
class Sample:
    """One sampled row: seconds since the run began, the script line, the phase (``move``, ``hold``,
    ``track``), the target (its JSON form), goal and present joint angles (degrees), the pointing error
    (degrees) and whether the rig moves."""

    time_s: float
    line: int
    phase: str
    target: dict[str, Any]
    goal_pan_deg: float
    goal_tilt_deg: float
    pan_deg: float
    tilt_deg: float
    pointing_error_deg: float
    moving: bool

    def as_dict(self) -> dict[str, Any]:
        """The row as plain data, in column order."""
        return {name: getattr(self, name) for name in self.__slots__}


@dataclass(frozen=True, slots=True)
class Arrival:
    """A move of the script has arrived (settled: the controller's ``wait()``): its step, the rig's state there,
    and how many moves have arrived so far (1 for the first)."""

    step: Step
    state: RigState
    count: int


@dataclass(slots=True)
class Summary:
    """What a run did (degrees, seconds of the controller's clock)."""

    moves: int = 0
    sections: int = 0
    tracked: int = 0
    clamped: int = 0
    samples: int = 0
    duration_s: float = 0.0
    max_arrival_error: float = 0.0
    arrival_error_line: int | None = None
    max_tracking_error: float = 0.0
    tracking_error_line: int | None = None
    max_speed: dict[str, float] = field(default_factory=lambda: {"pan": 0.0, "tilt": 0.0})
    longest_pan_move: float = 0.0
    long_way_round: int = 0
    forced_long_way: int = 0
    arrivals: int = 0


def _trace_form(target: Target) -> dict[str, Any]:
    """The target as the trace shows it: its JSON form; a preset's name together with its pose."""
    if isinstance(target, PresetTarget):
        return {**target.to_data(), **target.target.to_data()}
    return target.to_data()


class Runner:
    """Plays a script on a connected controller, sampling its state once per control period.

    ``on_sample(Sample)`` gets every row; ``say(text)`` every progress line; ``on_arrive(Arrival)`` is called
    after each move of the script has arrived, before its hold (an exception from it stops the run). ``unit``
    names what a step's number counts in the progress lines (``"line"`` of a script, ``"step"`` of a tour). Time
    is the controller's clock.
    """

    def __init__(
        self,
        rig: PanTiltController,
        *,
        on_sample: Callable[[Sample], None] = lambda sample: None,
        say: Callable[[str], None] = lambda text: None,
        on_arrive: Callable[[Arrival], None] | None = None,
        unit: str = "line",
    ) -> None:
        self.rig = rig
        self.config = rig.config
        self.geometry = rig.geometry
        self.clock = rig.clock
        self.period = 1.0 / float(self.config.control.rate_hz)
        self.summary = Summary()
        self._on_sample = on_sample
        self._on_arrive = on_arrive
        self.say = say
        self.unit = unit
        self.t0 = self.clock.now()
        self.last: RigState = rig.state()

    def start_pose(self) -> tuple[float, float]:
        """Where the run starts, for continuity: the last commanded goal (radians), or the present position."""
        goal = self.rig.goal
        return goal if goal is not None else (self.last.pan, self.last.tilt)

    def run(self, script: Script) -> Summary:
        """Plan the whole script from where the rig is (:func:`~pantilt.scenario.plan`: InputError before anything
        moves), then play every move and section in order; the summary of what happened."""
        return self.play(plan(script, self.config, start=self.start_pose()))

    def play(self, parts: Iterable[Planned | Section]) -> Summary:
        """Play parts as they come (an endless tour is an endless iterable): moves, planned sections, and sections
        not planned yet (planned here, from where the rig is, before they move)."""
        for part in parts:
            if isinstance(part, Move):
                first = part.step
            else:
                first = (part.section if isinstance(part, PlannedSection) else part).steps[0]
            if first.label:
                self.say(first.label)
            if isinstance(part, Move) and part.step.vehicle is not None:
                self.ride(part.step)
            elif isinstance(part, Move) and part.step.follow is not None:
                self.follow(part.step)
            elif isinstance(part, Move):
                self.move(part.step, arrive=True)
            else:
                self.track(part)
        self.summary.duration_s = self.now() - self.t0
        return self.summary

    # -- time

    def now(self) -> float:
        return float(self.clock.now())

    def pace_until(self, t: float) -> None:
        """Let the clock reach ``t`` (seconds of the controller's clock)."""
        self.clock.sleep(t - self.now())

    # -- recording

    def record(
        self, state: RigState, line: int, phase: str, target: Target, geometry: PanTiltGeometry | None = None
    ) -> float:
        """One sample of ``state`` against ``target`` (on ``geometry``, the rig's own by default: a vehicle step
        gives the base where the vehicle has it); returns the pointing error in degrees."""
        on = geometry if geometry is not None else self.geometry
        error = math.degrees(target.pointing_error(on, state.pan, state.tilt))
        speeds = self.summary.max_speed
        for axis, servo in state.servos.items():
            speed = abs(math.degrees(servo.velocity))
            if speed > speeds[axis]:
                speeds[axis] = speed
        self.summary.samples += 1
        self._on_sample(
            Sample(
                time_s=round(state.time_s - self.t0, 6),
                line=line,
                phase=phase,
                target=_trace_form(target),
                goal_pan_deg=round(math.degrees(state.goal_pan), 6),
                goal_tilt_deg=round(math.degrees(state.goal_tilt), 6),
                pan_deg=round(math.degrees(state.pan), 6),
                tilt_deg=round(math.degrees(state.tilt), 6),
                pointing_error_deg=round(error, 6),
                moving=bool(state.moving),
            )
        )
        self.last = state
        return error

    # -- moves

    def _arrived(self, state: RigState) -> bool:
        tol = math.radians(ARRIVAL_TOLERANCE_DEG)
        return not state.moving and abs(state.pan - state.goal_pan) <= tol and abs(state.tilt - state.goal_tilt) <= tol

    def settle(self, line: int, phase: str, target: Target, limit_s: float) -> RigState:
        """Sample until both axes are in position; then the controller's own wait() confirms (it resends a
        goal that did not land, and raises Timeout naming the axis)."""
        deadline = self.now() + limit_s
        slot = self.now()
        while True:
            state = self.rig.state()
            self.record(state, line, phase, target)
            if self._arrived(state) or self.now() >= deadline:
                break
            slot = max(slot + self.period, self.now())
            self.pace_until(slot)
        return self.rig.wait(timeout=limit_s)

    def move(self, step: Step, phase: str = "move", *, goal: Target | None = None, arrive: bool = False) -> float:
        """One move: command, sample to arrival, then hold. ``goal``: what to command (default: the step's target,
        which the rows are sampled against either way); ``arrive``: a move of the script, whose arrival is
        reported to ``on_arrive``. Returns the pointing error at arrival (degrees)."""
        start_pan = self.last.pan
        commanded = goal if goal is not None else step.target
        try:
            result: MoveResult = self.rig.move_to(
                commanded, strict=isinstance(commanded, PresetTarget), speed=step.speed
            )
        except InputError as exc:  # the move the limits cannot plan (a long one at a low speed): nothing moved
            raise InputError(f"{self.unit} {step.line}: {exc}") from None
        summary = self.summary
        summary.moves += 1
        self._check_pan_travel(start_pan, result.pan)
        arrived = self.settle(step.line, phase, step.target, 2.0 * result.duration_s + 1.0)
        error = math.degrees(step.target.pointing_error(self.geometry, arrived.pan, arrived.tilt))
        if result.clamped:
            summary.clamped += 1
        elif error > summary.max_arrival_error:
            summary.max_arrival_error = error
            summary.arrival_error_line = step.line
        clamp_note = ""
        if result.clamped:
            clamp_note = f", clamped ({math.degrees(result.pointing_error):.2f}° short: beyond the limits)"
        hold_note = f", hold {step.hold_s:g} s" if step.hold_s > 0.0 else ""
        self.say(
            f"  {self.unit} {step.line:>3}  {step.target.describe():<34} pan {math.degrees(arrived.pan):8.2f}°  "
            f"tilt {math.degrees(arrived.tilt):7.2f}°  in {result.duration_s:5.2f} s, error {error:.3f}°"
            f"{clamp_note}{hold_note}"
        )
        if arrive:
            summary.arrivals += 1
            if self._on_arrive is not None:
                self._on_arrive(Arrival(step, arrived, summary.arrivals))
        if step.hold_s > 0.0:
            self.hold(step)
        return error

    def hold(self, step: Step) -> None:
        """Dwell ``step.hold_s`` seconds, sampling; a long hold says how far it has got."""
        begin = self.now()
        end = begin + step.hold_s
        slot = begin
        next_progress = begin + PROGRESS_EVERY_S
        while (slot := slot + self.period) < end:
            self.pace_until(slot)
            self.record(self.rig.state(), step.line, "hold", step.target)
            if slot >= next_progress:
                self.say(f"  {self.unit} {step.line:>3}  held {next_progress - begin:.1f} s of {step.hold_s:g} s")
                next_progress += PROGRESS_EVERY_S
        self.pace_until(end)

    def _check_pan_travel(self, start: float, goal: float) -> None:
        travel = abs(goal - start)
        summary = self.summary
        summary.longest_pan_move = max(summary.longest_pan_move, math.degrees(travel))
        if travel <= math.pi + 1e-6:
            return
        # The same heading, one turn nearer: was it within the limits (then the long way was a choice)?
        nearer = goal - math.tau * round((goal - start) / math.tau)
        low, high = self.geometry.pan_limits
        if abs(nearer - start) < travel - 1e-6 and low <= nearer <= high:
            summary.long_way_round += 1
        else:
            summary.forced_long_way += 1

    # -- riding a vehicle

    def ride(self, step: Step) -> None:
        """A vehicle step: for ``hold_s`` seconds the base turns with the vehicle and the rig holds the step's
        world-frame target, solved every control cycle on the geometry the vehicle carries (the live loop's
        path, aimed :attr:`~pantilt.controller.loop.ControlLoop.lag_s` ahead); sampled once a period against
        that geometry. Its errors count as tracking errors from :data:`SETTLE_S` after the rig first came within
        the arrival tolerance. It runs no ``on_arrive`` (nothing settles on a moving base), and ends holding the
        joints where it is."""
        vehicle = step.vehicle
        assert vehicle is not None
        start = self.now()
        current = self.start_pose()

        def pointing(t: float) -> JointsTarget:
            nonlocal current
            # Where the vehicle will have the base when the servos get there: they trail the goals (lag_s).
            ahead = t + self.rig.loop.lag_s - start
            solution = step.target.solve(vehicle.geometry(self.geometry, ahead), current=current)
            current = (float(solution.pan), float(solution.tilt))
            return JointsTarget(*current)

        self.rig.set_path(pointing)
        summary = self.summary
        summary.moves += 1
        locked_at: float | None = None
        worst = 0.0
        end = start + step.hold_s
        while self.now() < end - 1e-9:
            state = self.rig.run_for(min(self.period, end - self.now())) or self.rig.state()
            carried = vehicle.geometry(self.geometry, state.time_s - start)
            error = self.record(state, step.line, "vehicle", step.target, carried)
            if locked_at is None and error <= ARRIVAL_TOLERANCE_DEG:
                locked_at = state.time_s
            if locked_at is not None and state.time_s >= locked_at + SETTLE_S:  # past the arrival's overshoot
                worst = max(worst, error)
                if error > summary.max_tracking_error:
                    summary.max_tracking_error = error
                    summary.tracking_error_line = step.line
        self.rig.set_joints(self.last.pan, self.last.tilt)  # the vehicle's script ends: hold there
        lock_note = (
            f"max pointing error {worst:.3f}° once locked"
            if locked_at is not None
            else f"never within {ARRIVAL_TOLERANCE_DEG:g}° (a vehicle turning faster than the axes?)"
        )
        self.say(
            f"  {self.unit} {step.line:>3}  {step.target.describe():<34} held {step.hold_s:g} s on "
            f"{vehicle.describe()}: {lock_note}"
        )

    # -- following what a synthetic camera sees

    def follow(self, step: Step) -> None:
        """A ``"follow"`` step: move to the object's first place (a replay: to the step's target, if it has one);
        then a synthetic camera sees the object through the rig's pose at each capture instant (the loop's pose
        history) — or the recorded detections come at their times — the frames reach the image tracker
        ``latency_s`` later, and the loop follows the tracker's prediction. The samples' pointing error is against
        where the object truly is (a replay: against the tracker's target, the following error)."""
        import dataclasses

        from pantilt.vision.synthetic import SyntheticCamera
        from pantilt.vision.tracker import Tracker

        follow, camera_config = step.follow, self.config.camera
        assert follow is not None
        if camera_config is None:
            raise InputError(f"{self.unit} {step.line}: follow needs the camera's intrinsics: add [camera]")
        rig, path = self.rig, follow.path
        if follow.go_first:
            self.move(step)  # to the object's first place, or where the replay was recorded from
        rig.loop.cycle()  # one state read: the pose history the first frame is seen from
        here = JointsTarget(self.last.pan, self.last.tilt)
        tracker = Tracker.of_config(self.config, self.geometry, rig.pose_at, lead_s=self.period)
        camera = SyntheticCamera(
            camera_config.intrinsics,
            self.geometry,
            rig.pose_at,
            fps=follow.fps,
            latency_s=follow.latency_s,
            noise_px=follow.noise_px,
            dropout=follow.dropout,
            seed=follow.seed,
        )
        start = self.now()
        # The camera's events in time order: ("frame", capture time) or ("seen", a detection to deliver).
        events: list[tuple[float, str, Any]] = []
        if path is not None:
            duration = path.duration_s
            events = [(t, "frame", None) for t in camera.frame_times(start, duration)]
        else:
            events = [
                (start + float(d.t or 0.0) + follow.latency_s, "seen", dataclasses.replace(d, t=start + (d.t or 0.0)))
                for d in follow.replay
            ]
            duration = events[-1][0] - start + tracker.lost_after_s  # the last frame, then the moment it is lost
        frames = sum(1 for e in events if e[1] == "frame") or len(events)
        delivered = 0

        def truth(t: float) -> Target:
            if path is None:
                return tracker(t) if tracker.state(t) != "waiting" else here  # replayed: the following error
            where = path.at(t - start)
            return PointTarget(where) if path.kind == "point" else DirectionTarget(where)

        def feed() -> Iterator[object]:
            nonlocal delivered
            slot, end = start, start + duration
            while slot <= end + 1e-9:
                while events and events[0][0] <= slot:  # the camera's events up to this slot, in time order
                    due, kind, payload = events.pop(0)
                    self.pace_until(due)
                    if kind == "frame":
                        seen = camera.capture(path, start, due) if path is not None else None
                        if seen is not None:
                            at = due + camera.latency_s
                            events.insert(next((i for i, e in enumerate(events) if e[0] > at), len(events)),
                                          (at, "seen", seen))
                    else:
                        tracker.observe(payload, self.now())
                        delivered += 1
                self.pace_until(slot)
                # Until the first frame arrives the rig holds where it is (the object's first place).
                yield tracker if tracker.state(self.now()) != "waiting" else (step.target if follow.go_first else here)
                slot += self.period

        summary = self.summary
        summary.sections += 1
        worst, count = 0.0, 0
        for tracked in rig.track(feed(), state_every=1):
            count += 1
            state = tracked.state if tracked.state is not None else rig.state()
            error = self.record(state, step.line, "follow", truth(state.time_s))
            worst = max(worst, error)
            if error > summary.max_tracking_error:
                summary.max_tracking_error, summary.tracking_error_line = error, step.line
        summary.tracked += count
        self.say(
            f"  {self.unit} {step.line:>3}  followed for {duration:.2f} s: {delivered} detections of {frames} "
            f"frames, max pointing error {worst:.3f}°"
        )

    # -- tracking

    def track(self, part: Section | PlannedSection) -> None:
        """A tracked section: move to its first keyframe, then follow the planned path through the keyframes at
        their times (a section not planned yet is planned first, from where the rig is)."""
        if isinstance(part, Section):
            (planned,) = plan([part], self.config, start=self.start_pose())
            assert isinstance(planned, PlannedSection)
            part = planned
        section, path = part.section, part.path
        steps = section.steps
        first = steps[0]
        keyframes = path.keyframes
        # To the first keyframe as planned (its solution, clamped or not, as the path starts from it).
        self.move(Step(first.line, first.target, None, 0.0, first.label), goal=SolvedTarget(keyframes[0]))
        summary = self.summary
        summary.sections += 1
        summary.clamped += sum(1 for k in keyframes[1:] if k.clamped)
        shown: list[Any] = [first.line, first.target, bool(keyframes[0].clamped)]
        start = self.now()

        def feed() -> Iterator[Target]:
            for sample in path.samples(self.period):
                self.pace_until(start + sample.t)
                shown[:] = self._shown(steps, keyframes, sample)
                yield JointsTarget(sample.pan, sample.tilt)

        previous_pan: float | None = None
        worst = 0.0
        count = 0
        span = path.span_s
        next_progress = PROGRESS_EVERY_S
        for step in self.rig.track(feed(), state_every=1):
            count += 1
            elapsed = self.now() - start
            if span > PROGRESS_EVERY_S and elapsed >= next_progress and elapsed < span:
                self.say(f"  lines {section.lines}  tracked {next_progress:.1f} s of {span:.1f} s")
                next_progress += PROGRESS_EVERY_S
            pan = float(step.solution.pan)
            if previous_pan is not None and abs(pan - previous_pan) > math.pi:
                summary.long_way_round += 1
            previous_pan = pan
            state = step.state if step.state is not None else self.rig.state()
            line, target, clamped = shown
            error = self.record(state, line, "track", target)
            if clamped:
                continue
            worst = max(worst, error)
            if error > summary.max_tracking_error:
                summary.max_tracking_error = error
                summary.tracking_error_line = line
        summary.tracked += count
        # The stream's end: the last target is reached with a normal move; sample it to arrival.
        last = steps[-1]
        gap = max(abs(self.last.goal_pan - self.last.pan), abs(self.last.goal_tilt - self.last.tilt))
        slowest = min(self.config.pan.max_speed_rad_s, self.config.tilt.max_speed_rad_s)
        self.settle(last.line, "track", last.target, 2.0 * gap / slowest + 1.0)
        self.say(
            f"  lines {section.lines}  tracked {count} targets over {span:.2f} s, max pointing error {worst:.3f}°"
        )

    @staticmethod
    def _shown(steps: list[Step], keyframes: Any, sample: PathSample) -> list[Any]:
        """``[line, target, clamped]`` of a path sample as the trace shows it: a keyframe as the script gave it;
        between keyframes the joint angles of the path (degrees), or on a great circle its boresight."""
        step = steps[sample.index]
        if sample.at_keyframe:
            return [step.line, step.target, bool(keyframes[sample.index].clamped)]
        if sample.boresight is not None:
            x, y, z = (round(c, 9) for c in sample.boresight)
            return [step.line, DirectionTarget((x, y, z)), False]
        pan, tilt = round(math.degrees(sample.pan), 6), round(math.degrees(sample.tilt), 6)
        return [step.line, JointsTarget.from_deg(pan, tilt), False]
