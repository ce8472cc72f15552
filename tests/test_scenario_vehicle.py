"""A script's vehicle step (``pantilt sim`` and ``play``): the rig rides a scripted vehicle and holds a world-frame
pointing while the base turns — the earth-frame lock a MAVLink autopilot asks for, without MAVLink. On a manual
clock on both backends; the reference for the camera's world pointing is scipy's rotations of the vehicle and the
joints."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import pytest
from _backends import BACKENDS, make_bus
from scipy.spatial.transform import Rotation

from pantilt.config import default_config
from pantilt.controller import PanTiltController
from pantilt.errors import InputError
from pantilt.scenario import Runner, Sample, parse_script


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[PanTiltController]:
    bus = make_bus(request.param)
    controller = PanTiltController(default_config(), bus=bus, clock=bus.clock)
    controller.connect()
    yield controller
    controller.close()


def script_of(*lines: dict[str, Any]) -> Any:
    return parse_script([(i, json.dumps(line)) for i, line in enumerate(lines, start=1)], default_config())


@pytest.mark.parametrize("rig", BACKENDS, indirect=True)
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
    from pantilt.quaternion import Quaternion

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
