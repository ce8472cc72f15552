"""MAVSDK 4.1.0 (Python; its C++ core over ctypes), a MAVLink client nobody here wrote, against the gimbal endpoint
over UDP on 127.0.0.1: discover the gimbal, take control, set angles once and streamed, set rates, point at a
location, read the attitude, release control. MAVSDK runs on the real clock, so the rig does too (MockBus on the
monotonic clock, the loop and the endpoint in their threads): outcomes are asserted with generous deadlines, never
durations."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

pytest.importorskip("pymavlink")
mavsdk = pytest.importorskip(
    "mavsdk",
    reason="MAVSDK 4.1.0 is not installed: the test extra installs it where it has a wheel (Linux x86_64, aarch64)",
)

from _backends import make_bus  # noqa: E402
from mavsdk.plugins.gimbal import ControlMode, Gimbal, GimbalMode, SendMode  # noqa: E402

from pantilt.clock import MonotonicClock  # noqa: E402
from pantilt.config import default_config  # noqa: E402
from pantilt.controller import PanTiltController  # noqa: E402
from pantilt.mavlink import GimbalEndpoint  # noqa: E402

DEADLINE_S = 15.0
DEG = math.pi / 180.0


def eventually(what: str, check: Callable[[], Any], deadline: float = DEADLINE_S) -> Any:
    """``check()``'s first truthy value, asked every 20 ms until ``deadline`` real seconds have passed."""
    end = time.monotonic() + deadline
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"not within {deadline:g} s: {what}")
        time.sleep(0.02)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def setup() -> Iterator[tuple[Any, PanTiltController, GimbalEndpoint]]:
    port = free_udp_port()
    bus = make_bus("mock", clock=MonotonicClock())
    rig = PanTiltController(default_config(), bus=bus, clock=bus.clock)
    rig.connect()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{port}").start()
    try:
        yield sdk, rig, endpoint
    finally:
        endpoint.stop()
        rig.close()
        sdk.destroy()


def pose(rig: PanTiltController) -> tuple[float, float]:
    state = rig.loop.latest_state()
    assert state is not None
    return math.degrees(state.pan), math.degrees(state.tilt)


def near(rig: PanTiltController, pan: float, tilt: float, tol: float = 0.2) -> bool:
    here = pose(rig)
    return abs(here[0] - pan) <= tol and abs(here[1] - tilt) <= tol


def test_mavsdk_drives_the_gimbal(setup: tuple[Any, PanTiltController, GimbalEndpoint]) -> None:
    sdk, rig, endpoint = setup
    system = eventually("MAVSDK sees the system", lambda: (sdk.get_systems() or [None])[0])
    gimbal = Gimbal(system)
    listed = eventually("MAVSDK lists the gimbal", lambda: gimbal.gimbal_list().gimbals)
    item = listed[0]
    assert (item.gimbal_manager_component_id, item.gimbal_device_id) == (154, 1)
    assert item.vendor_name == "pantilt"
    gid = item.gimbal_id

    gimbal.take_control(gid, ControlMode.PRIMARY)

    def in_control() -> Any:
        status = gimbal.get_control_status(gid)  # MAVSDK's view, from GIMBAL_MANAGER_STATUS
        return status if status.control_mode == ControlMode.PRIMARY else None

    status = eventually("MAVSDK in primary control", in_control)
    assert endpoint.control[0] == (status.sysid_primary_control, status.compid_primary_control)

    # Once: MAVLink yaw right +30° is pan −30°; pitch −20° is tilt −20°.
    gimbal.set_angles(gid, 0.0, -20.0, 30.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)
    eventually("the rig at pan −30°, tilt −20°", lambda: near(rig, -30.0, -20.0))

    def attitude_there() -> bool:
        forward = gimbal.get_attitude(gid).euler_angle_forward
        return abs(forward.pitch_deg + 20.0) <= 0.5 and abs(forward.yaw_deg - 30.0) <= 0.5

    eventually("MAVSDK's get_attitude says pitch −20°, yaw 30°", attitude_there)

    # Streamed: GIMBAL_MANAGER_SET_ATTITUDE.
    for yaw in range(-10, 11):
        gimbal.set_angles(gid, 0.0, 10.0, float(yaw), GimbalMode.YAW_FOLLOW, SendMode.STREAM)
        time.sleep(0.02)
    eventually("the rig follows the stream to pan −10°, tilt 10°", lambda: near(rig, -10.0, 10.0))
    assert endpoint.stats.applied["GIMBAL_MANAGER_SET_ATTITUDE"] >= 15  # UDP on loopback: nothing lost, but no race

    # Rates by command: yaw right 20°/s turns pan at −20°/s; they last (the endpoint renews them) until changed.
    gimbal.set_angular_rates(gid, 0.0, 0.0, 20.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)

    def turning() -> bool:
        poses = rig.loop.history()
        recent = [p for p in poses if p.time >= poses[-1].time - 0.5]
        if len(recent) < 2 or recent[-1].time - recent[0].time < 0.45:
            return False
        rate = (recent[-1].pan - recent[0].pan) / (recent[-1].time - recent[0].time)
        return abs(rate + 20.0 * DEG) <= 0.05 * 20.0 * DEG

    eventually("pan turning at −20°/s", turning)
    gimbal.set_angular_rates(gid, 0.0, 0.0, 0.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)
    eventually("the rig at rest", lambda: not rig.loop.latest_state().moving)  # type: ignore[union-attr]

    # A region of interest: COMMAND_INT 195, altitude relative to home (the site).
    site = rig.config.site
    assert site is not None
    lat, lon, up = site.lat_deg + 0.01, site.lon_deg + 0.01, 100.0
    gimbal.set_roi_location(gid, lat, lon, up)
    pymap3d = pytest.importorskip("pymap3d")
    h0 = site.altitude_msl_m + site.geoid_separation_m
    azimuth, elevation, _ = pymap3d.geodetic2aer(lat, lon, h0 + up, site.lat_deg, site.lon_deg, h0)
    eventually("the rig looks at the ROI", lambda: near(rig, -azimuth, elevation, 0.2))

    gimbal.release_control(gid)
    eventually("control released", lambda: gimbal.get_control_status(gid).control_mode == ControlMode.NONE)
    assert endpoint.control == (None, None)
    # Nothing MAVSDK sent was refused for control or failed (it may ask for messages a gimbal does not provide).
    assert [r for r in endpoint.stats.ignored if "control" in r or "failed" in r or "range" in r] == []
