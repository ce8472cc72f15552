"""The live soak (tools/soak_live.py, ``python tools/soak.py --live``), short: the live loop and the MAVLink endpoint
under seeded wire faults, two ground stations contending for control and a vehicle's attitude at 50 Hz, on a manual
clock — 15 s of it, a few seconds of real time. Each test asserts one property of the run; then the soak's checks
are shown to be able to fail."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

pytest.importorskip("pymavlink")

TOOLS = Path(__file__).resolve().parent.parent / "tools"


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("pantilt_tools_soak_live", TOOLS / "soak_live.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


live = _load()
OPTIONS = dict(seconds=15.0, seed=3)


@pytest.fixture(scope="module")
def report() -> Any:
    result = live.run_live_soak(live.LiveSoakOptions(**OPTIONS))
    print(result.format())  # shown with -s, and on a failure
    return result


def check(report: Any, name: str) -> Any:
    found = [c for c in report.checks if c.name == name]
    assert len(found) == 1, [c.name for c in report.checks]
    return found[0]


def test_every_check_of_the_live_soak_holds(report: Any) -> None:
    assert report.crash is None
    assert [c.name for c in report.checks if not c.ok] == []
    assert report.ok


def test_no_goal_outside_the_limits_while_clients_ask_beyond_them(report: Any) -> None:
    assert report.goals_out_of_limits == 0
    assert report.goals_checked >= 2 * (report.cycles - report.cycles_failed) * 0.9  # both servos, every cycle
    assert report.stats["ignored"]["rate beyond the max speed"] > 0  # A asked beyond the max speed


def test_control_goes_to_a_then_nobody_when_a_falls_silent_then_b_then_nobody(report: Any) -> None:
    timeline = report.control_timeline
    assert [who for _, who in timeline] == ["A", "nobody", "B", "nobody"]
    a_took, a_lost, b_took, b_released = (t for t, _ in timeline)
    assert 0.05 * 15 <= a_took < 0.05 * 15 + 0.1  # at its CONFIGURE
    assert 3.0 <= report.a_lost_control_after_s <= 4.0  # mavlink.control_timeout_s after its last heartbeat
    assert 0.35 * 15 + 2.0 <= a_lost <= 0.35 * 15 + 4.0  # A fell silent at 35 % (its last heartbeat up to 1 s before)
    assert 0.55 * 15 <= b_took < 0.55 * 15 + 0.6  # B's CONFIGURE, asked every 0.5 s until it has control
    assert 0.9 * 15 <= b_released < 0.9 * 15 + 0.6


def test_b_is_ignored_and_denied_while_a_has_control(report: Any) -> None:
    sent = int(report.samples["counts"][0].split("B sent ")[1].split()[0])
    assert sent > 0 and report.stats["ignored"]["not in control"] >= sent
    assert report.b_acks["MAV_RESULT_DENIED"] >= 1 and "MAV_RESULT_ACCEPTED" not in report.b_acks


def test_the_deadman_stops_the_rates_of_the_client_that_vanished(report: Any) -> None:
    assert report.deadman_s is not None
    assert 0.5 <= report.deadman_s <= report.deadman_bound_s  # not before setpoint_timeout_s, and in time


def test_bad_messages_are_counted_not_raised(report: Any) -> None:
    ignored = report.stats["ignored"]
    assert ignored["quaternion not of unit length"] > 0 and ignored["unknown gimbal device id"] > 0
    assert report.stats["dropped"]["bad data"] > 0  # the garbage bytes
    assert "internal error" not in ignored


def test_the_wire_faults_happened_and_cost_few_cycles(report: Any) -> None:
    assert {"drop", "corrupt status", "corrupt instruction"} <= set(report.injected)
    assert report.retries["timeout"] > 0 and report.retries["corrupt"] > 0
    assert 0 < report.cycles_failed < 0.05 * report.cycles
    assert report.cycles >= 0.99 * 15 * 100  # one cycle a period (control.rate_hz 100) all along


def test_the_same_seed_is_the_same_run(report: Any) -> None:
    again = live.run_live_soak(live.LiveSoakOptions(**OPTIONS))
    first, second = report.as_dict(), again.as_dict()
    first.pop("elapsed_s")
    second.pop("elapsed_s")
    assert first == second


def test_the_goal_check_catches_a_goal_outside_the_limits() -> None:
    # The check must be able to fail: with the limits it checks against narrowed to a few ticks, the goals the
    # clients drive the rig to are outside them.
    soak = live._LiveSoak(live.LiveSoakOptions(seconds=10.0, seed=3))
    soak.tick_limits = {servo_id: (2040, 2056) for servo_id in soak.tick_limits}
    result = soak.run()
    goal_check = check(result, "no goal position outside the joint limits")
    assert not goal_check.ok and result.goals_out_of_limits > 0
    assert "goals out of limits" in result.samples and not result.ok
