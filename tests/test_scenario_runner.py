"""The scenario runner on a controller, one suite on both backends (MockBus and dxlsim:// on a manual clock): the
keyframed sections through their keyframes at their times, the arrival hook, the speed scale, a vehicle step; and
tours as rounds of moves.

The joint path is checked against scipy's CubicSpline; nothing here waits on the real clock.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from _backends import BACKENDS, make_bus
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from pantilt.config import Tour, TourStep, default_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.errors import InputError
from pantilt.quaternion import Quaternion
from pantilt.scenario import (
    Arrival,
    Runner,
    Sample,
    Section,
    parse_script,
    tour_moves,
    tour_order,
    tour_rounds,
)
from pantilt.targets import JointsTarget

TICK_DEG = 360.0 / 4096
PERIOD_S = 0.01  # sim.toml: control.rate_hz = 100
both = pytest.mark.parametrize("backend", BACKENDS)


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[PanTiltController]:
    bus = make_bus(request.param)
    controller = PanTiltController(default_config(), bus=bus, clock=bus.clock)
    controller.connect()
    yield controller
    controller.close()


on_both = pytest.mark.parametrize("rig", BACKENDS, indirect=True)


def script_of(*lines: dict[str, Any]) -> Any:
    return parse_script([(i, json.dumps(line)) for i, line in enumerate(lines, start=1)], default_config())


# --------------------------------------------------------------------------- keyframed sections


@on_both
def test_a_section_follows_the_spline_and_reaches_every_keyframe_at_its_time(rig: PanTiltController) -> None:
    keyframes = [(0.0, 0.0, 0.0), (1.0, 30.0, 10.0), (2.5, -20.0, 25.0), (3.5, -20.0, 5.0)]
    lines = [{"pan_deg": 10, "tilt_deg": 0, "hold_s": 0.1}] + [
        {"pan_deg": p, "tilt_deg": t, "t_s": 5.0 + ts} for ts, p, t in keyframes
    ]
    rows: list[Sample] = []
    summary = Runner(rig, on_sample=rows.append).run(script_of(*lines))
    assert summary.sections == 1 and summary.tracked == 351  # 3.5 s at 100 Hz, and the last keyframe
    tracked = [r for r in rows if r.phase == "track"][: summary.tracked]
    times = [k[0] for k in keyframes]
    pan = CubicSpline(times, [k[1] for k in keyframes], bc_type="clamped")
    tilt = CubicSpline(times, [k[2] for k in keyframes], bc_type="clamped")
    grid = np.arange(351) * PERIOD_S
    # the targets the rig was given: the spline at the control period (the keyframes as the script gave them)
    assert [r.target["pan_deg"] for r in tracked] == pytest.approx(list(pan(grid)), abs=1e-6)
    assert [r.target["tilt_deg"] for r in tracked] == pytest.approx(list(tilt(grid)), abs=1e-6)
    start = tracked[0].time_s
    for ts, p, t in keyframes:
        (row,) = [r for r in tracked if r.line == 2 + keyframes.index((ts, p, t)) and r.target == {"pan_deg": p,
                                                                                                "tilt_deg": t}]
        # written at its time (the exchanges of one cycle take a millisecond of the emulator's clock) ...
        assert row.time_s - start == pytest.approx(ts, abs=0.002)
        # ... as the goal (the servo's Goal Position, read back: within a tick)
        assert (row.goal_pan_deg, row.goal_tilt_deg) == pytest.approx((p, t), abs=TICK_DEG)
    # the rig follows: within a degree all along, and at the last keyframe at rest
    assert max(r.pointing_error_deg for r in tracked) < 1.0
    assert summary.max_tracking_error < 1.0
    last = rows[-1]
    assert (last.pan_deg, last.tilt_deg) == pytest.approx((-20.0, 5.0), abs=TICK_DEG) and not last.moving
    # and never faster than the limits (Present Velocity is quantised to 1.374 °/s)
    assert max(summary.max_speed.values()) <= 120.0 + 1.4


@on_both
def test_a_section_not_planned_yet_is_planned_from_where_the_rig_is(rig: PanTiltController) -> None:
    rig.move_joints(math.radians(170), 0.0, wait=True)
    (section,) = script_of({"dir": [-1, 0, 0], "t_s": 0}, {"dir": [-1, 0.1, 0], "t_s": 1})
    assert isinstance(section, Section)
    rows: list[Sample] = []
    runner = Runner(rig, on_sample=rows.append)
    runner.track(section)
    # from pan 170° the heading 180° is +180° (not -180°, a whole turn away), then 174.3°
    assert rows[-1].pan_deg == pytest.approx(math.degrees(math.atan2(0.1, -1)), abs=TICK_DEG)
    assert min(r.pan_deg for r in rows) > 169.0


@on_both
def test_a_section_the_limits_cannot_follow_is_refused_before_anything_moves(rig: PanTiltController) -> None:
    before = rig.state()
    writes = len(rig.bus.writes(item="Goal Position")) if rig.bus is not None else 0  # type: ignore[attr-defined]
    script = script_of({"pan_deg": 90, "tilt_deg": 0}, {"pan_deg": 0, "tilt_deg": 0, "t_s": 0},
                       {"pan_deg": 90, "tilt_deg": 0, "t_s": 0.5})
    with pytest.raises(InputError, match=r"lines 2-3 \(t_s 0 to 0.5\): the path needs pan at 270\.0°/s"):
        Runner(rig).run(script)
    assert rig.bus.writes(item="Goal Position")[writes:] == []  # type: ignore[union-attr,attr-defined]
    assert rig.state().pan == pytest.approx(before.pan)


# --------------------------------------------------------------------------- moves: the arrival hook, the speed


@on_both
def test_on_arrive_comes_after_each_move_has_settled_and_before_its_hold(rig: PanTiltController) -> None:
    rows: list[Sample] = []
    arrivals: list[tuple[Arrival, int]] = []
    script = script_of(
        {"pan_deg": 40, "tilt_deg": 10, "hold_s": 0.3, "label": "first"},
        {"pan_deg": 0, "tilt_deg": 0, "t_s": 0},  # the move to a section's start is not an arrival of the script
        {"pan_deg": 10, "tilt_deg": 0, "t_s": 1},
        {"preset": "left"},
    )
    summary = Runner(rig, on_sample=rows.append, on_arrive=lambda a: arrivals.append((a, len(rows)))).run(script)
    assert [(a.step.line, a.count) for a, _ in arrivals] == [(1, 1), (4, 2)]
    assert summary.arrivals == 2 and summary.moves == 3
    first, seen = arrivals[0]
    assert not first.state.moving
    assert (math.degrees(first.state.pan), math.degrees(first.state.tilt)) == pytest.approx((40, 10), abs=TICK_DEG)
    # no hold row before the call, all of line 1's hold after it
    assert all(r.phase != "hold" for r in rows[:seen])
    holds = [r for r in rows[seen:] if r.phase == "hold" and r.line == 1]
    assert len(holds) == pytest.approx(0.3 / PERIOD_S, abs=2)
    assert arrivals[1][0].step.label is None and first.step.label == "first"


@on_both
def test_an_error_from_on_arrive_stops_the_run_there(rig: PanTiltController) -> None:
    rows: list[Sample] = []

    def shoot(arrival: Arrival) -> None:
        raise RuntimeError(f"no camera at line {arrival.step.line}")

    script = script_of({"pan_deg": 20, "tilt_deg": 0, "hold_s": 1}, {"pan_deg": -20, "tilt_deg": 0})
    with pytest.raises(RuntimeError, match="no camera at line 1"):
        Runner(rig, on_sample=rows.append, on_arrive=shoot).run(script)
    assert {r.line for r in rows} == {1} and all(r.phase == "move" for r in rows)


@on_both
def test_a_long_hold_says_how_far_it_has_got(rig: PanTiltController) -> None:
    said: list[str] = []
    rows: list[Sample] = []
    Runner(rig, say=said.append, on_sample=rows.append).run(script_of({"pan_deg": 5, "tilt_deg": 0, "hold_s": 25}))
    progress = [line for line in said if "held" in line]
    assert progress == ["  line   1  held 10.0 s of 25 s", "  line   1  held 20.0 s of 25 s"]
    holds = [r for r in rows if r.phase == "hold"]
    assert len(holds) == pytest.approx(25 / PERIOD_S, abs=2) and holds[-1].time_s - holds[0].time_s > 24.9


@on_both
def test_a_move_at_half_speed_turns_at_half_the_max_speed(rig: PanTiltController) -> None:
    full = Runner(rig).run(script_of({"pan_deg": 100, "tilt_deg": 0}))
    half = Runner(rig).run(script_of({"pan_deg": 0, "tilt_deg": 0, "speed": 0.5}))
    assert full.max_speed["pan"] > 110.0
    assert 55.0 < half.max_speed["pan"] <= 60.0 + 1.4  # Present Velocity is quantised to 1.374 °/s
    assert half.duration_s > 1.6 * full.duration_s


@on_both
def test_a_move_the_servo_profile_cannot_time_is_refused_naming_its_line(rig: PanTiltController) -> None:
    # 170° at a tenth of 120°/s takes 14 s and more: within the profile's 32.7 s; at a fiftieth, 71 s: beyond it
    rows: list[Sample] = []
    script = script_of({"pan_deg": 170, "tilt_deg": 0, "speed": 0.1}, {"pan_deg": -170, "tilt_deg": 0, "speed": 0.02})
    with pytest.raises(InputError, match=r"^line 2: the move needs .* longer than the servo profile's 32\.737 s"):
        Runner(rig, on_sample=rows.append).run(script)
    assert {r.line for r in rows} == {1}
    assert rig.state().pan == pytest.approx(math.radians(170), abs=math.radians(TICK_DEG))  # nothing else moved


# --------------------------------------------------------------------------- tours


def tour(**changes: Any) -> Tour:
    steps = tuple(TourStep(JointsTarget.from_deg(p, 0.0), dwell_s=0.1 * i) for i, p in enumerate((10, 20, 30, 40)))
    return dataclasses.replace(Tour("t", steps), **changes)


def test_a_sequential_tour_visits_the_steps_as_listed_every_round() -> None:
    assert list(tour_order(tour(repeat=3))) == [[0, 1, 2, 3]] * 3


def test_a_pingpong_tour_goes_there_and_back_without_visiting_a_turn_twice() -> None:
    assert list(tour_order(tour(repeat=4, direction="pingpong"))) == [[0, 1, 2, 3], [2, 1, 0], [1, 2, 3], [2, 1, 0]]
    single = dataclasses.replace(tour(repeat=3, direction="pingpong"), steps=tour().steps[:1])
    assert list(tour_order(single)) == [[0], [0], [0]]


def test_a_random_tour_is_a_new_order_each_round_the_same_for_a_seed() -> None:
    rounds = list(tour_order(tour(repeat=200, order="random", seed=7)))
    assert rounds == list(tour_order(tour(repeat=200, order="random", seed=7)))  # reproducible
    assert rounds != list(tour_order(tour(repeat=200, order="random", seed=8)))
    assert all(sorted(r) == [0, 1, 2, 3] for r in rounds)
    assert len({tuple(r) for r in rounds}) > 12  # of the 24 orders
    flat = [i for r in rounds for i in r]
    assert all(a != b for a, b in itertools.pairwise(flat))  # never the same stop twice in a row


def test_a_forever_tour_never_ends() -> None:
    endless = tour_order(tour(repeat=None))
    assert list(itertools.islice(endless, 1000))[-1] == [0, 1, 2, 3]
    moves = list(itertools.islice(tour_moves(tour(repeat=None)), 10))
    assert [m.step.line for m in moves] == [1, 2, 3, 4, 1, 2, 3, 4, 1, 2]
    assert moves[0].step.label == "round 1" and moves[4].step.label == "round 2"


def test_a_tours_moves_carry_the_dwell_speed_and_step_number() -> None:
    steps = (TourStep(JointsTarget.from_deg(10, 0), 2.0, 0.5), TourStep(JointsTarget.from_deg(-10, 5), 0.0, 1.0))
    (first, second), (third, fourth) = tour_rounds(Tour("t", steps, repeat=2))
    assert (first.step.line, first.step.hold_s, first.step.speed, first.step.label) == (1, 2.0, 0.5, "round 1 of 2")
    assert (second.step.line, second.step.hold_s, second.step.speed, second.step.label) == (2, 0.0, 1.0, None)
    assert third.step.label == "round 2 of 2" and fourth.step.target == steps[1].target
    (only,) = tour_rounds(Tour("t", steps))
    assert only[0].step.label is None  # one round: nothing to number


@on_both
def test_a_tour_plays_on_the_runner_with_its_dwells(rig: PanTiltController) -> None:
    config = default_config()
    patrol = config.tour("patrol")
    rows: list[Sample] = []
    arrivals: list[int] = []
    said: list[str] = []
    summary = Runner(rig, on_sample=rows.append, say=said.append, on_arrive=lambda a: arrivals.append(a.step.line),
                     unit="step").play(tour_moves(patrol))
    assert arrivals == [1, 2, 3, 4, 1, 2, 3, 4]
    assert summary.moves == 8 and summary.max_arrival_error < TICK_DEG
    dwell = {i + 1: s.dwell_s for i, s in enumerate(patrol.steps)}
    for line, seconds in dwell.items():
        holds = [r for r in rows if r.phase == "hold" and r.line == line]
        assert len(holds) == pytest.approx(2 * seconds / PERIOD_S, abs=4)
    assert said[0] == "round 1 of 2" and said[1].startswith("  step   1  preset left")
    # the step at half speed (patrol's step 2, from preset left to up: pan is the longer axis) turns at most at
    # half the max speed, measured over 0.1 s of its first round's rows (two ticks of slack)
    index = next(i for i, r in enumerate(rows) if r.line == 2 and r.phase == "move")
    moving_to_up = list(itertools.takewhile(lambda r: r.line == 2 and r.phase == "move", rows[index:]))
    pans, times = np.array([r.pan_deg for r in moving_to_up]), np.array([r.time_s for r in moving_to_up])
    speeds = np.abs(pans[10:] - pans[:-10]) / (times[10:] - times[:-10])
    assert 50.0 < np.max(speeds) <= 60.0 + 2 * TICK_DEG / 0.1


def test_a_tour_config_round_trips_through_toml() -> None:
    config = default_config()
    again = parse_config(config.to_data(), source=config.source)
    assert again.tours == config.tours
    from pantilt.config import loads_config

    assert loads_config(config.dump_toml(), source=config.source).tours == config.tours


# --------------------------------------------------------------------------- a vehicle step: the base turns
# The rig rides a scripted vehicle and holds a world-frame pointing while its base turns (the earth-frame lock a
# MAVLink autopilot asks for, without MAVLink). The reference for the camera's world pointing: scipy's rotations of
# the vehicle and the joints.


@on_both
def test_the_rig_holds_its_world_pointing_while_the_vehicle_yaws(rig: PanTiltController) -> None:
    samples: list[Sample] = []
    said: list[str] = []
    vehicle = {"ypr_deg": [-60.0, 0.0, 0.0], "rates_dps": [30.0, 0.0, 0.0]}
    script = script_of(
        {"ypr_deg": [20.0, -10.0, 0.0]},
        {"ypr_deg": [20.0, -10.0, 0.0], "hold_s": 4.0, "vehicle": vehicle},
    )
    summary = Runner(rig, on_sample=samples.append, say=said.append).run(script)
    riding = [s for s in samples if s.phase == "vehicle"]
    assert len(riding) == pytest.approx(400, abs=2)  # 4 s at the control rate
    wanted = Rotation.from_euler("ZYX", [20.0, -10.0, 0.0], degrees=True).apply([1.0, 0.0, 0.0])
    t0 = riding[0].time_s
    errors = []
    for s in riding:
        if s.time_s - t0 < 1.5:
            continue  # the rig first swings from where the fixed base had it
        base = Rotation.from_euler("ZYX", [-60.0 + 30.0 * (s.time_s - t0), 0.0, 0.0], degrees=True)
        camera = base * Rotation.from_euler("ZY", [s.pan_deg, -s.tilt_deg], degrees=True)
        boresight = camera.apply([1.0, 0.0, 0.0])
        errors.append(math.degrees(math.acos(min(1.0, float(wanted @ boresight)))))
        # The trace says the same, within what the step's start is known to here: its first read comes one
        # exchange (≤ 1.5 ms, 0.05° of the vehicle's turn) after it began.
        assert s.pointing_error_deg == pytest.approx(errors[-1], abs=0.05)
    assert max(errors) < 0.25
    # The vehicle turned 120° left, so the pan turned 120° right: from 80° to −40°.
    assert riding[-1].pan_deg == pytest.approx(20.0 - (-60.0 + 120.0), abs=0.5)
    assert summary.max_tracking_error < 0.5
    assert any("held 4 s on a vehicle at (-60°, 0°, 0°) turning (30, 0, 0) °/s" in line for line in said)
    assert rig.loop.setpoint.kind == "target"  # it ends holding the joints, not following the vehicle on


def test_a_vehicle_step_is_checked_when_the_script_is_read() -> None:
    vehicle = {"ypr_deg": [0, 0, 0], "rates_dps": [0, 0, 10]}
    for line, words in (
        ({"ypr_deg": [0, 0, 0], "vehicle": vehicle}, "with a hold_s"),
        ({"ypr_deg": [0, 0, 0], "t_s": 0, "vehicle": vehicle}, "with a hold_s"),
        ({"pan_deg": 10, "tilt_deg": 0, "hold_s": 1, "vehicle": vehicle}, "pointing in the world"),
        ({"preset": "home", "hold_s": 1, "vehicle": vehicle}, "pointing in the world"),
        ({"dir": [1, 0, 0], "hold_s": 1, "vehicle": {"rates_dps": [0, 0, 1]}}, "ypr_deg"),
        ({"dir": [1, 0, 0], "hold_s": 1, "vehicle": {"ypr_deg": [0, 0]}}, "3 numbers"),
        ({"dir": [1, 0, 0], "hold_s": 1, "vehicle": {"ypr_deg": [0, 0, 0], "rates_dps": [0, 0, 1e4]}}, "±720"),
        ({"dir": [1, 0, 0], "hold_s": 1, "vehicle": {"ypr_deg": [0, 0, 0], "spin": 1}}, "ypr_deg"),
    ):
        with pytest.raises(InputError, match=words):
            script_of(line)
    (move,) = script_of({"dir": [1, 0, 0], "hold_s": 2, "vehicle": vehicle})
    assert move.step.vehicle.rates_dps == (0.0, 0.0, 10.0)
    q = move.step.vehicle.attitude(9.0)  # 9 s at 10 °/s of roll: rolled 90°
    expected = Rotation.from_euler("ZYX", [0.0, 0.0, 90.0], degrees=True).as_quat()
    assert abs(float(expected @ [q.x, q.y, q.z, q.w])) == pytest.approx(1.0, abs=1e-12)


def test_with_mount_changes_the_mount_alone() -> None:
    geometry = default_config().geometry()
    turned = Rotation.from_euler("ZYX", [30.0, 5.0, -2.0], degrees=True)
    x, y, z, w = turned.as_quat()
    moved = geometry.with_mount(Quaternion(w, x, y, z))
    assert (moved.pan_limits, moved.tilt_limits, moved.camera_offset) == (
        geometry.pan_limits,
        geometry.tilt_limits,
        geometry.camera_offset,
    )
    assert moved.site == geometry.site
    q = moved.forward(0.4, -0.2)
    expected = turned * Rotation.from_euler("ZY", [0.4, 0.2])
    assert abs(float(expected.as_quat() @ [q.x, q.y, q.z, q.w])) == pytest.approx(1.0, abs=1e-12)
