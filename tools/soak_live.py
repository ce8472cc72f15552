"""The live soak (issue 16): the live loop and the MAVLink endpoint under the first round's wire faults.

    python tools/soak.py --live [--seconds 60] [--seed N] [--quick] [--json FILE]

The rig is the built-in one on the real driver (:class:`~pantilt.bus.DynamixelBus` on ``dynamixel_sdk``) talking to
the emulator behind ``dxlsim://`` with a **manual clock** and the soak's seeded wire faults: dropped status packets,
bit-flipped status and instruction bytes (stalls are the real-time soak's: a status held back on a clock that moves
only when told would be a different fault). Around it runs :class:`~pantilt.mavlink.GimbalEndpoint` on a UDP port of
127.0.0.1, and three MAVLink clients share one link to it (as through a MAVLink router): the vehicle's autopilot
(system 1: heartbeats, ``AUTOPILOT_STATE_FOR_GIMBAL_DEVICE`` at 50 Hz while it yaws at 30 °/s), ground station A
(system 255) and ground station B (system 250), pymavlink scripts both. The clock advances one control period at a
time (``GimbalEndpoint.run_for``), so everything happens in order: a run is the same run for a seed, but for the
wire's real time per packet.

The script, in fractions of the run:

- 0.05: A takes control (``DO_GIMBAL_MANAGER_CONFIGURE`` −2 ×4, MAVSDK's way) and streams rate setpoints
  (``GIMBAL_MANAGER_SET_PITCHYAW``, angles NaN) at 20 Hz, drawn up to 1.5× the axes' max speed (those beyond it are
  refused and counted), with a heartbeat a second.
- 0.15: B, not in control, streams angle setpoints at 10 Hz and sends a ``DO_GIMBAL_MANAGER_PITCHYAW`` now and then:
  all ignored, the commands DENIED.
- 0.35: A falls silent in the middle of its stream (no message, no heartbeat): the deadman stops its rates within
  ``control.setpoint_timeout_s`` plus the deceleration, and A loses control after ``mavlink.control_timeout_s``.
- 0.55: B takes control and streams attitude setpoints, yaw locked in the earth frame while the vehicle yaws (some
  beyond the joint limits: clamped), and bad messages among them: a NaN quaternion, |q| = 1e6, rates of 1e9 rad/s, an
  unknown gimbal device id, a burst of garbage bytes.
- 0.9: B releases control.

What is checked (exit status 1 when a check fails): no goal outside the joint limits (every Goal Position the host
wrote, as the bus's observer hook reports it); no exception out of the endpoint (``run_for`` never raised, no
internal error counted); control handed over as specified (the primary controller, sampled every period, goes
nobody → A → nobody → B → nobody, A's loss within ``control_timeout_s`` plus a second of its last heartbeat); B
ignored while A had control (its setpoints counted as not in control, its commands DENIED); A's rates stopped by the
deadman in time; the faults happened (retries on the bus, failed cycles) and the loop carried on through them.
"""

from __future__ import annotations

import itertools
import logging
import math
import random
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import pantilt.sim.urlhandler  # noqa: F401  (registers dxlsim://)
from pantilt.bus import DynamixelBus
from pantilt.bus.events import BusEvent, Exchange, Retry
from pantilt.config import RigConfig, default_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.controller.loop import Cycle
from pantilt.errors import CommunicationError
from pantilt.sim.events import InstructionCorrupted, NetworkEvent, StatusSent

__all__ = ["LiveSoakOptions", "LiveSoakReport", "run_live_soak"]

BAUD = 1_000_000
A, B, VEHICLE = (255, 190), (250, 190), (1, 1)
GIMBAL = (1, 154)
DEG = math.pi / 180.0
_SAMPLES = 8


@dataclass(frozen=True)
class LiveSoakOptions:
    """What the live soak runs: ``seconds`` of the manual clock; probabilities in 0..1."""

    seconds: float = 60.0
    seed: int = 1
    drop: float = 0.05  # per status transmission
    corrupt: float = 0.01  # per status byte
    corrupt_instruction: float = 0.01  # per instruction byte
    retries: int = 8
    control_timeout_s: float = 3.0
    setpoint_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if not 10.0 <= self.seconds <= 3600.0:
            raise ValueError(f"seconds must be within 10..3600, got {self.seconds}")
        for name in ("drop", "corrupt", "corrupt_instruction"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within 0..1, got {value}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")


@dataclass
class Check:
    """One property and whether it held, with what was measured."""

    name: str
    ok: bool
    detail: str


@dataclass
class LiveSoakReport:
    """What the live soak counted, and its checks."""

    options: dict[str, Any]
    cycles: int = 0
    cycles_failed: int = 0
    goals_checked: int = 0
    goals_out_of_limits: int = 0
    retries: Counter[str] = field(default_factory=Counter)
    injected: Counter[str] = field(default_factory=Counter)
    crash: str | None = None
    control_timeline: list[tuple[float, str]] = field(default_factory=list)
    deadman_s: float | None = None
    deadman_bound_s: float = 0.0
    a_lost_control_after_s: float | None = None
    b_acks: Counter[str] = field(default_factory=Counter)
    stats: dict[str, dict[str, int]] = field(default_factory=dict)
    samples: dict[str, list[str]] = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def as_dict(self) -> dict[str, Any]:
        # (dataclasses.asdict rebuilds a Counter from its items, turning each into a key: copy by hand)
        data: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            data[f.name] = [asdict(c) for c in value] if f.name == "checks" else (
                dict(value) if isinstance(value, Counter) else value)
        data["ok"] = self.ok
        return data

    def format(self) -> str:
        lines = [
            f"live soak: {self.options['seconds']:g} s of the manual clock, {self.cycles} cycles "
            f"({self.cycles_failed} failed), {self.elapsed_s:.1f} s of wall time",
            f"  faults injected: {_inline(self.injected)}; retries on the bus: {_inline(self.retries)}",
            "  control: " + " → ".join(f"{who} at {t:.2f} s" for t, who in self.control_timeline),
            f"  endpoint ignored: {_inline(self.stats.get('ignored', {}))}",
            f"  endpoint dropped: {_inline(self.stats.get('dropped', {}))}",
        ]
        for check in self.checks:
            lines.append(f"  [{'ok' if check.ok else 'FAIL'}] {check.name}: {check.detail}")
        for what, texts in self.samples.items():
            lines.append(f"  {what}:")
            lines.extend(f"    {t}" for t in texts)
        return "\n".join(lines)


def _inline(counts: Any) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(dict(counts).items())) or "none"


def _config(opts: LiveSoakOptions) -> RigConfig:
    data = default_config().to_data()
    faults = f"drop:{opts.drop!r},corrupt:{opts.corrupt!r},corrupt_instruction:{opts.corrupt_instruction!r}"
    data["bus"].update(
        port=f"dxlsim://?ids=1,2&model=xm430-w350&baud={BAUD}&firmware=46&clock=manual&timing=instant"
        f"&faults={faults}&seed={opts.seed}",
        retries=opts.retries,
    )
    data["safety"].update(reboot_on_alert=False)
    data["control"].update(setpoint_timeout_s=opts.setpoint_timeout_s)
    data.setdefault("mavlink", {})["control_timeout_s"] = opts.control_timeout_s
    return parse_config(data, source="<live soak>")


class _Clients:
    """The autopilot and the two ground stations: pymavlink senders on one UDP link to the endpoint."""

    def __init__(self, mavutil: Any) -> None:
        self.m = mavutil.mavlink
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=A[0], source_component=A[1])
        self.port = int(self.conn.port.getsockname()[1])
        self.senders = {
            who: self.m.MAVLink(self.conn, srcSystem=who[0], srcComponent=who[1]) for who in (A, B, VEHICLE)
        }
        self.inbox: list[Any] = []

    def drain(self) -> None:
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            if msg.get_type() == "COMMAND_ACK":
                self.inbox.append(msg)

    def heartbeat(self, who: tuple[int, int]) -> None:
        m = self.m
        kind = m.MAV_TYPE_QUADROTOR if who == VEHICLE else m.MAV_TYPE_GCS
        self.senders[who].heartbeat_send(kind, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)

    def command(self, who: tuple[int, int], command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.senders[who].command_long_send(GIMBAL[0], GIMBAL[1], command, 0, *p)

    def garbage(self, rng: random.Random) -> None:
        self.conn.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))

    def close(self) -> None:
        self.conn.close()


def _vehicle_q(yaw: float) -> list[float]:
    """The vehicle's attitude (NED, FRD body), level, heading ``yaw`` (rad), as MAVLink's [w, x, y, z]."""
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def _frd_q(pitch: float, yaw: float) -> list[float]:
    """A camera attitude of ``pitch``, ``yaw`` (rad, FRD: yaw clockwise, pitch up positive) as [w, x, y, z]."""
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return [cy * cp, -sy * sp, cy * sp, sy * cp]


class _LiveSoak:
    def __init__(self, opts: LiveSoakOptions) -> None:
        self.opts = opts
        self.report = LiveSoakReport(options=asdict(opts))
        self.config = _config(opts)
        pan, tilt = self.config.pan, self.config.tilt
        self.tick_limits = {pan.id: pan.joint().tick_limits, tilt.id: tilt.joint().tick_limits}
        self.rng = random.Random(opts.seed)
        self.goals: list[tuple[float, tuple[float, float] | None]] = []  # (clock time, goal) of each cycle
        self._b_ignored_sent = 0
        self._b_commands = (0, 0)  # (B's PITCHYAW commands sent, acknowledged)

    # ------------------------------------------------------------------ the hooks

    def _bus(self, event: BusEvent) -> None:
        r = self.report
        if isinstance(event, Retry):
            r.retries[event.kind] += 1
            return
        if not isinstance(event, Exchange) or event.instruction not in ("write", "sync_write"):
            return
        goals = event.item_values.get("Goal Position") or (event.values if event.item == "Goal Position" else {})
        for servo_id, ticks in goals.items():
            r.goals_checked += 1
            lo, hi = self.tick_limits[servo_id]
            if not lo <= ticks <= hi:
                r.goals_out_of_limits += 1
                texts = r.samples.setdefault("goals out of limits", [])
                if len(texts) < _SAMPLES:
                    texts.append(f"servo {servo_id}: {ticks} ticks, limits {lo}..{hi}")

    def _network(self, event: NetworkEvent) -> None:
        if isinstance(event, InstructionCorrupted):
            self.report.injected["corrupt instruction"] += 1
        elif isinstance(event, StatusSent):
            if event.dropped:
                self.report.injected["drop"] += 1
            if event.corrupted:
                self.report.injected["corrupt status"] += 1

    def _cycle(self, cycle: Cycle) -> None:
        self.report.cycles += 1
        if cycle.error is not None:
            self.report.cycles_failed += 1
        self.goals.append((cycle.time, cycle.goal))

    # ------------------------------------------------------------------ the run

    def run(self) -> LiveSoakReport:
        started = time.perf_counter()
        # Thousands of retry warnings under these faults: counted through the bus's hook, not printed.
        logger = logging.getLogger("pantilt")
        was = logger.propagate, logger.level
        logger.propagate, logger.level = False, logging.ERROR
        try:
            return self._run(started)
        finally:
            logger.propagate, logger.level = was

    def _run(self, started: float) -> LiveSoakReport:
        from pantilt.mavlink import GimbalEndpoint, load_mavutil

        r = self.report
        mavutil = load_mavutil()
        clients = _Clients(mavutil)
        bus = DynamixelBus(self.config.bus.port, baudrate=BAUD, protocol=2, retries=self.opts.retries)
        rig = PanTiltController(self.config, bus=bus, clock=bus.clock)
        endpoint: Any = None
        try:
            network = bus.serial.network
            network.add_observer(self._network)
            bus.add_observer(self._bus)
            for attempt in range(5):
                try:
                    rig.connect()
                    break
                except CommunicationError:
                    if attempt == 4:
                        raise
            rig.loop.add_observer(self._cycle)
            endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{clients.port}")
            endpoint.start()
            try:
                self._script(rig, endpoint, clients)
            except Exception as exc:  # an exception out of the endpoint is the finding
                r.crash = f"{type(exc).__name__}: {exc}"
        finally:
            if endpoint is not None:
                r.stats = endpoint.stats.as_dict()
                endpoint.stop()
            rig.close()
            clients.close()
        r.elapsed_s = time.perf_counter() - started
        self._check(rig)
        return r

    def _script(self, rig: PanTiltController, endpoint: Any, clients: _Clients) -> None:
        opts, r, rng = self.opts, self.report, self.rng
        m = clients.m
        clock = rig.clock
        t0 = clock.now()
        period = rig.loop.period
        pan_max, tilt_max = self.config.pan.max_speed_rad_s, self.config.tilt.max_speed_rad_s
        marks = {name: t0 + f * opts.seconds for name, f in
                 (("a", 0.05), ("b", 0.15), ("a_silent", 0.35), ("b_takes", 0.55), ("b_releases", 0.9))}
        end = t0 + opts.seconds
        yaw = 0.0
        tick = 0
        primary_was: Any = None  # nobody has control at the start
        last_a_heartbeat = last_a_rates = None
        a_rates_sent = b_ignored_sent = 0
        b_commands: list[bool] = []  # per PITCHYAW command B sent: whether A had control then
        a_lost_at = end
        bad_kinds = ("nan quaternion", "huge quaternion", "huge rates", "unknown device", "garbage")
        while clock.now() < end - 1e-9:
            now = clock.now()
            # the vehicle: attitude at 50 Hz (every other 10 ms period), heartbeat at 1 Hz
            if tick % max(1, round(0.02 / period)) == 0:
                clients.senders[VEHICLE].autopilot_state_for_gimbal_device_send(
                    GIMBAL[0], GIMBAL[1], int((now - t0) * 1e6), _vehicle_q(yaw), 0, 0.0, 0.0, 0.0, 0,
                    30 * DEG, 0, 0, 30 * DEG,
                )

            def every(seconds: float, tick: int = tick) -> bool:  # once every that many seconds of the clock
                return tick % max(1, round(seconds / period)) == 0

            if every(1.0):
                clients.heartbeat(VEHICLE)
                clients.heartbeat(B)
            a_alive = marks["a"] <= now < marks["a_silent"]
            if a_alive:
                if last_a_heartbeat is None:
                    clients.heartbeat(A)
                    clients.command(A, m.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -2, -2)
                    last_a_heartbeat = now
                if every(1.0):
                    clients.heartbeat(A)
                    last_a_heartbeat = now
                if every(0.05):
                    if now < marks["a_silent"] - 1.0:
                        pitch_rate = rng.uniform(-1.5, 1.5) * tilt_max
                        yaw_rate = rng.uniform(-1.5, 1.5) * pan_max
                    else:
                        # The last second: a steady 20 °/s toward the middle of the pan range, so that the rig is
                        # turning, away from a limit, when A falls silent (the deadman has something to stop).
                        state = rig.loop.latest_state()
                        pitch_rate, yaw_rate = 0.0, math.copysign(20 * DEG, state.pan if state else 1.0)
                    clients.senders[A].gimbal_manager_set_pitchyaw_send(
                        GIMBAL[0], GIMBAL[1], 0, 0, math.nan, math.nan, pitch_rate, yaw_rate
                    )
                    a_rates_sent += 1
                    last_a_rates = now
            if marks["b"] <= now < marks["b_takes"] and every(0.1):
                # B is not in control while A has it (and A's control has not timed out): ignored
                clients.senders[B].gimbal_manager_set_pitchyaw_send(
                    GIMBAL[0], GIMBAL[1], 0, 0, rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0), math.nan, math.nan
                )
                if endpoint.control[0] == A:
                    b_ignored_sent += 1
                if every(1.0):
                    clients.command(B, m.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -10.0, 20.0, math.nan, math.nan, 0, 0)
                    b_commands.append(endpoint.control[0] == A)  # acked in order: the k-th ack is for the k-th
            if marks["b_takes"] <= now < marks["b_releases"]:
                if primary_was != B and endpoint.control[0] != B and every(0.5):
                    clients.command(B, m.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -2, -2)
                if every(0.05):
                    flags = m.GIMBAL_MANAGER_FLAGS_YAW_LOCK | m.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
                    pitch = rng.uniform(-1.2, 1.2) * math.pi / 2  # beyond the tilt limits now and then
                    q = _frd_q(pitch, rng.uniform(-math.pi, math.pi))
                    clients.senders[B].gimbal_manager_set_attitude_send(
                        GIMBAL[0], GIMBAL[1], flags, 0, q, math.nan, math.nan, math.nan
                    )
                if every(0.25):
                    bad = bad_kinds[(tick // max(1, round(0.25 / period))) % len(bad_kinds)]
                    sender = clients.senders[B]
                    if bad == "nan quaternion":
                        sender.gimbal_manager_set_attitude_send(1, 154, 0, 0, [math.nan, 0, 0, 0], *[math.nan] * 3)
                    elif bad == "huge quaternion":
                        sender.gimbal_manager_set_attitude_send(1, 154, 0, 0, [1e6, 0, 0, 0], *[math.nan] * 3)
                    elif bad == "huge rates":
                        sender.gimbal_manager_set_pitchyaw_send(1, 154, 0, 0, math.nan, math.nan, 1e9, -1e9)
                    elif bad == "unknown device":
                        sender.gimbal_manager_set_pitchyaw_send(1, 154, 0, 9, 0.1, 0.1, math.nan, math.nan)
                    else:
                        clients.garbage(rng)
            if now >= marks["b_releases"] and endpoint.control[0] == B and every(0.5):
                clients.command(B, m.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -3, -3, -3, -3)
            endpoint.run_for(period)
            clients.drain()
            primary = endpoint.control[0]
            if primary != primary_was:
                who = {A: "A", B: "B", None: "nobody"}.get(primary, str(primary))
                r.control_timeline.append((clock.now() - t0, who))
                if primary_was == A and primary != A and last_a_heartbeat is not None:
                    r.a_lost_control_after_s = clock.now() - last_a_heartbeat
                    a_lost_at = clock.now()
                primary_was = primary
            yaw += 30 * DEG * period
            tick += 1
        acks = [
            m.enums["MAV_RESULT"][ack.result].name
            for ack in clients.inbox
            if ack.command == m.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW and ack.target_system == B[0]
        ]
        # B's commands while A had control (after A's control timed out, nobody has it: B may drive then)
        r.b_acks = Counter(a for a, while_a in zip(acks, b_commands, strict=False) if while_a)
        self._b_commands = (len(b_commands), len(acks))
        self._deadman(last_a_rates, a_lost_at)
        r.samples.setdefault("counts", []).append(
            f"A sent {a_rates_sent} rate setpoints; B sent {b_ignored_sent} setpoints while A had control"
        )
        self._b_ignored_sent = b_ignored_sent

    def _deadman(self, last_rates: float | None, until: float) -> None:
        """When the goals came to rest after A's last rate setpoint: the first cycle from which on every goal is
        the one before it, until A lost control (from then on, while nobody has control, B's setpoints count)."""
        r = self.report
        if last_rates is None:
            return
        cfg = self.config
        # A's rates are taken up to the max speed (beyond it refused): from there the brake takes speed / accel.
        decel = max(cfg.pan.max_speed_rad_s / cfg.pan.max_accel_rad_s2,
                    cfg.tilt.max_speed_rad_s / cfg.tilt.max_accel_rad_s2)
        r.deadman_bound_s = self.opts.setpoint_timeout_s + decel + 3 * (1.0 / cfg.control.rate_hz)
        after = [(t, g) for t, g in self.goals if last_rates <= t < until and g is not None]
        rest = None
        for (t1, g1), (_t2, g2) in itertools.pairwise(after):
            if rest is None and g1 == g2:
                rest = t1
            elif g1 != g2:
                rest = None
        if rest is not None:
            r.deadman_s = rest - last_rates

    def _check(self, rig: PanTiltController) -> None:
        r, opts = self.report, self.opts
        stats_ignored = r.stats.get("ignored", {})
        r.checks.append(Check(
            "no goal position outside the joint limits",
            r.goals_out_of_limits == 0 and r.goals_checked > r.cycles // 2,
            f"{r.goals_checked} goals checked, {r.goals_out_of_limits} outside",
        ))
        r.checks.append(Check(
            "no exception out of the endpoint",
            r.crash is None and stats_ignored.get("internal error", 0) == 0,
            r.crash or f"{sum(stats_ignored.values())} messages ignored, none by an internal error",
        ))
        timeline = [who for _t, who in r.control_timeline]
        lost = r.a_lost_control_after_s
        handed = (
            timeline == ["A", "nobody", "B", "nobody"]
            and lost is not None
            and opts.control_timeout_s <= lost <= opts.control_timeout_s + 1.0
        )
        r.checks.append(Check(
            "control handed over as specified",
            handed,
            f"{' → '.join(timeline) or 'nobody all along'}; A lost control "
            + (f"{lost:.2f} s after its last heartbeat" if lost is not None else "never")
            + f" (control_timeout_s {opts.control_timeout_s:g})",
        ))
        not_in_control = stats_ignored.get("not in control", 0)
        denied = r.b_acks.get("MAV_RESULT_DENIED", 0)
        r.checks.append(Check(
            "B ignored while A had control",
            not_in_control >= self._b_ignored_sent > 0
            and denied >= 1
            and denied == sum(r.b_acks.values())
            and self._b_commands[0] == self._b_commands[1],
            f"{not_in_control} setpoints ignored as not in control (B sent {self._b_ignored_sent} while A had it); "
            f"B's PITCHYAW commands while A had control: {_inline(r.b_acks)} ({self._b_commands[1]} of "
            f"{self._b_commands[0]} commands acknowledged)",
        ))
        r.checks.append(Check(
            "A's rates stopped by the deadman",
            r.deadman_s is not None and opts.setpoint_timeout_s <= r.deadman_s <= r.deadman_bound_s,
            (f"at rest {r.deadman_s:.3f} s after A's last rate setpoint" if r.deadman_s is not None
             else "never at rest")
            + f", not before setpoint_timeout_s {opts.setpoint_timeout_s:g} s and within {r.deadman_bound_s:.3f} s "
            "(+ deceleration + 3 periods)",
        ))
        faulted = sum(r.injected.values())
        r.checks.append(Check(
            "the faults happened and the loop went on",
            faulted > 0 and sum(r.retries.values()) > 0 and r.cycles > 0.9 * opts.seconds * rig.config.control.rate_hz,
            f"{faulted} faults injected, {sum(r.retries.values())} retries, {r.cycles_failed} of {r.cycles} cycles "
            "failed",
        ))


def run_live_soak(opts: LiveSoakOptions) -> LiveSoakReport:
    """Run the live soak with ``opts``; the report says what was counted and which checks held."""
    return _LiveSoak(opts).run()
