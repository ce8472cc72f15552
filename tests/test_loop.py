"""The live control loop: setpoints (targets, joints, rates), the deadman, the pose history, timed moves, and the
loop's thread — on both backends (MockBus, and the real driver over dxlsim://), on a manual clock where the caller
runs the cycles, so every figure is exact. The thread tests use a real clock but assert no timing."""

from __future__ import annotations

import itertools
import math
import threading
from typing import Any

import pytest
from _backends import BACKENDS, make_bus

from pantilt.clock import RealClock
from pantilt.config import RigConfig, default_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.controller.loop import Cycle
from pantilt.errors import InputError, PantiltError
from pantilt.targets import DirectionTarget, JointsTarget

DEG = math.pi / 180.0
both = pytest.mark.parametrize("backend", BACKENDS)


def rig_config(edits: dict[str, Any] | None = None) -> RigConfig:
    tree = default_config().to_data()
    for dotted, value in (edits or {}).items():
        section, key = dotted.split(".", 1)
        tree[section][key] = value
    return parse_config(tree, source="<test>")


def make_rig(backend: str, config: RigConfig | None = None, **bus_args: Any) -> tuple[PanTiltController, Any]:
    bus = make_bus(backend, **bus_args)
    rig = PanTiltController(config or rig_config(), bus=bus, clock=bus.clock)
    rig.connect()
    return rig, bus


def present(bus: Any, servo_id: int, rig: PanTiltController) -> float:
    joint = (rig.config.pan if servo_id == 1 else rig.config.tilt).joint()
    return joint.to_radians(bus.servo(servo_id).value("Present Position"))


def velocity(bus: Any, servo_id: int, rig: PanTiltController) -> float:
    joint = (rig.config.pan if servo_id == 1 else rig.config.tilt).joint()
    return joint.units_to_velocity(bus.servo(servo_id).value("Present Velocity"))


def goals(bus: Any, servo_id: int, rig: PanTiltController) -> list[float]:
    """The goals written, in radians, as the ticks on the wire say (one tick of quantization)."""
    joint = (rig.config.pan if servo_id == 1 else rig.config.tilt).joint()
    return [joint.to_radians(v) for v in bus.written_values(servo_id, "Goal Position")]


def run_cycles(rig: PanTiltController, seconds: float) -> list[Cycle]:
    """Run the loop's cycles here for ``seconds`` of the manual clock, one per period (as run_for does), and keep
    them: their goals in radians, before the ticks."""
    loop, clock = rig.loop, rig.clock
    end = clock.now() + seconds
    cycles = []
    loop.begin()
    while clock.now() < end - 1e-12:
        cycle = loop.cycle()
        assert cycle.error is None, cycle.error
        cycles.append(cycle)
        clock.sleep(min(cycle.time + loop.period, end) - clock.now())
    return cycles


def goal_speeds(cycles: list[Cycle], axis: int) -> list[float]:
    """(goal[k+1] − goal[k]) / (t[k+1] − t[k]) of the cycles' goals (rad/s)."""
    out = []
    for a, b in itertools.pairwise(cycles):
        assert a.goal is not None and b.goal is not None
        out.append((b.goal[axis] - a.goal[axis]) / (b.time - a.time))
    return out


# --------------------------------------------------------------------------- targets


@both
def test_a_target_is_followed_at_the_control_rate_within_the_limits(backend: str) -> None:
    rig, bus = make_rig(backend)
    bus.clear_transactions()
    rig.set_target(JointsTarget(90 * DEG, 30 * DEG))
    assert not rig.loop.running  # a manual clock: nothing runs by itself
    cycles = run_cycles(rig, 2.0)
    period = 1.0 / rig.config.control.rate_hz
    assert len(goals(bus, 1, rig)) == len(cycles) == pytest.approx(2.0 / period, abs=1)  # one goal a cycle
    speeds = goal_speeds(cycles, 0)
    assert max(abs(v) for v in speeds) <= rig.config.pan.max_speed_rad_s * (1 + 1e-9)
    accels = [(b - a) / period for a, b in itertools.pairwise(speeds)]
    assert max(abs(a) for a in accels) <= rig.config.pan.max_accel_rad_s2 * 1.01
    assert cycles[-1].goal == pytest.approx((90 * DEG, 30 * DEG), abs=1e-9)
    assert present(bus, 1, rig) == pytest.approx(90 * DEG, abs=0.2 * DEG)
    assert present(bus, 2, rig) == pytest.approx(30 * DEG, abs=0.2 * DEG)
    rig.close()


@both
def test_a_target_that_cannot_be_solved_is_refused_at_once_and_nothing_changes(backend: str) -> None:
    rig, bus = make_rig(backend)
    rig.set_target(JointsTarget(10 * DEG, 0.0))
    before = rig.loop.setpoint
    bus.clear_transactions()
    with pytest.raises(InputError, match="zero length"):
        rig.set_target(DirectionTarget((0.0, 0.0, 0.0)))
    assert rig.loop.setpoint == before and bus.writes() == []
    rig.close()


@both
def test_set_target_during_a_planned_move_takes_over_its_motion(backend: str) -> None:
    rig, bus = make_rig(backend)
    rig.move_joints(150 * DEG, 0.0)
    bus.advance(0.6)  # mid-move, near full speed
    moving = velocity(bus, 1, rig)
    assert moving > 60 * DEG
    bus.clear_transactions()
    rig.set_target(JointsTarget(170 * DEG, 0.0))
    rig.run_for(0.2)
    pan_goals = goals(bus, 1, rig)
    period = 1.0 / rig.config.control.rate_hz
    first_speed = (pan_goals[1] - pan_goals[0]) / period
    # the goal goes on from the motion under way: no stop, no jump beyond what max_accel allows
    assert abs(first_speed - moving) <= rig.config.pan.max_accel_rad_s2 * 3 * period + 5 * DEG
    rig.close()


@both
def test_a_path_is_asked_every_cycle_and_followed(backend: str) -> None:
    rig, bus = make_rig(backend)
    start = rig.clock.now()
    asked: list[float] = []

    def sweep(t: float) -> JointsTarget:  # pan at 20 °/s from 0, tilt still at 10°
        asked.append(t)
        return JointsTarget(20 * DEG * (t - start), 10 * DEG)

    rig.set_path(sweep)
    cycles = run_cycles(rig, 3.0)
    assert [c.time for c in cycles] == asked[1:]  # once when set (checked), then once a cycle at its time
    last = cycles[-1]
    assert last.goal is not None
    assert last.goal[0] == pytest.approx(20 * DEG * (last.time - start), abs=1e-9)  # caught up: on the path
    assert present(bus, 1, rig) == pytest.approx(20 * DEG * (last.time - start), abs=0.5 * DEG)
    assert present(bus, 2, rig) == pytest.approx(10 * DEG, abs=0.2 * DEG)
    speeds = goal_speeds(cycles, 0)
    assert max(abs(v) for v in speeds) <= rig.config.pan.max_speed_rad_s * (1 + 1e-9)
    rig.close()


@both
def test_a_loop_observer_sees_every_cycle_after_its_goal_is_on_the_wire_and_cannot_stop_the_loop(
    backend: str,
) -> None:
    rig, bus = make_rig(backend)
    seen: list[tuple[Cycle, int]] = []
    written = lambda: len(bus.written_values(1, "Goal Position"))  # noqa: E731
    rig.loop.add_observer(lambda cycle: seen.append((cycle, written())))

    def broken(cycle: Cycle) -> None:
        raise ZeroDivisionError("an observer's own bug")

    rig.loop.add_observer(broken)
    rig.set_joints(10 * DEG, 5 * DEG)
    wanted = rig.loop.setpoint
    before, packets = rig.loop.cycles, written()
    rig.run_for(0.5)
    assert [c.index for c, _ in seen] == list(range(before, rig.loop.cycles))  # every cycle, in order, once
    assert all(c.setpoint is wanted and c.goal is not None for c, _ in seen)
    counts = [n for _, n in seen]
    assert counts == list(range(packets + 1, packets + 1 + len(counts)))  # each after its own goal packet
    assert rig.loop.fatal is None and present(bus, 1, rig) == pytest.approx(10 * DEG, abs=0.2 * DEG)
    rig.loop.remove_observer(broken)
    with pytest.raises(InputError, match="not observing"):
        rig.loop.remove_observer(broken)
    with pytest.raises(InputError, match="callable"):
        rig.loop.add_observer("print")  # type: ignore[arg-type]
    rig.close()


@both
def test_a_bad_path_is_refused_at_once_and_one_failing_later_stops_the_loop(backend: str) -> None:
    rig, bus = make_rig(backend)
    rig.set_target(JointsTarget(10 * DEG, 0.0))
    before = rig.loop.setpoint
    with pytest.raises(TypeError, match="function of the clock time"):
        rig.set_path(JointsTarget(0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="zero length"):
        rig.set_path(lambda t: DirectionTarget((0.0, 0.0, 0.0)))
    assert rig.loop.setpoint == before
    calls = 0

    def fails_later(t: float) -> JointsTarget:
        nonlocal calls
        calls += 1
        if calls > 5:
            raise RuntimeError("the tracker lost its model")
        return JointsTarget(10 * DEG, 0.0)

    rig.set_path(fails_later)
    with pytest.raises(RuntimeError, match="lost its model"):
        rig.run_for(1.0)
    assert rig.loop.setpoint.kind == "hold"  # the rig holds
    bus.clear_transactions()
    with pytest.raises(RuntimeError, match="lost its model"):
        rig.run_for(0.1)  # every caller of the loop gets it
    assert bus.writes() == []
    rig.recover()
    rig.set_joints(0.0, 0.0)
    rig.run_for(0.2)
    assert goals(bus, 1, rig)  # running again
    rig.close()


# --------------------------------------------------------------------------- rates and the deadman


@both
def test_set_rates_turns_at_that_rate(backend: str) -> None:
    rig, bus = make_rig(backend, rig_config({"control.setpoint_timeout_s": 0.5}))
    rate = 10 * DEG
    samples = []
    for _ in range(50):  # 5 s, the rate renewed every 0.1 s (a joystick)
        rig.set_rates(rate, 0.0)
        rig.run_for(0.1)
        samples.append((rig.clock.now(), present(bus, 1, rig), velocity(bus, 1, rig)))
    t0, p0, _ = samples[10]  # after the acceleration
    t1, p1, _ = samples[-1]
    assert (p1 - p0) / (t1 - t0) == pytest.approx(rate, rel=0.02)  # the position advances at 10 °/s within 2 %
    # Present Velocity (0.229 rev/min a unit: 1.37 °/s) says so too, on average over the run
    read = [v for _, _, v in samples[10:]]
    assert sum(read) / len(read) == pytest.approx(rate, rel=0.1)
    rig.close()


@both
def test_the_deadman_stops_rates_that_are_not_renewed(backend: str) -> None:
    config = rig_config({"control.setpoint_timeout_s": 0.5})
    rig, bus = make_rig(backend, config)
    rate = 60 * DEG
    rig.set_rates(rate, -rate / 2)
    set_at = rig.clock.now()
    rig.run_for(0.4)  # within the timeout: turning
    assert velocity(bus, 1, rig) > 0.5 * rate
    decel = rate / config.pan.max_accel_rad_s2
    rig.run_for(0.1 + decel + 0.3)  # the client fell silent: timeout, then the deceleration
    assert rig.clock.now() - set_at >= 0.5 + decel
    assert velocity(bus, 1, rig) == 0.0 and velocity(bus, 2, rig) == 0.0
    stopped = goals(bus, 1, rig)[-1]
    rig.run_for(0.5)
    assert goals(bus, 1, rig)[-1] == stopped  # held there: the loop never runs on stale rates
    rig.close()


@both
def test_rates_slow_in_time_to_stop_at_a_joint_limit(backend: str) -> None:
    config = rig_config({"pan.min_deg": -100.0, "pan.max_deg": 100.0})
    rig, bus = make_rig(backend, config)
    cycles = []
    for _ in range(40):
        rig.set_rates(config.pan.max_speed_rad_s, 0.0)
        cycles += run_cycles(rig, 0.1)
    pans = [c.goal[0] for c in cycles if c.goal is not None]
    assert max(pans) <= 100 * DEG + 1e-12 and pans[-1] == pytest.approx(100 * DEG, abs=1e-9)  # stopped at it
    assert max(bus.written_values(1, "Goal Position")) <= config.pan.joint().to_ticks(100 * DEG)  # on the wire too
    speeds = goal_speeds(cycles, 0)
    accels = [(b - a) / (1.0 / config.control.rate_hz) for a, b in itertools.pairwise(speeds)]
    # Braked within the limit. The one step that lands on the limit comes from wherever the braking curve crossed
    # it between two cycles (here a ninth of a·dt more): that step is the discretization, not a looser brake.
    landing = pans.index(max(pans)) - 2  # the speed change into the step that reaches the limit
    within = [a for k, a in enumerate(accels) if k != landing]
    assert max(abs(a) for a in within) <= config.pan.max_accel_rad_s2 * 1.01
    assert abs(accels[landing]) <= config.pan.max_accel_rad_s2 * 1.2
    rig.close()


@both
@pytest.mark.parametrize(
    ("rates", "words"),
    [((1e9, 0.0), "beyond pan.max_speed_dps"), ((0.0, math.nan), "tilt_rate"), ((math.inf, 0.0), "pan_rate")],
)
def test_bad_rates_are_refused_and_nothing_changes(backend: str, rates: tuple[float, float], words: str) -> None:
    rig, bus = make_rig(backend)
    bus.clear_transactions()
    with pytest.raises(InputError, match=words):
        rig.set_rates(*rates)
    assert rig.loop.setpoint.kind == "hold" and bus.writes() == []
    rig.close()


# --------------------------------------------------------------------------- the pose history


@both
def test_pose_at_interpolates_the_history_and_refuses_times_outside_it(backend: str) -> None:
    rig, _bus = make_rig(backend)
    rig.set_rates(30 * DEG, 15 * DEG)
    for _ in range(10):
        rig.set_rates(30 * DEG, 15 * DEG)
        rig.run_for(0.1)
    poses = rig.loop.history()
    assert len(poses) > 20 and all(p.measured for p in poses)
    a, b = poses[5], poses[6]
    mid = rig.pose_at(0.5 * (a.time + b.time))
    assert not mid.measured
    assert mid.pan == pytest.approx(0.5 * (a.pan + b.pan)) and mid.tilt == pytest.approx(0.5 * (a.tilt + b.tilt))
    assert mid.orientation.is_close(rig.geometry.forward(mid.pan, mid.tilt))
    assert rig.pose_at(a.time) == a
    with pytest.raises(InputError, match="older than the pose history"):
        rig.pose_at(poses[0].time - 1.0)
    with pytest.raises(InputError, match="in the future"):
        rig.pose_at(rig.clock.now() + 1.0)
    rig.close()


@both
def test_the_pose_history_covers_a_planned_move_too(backend: str) -> None:
    # A planned move is the servos' own profile, its wait polls the state: those reads are history as well, so a
    # frame captured during the move is seen from where the rig really was (not a line across the gap).
    rig, _bus = make_rig(backend)
    start = rig.clock.now()
    rig.move_joints(60 * DEG, 0.0, wait=True)
    end = rig.clock.now()
    during = [p for p in rig.loop.history() if start < p.time < end]
    assert len(during) >= 10
    pans = [p.pan for p in during]
    assert pans == sorted(pans) and pans[0] < 30 * DEG < pans[-1]  # the move, read along the way
    for pose in during[:: max(1, len(during) // 5)]:
        assert rig.pose_at(pose.time).pan == pytest.approx(pose.pan)
    rig.close()


# --------------------------------------------------------------------------- timed moves


@both
def test_a_timed_move_arrives_on_both_axes_together_in_exactly_that_time(backend: str) -> None:
    rig, bus = make_rig(backend)
    clock = rig.clock
    start = clock.now()
    plan = rig.move_joints(40 * DEG, -20 * DEG, duration=2.0).plan
    assert plan.duration_s == 2.0
    arrived: dict[int, float] = {}
    while len(arrived) < 2 and clock.now() - start < 5.0:
        clock.advance(0.001)
        for servo_id in (1, 2):
            servo = bus.servo(servo_id)
            servo.update()
            if servo_id not in arrived and servo.value("Moving Status") & 0x01:
                arrived[servo_id] = clock.now()
    period = 1.0 / rig.config.control.rate_hz
    assert abs(arrived[1] - arrived[2]) <= period
    assert arrived[1] - start == pytest.approx(2.0, abs=period)
    rig.close()


@both
def test_a_timed_move_shorter_than_the_limits_allow_is_refused_before_anything_moves(backend: str) -> None:
    rig, bus = make_rig(backend)
    bus.clear_transactions()
    with pytest.raises(InputError, match=r"shorter than the speed and acceleration limits allow: the shortest is"):
        rig.move_joints(170 * DEG, 0.0, duration=0.5)
    assert not bus.writes()
    with pytest.raises(InputError, match="duration"):
        rig.move_joints(10 * DEG, 0.0, duration=-1.0)
    rig.close()


# --------------------------------------------------------------------------- the thread


def test_the_loop_runs_by_itself_on_a_real_clock_and_ends_with_close() -> None:
    clock = RealClock(speed=4.0)
    bus = make_bus("mock", clock=clock)
    rig = PanTiltController(rig_config(), bus=bus, clock=clock)
    rig.connect()
    try:
        rig.set_target(JointsTarget(20 * DEG, 0.0))  # the first setpoint starts the thread
        assert rig.loop.running
        seen: list[float] = []
        errors: list[BaseException] = []

        def watch() -> None:
            try:
                for _ in range(20):
                    seen.append(rig.state().pan)  # state() from another thread while the loop runs
                    rig.loop.next_cycle(rig.loop.cycles, timeout=10.0)
            except BaseException as exc:
                errors.append(exc)

        watcher = threading.Thread(target=watch)
        watcher.start()
        watcher.join(timeout=60.0)
        assert not watcher.is_alive() and errors == [] and len(seen) == 20
        state = rig.wait(timeout=10.0)  # waits on the loop's own reads
        assert state.pan == pytest.approx(20 * DEG, abs=0.3 * DEG)
        rig.set_rates(10 * DEG, 0.0)  # another setpoint: the same thread takes it
        assert rig.loop.running
        rig.stop()  # ends the motion; the loop holds (and keeps reading)
        assert rig.loop.setpoint.kind == "hold" and rig.loop.running
        rig.loop.close()  # ends the thread; a new setpoint starts it again (a second start is well defined)
        assert not rig.loop.running
        rig.set_target(JointsTarget(0.0, 0.0))
        assert rig.loop.running
    finally:
        rig.close()
    assert not rig.loop.running  # close() ends the loop
    with pytest.raises(PantiltError, match="not connected"):
        rig.set_target(JointsTarget(0.0, 0.0))


def test_a_loop_on_a_manual_clock_does_not_start_by_itself() -> None:
    rig, _ = make_rig("mock")
    rig.set_rates(5 * DEG, 0.0)
    assert not rig.loop.running
    with pytest.raises(PantiltError, match="manual clock"):
        rig.loop.start()
    rig.close()


@both
def test_wait_after_set_target_runs_the_cycles_on_a_manual_clock_until_arrival(backend: str) -> None:
    rig, _bus = make_rig(backend)
    rig.set_target(JointsTarget(45 * DEG, -10 * DEG))
    state = rig.wait(timeout=5.0)  # nobody runs the loop but this call: it does
    assert (state.pan, state.tilt) == pytest.approx((45 * DEG, -10 * DEG), abs=0.5 * DEG)
    assert rig.loop.arrived
    rig.close()


def test_a_slow_stream_is_followed_at_the_control_rate_not_one_step_per_line() -> None:
    # issue 11: `(echo '{"pan_deg":90,"tilt_deg":0}'; sleep 2; echo ...) | pantilt track` moved 0.06° a line.
    import json
    import subprocess
    import sys
    import time

    track = subprocess.Popen(
        [sys.executable, "-m", "pantilt", "track", "--json"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert track.stdin is not None and track.stdout is not None
    try:
        track.stdin.write('{"pan_deg": 90, "tilt_deg": 0}\n')
        track.stdin.flush()
        first = json.loads(track.stdout.readline())
        time.sleep(2.0)  # a 2-second gap in the stream (90° at 120 °/s takes 0.75 s, plus the ramps)
        track.stdin.write('{"pan_deg": 90, "tilt_deg": 10}\n')
        track.stdin.flush()
        second = json.loads(track.stdout.readline())
        _, err = track.communicate(timeout=30)
    finally:
        if track.poll() is None:
            track.kill()
            track.communicate()
    assert track.returncode == 0, err
    assert first["pan_deg"] < 5.0  # the first line's state: the move has just begun
    assert second["pan_deg"] == pytest.approx(90.0, abs=1.0)  # followed meanwhile, at the control rate
