"""The MAVLink gimbal endpoint (issue 15): status rate, setpoint latency, angles, rates, the stop, the earth lock.

All on the built-in simulated rig's settings behind ``dxlsim://…&timing=wire`` at 1 Mbps (two XM430-W350, Return
Delay Time 0), in real time: the endpoint's thread and the loop's, over UDP on 127.0.0.1, with pymavlink scripts as
the ground station and the autopilot, and MAVSDK 4.1.0 where it is installed. Each row says what it compares with.

- **GIMBAL_DEVICE_ATTITUDE_STATUS rate** received by a pymavlink ground station over 30 s (``--quick``: 5 s), against
  the configured ``status_rate_hz`` (10). Target: within 5 %.
- **Setpoint message in → goal packet out**: a GIMBAL_MANAGER_SET_ATTITUDE sent (perf_counter just before the
  send) to the end of the first loop cycle that followed the setpoint it became (the loop's public observer hook,
  after that cycle's Goal Position Sync Write): median and p99. Bounded by the loop's period (10 ms at 100 Hz): the
  endpoint's thread wakes on the datagram (select) and hands the setpoint on at once.
- **set_angles(pitch=−20°, yaw=30°)** by MAVSDK (by a pymavlink DO_GIMBAL_MANAGER_PITCHYAW without it): the rig's
  error from tilt −20°, pan −30° once settled (target ≤ 0.2°), and MAVSDK's ``get_attitude`` error from the same
  (target ≤ 0.5°).
- **Rates**: a 20 Hz stream of GIMBAL_MANAGER_SET_ATTITUDE rates (yaw 20 °/s), the pan position's slope over its
  last 2 s. Target: within 2 %. Then the stream stops: the time until Present Velocity reads 0, against
  ``control.setpoint_timeout_s`` + the deceleration + the servo's lag (three periods).
- **Earth-frame lock**: a pymavlink autopilot streams AUTOPILOT_STATE_FOR_GIMBAL_DEVICE at 50 Hz while its vehicle
  yaws at 30 °/s; the gimbal holds north, 10° down (GIMBAL_MANAGER_SET_ATTITUDE with YAW_LOCK|PITCH_LOCK,
  YAW_IN_EARTH_FRAME): the camera's earth yaw error (the vehicle's yaw at each state read plus the rig's yaw,
  −pan) over 5 s after a second to settle, max and RMS.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pantilt  # noqa: F401  (registers dxlsim://)
from benchmarks._timing import Row, fixed, percentile, stat_of
from benchmarks.loop import _rig  # the built-in rig on the emulator with wire timing at 1 Mbps, connected

SECTION = "mavlink"
DEG = math.pi / 180.0
NAN = math.nan


@contextmanager
def _session(**control: Any) -> Iterator[tuple[Any, Any, Any, Any]]:
    """(rig, endpoint, ground station connection, the dialect) with the ground station in control."""
    from pantilt.mavlink import GimbalEndpoint, load_mavutil

    mavutil = load_mavutil()
    mav = mavutil.mavlink
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = gcs.port.getsockname()[1]
    rig = _rig(**control)
    endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{port}")
    try:
        endpoint.start()
        if gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is None:
            raise RuntimeError("no heartbeat from the endpoint")
        gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        gcs.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0, -2, -2, -2, -2, 0, 0, 0)
        _wait(lambda: endpoint.control[0] is not None, 5.0, "control")
        yield rig, endpoint, gcs, mav
    finally:
        endpoint.stop()
        rig.close()
        gcs.close()


def _wait(check: Callable[[], object], seconds: float, what: str) -> None:
    end = time.monotonic() + seconds
    while not check():
        if time.monotonic() > end:
            raise RuntimeError(f"{what}: not within {seconds:g} s")
        time.sleep(0.002)


def _status_rate_rows(quick: bool) -> list[Row]:
    seconds = 5.0 if quick else 30.0
    with _session() as (_rig, endpoint, gcs, _mav):
        configured = endpoint.settings.status_rate_hz
        stamps: list[float] = []
        end = time.monotonic() + seconds + 0.5
        while time.monotonic() < end:
            msg = gcs.recv_match(type="GIMBAL_DEVICE_ATTITUDE_STATUS", blocking=True, timeout=0.2)
            if msg is not None:
                stamps.append(msg.time_boot_ms * 1e-3)
    window = [t for t in stamps if t >= stamps[0] + 0.25]
    span = window[-1] - window[0]
    rate = (len(window) - 1) / span
    error = rate / configured - 1
    return [
        Row(
            SECTION,
            f"GIMBAL_DEVICE_ATTITUDE_STATUS rate over {seconds:g} s",
            fixed(1 / rate),
            unit="Hz",
            note=f"{rate:.3f} Hz against status_rate_hz {configured:g} ({error:+.2%}), from its time_boot_ms; "
            f"target within 5 %: {'meets' if abs(error) <= 0.05 else 'MISSES'}",
            extra={"rate_hz": rate, "messages": len(window)},
        )
    ]


def _latency_rows(quick: bool) -> list[Row]:
    from pantilt.mavlink.frames import euler_frd

    count = 20 if quick else 60
    with _session() as (rig, _endpoint, gcs, _mav):
        cycles: list[tuple[float, object]] = []
        rig.loop.add_observer(lambda cycle: cycles.append((time.perf_counter(), cycle.setpoint)))
        out = []
        for k in range(count):
            time.sleep(0.3 + 0.001 * (k % 10))  # at rest, and at every phase of the period
            before, seen = rig.loop.setpoint, len(cycles)
            q = list(euler_frd(0.0, 5 * DEG * (k % 2), 10 * DEG * (k % 2)).as_wxyz())
            t0 = time.perf_counter()
            gcs.mav.gimbal_manager_set_attitude_send(1, 154, 0, 0, q, NAN, NAN, NAN)
            end = t0 + 2.0
            while True:
                fresh = [t for t, setpoint in cycles[seen:] if setpoint is not before]
                if fresh:
                    out.append(fresh[0] - t0)
                    break
                if time.perf_counter() > end:
                    raise RuntimeError("no goal for the setpoint within 2 s")
                time.sleep(0.0002)
        period = rig.loop.period
    p99 = percentile(out, 99)
    return [
        Row(
            SECTION,
            "GIMBAL_MANAGER_SET_ATTITUDE in → goal packet out",
            stat_of(out),
            note=f"p99 {p99 * 1e3:.2f} ms; the loop at {1 / period:g} Hz takes it at its next cycle (the endpoint's "
            "thread wakes on the datagram)",
            extra={"p99_s": p99, "samples": len(out)},
        )
    ]


def _angles_rows(quick: bool) -> list[Row]:
    try:
        import mavsdk
        from mavsdk.plugins.gimbal import ControlMode, Gimbal, GimbalMode, SendMode
    except ImportError:
        mavsdk = None
    from pantilt.mavlink import GimbalEndpoint, load_mavutil

    rig = _rig()
    try:
        if mavsdk is None:
            with _session() as (rig2, _endpoint, gcs, mav):
                gcs.mav.command_long_send(1, 154, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -20, 30, NAN, NAN, 0, 0, 0)
                time.sleep(2.0)
                state = rig2.loop.latest_state()
                rig_error = max(abs(math.degrees(state.pan) + 30.0), abs(math.degrees(state.tilt) + 20.0))
            return [
                Row(
                    SECTION,
                    "DO_GIMBAL_MANAGER_PITCHYAW(pitch −20°, yaw 30°) → the rig's error",
                    fixed(rig_error),
                    unit="°",
                    note=f"MAVSDK not installed (pymavlink instead); target ≤ 0.2°: "
                    f"{'meets' if rig_error <= 0.2 else 'MISSES'}",
                )
            ]
        import socket

        load_mavutil()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{port}").start()
        try:
            _wait(lambda: sdk.get_systems(), 15.0, "MAVSDK sees the system")
            gimbal = Gimbal(sdk.get_systems()[0])
            _wait(lambda: gimbal.gimbal_list().gimbals, 15.0, "MAVSDK lists the gimbal")
            gid = gimbal.gimbal_list().gimbals[0].gimbal_id
            gimbal.take_control(gid, ControlMode.PRIMARY)
            t0 = time.perf_counter()
            gimbal.set_angles(gid, 0.0, -20.0, 30.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)

            def rig_error() -> float:
                state = rig.loop.latest_state()
                return max(abs(math.degrees(state.pan) + 30.0), abs(math.degrees(state.tilt) + 20.0))

            _wait(lambda: rig_error() <= 0.2, 5.0, "the rig at the angles")
            arrived = time.perf_counter() - t0
            time.sleep(0.5)
            settled = rig_error()
            forward = gimbal.get_attitude(gid).euler_angle_forward
            sdk_error = max(abs(forward.pitch_deg + 20.0), abs(forward.yaw_deg - 30.0))
        finally:
            endpoint.stop()
            sdk.destroy()
    finally:
        rig.close()
    return [
        Row(
            SECTION,
            "MAVSDK set_angles(pitch −20°, yaw 30°) → the rig's error",
            fixed(settled),
            unit="°",
            note=f"within 0.2° after {arrived:.2f} s; target ≤ 0.2° (tilt −20°, pan −30°): "
            f"{'meets' if settled <= 0.2 else 'MISSES'}",
        ),
        Row(
            SECTION,
            "MAVSDK get_attitude → error from the angles",
            fixed(sdk_error),
            unit="°",
            note=f"euler_angle_forward ({forward.pitch_deg:.3f}°, {forward.yaw_deg:.3f}°); target ≤ 0.5°: "
            f"{'meets' if sdk_error <= 0.5 else 'MISSES'}",
        ),
    ]


def _rates_rows(quick: bool) -> list[Row]:
    rate = 20 * DEG
    with _session(setpoint_timeout_s=0.5) as (rig, _endpoint, gcs, _mav):
        clock = rig.clock
        start = clock.now()
        last_sent = start
        while clock.now() - start < 3.0:
            gcs.mav.gimbal_manager_set_attitude_send(1, 154, 0, 0, [NAN] * 4, NAN, 0.0, rate)
            last_sent = clock.now()
            time.sleep(0.05)
        poses = [p for p in rig.loop.history() if last_sent - 2.0 <= p.time <= last_sent]
        slope = (poses[-1].pan - poses[0].pan) / (poses[-1].time - poses[0].time)
        while True:
            state = rig.loop.latest_state()
            if state is not None and state.time_s > last_sent and state.servos["pan"].velocity == 0.0:
                stopped = state.time_s - last_sent
                break
            if clock.now() - last_sent > 5.0:
                raise RuntimeError("the deadman did not stop the rig within 5 s")
            time.sleep(0.002)
        decel = rate / rig.config.pan.max_accel_rad_s2
        timeout = rig.config.control.setpoint_timeout_s
        lag = 3 * rig.loop.period
    error = -slope / rate - 1
    bound = timeout + decel + lag
    return [
        Row(
            SECTION,
            "20 Hz rate stream, yaw 20 °/s: pan slope over 2 s",
            fixed(math.degrees(-slope)),
            unit="°/s",
            note=f"{error:+.2%}; target within 2 %: {'meets' if abs(error) <= 0.02 else 'MISSES'}",
        ),
        Row(
            SECTION,
            "rate stream stops → Present Velocity 0",
            fixed(stopped),
            note=f"bound: setpoint_timeout_s {timeout:g} s + deceleration {decel * 1e3:.0f} ms + the servo's lag "
            f"({lag * 1e3:.0f} ms) = {bound:.3f} s: {'meets' if stopped <= bound else 'MISSES'}",
        ),
    ]


def _lock_rows(quick: bool) -> list[Row]:
    from pantilt.mavlink import frames, load_mavutil
    from pantilt.mavlink.protocol import PITCH_LOCK, YAW_IN_EARTH_FRAME, YAW_LOCK

    mavutil = load_mavutil()
    yaw_rate = 30 * DEG
    with _session() as (rig, _endpoint, gcs, _mav):
        clock = rig.clock
        address = next(iter(gcs.clients))
        autopilot = mavutil.mavlink_connection(
            f"udpout:{address[0]}:{address[1]}", source_system=1, source_component=1
        )
        t0 = clock.now()

        def vehicle_yaw(t: float) -> float:
            return -90 * DEG + yaw_rate * (t - t0)  # −90° .. +90° in the 6 s: the pan stays within its limits

        stop = threading.Event()

        def stream() -> None:
            next_at = time.perf_counter()
            while not stop.is_set():
                t = clock.now()
                q = list(frames.euler_frd(0.0, 0.0, vehicle_yaw(t)).as_wxyz())
                autopilot.mav.autopilot_state_for_gimbal_device_send(
                    1, 154, 0, q, 0, 0, 0, 0, 0, yaw_rate, 0, 0, yaw_rate
                )
                next_at += 0.02
                time.sleep(max(next_at - time.perf_counter(), 0.0))

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        try:
            setpoint = list(frames.euler_frd(0.0, -10 * DEG, 0.0).as_wxyz())
            flags = YAW_LOCK | PITCH_LOCK | YAW_IN_EARTH_FRAME
            time.sleep(0.1)
            gcs.mav.gimbal_manager_set_attitude_send(1, 154, flags, 0, setpoint, NAN, NAN, NAN)
            time.sleep(6.0)
        finally:
            stop.set()
            thread.join()
            autopilot.close()
        poses = [p for p in rig.loop.history() if p.time >= t0 + 1.0]
    errors = []
    for pose in poses:
        earth_yaw = vehicle_yaw(pose.time) - pose.pan  # FRD yaw: the vehicle's plus the rig's (−pan)
        errors.append(math.degrees(math.remainder(earth_yaw, 2 * math.pi)))
    rms = math.sqrt(statistics.fmean(e * e for e in errors))
    worst = max(abs(e) for e in errors)
    return [
        Row(
            SECTION,
            "earth-frame lock, vehicle yawing at 30 °/s: yaw error max",
            fixed(worst),
            unit="°",
            note=f"RMS {rms:.3f}° over {len(errors)} state reads ({poses[-1].time - poses[0].time:.1f} s); "
            "AUTOPILOT_STATE_FOR_GIMBAL_DEVICE at 50 Hz with its yaw rate fed forward",
            extra={"rms_deg": rms, "reads": len(errors)},
        )
    ]


def run(quick: bool) -> list[Row]:
    parts: list[Callable[[bool], list[Row]]] = [
        _status_rate_rows,
        _latency_rows,
        _angles_rows,
        _rates_rows,
        _lock_rows,
    ]
    rows: list[Row] = []
    for part in parts:
        rows.extend(part(quick))
    return rows
