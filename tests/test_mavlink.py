"""The MAVLink gimbal endpoint, driven by pymavlink scripts over UDP on 127.0.0.1 playing a ground station and
ArduPilot/PX4 autopilots, on a manual clock: the endpoint's timing (heartbeat, status rates, control loss) and the
rig's motion are exact. References: MAVSDK's measured quaternion and scipy's rotations for the frames, pymap3d's
azimuth/elevation for the ROI."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pymavlink")

from _backends import BACKENDS, make_bus
from scipy.spatial.transform import Rotation

from pantilt.config import RigConfig, default_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.errors import ConfigError, HardwareErrorStatus, InputError
from pantilt.mavlink import (
    GimbalEndpoint,
    frames,
    load_mavutil,
)
from pantilt.quaternion import Quaternion

mavutil = load_mavutil()
mav = mavutil.mavlink
DEG = math.pi / 180.0
NAN = math.nan
GCS = (255, 190)
GIMBAL = (1, 154)


def rig_config(edits: dict[str, Any] | None = None) -> RigConfig:
    tree = default_config().to_data()
    for dotted, value in (edits or {}).items():
        section, key = dotted.split(".", 1)
        tree.setdefault(section, {})[key] = value
    return parse_config(tree, source="<test>")


class Peer:
    """A pymavlink script on 127.0.0.1: listens (udpin, an ephemeral port) for the endpoint, which sends to it."""

    def __init__(self, sysid: int = GCS[0], compid: int = GCS[1]) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=sysid, source_component=compid)
        self.port = self.conn.port.getsockname()[1]
        self.mav = self.conn.mav
        self.inbox: list[Any] = []

    def drain(self) -> list[Any]:
        got = []
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_type() != "BAD_DATA":
                got.append(m)
        self.inbox.extend(got)
        return got

    def of(self, kind: str) -> list[Any]:
        self.drain()
        return [m for m in self.inbox if m.get_type() == kind]

    def acks(self, command: int) -> list[int]:
        return [m.result for m in self.of("COMMAND_ACK") if m.command == command]

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.command_long_send(GIMBAL[0], GIMBAL[1], command, 0, *p)

    def take_control(self) -> None:
        self.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        self.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -2, -2)

    def set_attitude(self, q: Any, rates: tuple[float, float, float] = (NAN, NAN, NAN), flags: int = 0) -> None:
        self.mav.gimbal_manager_set_attitude_send(GIMBAL[0], GIMBAL[1], flags, 0, list(q), *rates)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def make() -> Iterator[Any]:
    made: list[Any] = []

    def build(config: RigConfig | None = None, backend: str = "mock", **kwargs: Any) -> tuple[Any, Any, Peer]:
        bus = make_bus(backend)
        rig = PanTiltController(config or rig_config(), bus=bus, clock=bus.clock)
        rig.connect()
        peer = Peer()
        endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{peer.port}", **kwargs)
        endpoint.start()
        peer.drain()  # the first heartbeat: the peer learns where the endpoint is
        assert peer.conn.clients, "no heartbeat at start"
        made.append((endpoint, rig, peer))
        return endpoint, rig, peer

    yield build
    for endpoint, rig, peer in made:
        endpoint.stop()
        rig.close()
        peer.close()


def joints_deg(rig: PanTiltController) -> tuple[float, float]:
    state = rig.loop.latest_state()
    assert state is not None
    return math.degrees(state.pan), math.degrees(state.tilt)


def slope(rig: PanTiltController, seconds: float) -> tuple[float, float]:
    """The present positions' mean rates (pan, tilt in rad/s) over the last ``seconds`` of the pose history."""
    poses = rig.loop.history()
    last = poses[-1]
    first = next(p for p in poses if p.time >= last.time - seconds)
    span = last.time - first.time
    return (last.pan - first.pan) / span, (last.tilt - first.tilt) / span


def scipy_frd(q: Any) -> Rotation:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


# --------------------------------------------------------------------------- frames


def test_euler_angles_are_those_mavsdk_sends() -> None:
    """MAVSDK set_angles(roll=0, pitch=-10°, yaw=15°) sent q = [0.98767, 0.01138, -0.08641, 0.13003] (measured)."""
    q = frames.euler_frd(0.0, -10 * DEG, 15 * DEG)
    assert q.as_wxyz() == pytest.approx((0.98767, 0.01138, -0.08641, 0.13003), abs=2e-5)
    ref = Rotation.from_euler("ZYX", [15, -10, 0], degrees=True).as_quat()
    assert (q.x, q.y, q.z, q.w) == pytest.approx(tuple(ref), abs=1e-12)


def test_frd_to_flu_is_the_half_turn_about_x_and_yaw_is_minus_pan() -> None:
    flip = Rotation.from_euler("x", 180, degrees=True)
    for ypr in ([15, -10, 0], [-120, 40, 5], [170, -80, -30]):
        q_frd = Rotation.from_euler("ZYX", ypr, degrees=True)
        expected = (flip * q_frd * flip.inv()).as_matrix()
        w, x, y, z = (float(v) for v in q_frd.as_quat(scalar_first=True))
        got = frames.frd_to_flu(Quaternion(w, x, y, z)).to_matrix()
        assert got == pytest.approx(expected, abs=1e-12)
    # The measured vector points the camera 15° right and 10° down: pan −15°, tilt −10° on an upright rig.
    measured = frames.frd_to_flu(Quaternion(0.98767, 0.01138, -0.08641, 0.13003).normalized())
    geometry = default_config().geometry()
    solution = geometry.solve(measured)
    assert (solution.pan_deg, solution.tilt_deg) == pytest.approx((-15.0, -10.0), abs=2e-3)
    assert frames.joints_from_angles(-10 * DEG, 15 * DEG) == pytest.approx((-15 * DEG, -10 * DEG))
    assert frames.joint_rates(0.1, 0.2) == (-0.2, 0.1)


# --------------------------------------------------------------------------- out: heartbeat, status, information


def test_heartbeat_and_status_rates_on_the_controllers_clock(make: Any) -> None:
    endpoint, rig, peer = make()
    start = rig.clock.now()
    endpoint.run_for(2.0 - 1e-6)
    beats = peer.of("HEARTBEAT")
    assert len(beats) == 2  # at 0 and 1 s
    assert (beats[0].type, beats[0].autopilot) == (mav.MAV_TYPE_GIMBAL, mav.MAV_AUTOPILOT_INVALID)
    assert (beats[0].get_srcSystem(), beats[0].get_srcComponent()) == GIMBAL
    assert len(peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")) == 20  # 10 Hz
    assert len(peer.of("GIMBAL_MANAGER_STATUS")) == 10  # 5 Hz
    status = peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")[-1]
    assert status.gimbal_device_id == 1
    assert status.time_boot_ms == pytest.approx((rig.clock.now() - start) * 1000, abs=101)
    assert status.flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    assert status.failure_flags == 0
    assert endpoint.stats.sent["HEARTBEAT"] == 2


def test_information_on_request(make: Any) -> None:
    endpoint, _rig, peer = make(rig_config({"tilt.min_deg": -45.0, "tilt.max_deg": 60.0, "pan.min_deg": -100.0}))
    peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 280)
    peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 283)
    peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 148)  # AUTOPILOT_VERSION: not a gimbal's
    endpoint.poll()
    assert peer.acks(mav.MAV_CMD_REQUEST_MESSAGE) == [mav.MAV_RESULT_ACCEPTED] * 2 + [mav.MAV_RESULT_UNSUPPORTED]
    (manager,) = peer.of("GIMBAL_MANAGER_INFORMATION")
    (device,) = peer.of("GIMBAL_DEVICE_INFORMATION")
    for info in (manager, device):
        assert math.degrees(info.pitch_min) == pytest.approx(-45.0)
        assert math.degrees(info.pitch_max) == pytest.approx(60.0)
        assert math.degrees(info.yaw_min) == pytest.approx(-180.0)  # yaw = −pan: −pan_max
        assert math.degrees(info.yaw_max) == pytest.approx(100.0)
        assert info.gimbal_device_id == 1
    caps = manager.cap_flags
    for flag in ("HAS_RETRACT", "HAS_NEUTRAL", "HAS_PITCH_AXIS", "HAS_YAW_AXIS", "HAS_YAW_LOCK", "HAS_PITCH_LOCK"):
        assert caps & getattr(mav, f"GIMBAL_MANAGER_CAP_FLAGS_{flag}"), flag
    assert caps & mav.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL  # the built-in rig has a [site]
    assert not caps & mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_ROLL_AXIS
    assert device.vendor_name == "pantilt"
    assert "xm430" in device.model_name


# --------------------------------------------------------------------------- in: angles, rates, control


@pytest.mark.parametrize("backend", BACKENDS)
def test_set_angles_once_by_command_puts_the_rig_there_and_the_status_says_so(make: Any, backend: str) -> None:
    endpoint, rig, peer = make(backend=backend)
    peer.take_control()
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -20.0, 30.0, NAN, NAN, 0, 0, 0)
    endpoint.run_for(2.0)
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE) == [mav.MAV_RESULT_ACCEPTED]
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == [mav.MAV_RESULT_ACCEPTED]
    pan, tilt = joints_deg(rig)
    assert pan == pytest.approx(-30.0, abs=0.2)
    assert tilt == pytest.approx(-20.0, abs=0.2)
    status = peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")[-1]
    yaw, pitch, roll = scipy_frd(status.q).as_euler("ZYX", degrees=True)
    assert (yaw, pitch, roll) == pytest.approx((30.0, -20.0, 0.0), abs=0.2)
    manager = peer.of("GIMBAL_MANAGER_STATUS")[-1]
    assert (manager.primary_control_sysid, manager.primary_control_compid) == GCS


def test_streamed_attitude_setpoints_follow(make: Any) -> None:
    endpoint, rig, peer = make()
    peer.take_control()
    for k in range(50):
        yaw = 20.0 * k / 49
        peer.set_attitude(frames.euler_frd(0.0, 10 * DEG, yaw * DEG).as_wxyz())
        endpoint.run_for(0.04)
    endpoint.run_for(1.0)
    assert endpoint.stats.applied["GIMBAL_MANAGER_SET_ATTITUDE"] == 50
    assert joints_deg(rig) == pytest.approx((-20.0, 10.0), abs=0.2)


def test_streamed_rates_turn_the_rig_and_the_deadman_stops_it(make: Any) -> None:
    endpoint, rig, peer = make()
    peer.take_control()
    rate = 30 * DEG
    for _ in range(40):  # 2 s at 20 Hz: yaw right 30°/s, pitch up 10°/s
        peer.set_attitude((NAN, NAN, NAN, NAN), (NAN, 10 * DEG, rate))
        endpoint.run_for(0.05)
    pan_rate, tilt_rate = slope(rig, 1.0)
    assert pan_rate == pytest.approx(-rate, rel=0.02)
    assert tilt_rate == pytest.approx(10 * DEG, rel=0.02)
    # The stream stops: the deadman (control.setpoint_timeout_s) brings the rig to rest.
    endpoint.run_for(rig.config.control.setpoint_timeout_s + 0.5)
    state = rig.loop.latest_state()
    assert state is not None
    assert abs(state.servos["pan"].velocity) < 1e-3 and abs(state.servos["tilt"].velocity) < 1e-3


def test_rates_by_command_last_while_the_sender_is_heard_and_stop_when_it_falls_silent(make: Any) -> None:
    config = rig_config({"mavlink.control_timeout_s": 1.0})
    endpoint, rig, peer = make(config)
    peer.take_control()
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, NAN, NAN, 0.0, -20.0, 0, 0, 0)  # yaw left 20°/s
    for _ in range(3):  # heartbeats keep it going past the deadman's half second
        endpoint.run_for(0.5)
        peer.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
    assert slope(rig, 1.0)[0] == pytest.approx(20 * DEG, rel=0.02)
    endpoint.run_for(2.5)  # silence: control is lost after 1 s, the rates are not renewed, the deadman stops
    state = rig.loop.latest_state()
    assert state is not None and abs(state.servos["pan"].velocity) < 1e-3
    assert endpoint.control == (None, None)
    manager = peer.of("GIMBAL_MANAGER_STATUS")[-1]
    assert manager.primary_control_sysid == 0
    assert endpoint.stats.applied["control lost (silent)"] == 2  # primary and secondary (MAVSDK's way: both)


def test_a_client_not_in_control_is_ignored_and_denied(make: Any) -> None:
    endpoint, rig, peer = make()
    peer.take_control()
    endpoint.poll()
    peer.drain()
    # A second client sends to the endpoint's address (its source port, seen in what the peer received).
    address = next(iter(peer.conn.clients))
    conn = mavutil.mavlink_connection(f"udpout:{address[0]}:{address[1]}", source_system=200, source_component=191)
    try:
        yawed = list(frames.euler_frd(0, 0, 0.5).as_wxyz())
        conn.mav.gimbal_manager_set_attitude_send(1, 154, 0, 0, yawed, NAN, NAN, NAN)
        conn.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, 0, 40, NAN, NAN, 0, 0, 0)
        endpoint.run_for(0.5)
        assert endpoint.stats.ignored["not in control"] == 2
        assert endpoint.stats.acks["MAV_RESULT_DENIED"] == 1
        assert joints_deg(rig) == pytest.approx((0.0, 0.0), abs=0.1)
        # It takes control (allowed: no allowed_systems), and then it drives.
        conn.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -2, -2, -1, -1, 0, 0, 0)
        conn.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, 0, 40, NAN, NAN, 0, 0, 0)
        endpoint.run_for(1.5)
        assert endpoint.control == ((200, 191), GCS)
        assert joints_deg(rig)[0] == pytest.approx(-40.0, abs=0.2)
        # Release: -3 releases only what the sender holds.
        conn.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -3, -3, -3, -3, 0, 0, 0)
        endpoint.poll()
        assert endpoint.control == (None, GCS)
    finally:
        conn.close()


def test_allowed_systems_only_may_take_control(make: Any) -> None:
    endpoint, rig, peer = make(rig_config({"mavlink.allowed_systems": [7]}))
    peer.take_control()
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0.0, 40.0, NAN, NAN, 0, 0, 0)
    peer.set_attitude(frames.euler_frd(0, 0, 0.5).as_wxyz())
    endpoint.run_for(1.0)
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE) == [mav.MAV_RESULT_DENIED]
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == [mav.MAV_RESULT_DENIED]
    assert endpoint.stats.ignored["system not allowed"] == 3
    assert endpoint.control == (None, None)
    assert joints_deg(rig) == pytest.approx((0.0, 0.0), abs=0.1)


def test_malformed_and_out_of_range_inputs_are_refused_and_counted(make: Any) -> None:
    endpoint, rig, peer = make(rig_config({"tilt.min_deg": -45.0, "tilt.max_deg": 60.0}))
    peer.take_control()
    peer.set_attitude((NAN, NAN, NAN, NAN))  # nothing set
    peer.set_attitude((2.0, 0.0, 0.0, 0.0))  # |q| = 2
    peer.set_attitude((NAN, NAN, NAN, NAN), (0.0, 0.0, 10.0))  # 573°/s, beyond the max speed
    peer.mav.gimbal_manager_set_attitude_send(1, 154, 0, 5, [1.0, 0, 0, 0], NAN, NAN, NAN)  # device 5: not ours
    peer.mav.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, NAN, NAN, NAN, NAN)
    peer.mav.gimbal_manager_set_manual_control_send(1, 154, 0, 0, 3.0, 0.0, NAN, NAN)
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, NAN, NAN, NAN, NAN, 0, 0, 0)
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0.0, 0.0, NAN, NAN, 0, 0, 4)  # device 4
    peer.command(31337)  # not a command anyone knows
    peer.mav.gimbal_manager_set_attitude_send(1, 99, 0, 0, [1.0, 0, 0, 0], NAN, NAN, NAN)  # another component
    endpoint.run_for(0.5)
    ignored = endpoint.stats.ignored
    assert ignored["nothing set (all NaN)"] == 3
    assert ignored["quaternion not of unit length"] == 1
    assert ignored["rate beyond the max speed"] == 1
    assert ignored["unknown gimbal device id"] == 2
    assert ignored["manual control beyond -1..1"] == 1
    assert ignored["unsupported command"] == 1
    assert ignored["not for this component"] == 1
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == [mav.MAV_RESULT_DENIED] * 2
    assert peer.acks(31337) == [mav.MAV_RESULT_UNSUPPORTED]
    # Beyond the tilt limit: clamped there, and the status says the axis is at its limit.
    peer.set_attitude(frames.euler_frd(0.0, 80 * DEG, 0.0).as_wxyz())
    endpoint.run_for(1.5)
    assert joints_deg(rig)[1] == pytest.approx(60.0, abs=0.1)
    status = peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")[-1]
    assert status.failure_flags & mav.GIMBAL_DEVICE_ERROR_FLAGS_AT_PITCH_LIMIT
    _, pitch, _ = scipy_frd(status.q).as_euler("ZYX", degrees=True)
    assert pitch == pytest.approx(60.0, abs=0.1)  # where the rig is, not where it was asked


def test_roi_location_points_at_the_place(make: Any) -> None:
    pymap3d = pytest.importorskip("pymap3d")
    endpoint, rig, peer = make()
    site = rig.config.site
    assert site is not None
    lat, lon, up = site.lat_deg + 0.01, site.lon_deg + 0.01, 200.0  # about 1.3 km north-east, 200 m up
    peer.take_control()
    peer.mav.command_int_send(
        1, 154, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, 0,
        round(lat * 1e7), round(lon * 1e7), up,
    )
    endpoint.run_for(2.0)
    assert peer.acks(mav.MAV_CMD_DO_SET_ROI_LOCATION) == [mav.MAV_RESULT_ACCEPTED]
    h0 = site.altitude_msl_m + site.geoid_separation_m
    azimuth, elevation, _ = pymap3d.geodetic2aer(lat, lon, h0 + up, site.lat_deg, site.lon_deg, h0)
    pan, tilt = joints_deg(rig)
    assert pan == pytest.approx(site.heading_deg - azimuth, abs=0.2)  # heading 0: pan = −azimuth
    assert tilt == pytest.approx(elevation, abs=0.2)  # the 2 cm camera offset is nothing at 1.3 km
    peer.command(mav.MAV_CMD_DO_SET_ROI_NONE)
    endpoint.run_for(0.5)
    assert peer.acks(mav.MAV_CMD_DO_SET_ROI_NONE) == [mav.MAV_RESULT_ACCEPTED]
    assert rig.loop.setpoint.kind == "target"


def test_roi_altitude_frames(make: Any) -> None:
    """Above mean sea level (GLOBAL, and COMMAND_LONG's implied frame) is 45.9 m of geoid below the ellipsoid
    height; relative (and terrain, flat ground at the site) is above the site; a local frame is refused."""
    endpoint, rig, peer = make()
    site = rig.config.site
    assert site is not None
    peer.take_control()
    lat, lon = site.lat_deg + 0.002, site.lon_deg
    for frame, up in ((mav.MAV_FRAME_GLOBAL_INT, 146.0), (mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, 100.0)):
        peer.mav.command_int_send(
            1, 154, frame, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), up
        )
        endpoint.run_for(1.5)
        # Both are 100 m above the site (altitude_msl_m 46): 222 m north, elevation atan(100 / 222.4).
        assert joints_deg(rig)[1] == pytest.approx(math.degrees(math.atan2(100.0, 222.4)), abs=0.2)
    peer.command(mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, lat, lon, 46.0)  # COMMAND_LONG: MSL, level
    endpoint.run_for(1.5)
    assert joints_deg(rig)[1] == pytest.approx(0.0, abs=0.2)
    local = mav.MAV_FRAME_LOCAL_NED
    peer.mav.command_int_send(1, 154, local, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, 0, 1, 1, 1)
    endpoint.poll()
    assert peer.acks(mav.MAV_CMD_DO_SET_ROI_LOCATION) == [mav.MAV_RESULT_ACCEPTED] * 3 + [mav.MAV_RESULT_UNSUPPORTED]


def test_roi_without_a_site_is_denied(make: Any) -> None:
    tree = default_config().to_data()
    del tree["site"]
    endpoint, _rig, peer = make(parse_config(tree, source="<test>"))
    peer.take_control()
    peer.mav.command_int_send(1, 154, 3, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, 0, 515000000, 0, 10.0)
    endpoint.poll()
    assert peer.acks(mav.MAV_CMD_DO_SET_ROI_LOCATION) == [mav.MAV_RESULT_DENIED]


def test_retract_parks_and_releases_per_on_exit_and_neutral_homes(make: Any) -> None:
    park = {"pan_deg": 0.0, "tilt_deg": -80.0}
    config = rig_config({"safety.on_exit": "release", "presets.stow": park, "control.park": "stow"})
    endpoint, rig, peer = make(config)
    peer.take_control()
    peer.set_attitude((NAN, NAN, NAN, NAN), flags=mav.GIMBAL_MANAGER_FLAGS_RETRACT)
    endpoint.run_for(2.0)
    assert joints_deg(rig)[1] == pytest.approx(-80.0, abs=0.2)
    assert rig.torque() == {"pan": False, "tilt": False}
    assert peer.of("GIMBAL_MANAGER_STATUS")[-1].flags & mav.GIMBAL_MANAGER_FLAGS_RETRACT
    peer.set_attitude((NAN, NAN, NAN, NAN), flags=mav.GIMBAL_MANAGER_FLAGS_NEUTRAL)
    endpoint.run_for(2.0)
    assert rig.torque() == {"pan": True, "tilt": True}
    assert joints_deg(rig) == pytest.approx((0.0, 0.0), abs=0.2)


def test_message_interval_changes_the_attitude_status_rate(make: Any) -> None:
    endpoint, _rig, peer = make()
    peer.inbox.clear()
    peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 285, 40_000)  # 25 Hz, from now
    endpoint.run_for(1.0 - 1e-6)
    assert len(peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")) == 25
    peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 285, -1)  # off
    endpoint.poll()
    assert peer.acks(mav.MAV_CMD_SET_MESSAGE_INTERVAL) == [mav.MAV_RESULT_ACCEPTED] * 2
    peer.inbox.clear()
    endpoint.run_for(1.0)
    assert peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS") == []


def test_failure_flags_from_the_servos_health(make: Any) -> None:
    endpoint, rig, peer = make()
    endpoint.run_for(0.2)
    rig.bus.hardware_error(1, HardwareErrorStatus.OVERLOAD)  # type: ignore[union-attr]
    endpoint.run_for(1.0)
    status = peer.of("GIMBAL_DEVICE_ATTITUDE_STATUS")[-1]
    assert status.failure_flags & mav.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
    assert peer.of("HEARTBEAT")[-1].system_status == mav.MAV_STATE_CRITICAL
    # A setpoint now is refused by the rig (its fault) and counted; nothing raises.
    peer.take_control()
    peer.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0.0, 10.0, NAN, NAN, 0, 0, 0)
    endpoint.run_for(0.2)
    assert peer.acks(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == [mav.MAV_RESULT_FAILED]


# --------------------------------------------------------------------------- autopilots: ArduPilot and PX4


def vehicle_q(yaw_deg: float) -> list[float]:
    return list(frames.euler_frd(0.0, 0.0, yaw_deg * DEG).as_wxyz())


def test_earth_frame_lock_while_an_ardupilot_vehicle_yaws(make: Any) -> None:
    """ArduPilot streams AUTOPILOT_STATE_FOR_GIMBAL_DEVICE at 50 Hz and sends GIMBAL_DEVICE_SET_ATTITUDE with
    ROLL|PITCH|YAW_LOCK (earth frame, no YAW_IN_* flag: the legacy usage). The vehicle yaws right at 30°/s; the
    camera holds north and 10° down."""
    endpoint, rig, autopilot = make()
    ap = autopilot.mav
    ap.srcSystem, ap.srcComponent = 1, 1  # the vehicle: system 1, its autopilot
    lock = mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK | mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK
    setpoint = list(frames.euler_frd(0.0, -10 * DEG, 0.0).as_wxyz())
    errors = []
    yaw = -30.0
    for k in range(150):  # 3 s at 50 Hz
        t = rig.clock.now()
        ap.autopilot_state_for_gimbal_device_send(
            1, 154, int(t * 1e6), vehicle_q(yaw), 0, 0, 0, 0, 0, 30 * DEG, 0, 0, 30 * DEG
        )
        if k % 5 == 0:
            ap.gimbal_device_set_attitude_send(1, 154, lock, setpoint, NAN, NAN, NAN)
        endpoint.run_for(0.02)
        yaw += 30.0 * 0.02
        if k >= 75:  # after the start: the camera's earth attitude = vehicle ⊗ camera in the vehicle frame
            state = rig.loop.latest_state()
            assert state is not None
            camera_ned = scipy_frd(vehicle_q(yaw)) * scipy_frd(frames.flu_to_frd(state.orientation).as_wxyz())
            cam_yaw, cam_pitch, _ = camera_ned.as_euler("ZYX", degrees=True)
            errors.append(max(abs(cam_yaw), abs(cam_pitch + 10.0)))
    assert endpoint.stats.applied["AUTOPILOT_STATE_FOR_GIMBAL_DEVICE"] == 150
    assert endpoint.stats.applied["GIMBAL_DEVICE_SET_ATTITUDE"] == 30
    assert max(errors) < 1.0
    assert autopilot.of("GIMBAL_MANAGER_STATUS")[-1].flags & mav.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
    # The autopilot falls silent: the rig holds the last prediction, it does not swing to another frame.
    endpoint.run_for(1.0)
    held = joints_deg(rig)
    endpoint.run_for(2.0)
    assert joints_deg(rig) == pytest.approx(held, abs=0.05)
    assert held[0] == pytest.approx(yaw - 0.02 * 30.0 + 30.0 * 0.25, abs=0.3)  # the last yaw, 0.25 s ahead


def test_attitude_quaternion_serves_when_no_gimbal_state_comes(make: Any) -> None:
    """An autopilot that streams only ATTITUDE_QUATERNION (body rates): the earth-frame yaw is held by it too."""
    endpoint, rig, autopilot = make()
    ap = autopilot.mav
    ap.srcSystem, ap.srcComponent = 1, 1
    earth = mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK | mav.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
    for _ in range(50):
        w, x, y, z = vehicle_q(40.0)
        ap.attitude_quaternion_send(0, w, x, y, z, 0.0, 0.0, 0.0)
        ap.gimbal_manager_set_attitude_send(1, 154, earth, 0, vehicle_q(10.0), NAN, NAN, NAN)
        endpoint.run_for(0.04)
    assert endpoint.stats.applied["ATTITUDE_QUATERNION"] == 50
    assert joints_deg(rig)[0] == pytest.approx(30.0, abs=0.2)  # north-east-ish 10°, the vehicle at 40°: 30° left


def test_ardupilot_vehicle_frame_setpoint_has_no_lock_flags(make: Any) -> None:
    endpoint, rig, autopilot = make()
    ap = autopilot.mav
    ap.srcSystem, ap.srcComponent = 1, 1
    for _ in range(50):
        ap.autopilot_state_for_gimbal_device_send(1, 154, 0, vehicle_q(90.0), 0, 0, 0, 0, 0, 0, 0, 0, 0)
        ap.gimbal_device_set_attitude_send(1, 154, 0, list(frames.euler_frd(0, 0, 20 * DEG).as_wxyz()), NAN, NAN, NAN)
        endpoint.run_for(0.04)
    assert joints_deg(rig) == pytest.approx((-20.0, 0.0), abs=0.2)  # relative to the vehicle: its heading aside


def test_px4_requests_device_information_by_broadcast_and_sends_per_axis_flags(make: Any) -> None:
    endpoint, rig, autopilot = make()
    ap = autopilot.mav
    ap.srcSystem, ap.srcComponent = 1, 1
    ap.command_long_send(0, 0, mav.MAV_CMD_REQUEST_MESSAGE, 0, 283, 0, 0, 0, 0, 0, 0)
    endpoint.poll()
    assert len(autopilot.of("GIMBAL_DEVICE_INFORMATION")) == 1
    # PX4: yaw relative to the vehicle (YAW_IN_VEHICLE_FRAME), pitch held to the horizon (PITCH_LOCK): the
    # vehicle pitched 10° nose-down, the camera asks 5° up → tilt 15° relative to the base.
    flags = mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
    pitched = list(frames.euler_frd(0.0, -10 * DEG, 45 * DEG).as_wxyz())
    for _ in range(50):
        ap.autopilot_state_for_gimbal_device_send(1, 154, 0, pitched, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        up = list(frames.euler_frd(0, 5 * DEG, 0).as_wxyz())
        ap.gimbal_device_set_attitude_send(1, 154, flags, up, NAN, NAN, NAN)
        endpoint.run_for(0.04)
    assert joints_deg(rig) == pytest.approx((0.0, 15.0), abs=0.2)


# --------------------------------------------------------------------------- signing


def test_signing_drops_unsigned_and_wrongly_signed_messages(make: Any, tmp_path: Path) -> None:
    key = bytes(range(32))
    (tmp_path / "key").write_text(key.hex())
    tree = default_config().to_data()
    tree["mavlink"] = {"signing_key_file": "key"}
    (tmp_path / "rig.toml").write_text("")  # the key file is found beside the config file
    config = parse_config(tree, source=str(tmp_path / "rig.toml"))
    endpoint, _rig, peer = make(config)
    peer.take_control()  # unsigned: dropped
    endpoint.poll()
    assert endpoint.stats.dropped["bad signature"] == 2
    assert endpoint.control == (None, None)
    assert all(m.get_msgbuf()[2] & mav.MAVLINK_IFLAG_SIGNED for m in peer.of("HEARTBEAT"))  # it signs its own
    peer.conn.setup_signing(bytes(32), sign_outgoing=True)  # the wrong key
    peer.take_control()
    endpoint.poll()
    assert endpoint.stats.dropped["bad signature"] == 4
    peer.conn.setup_signing(key, sign_outgoing=True)
    peer.take_control()
    endpoint.poll()
    assert endpoint.control == (GCS, GCS)


def test_a_signing_key_file_that_is_not_a_key_is_an_input_error(tmp_path: Path) -> None:
    (tmp_path / "key").write_bytes(b"short")
    tree = default_config().to_data()
    tree["mavlink"] = {"signing_key_file": str(tmp_path / "key")}
    bus = make_bus("mock")
    rig = PanTiltController(parse_config(tree, source="<test>"), bus=bus, clock=bus.clock)
    with pytest.raises(InputError, match="32-byte key"):
        GimbalEndpoint(rig)
    rig.close()


# --------------------------------------------------------------------------- the config and the API


def test_the_mavlink_table_is_validated_naming_the_key() -> None:
    config = rig_config({"mavlink.allowed_systems": [1, 255], "mavlink.status_rate_hz": 20})
    assert config.mavlink.allowed_systems == (1, 255)
    assert config.mavlink.status_rate_hz == 20.0
    assert default_config().mavlink.connection == "udpout:127.0.0.1:14550"
    assert parse_config(config.to_data(), source="<again>").mavlink == config.mavlink
    for key, value, words in (
        ("system_id", 0, "mavlink.system_id"),
        ("gimbal_device_id", 7, "mavlink.gimbal_device_id"),
        ("status_rate_hz", 0, "mavlink.status_rate_hz"),
        ("allowed_systems", [300], "mavlink.allowed_systems"),
        ("connection", "http://x", "mavlink.connection"),
        ("conection", "udpin:0.0.0.0:1", "did you mean"),
    ):
        with pytest.raises(ConfigError, match=words):
            rig_config({f"mavlink.{key}": value})


def test_the_endpoint_needs_starting_and_stops_cleanly(make: Any) -> None:
    bus = make_bus("mock")
    rig = PanTiltController(rig_config(), bus=bus, clock=bus.clock)
    rig.connect()
    peer = Peer()
    endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{peer.port}", system_id=3)
    with pytest.raises(Exception, match="not started"):
        endpoint.poll()
    with endpoint:
        assert endpoint.running
        endpoint.run_for(0.1)
    assert not endpoint.running
    endpoint.stop()
    assert peer.of("HEARTBEAT")[0].get_srcSystem() == 3
    with pytest.raises(InputError, match="gimbal_device_id"):
        GimbalEndpoint(rig, gimbal_device_id=9)
    rig.close()
    peer.close()


def test_nothing_listens_beyond_loopback_by_default(make: Any) -> None:
    endpoint, _rig, _peer = make()
    address = endpoint.local_address
    assert address is not None and address[0] == "127.0.0.1"  # not 0.0.0.0, which a first send would bind


def test_counts_by_type() -> None:
    from pantilt.mavlink import EndpointStats

    stats = EndpointStats()
    stats.received["HEARTBEAT"] += 3
    stats.ignored["not in control"] += 2
    assert "ignored 2 (not in control 2)" in stats.summary()
    assert stats.as_dict()["received"] == {"HEARTBEAT": 3}
    assert Counter(stats.dropped) == Counter()


# --------------------------------------------------------------------------- robustness


def test_garbage_never_raises_and_never_puts_a_goal_outside_the_limits(make: Any) -> None:
    """Three hundred messages with random fields — NaN, infinities, huge and negative values, random flags and ids,
    random bytes — from a client in control: nothing raises out of the endpoint, every Goal Position written is
    within the joint limits, and the endpoint still answers afterwards."""
    import random

    config = rig_config({"pan.min_deg": -120.0, "pan.max_deg": 120.0, "tilt.min_deg": -45.0, "tilt.max_deg": 60.0})
    endpoint, rig, peer = make(config)
    peer.take_control()
    rng = random.Random(15)
    specials = [NAN, math.inf, -math.inf, 0.0, -0.0, 1e30, -1e30, 1.0, -1.0, 3.0]

    def value() -> float:
        return rng.choice(specials) if rng.random() < 0.5 else rng.uniform(-400.0, 400.0)

    def flags() -> int:
        return rng.choice([0, 1, 2, 4, 8, 16, 32, 64, 16 | 64, 12 | 16, rng.randrange(0, 1 << 16)])

    send = peer.mav
    for k in range(300):
        choice = k % 7
        if rng.random() < 0.5:
            q = [value() for _ in range(4)]
        else:  # a unit quaternion far beyond the limits
            q = list(frames.euler_frd(0, rng.uniform(-4, 4), rng.uniform(-4, 4)).as_wxyz())
        if choice == 0:
            send.gimbal_manager_set_attitude_send(1, 154, flags(), rng.choice([0, 1, 2]), q, value(), value(), value())
        elif choice == 1:
            send.gimbal_manager_set_pitchyaw_send(1, 154, flags(), 0, value(), value(), value(), value())
        elif choice == 2:
            send.gimbal_manager_set_manual_control_send(1, 154, flags(), 0, value(), value(), value(), value())
        elif choice == 3:
            send.gimbal_device_set_attitude_send(1, 154, flags(), q, value(), value(), value())
        elif choice == 4:
            command = rng.choice([1000, 1001, 195, 197, 511, 512, rng.randrange(0, 65536)])
            send.command_long_send(1, 154, command, 0, *(value() for _ in range(7)))
        elif choice == 5:
            delay = rng.randrange(0, 1 << 32)
            send.autopilot_state_for_gimbal_device_send(1, 154, 0, q, delay, 0, 0, 0, 0, value(), 0, 0, value())
        else:
            peer.conn.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60))))
        endpoint.run_for(0.01)
        if k % 50 == 49:  # keep control (a random CONFIGURE may have released it)
            peer.take_control()
    endpoint.run_for(1.0)
    for servo_id, joint in ((1, config.pan.joint()), (2, config.tilt.joint())):
        written = [joint.to_radians(v) for v in rig.bus.written_values(servo_id, "Goal Position")]  # type: ignore[union-attr]
        low, high = joint.limits
        assert written and all(low - 1e-9 <= a <= high + 1e-9 for a in written)
    assert not [reason for reason in endpoint.stats.ignored if reason.startswith("failed")]  # no handler broke
    assert len(endpoint.stats.ignored) < 25 and len(endpoint.stats.received) < 12  # the counts' keys: a small set
    assert sum(endpoint.stats.ignored.values()) > 50  # much of it refused, and counted
    peer.inbox.clear()
    peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 280)
    endpoint.poll()
    assert len(peer.of("GIMBAL_MANAGER_INFORMATION")) == 1
