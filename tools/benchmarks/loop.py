"""The live loop (issue 12): streams and rates, the deadman, setpoint latency, the loop's rate, timed moves.

All on the built-in simulated rig's settings behind ``dxlsim://…&timing=wire`` at 1 Mbps (two XM430-W350, Return
Delay Time 0; bytes readable only after their transmission time), in real time: the loop's own thread, or
``track()``'s, runs the cycles as on a real rig. Each row says what it compares with.

- **A 2 Hz stream of one far target** (pan 150°, tilt 40° from rest at 0°, 0°: the target sent every 0.5 s, as a
  slow tracker or a ground station would) against a plain ``aim`` to it (one planned move): the time from the first
  command until both axes are within 0.2° of it, the stream's from the loop's pose history, the aim's from polling
  ``state()``. Target: the stream within 10 % of the aim.
- **set_rates at 10 °/s** for 5 s (3 s with --quick), renewed every 0.1 s as a joystick would: the pan
  position's slope over the last 4 s (2 s), and Present Velocity read back (its unit is 0.229 rev/min = 1.374 °/s,
  so it can say 7 × 1.374 = 9.62 or 8 × 1.374 = 10.99 °/s, never 10: the slope is the figure, the register's mean
  is shown beside). Target: within 2 %. Then the rates stop being renewed: the time until Present Velocity reads
  0, against ``control.setpoint_timeout_s`` plus the deceleration time (10 °/s ÷ max_accel).
- **Setpoint → goal packet**: ``set_target`` from another thread while the loop's thread runs at ``rate_hz``, to
  the end of the first cycle that followed it, as the loop's public observer hook tells (perf_counter at the
  call, and in the observer: after that cycle's Goal Position Sync Write and its state read). A periodic loop
  takes a setpoint at its next cycle, so it is shown at 50 Hz and 500 Hz; the event-driven path (``track()``, a
  target written the moment it is taken) is in [controller] beside the bare SDK loop.
- **The loop's rate with health every cycle**: the thread at ``rate_hz`` = 1000 (above what the wire carries with
  a state read), following a moving target: cycles per second over the run. Target: ≥ 500 Hz.
- **aim with duration 2 s**: Moving Status of both servos polled after the move's Sync Write; each axis' arrival
  (the profile done and in position) minus 2 s. Target: within one control period (1 / control.rate_hz).
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import pantilt  # noqa: F401  (registers dxlsim://)
from benchmarks._timing import Row, fixed, percentile, stat_of
from pantilt.quaternion import Quaternion

SECTION = "loop"
BAUD = 1_000_000
DEG = math.pi / 180.0
FAR = (150.0, 40.0)  # the far target, joint degrees
ARRIVED_DEG = 0.2


def _rig(**control: Any) -> Any:
    """The built-in rig on the emulator with wire timing at 1 Mbps, connected (real time)."""
    from pantilt.config import default_config, parse_config
    from pantilt.controller import PanTiltController

    data = default_config().to_data()
    data["bus"].update(port=f"dxlsim://?ids=1,2&model=xm430-w350&baud={BAUD}&firmware=46&timing=wire", baud=BAUD)
    data["bus"]["return_delay_us"] = 0
    data["control"].update(control)
    rig = PanTiltController(parse_config(data, source="<bench>"))
    rig.connect()
    return rig


def _far_quaternion() -> Quaternion:
    # The orientation the joints (150°, 40°) give on the built-in rig: a far target in the world frame.
    return Quaternion.from_euler(FAR[0] * DEG, -FAR[1] * DEG, 0.0)


def _home(rig: Any) -> None:
    rig.move_joints(0.0, 0.0, wait=True, timeout=30.0)


def _within(pan: float, tilt: float) -> bool:
    return abs(pan - FAR[0] * DEG) <= ARRIVED_DEG * DEG and abs(tilt - FAR[1] * DEG) <= ARRIVED_DEG * DEG


def _aim_time(rig: Any) -> float:
    """Seconds from aim() to both axes within the tolerance, polling state()."""
    clock = rig.clock
    t0 = clock.now()
    rig.aim(_far_quaternion())
    while True:
        state = rig.state()
        if _within(state.pan, state.tilt):
            return clock.now() - t0
        if clock.now() - t0 > 10.0:
            raise RuntimeError("aim did not arrive within 10 s")
        time.sleep(0.002)


def _stream_time(rig: Any) -> float:
    """Seconds from the stream's first target to both axes within the tolerance (the loop's pose history)."""
    clock = rig.clock
    target = _far_quaternion()
    t0 = clock.now()

    def every_half_second() -> Iterator[object]:
        while clock.now() - t0 < 4.0:
            yield target
            time.sleep(0.5)
            state = rig.loop.latest_state()
            if state is not None and _within(state.pan, state.tilt):
                return  # arrived: the rest of the stream would only hold

    for _ in rig.track(every_half_second(), finish=False):
        pass
    for pose in rig.loop.history():
        if pose.time >= t0 and _within(pose.pan, pose.tilt):
            return float(pose.time - t0)
    raise RuntimeError("the 2 Hz stream did not arrive within 4 s")


def _stream_rows(quick: bool) -> list[Row]:
    rig = _rig()
    repeats = 1 if quick else 7
    aims, streams = [], []
    try:
        for _ in range(repeats):  # interleaved: a load change hits both alike
            _home(rig)
            aims.append(_aim_time(rig))
            _home(rig)
            streams.append(_stream_time(rig))
    finally:
        rig.close()
    aim_name = "plain aim to a far target (150°, 40°): time to within 0.2°"
    ratio = statistics.median(streams) / statistics.median(aims)
    return [
        Row(SECTION, aim_name, stat_of(aims), note="one planned move (the time-based profile)"),
        Row(
            SECTION,
            "2 Hz stream of the same target: time to within 0.2°",
            stat_of(streams),
            anchor=aim_name,
            note=f"{ratio - 1:+.1%} vs the aim; target within 10 %: {'meets' if abs(ratio - 1) <= 0.10 else 'MISSES'}",
        ),
    ]


def _rates_rows(quick: bool) -> list[Row]:
    rig = _rig(setpoint_timeout_s=0.5)
    rate = 10.0 * DEG
    clock = rig.clock
    samples: list[tuple[float, float, float]] = []
    try:
        _home(rig)
        end = clock.now() + (3.0 if quick else 5.0)
        last_set = clock.now()
        while clock.now() < end:
            rig.set_rates(rate, 0.0)
            last_set = clock.now()
            time.sleep(0.1)
            state = rig.loop.latest_state()
            if state is not None:
                samples.append((state.time_s, state.pan, state.servos["pan"].velocity))
        while True:
            state = rig.loop.latest_state()
            if state is not None and state.time_s > last_set and state.servos["pan"].velocity == 0.0:
                stopped = state.time_s - last_set
                break
            if clock.now() - last_set > 5.0:
                raise RuntimeError("the deadman did not stop the rig within 5 s")
            time.sleep(0.002)
        decel = rate / rig.config.pan.max_accel_rad_s2
        timeout = rig.config.control.setpoint_timeout_s
        period = rig.loop.period
    finally:
        rig.close()
    steady = [s for s in samples if s[0] >= samples[0][0] + 1.0]
    (t_a, p_a, _), (t_b, p_b, _) = steady[0], steady[-1]
    slope = (p_b - p_a) / (t_b - t_a)
    register = statistics.fmean(v for _, _, v in steady)
    error = slope / rate - 1
    # The goals stop within the timeout plus the deceleration; the servo trails its goals by its profile horizon
    # (two periods) and the state is read once a period.
    lag = 3 * period
    bound = timeout + decel + lag
    return [
        Row(
            SECTION,
            f"set_rates 10 °/s: position slope over {t_b - t_a:.0f} s",
            fixed(math.degrees(slope)),
            unit="°/s",
            note=f"{math.degrees(slope):.3f} °/s, {error:+.2%}; target within 2 %: "
            f"{'meets' if abs(error) <= 0.02 else 'MISSES'}; Present Velocity's mean {math.degrees(register):.2f} °/s "
            "(its unit: 1.374 °/s)",
            extra={"slope_dps": math.degrees(slope), "present_velocity_mean_dps": math.degrees(register)},
        ),
        Row(
            SECTION,
            "deadman: last set_rates → Present Velocity 0",
            fixed(stopped),
            note=f"bound: setpoint_timeout_s {timeout:g} s + deceleration {decel * 1e3:.0f} ms + the servo's lag "
            f"behind its goal and one read ({lag * 1e3:.0f} ms) = {bound:.3f} s: "
            f"{'meets' if stopped <= bound else 'MISSES'}",
        ),
    ]


def _latency(rate_hz: float, count: int) -> tuple[list[float], str]:
    """set_target → the first goal the loop writes for it (s), ``count`` times, the loop's thread at ``rate_hz``."""
    rig = _rig(rate_hz=rate_hz)
    # The loop's public cycle hook: called once a cycle's goal packet is on the wire, with the setpoint it followed.
    cycles: list[tuple[float, object]] = []
    rig.loop.add_observer(lambda cycle: cycles.append((time.perf_counter(), cycle.setpoint)))
    out = []
    try:
        targets = [(0.0, 0.0), (20.0, 5.0)]
        rig.set_joints(0.0, 0.0)
        for k in range(count):
            rig.run_for(0.35)  # at rest on the last target
            pan, tilt = targets[(k + 1) % 2]
            time.sleep(rig.loop.period * (k % 10) / 10)  # the call at every phase of the period
            before = len(cycles)
            t0 = time.perf_counter()
            rig.set_joints(pan * DEG, tilt * DEG)
            wanted = rig.loop.setpoint
            while True:
                fresh = [t for t, setpoint in cycles[before:] if setpoint is wanted]
                if fresh:
                    out.append(fresh[0] - t0)
                    break
                time.sleep(0.0002)
    finally:
        rig.close()
    return out, f"{1e3 / rate_hz:g} ms period"


def _latency_rows(quick: bool) -> list[Row]:
    rows = []
    count = 10 if quick else 60
    for rate_hz in (50.0, 500.0):
        lat, period = _latency(rate_hz, count)
        p99 = percentile(lat, 99)
        rows.append(
            Row(
                SECTION,
                f"set_target → goal packet, loop thread at {rate_hz:g} Hz",
                stat_of(lat),
                note=f"p99 {p99 * 1e3:.2f} ms; taken at the next cycle of the {period}, told after that cycle's goal "
                "packet and state read",
                extra={"p99_s": p99, "samples": len(lat)},
            )
        )
    return rows


def _loop_rate_rows(quick: bool) -> list[Row]:
    rig = _rig(rate_hz=1000.0)
    seconds = 1.0 if quick else 3.0
    try:
        clock = rig.clock
        start = clock.now()
        rig.set_path(lambda t: (0.5 * math.sin(t - start), 0.2 * math.sin(0.5 * (t - start))))
        time.sleep(0.3)  # the thread under way
        c0, t0 = rig.loop.cycles, time.perf_counter()
        reads0 = _reads(rig)
        time.sleep(seconds)
        c1, t1 = rig.loop.cycles, time.perf_counter()
        reads1 = _reads(rig)
        rig.loop.close()
    finally:
        rig.close()
    per_cycle = (t1 - t0) / (c1 - c0)
    hz = 1 / per_cycle
    return [
        Row(
            SECTION,
            "loop thread, health every cycle (rate_hz 1000, a moving path)",
            fixed(per_cycle),
            unit="Hz",
            note=f"{c1 - c0} cycles in {t1 - t0:.1f} s, {reads1 - reads0} state reads; target ≥ 500 Hz: "
            f"{'meets' if hz >= 500 else 'MISSES'}",
        )
    ]


def _reads(rig: Any) -> int:
    return len(rig.loop.history())


def _timed_move_rows(quick: bool) -> list[Row]:
    rig = _rig()
    bus = rig.bus
    ids = (rig.config.pan.id, rig.config.tilt.id)
    repeats = 2 if quick else 7
    late: dict[str, list[float]] = {"pan": [], "tilt": []}
    period = rig.loop.period
    try:
        for k in range(repeats):
            _home(rig)
            q = _far_quaternion() if k % 2 == 0 else Quaternion.from_euler(-60 * DEG, 20 * DEG, 0.0)
            t0 = time.perf_counter()
            rig.aim(q, duration=2.0)
            arrived: dict[str, float] = {}
            while len(arrived) < 2:
                status = bus.sync_read("Moving Status", list(ids))
                now = time.perf_counter()
                for axis, servo_id in zip(("pan", "tilt"), ids, strict=True):
                    done = status[servo_id] & 0x01 and not status[servo_id] & 0x02
                    if axis not in arrived and done:
                        arrived[axis] = now - t0
                if now - t0 > 6.0:
                    raise RuntimeError("the timed move did not arrive within 6 s")
            for axis in late:
                late[axis].append(arrived[axis] - 2.0)
    finally:
        rig.close()
    worst = max(abs(x) for v in late.values() for x in v)
    return [
        Row(
            SECTION,
            f"aim duration 2 s: {axis} arrival − 2 s",
            stat_of([abs(x) for x in values]) if values else fixed(0.0),
            note=f"signed {', '.join(f'{x * 1e3:+.1f}' for x in values)} ms"
            + (
                f"; worst of both {worst * 1e3:.1f} ms, target within one period ({period * 1e3:.0f} ms): "
                f"{'meets' if worst <= period else 'MISSES'}"
                if axis == "tilt"
                else ""
            ),
        )
        for axis, values in late.items()
    ]


def run(quick: bool) -> list[Row]:
    parts: list[Callable[[bool], list[Row]]] = [
        _stream_rows,
        _rates_rows,
        _latency_rows,
        _loop_rate_rows,
        _timed_move_rows,
    ]
    rows: list[Row] = []
    for part in parts:
        rows.extend(part(quick))
    return rows

