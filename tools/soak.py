#!/usr/bin/env python3
"""Fault soak: control cycles on the emulator at wire timing, with seeded faults, and checks of what must hold.

    python tools/soak.py [--cycles 100000] [--seed N] [--json FILE] [--quick] [...]
    python tools/soak.py --live [--seconds 60] [--seed N] [--json FILE] [--quick]   (tools/soak_live.py)

One control cycle is one target taken by :meth:`PanTiltController.track` → one Sync Write of both goals → one
Bulk Read of both servos' state (the tracking block, with the health checks). A cycle that fails (an error after
the bus's retries) ends the ``track`` generator; the soak logs the error and tracks on with a new one, from the
next target. The rig is the built-in one (two XM430-W350 at 1 Mbps, ``config/sim.toml``, with ``bus.retries``
and ``safety`` as below), its bus a :class:`~pantilt.bus.DynamixelBus` on the real ``dynamixel_sdk`` talking to
the emulator with ``timing=wire``: every byte arrives after its transmission time, on the real clock
(``RealClock``, speed 1), against the SDK's real-time packet timeouts. So the timeouts and the wire time are
those of a 1 Mbps bus; the cycle rate is what the host manages (a few hundred cycles a second on a shared
machine with these faults: 100 000 cycles take some minutes).

Faults (the emulator's own :class:`~pantilt.sim.network.WireFaults`, drawn from a generator seeded with
``--seed``; the run's timing still varies, so two runs with one seed differ in their details): 5 % of status
packets dropped, 1 % of the bytes on the wire bit-flipped (status bytes and instruction bytes), a status held
back 50 ms now and then (``--stall``); and, placed by cycle so that they land inside the run whatever the
machine's speed: one servo off the bus for a second at 30 % of the run (``network.remove``/``add``: it hears
and sends nothing, its motion carries on, as the ``vanish:`` fault), and one overload shutdown at 60 %
(``SimNetwork.inject_hardware_error``, as the ``hwerror:`` fault), injected once the bus is quiet (see below).

The overload is handled the explicit way (``safety.reboot_on_alert = false``, ``on_exit = "hold"``): the
controller reports the HardwareAlert (servo, cause) and stops commanding; the soak leaves the rig in that state
for ``--hold-s`` seconds and checks it (the servo in alert has dropped torque, the other one is held at rest;
every command is refused and nothing goes on the wire), then calls :meth:`PanTiltController.recover` — a Reboot
of the servo in alert, set up again — and tracking resumes.

What is checked (exit status 1 when a check fails):

- **no crash or hang**: every cycle ran, nothing but the project's bus errors came out of the controller, and a
  watchdog timer on the whole run did not fire;
- **no goal outside the limits**: every Goal Position the host put on the wire (every Write, Sync Write and
  Bulk Write, taken before the wire corrupts it) is within the joint's tick limits, while the targets overrun
  them;
- **every fault reported with servo id and kind**: each host instruction is one *attempt*; the emulator's
  injections are attributed to the attempt they hit, and the statuses the host reads to the attempt that sent
  them. Every attempt whose own answer a fault spoiled must be reported (a retry logged by the bus, or an error
  raised or logged) naming a servo the fault hit, and every report must name a servo (no "?") and be explained
  by a fault: its own, a faulty late status it read, a corrupted instruction, a bus still busy with a stall.
  A lost Sync Write has no status packet in the protocol: counted as unobservable. After a stall the host can
  run one answer behind (the SDK takes the first status from the servo it waits for, and a late one is still on
  its way): such *lagging* attempts need no report of their own faults (they surface one attempt later);
- **no answer taken from a late status of another instruction**: that lag across a change of instruction makes
  the host decode one item's bytes as another's (see the bus bug this soak found); this counts it. The overload
  is injected on a quiet bus so that its own report is not confounded with it;
- **transient faults recovered within 3 cycles**: for each fault injected while tracking, the number of failed
  cycles from the cycle in which its effect ended (a drop or a flipped byte: at once; a stall: when the held-back
  status has gone by; the vanished servo: when it is back; a fault during a longer one: when that one ended) to
  the next successful cycle;
- **the overload ends in the safe state, and the reboot resumes**: as above, then after the reboot both servos
  hold torque, neither is in alert, tracking succeeds within 3 cycles and the servos follow their goals;
- **exit behaviour**: after ``close()``, torque as ``safety.on_exit`` says.

The retries: at these rates a Bulk Read of two 30-byte statuses fails about half the time (5 % drops twice,
1 % of 60 status bytes and of 22 instruction bytes), so the bus's default of 2 retries loses about one cycle in
eight, and runs of four failed cycles happen tens of times per 100 000 cycles. With 6 retries a 100 000-cycle run
lost 2.8 % of its cycles and its worst recovery took exactly 3 (24 faults): at the edge. The soak sets
``bus.retries`` to 8 (``--retries``): about 1 % of the cycles fail (10 000 cycles: 1.3 %, the vanish
included), the worst recovery took 2, and a run of four failed cycles is rare.
"""

from __future__ import annotations

import _thread
import argparse
import faulthandler
import json
import logging
import math
import random
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pantilt  # noqa: F401  (registers dxlsim://)
from pantilt.bus import DynamixelBus
from pantilt.bus.events import BusEvent, Retry
from pantilt.config import RigConfig, default_config, parse_config
from pantilt.controller import PanTiltController, TrackStep
from pantilt.errors import (
    BusError,
    CommunicationError,
    HardwareAlert,
    HardwareErrorStatus,
    StatusErrorNumber,
)
from pantilt.protocol import BROADCAST_ID, BYTE_TIMEOUT_S, Framer, Instruction, InstructionPacket
from pantilt.quaternion import Quaternion
from pantilt.sim.events import (
    HardwareErrorInjected,
    HostWrite,
    InstructionCorrupted,
    NetworkEvent,
    StatusDiscarded,
    StatusRead,
    StatusSent,
)
from pantilt.sim.network import SimNetwork
from pantilt.sim.servo import SimServo

__all__ = ["SoakOptions", "SoakReport", "main", "run_soak"]

#: The built-in rig's port (config/sim.toml), at wire timing; the soak adds its faults and seed (:func:`_port`).
PORT = "dxlsim://?ids=1,2&model=xm430-w350&baud=1000000&firmware=46&timing=wire"
BAUD = 1_000_000
MODEL = "xm430-w350"
FIRMWARE = 46
#: An instruction sent while the bus is still busy this long with earlier transmissions (a stalled status, or the
#: answers queued behind one) gets its answers late: a timeout then is the stall's doing. Longer than any normal
#: trailing status (two 30-byte statuses after a 24-byte Sync Write take 0.84 ms at 1 Mbps), far shorter than a
#: 50 ms stall.
_BUSY_S = 0.002
_WIRE_REPORTS = ("timeout", "corrupt", "crc")
_SAMPLES = 8  # examples kept of each kind of violation


# --------------------------------------------------------------------------- options and report


@dataclass(frozen=True)
class SoakOptions:
    """What the soak runs. Probabilities in 0..1, times in seconds, positions of the events as fractions of the
    run's cycles."""

    cycles: int = 100_000
    seed: int = 1
    drop: float = 0.05  # per status transmission
    corrupt: float = 0.01  # per status byte
    corrupt_instruction: float = 0.01  # per instruction byte
    stall: float = 0.0003  # per status transmission
    stall_s: float = 0.050
    vanish_id: int = 2
    vanish_at: float = 0.3
    vanish_s: float = 1.0
    overload_id: int = 1
    overload_at: float = 0.6
    hold_s: float = 0.3  # how long the rig stays in the safe state before the reboot
    retries: int = 8
    latency_ms: float = 1.0  # as config/sim.toml: no USB adapter behind dxlsim://
    rate_hz: float = 100_000.0  # the tracking rate asked for: as fast as the wire carries the cycles
    on_exit: str = "hold"
    max_recovery_cycles: int = 3
    watchdog_s: float | None = None  # None: 30 s plus 20 ms a cycle (a 50 Hz floor)

    def __post_init__(self) -> None:
        if self.cycles < 10:
            raise ValueError(f"cycles must be at least 10, got {self.cycles}")
        for name in ("drop", "corrupt", "corrupt_instruction", "stall", "vanish_at", "overload_at"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within 0..1, got {value}")
        if not 0.0 < self.vanish_at < self.overload_at < 1.0:
            raise ValueError("need 0 < vanish_at < overload_at < 1 (the vanish comes first, then the overload)")
        if self.on_exit not in ("hold", "release"):
            raise ValueError(f"on_exit must be 'hold' or 'release', got {self.on_exit!r}")
        if self.vanish_id not in (1, 2) or self.overload_id not in (1, 2):
            raise ValueError("vanish_id and overload_id must be 1 (pan) or 2 (tilt)")

    @property
    def watchdog_budget_s(self) -> float:
        """Seconds the whole run may take before the watchdog calls it a hang."""
        return self.watchdog_s if self.watchdog_s is not None else 30.0 + 0.020 * self.cycles + self.vanish_s


@dataclass
class Check:
    """One property and whether it held, with what was measured."""

    name: str
    ok: bool
    detail: str


@dataclass
class SoakReport:
    """Everything the soak counted; ``checks`` say what held. Times in seconds, angles in degrees."""

    options: dict[str, Any]
    cycles: int = 0
    cycles_ok: int = 0
    cycles_failed: int = 0
    elapsed_s: float = 0.0
    attempts: int = 0
    injected: dict[str, int] = field(default_factory=dict)  # "kind servo N" / "corrupt_instruction <instr>"
    reported: dict[str, int] = field(default_factory=dict)  # "retry|error kind servo N"
    errors: dict[str, int] = field(default_factory=dict)  # "ErrorClass servo N"
    matrix: dict[str, int] = field(default_factory=dict)  # "injected -> reported"
    attempts_faulted: int = 0
    attempts_reported: int = 0
    attempts_lagging: int = 0
    stale_statuses_read: int = 0
    stale_misreads: int = 0  # stale statuses of another instruction, from a servo the host waited for
    stale_refusals_asked_again: int = 0  # such statuses (refusals) the bus asked again about instead of taking
    unobservable: int = 0
    unreported: int = 0
    unexplained: int = 0
    misattributed: int = 0
    reports_without_id: int = 0
    targets_beyond_limits: int = 0  # joint-angle targets outside the limits (the quaternions not counted)
    goals_checked: int = 0
    goals_out_of_limits: int = 0
    goal_extremes: dict[str, list[int]] = field(default_factory=dict)  # "servo N": [lowest, highest] ticks written
    recovery_cycles: dict[str, int] = field(default_factory=dict)  # worst per fault kind
    recovery_histogram: dict[str, int] = field(default_factory=dict)  # failed cycles -> faults
    faults_recovered: int = 0
    faults_unrecovered: int = 0
    vanish_failed_cycles: int = 0
    stall_failed_cycles_max: int = 0
    overload: dict[str, Any] = field(default_factory=dict)
    reboots: int = 0
    exit_torque: dict[str, int] = field(default_factory=dict)
    max_follow_error_deg: float = 0.0
    #: the servos' lag behind their goals late in the run, beyond what slow host steps explain (degrees)
    max_follow_error_after_reboot_deg: float = 0.0
    longest_cycle_s: float = 0.0
    warnings_other: dict[str, int] = field(default_factory=dict)
    samples: dict[str, list[str]] = field(default_factory=dict)
    crash: str | None = None
    hang: bool = False
    checks: list[Check] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every check held."""
        return bool(self.checks) and all(c.ok for c in self.checks)

    @property
    def rate_hz(self) -> float:
        """Cycles per second of real time."""
        return self.cycles / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data."""
        data = asdict(self)
        data["ok"] = self.ok
        data["rate_hz"] = self.rate_hz
        return data

    def format(self) -> str:
        """The printed report."""
        lines = [
            f"soak: {self.cycles} cycles ({self.cycles_ok} ok, {self.cycles_failed} failed) in {self.elapsed_s:.1f} s"
            f" = {self.rate_hz:.0f} cycles/s; {self.attempts} instructions on the wire",
            "faults injected:",
            *_table(self.injected),
            "reported (bus retries logged, errors raised):",
            *_table(self.reported),
            "errors out of the controller:",
            *_table(self.errors),
            "injected -> reported (first fault of the attempt, on the servo reported):",
            *_table(self.matrix),
            f"attempts: {self.attempts_faulted} with a fault, {self.attempts_reported} reported, "
            f"{self.unobservable} unobservable (a lost Sync Write), {self.attempts_lagging} answered by a stale status "
            f"({self.stale_statuses_read} stale statuses read, {self.stale_misreads} of another instruction taken, "
            f"{self.stale_refusals_asked_again} refusals asked again); "
            f"unreported {self.unreported}, unexplained {self.unexplained}, misattributed {self.misattributed}, "
            f"without servo id {self.reports_without_id}",
            f"recovery: {self.faults_recovered} faults recovered, {self.faults_unrecovered} not; worst failed cycles "
            f"by kind {self.recovery_cycles or '{}'}; histogram {self.recovery_histogram or '{}'}",
            f"vanish: {self.vanish_failed_cycles} cycles failed while the servo was off the bus; a stall cost at most "
            f"{self.stall_failed_cycles_max} failed cycles",
            f"overload: {_inline(self.overload)}",
            f"reboots sent: {self.reboots}; torque after close: {self.exit_torque}",
            f"targets beyond the limits: {self.targets_beyond_limits}; goals checked: {self.goals_checked}, out of "
            f"limits: {self.goals_out_of_limits}; lowest and highest "
            f"ticks written {self.goal_extremes}",
            f"servos following their goals: worst {self.max_follow_error_deg:.2f}°, after the reboot "
            f"{self.max_follow_error_after_reboot_deg:.2f}°; longest cycle {self.longest_cycle_s * 1000:.1f} ms",
        ]
        if self.warnings_other:
            lines += ["other warnings:", *_table(self.warnings_other)]
        for kind, texts in self.samples.items():
            lines.append(f"examples of {kind}:")
            lines += [f"  {text}" for text in texts]
        if self.crash:
            lines.append(f"crash: {self.crash}")
        lines.append("checks:")
        lines += [f"  [{'ok' if c.ok else 'FAIL'}] {c.name}: {c.detail}" for c in self.checks]
        lines.append("soak: ok" if self.ok else "soak: FAILED")
        return "\n".join(lines)


def _table(counts: dict[str, int]) -> list[str]:
    if not counts:
        return ["  (none)"]
    width = max(len(k) for k in counts)
    return [f"  {k:<{width}}  {v}" for k, v in sorted(counts.items())]


def _inline(data: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v}" for k, v in data.items()) or "(none)"


# --------------------------------------------------------------------------- the ledger: faults vs reports


@dataclass(slots=True)
class _Attempt:
    """One host instruction on the wire, what the emulator did to it and what the host reported about it."""

    seq: int
    phase: str
    cycle: int
    t: float
    label: str
    addressed: tuple[int, ...]
    expects_status: bool
    vanished: frozenset[int]
    after_corrupt: bool  # follows a corrupted instruction within the servos' byte timeout
    stale: tuple[tuple[int, int], ...]  # (attempt, servo id) of earlier statuses still on their way when sent
    busy_s: float  # how long the bus was still busy with earlier transmissions when it was sent
    wants: dict[int, int] = field(default_factory=dict)  # the parameter count of the answer asked of each servo
    corrupted: bool = False
    faults: list[tuple[str, int]] = field(default_factory=list)  # its own statuses: (kind, servo id)
    consumed: list[tuple[str, int, int]] = field(default_factory=list)  # faulty earlier statuses read meanwhile
    reports: list[tuple[str, int | None, str]] = field(default_factory=list)  # (kind, servo id, source)
    misread: list[tuple[int, str]] = field(default_factory=list)  # late statuses of another instruction taken

    @property
    def taken_stale(self) -> set[tuple[int, int]]:
        """The statuses of earlier attempts the host will take for this attempt's answers.

        The SDK waits for the servos in order and matches a status to the one it waits for by ID alone, skipping
        the others: a status of that servo still on its way from an earlier attempt (after a stall held the bus)
        is read as this attempt's answer, and the host runs one answer behind until a timeout lets the bus drain.
        """
        if not self.expects_status or not self.stale:
            return set()
        taken: set[tuple[int, int]] = set()
        pending = iter(self.stale)
        for wanted in self.addressed:
            for seq, servo_id in pending:
                if servo_id == wanted:
                    taken.add((seq, servo_id))
                    break
            else:
                break
        return taken

    @property
    def lagging(self) -> bool:
        """Whether the host will take a stale status for one of this attempt's answers."""
        return bool(self.taken_stale)


class _Ledger:
    """Attributes the emulator's fault injections and the host's reports to attempts, checks the goals written,
    and measures the recovery in cycles."""

    def __init__(self, goal_address: int, tick_limits: dict[int, tuple[int, int]], report: SoakReport) -> None:
        self.goal_address = goal_address
        self.tick_limits = tick_limits
        self.r = report
        self.framer = Framer(2)
        self.phase = "connect"
        self.seq = 0
        self.writes = 0
        self.current: _Attempt | None = None
        self.vanished: set[int] = set()
        self.last_corrupt_t = -math.inf
        self.injected: Counter[str] = Counter()
        self.reported: Counter[str] = Counter()
        self.matrix: Counter[str] = Counter()
        # the servos each recent attempt's faults hit (a lagging attempt's reports may concern them)
        self.recent: dict[int, frozenset[int]] = {}
        self.keys: dict[int, bytes] = {}  # the instruction each recent attempt sent (its frame's bytes)
        self.last_stall_end = -math.inf
        # recovery: the cycle in progress, and faults waiting for their end cycle or for a successful cycle
        self.cycle = -1
        self.in_progress = False
        self.cycle_start = 0.0
        self.last_outcome_t = -math.inf
        self.pending_end: list[tuple[str, float, int]] = []  # (kind, end time, cycle injected): stalls
        self.open: list[tuple[str, int, int]] = []  # (kind, end cycle, cycle injected)
        self.worst: dict[str, int] = {}
        self.histogram: Counter[int] = Counter()
        self.stall_cost = 0

    # ------------------------------------------------------------------ the emulator's side

    def instruction(self, raw: bytes, now: float, stale: tuple[tuple[int, int], ...], busy_s: float) -> None:
        """The host writes ``raw`` (before the wire corrupts it); ``stale``: statuses still on their way;
        ``busy_s``: how long the bus stays busy with earlier transmissions."""
        self.finish()
        self.writes += 1
        self.framer.feed(raw)
        frames = list(self.framer)
        if self.framer.pending:
            self.framer.clear()
        label, expects = "?", False
        addressed: tuple[int, ...] = ()
        wants: dict[int, int] = {}
        self.seq += 1
        for index, frame in enumerate(frames):
            packet = frame.packet
            if not isinstance(packet, InstructionPacket):
                continue
            self._check_goals(packet)
            if index == 0:
                label, addressed, expects = _describe(packet)
                wants = _wanted_params(packet)
                self.keys[self.seq] = frame.raw
        self.keys.pop(self.seq - 256, None)
        self.current = _Attempt(
            self.seq,
            self.phase,
            self.cycle,
            now,
            label,
            addressed,
            expects,
            frozenset(self.vanished),
            now - self.last_corrupt_t <= BYTE_TIMEOUT_S,
            stale,
            busy_s,
            wants=wants,
        )
        if label == "reboot":
            self.r.reboots += 1

    def instruction_corrupted(self) -> None:
        a = self.current
        if a is None:
            return
        a.corrupted = True
        self.last_corrupt_t = a.t
        self.injected[f"corrupt_instruction {a.label}"] += 1
        self._fault_for_recovery("corrupt_instruction", a.t, immediate=True)

    def status_fault(self, servo_id: int, kinds: Sequence[str], end: float) -> None:
        a = self.current
        for kind in kinds:
            if kind == "stall":
                self.last_stall_end = max(self.last_stall_end, end)
            self.injected[f"{kind} servo {servo_id}"] += 1
            if a is not None:
                a.faults.append((kind, servo_id))
            self._fault_for_recovery(kind, end, immediate=kind != "stall")

    def stale_read(
        self,
        origin: int,
        servo_id: int,
        kinds: tuple[str, ...],
        status: bytes | None = None,
        own: bytes | None = None,
    ) -> None:
        """The host read bytes of a status sent for an earlier attempt (``kinds``: what was done to it).

        ``status``: its bytes as the host gets them; ``own``: the status the servo sent for the attempt in
        progress (as sent, before the wire's faults). When given, a late status the driver does not take for the
        answer (it is corrupt, or it has not the shape of the answer: the parameter count asked for, or none with a
        refusal) is no misread, nor one that says what the attempt's own status says."""
        self.r.stale_statuses_read += 1
        a = self.current
        if a is None:
            return
        if kinds:
            a.consumed.extend((kind, servo_id, origin) for kind in kinds)
        if (origin, servo_id) in a.taken_stale and self.keys.get(origin) != self.keys.get(a.seq):
            if status is not None and not _fits(status, a.wants.get(servo_id)):
                return  # skipped by the driver, which takes a status only when it fits the question
            if status is not None and own is not None and _answer(status) == _answer(own):
                return  # taken, but it tells what the attempt's own status tells: nothing is misread
            # The host took a late status of another instruction for this one's answer: its bytes decoded as
            # other items, or its error byte for this instruction's — unless the bus, seeing a refusal from a
            # servo whose status was late a moment ago, asks again (settled when the attempt ends: see finish).
            shown = "" if status is None else f", status {status.hex(' ')}"
            a.misread.append(
                (
                    servo_id,
                    f"#{a.seq} {a.phase} {a.label} {list(a.addressed)} read servo {servo_id}'s status of attempt "
                    f"#{origin} ({self.keys.get(origin, b'').hex(' ')}{shown})",
                )
            )

    # ------------------------------------------------------------------ the host's side

    def report(self, kind: str, servo_id: int | None, source: str) -> None:
        """A fault the host reported: ``kind`` timeout/corrupt/crc/status/alert, ``source`` retry or error."""
        who = "?" if servo_id is None else str(servo_id)
        self.reported[f"{source} {kind} servo {who}"] += 1
        if servo_id is None:
            self.r.reports_without_id += 1
        if self.current is not None:
            self.current.reports.append((kind, servo_id, source))

    def finish(self) -> None:
        """Settle the attempt in progress: were its faults reported, and its reports explained?"""
        a, self.current = self.current, None
        if a is None:
            return
        r = self.r
        r.attempts += 1
        for servo_id, text in a.misread:
            # Asked again, as a refusal just after a late status (or a CRC complaint, which it may also be).
            if ("stale", servo_id, "retry") in a.reports or ("crc", servo_id, "retry") in a.reports:
                r.stale_refusals_asked_again += 1  # the bus did not take it: it asked again
                continue
            r.stale_misreads += 1
            texts = r.samples.setdefault("stale statuses of another instruction read", [])
            if len(texts) < _SAMPLES:
                texts.append(text)
        wire = [rep for rep in a.reports if rep[0] in _WIRE_REPORTS]
        own = {sid for _kind, sid in a.faults}
        vanished = set(a.addressed) & a.vanished
        hit = own | vanished | (set(a.addressed) if a.corrupted else set())
        self.recent[a.seq] = frozenset(hit)
        self.recent.pop(a.seq - 64, None)
        if a.faults or a.corrupted or vanished:
            r.attempts_faulted += 1
        if wire:
            r.attempts_reported += 1
        if not a.expects_status and a.corrupted:
            r.unobservable += 1
        # Who a report may name: a servo whose answer a fault spoiled; any servo waited for when the instruction
        # was corrupted, or when a faulty status of an earlier attempt came in its place.
        explained = own | vanished
        if a.corrupted or a.after_corrupt or a.consumed or a.busy_s > _BUSY_S:
            explained |= set(a.addressed)
        if a.lagging:
            # its answers are those of the attempts since the oldest stale status: their faults explain
            r.attempts_lagging += 1
            oldest = min(seq for seq, _ in a.stale)
            for seq in range(oldest, a.seq):
                explained |= self.recent.get(seq, frozenset())
        elif a.expects_status and (own or vanished or a.corrupted) and not wire:
            r.unreported += 1
            self._sample("unreported faults", a)
        for kind, servo_id, _source in wire:
            if servo_id is None:
                continue  # counted as a report without servo id
            if servo_id in explained:
                self.matrix[f"{self._cause(a, servo_id)} -> {kind}"] += 1
            elif not explained:
                r.unexplained += 1
                self._sample("unexplained reports", a)
            else:
                r.misattributed += 1
                self._sample("misattributed reports", a)

    @staticmethod
    def _cause(a: _Attempt, servo_id: int) -> str:
        for kind, sid in a.faults:
            if sid == servo_id:
                return kind
        if servo_id in a.vanished:
            return "vanish"
        if a.corrupted:
            return "corrupt_instruction"
        if a.consumed:
            return f"{a.consumed[0][0]} (stale status)"
        if a.busy_s > _BUSY_S:
            return "stall (bus still busy)"
        if a.after_corrupt:
            return "corrupt_instruction (previous)"
        return "earlier fault (lagging)"

    def _sample(self, what: str, a: _Attempt) -> None:
        texts = self.r.samples.setdefault(what, [])
        if len(texts) < _SAMPLES:
            texts.append(
                f"#{a.seq} {a.phase} cycle {a.cycle} t={a.t:.4f} {a.label} {list(a.addressed)} faults={a.faults} "
                f"instruction corrupted={a.corrupted} vanished={sorted(a.vanished)} stale={list(a.stale)} "
                f"consumed={a.consumed} reports={a.reports}"
            )

    # ------------------------------------------------------------------ goals

    def _check_goals(self, packet: InstructionPacket) -> None:
        goal = self.goal_address
        params = packet.params
        found: list[tuple[int, int]] = []
        inst = packet.instruction
        if inst == Instruction.SYNC_WRITE and len(params) >= 4:
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            if address <= goal and goal + 4 <= address + length:  # the goal alone, or inside a block of items
                at = goal - address
                for i in range(4, len(params) - length + 1, 1 + length):
                    value = params[i + 1 + at : i + 5 + at]
                    found.append((params[i], int.from_bytes(value, "little", signed=True)))
        elif inst == Instruction.WRITE and packet.id != BROADCAST_ID and len(params) >= 6:
            if params[0] | params[1] << 8 == goal:
                found.append((packet.id, int.from_bytes(params[2:6], "little", signed=True)))
        elif inst == Instruction.BULK_WRITE:
            i = 0
            while i + 5 <= len(params):
                sid, address, length = params[i], params[i + 1] | params[i + 2] << 8, params[i + 3] | params[i + 4] << 8
                if address == goal and length == 4:
                    found.append((sid, int.from_bytes(params[i + 5 : i + 9], "little", signed=True)))
                i += 5 + length
        extremes = self.r.goal_extremes
        for servo_id, ticks in found:
            self.r.goals_checked += 1
            seen = extremes.setdefault(f"servo {servo_id}", [ticks, ticks])
            seen[0], seen[1] = min(seen[0], ticks), max(seen[1], ticks)
            lo, hi = self.tick_limits.get(servo_id, (0, -1))
            if not lo <= ticks <= hi:
                self.r.goals_out_of_limits += 1
                texts = self.r.samples.setdefault("goals out of limits", [])
                if len(texts) < _SAMPLES:
                    where = f"{self.phase}, cycle {self.cycle}"
                    texts.append(f"servo {servo_id}: {ticks} ticks, limits {lo}..{hi} ({where})")

    # ------------------------------------------------------------------ recovery in cycles

    def _fault_for_recovery(self, kind: str, end: float, *, immediate: bool) -> None:
        if self.phase != "track":
            return  # faults while connecting, in the safe state or recovering: no tracking cycle to recover
        if immediate:
            self.open.append((kind, self.cycle if self.in_progress else self.cycle + 1, self.cycle))
        else:
            self.pending_end.append((kind, end, self.cycle))

    def fault_ended(self, kind: str, cycle: int) -> None:
        """A fault whose end the soak itself knows (the vanished servo is back, the reboot done) ended in
        ``cycle``."""
        self._rebase(cycle)
        self.open.append((kind, cycle, cycle))

    def _rebase(self, cycle: int) -> None:
        # Faults that came while a longer one lasted (a drop while a servo was off the bus or a stalled status
        # held the bus) cannot be recovered from before it ends: their recovery counts from its end.
        self.open = [(kind, max(end, cycle), injected) for kind, end, injected in self.open]

    def cycle_started(self, k: int, t: float) -> None:
        if self.pending_end:
            still = []
            for kind, end, injected in self.pending_end:
                if end > t:
                    still.append((kind, end, injected))
                else:
                    # it ended during the previous cycle, or between that one and this
                    ended = self.cycle if self.cycle_start <= end <= self.last_outcome_t and self.cycle >= 0 else k
                    self._rebase(ended)
                    self.open.append((kind, ended, injected))
            self.pending_end = still
        self.cycle = k
        self.in_progress = True
        self.cycle_start = t

    def cycle_finished(self, ok: bool, t: float) -> None:
        self.in_progress = False
        self.last_outcome_t = t
        if not ok or not self.open:
            return
        k = self.cycle
        still = []
        for kind, end_cycle, injected in self.open:
            if end_cycle > k:
                still.append((kind, end_cycle, injected))
                continue
            gap = k - end_cycle
            self.worst[kind] = max(self.worst.get(kind, 0), gap)
            self.histogram[gap] += 1
            self.r.faults_recovered += 1
            if kind == "stall":
                self.stall_cost = max(self.stall_cost, k - injected)
        self.open = still

    def unrecovered(self, last_cycle: int, limit: int) -> list[tuple[str, int, int]]:
        """Faults with no successful cycle after them, beyond ``limit`` cycles before the end."""
        # A fault whose effect outlasted the run (a stall still holding the bus at the last cycle) had no cycle to
        # recover in: like one that ended within ``limit`` cycles of the end, it cannot be judged.
        return [(kind, end, inj) for kind, end, inj in self.open if last_cycle - end > limit]


def _describe(packet: InstructionPacket) -> tuple[str, tuple[int, ...], bool]:
    """(label, ids addressed in the order they answer, whether a status comes back) of an instruction."""
    inst, params = packet.instruction, packet.params
    try:
        name = Instruction(inst).name.lower().replace("_", " ")
    except ValueError:
        name = f"instruction 0x{inst:02x}"
    if packet.id != BROADCAST_ID:
        return name, (packet.id,), True
    ids: tuple[int, ...] = ()
    if inst in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ):
        ids = tuple(params[4:])
    elif inst in (Instruction.BULK_READ, Instruction.FAST_BULK_READ):
        ids = tuple(params[0::5])
    elif inst == Instruction.SYNC_WRITE and len(params) >= 4:
        length = params[2] | params[3] << 8
        ids = tuple(params[4 :: length + 1])
    expects = inst in (
        Instruction.PING,
        Instruction.SYNC_READ,
        Instruction.FAST_SYNC_READ,
        Instruction.BULK_READ,
        Instruction.FAST_BULK_READ,
    )
    return name, ids, expects


def _wanted_params(packet: InstructionPacket) -> dict[int, int]:
    """The parameter count of the status each servo answers ``packet`` with (Protocol 2.0)."""
    inst, params = packet.instruction, packet.params
    if packet.id != BROADCAST_ID:
        if inst == Instruction.READ and len(params) == 4:
            return {packet.id: params[2] | params[3] << 8}
        return {packet.id: 3 if inst == Instruction.PING else 0}
    if inst == Instruction.SYNC_READ and len(params) >= 4:
        return dict.fromkeys(params[4:], params[2] | params[3] << 8)
    if inst == Instruction.BULK_READ:
        return {params[i]: params[i + 3] | params[i + 4] << 8 for i in range(0, len(params) - 4, 5)}
    return {}


def _fits(status: bytes, wanted: int | None) -> bool:
    """Whether the driver takes ``status`` (Protocol 2.0) for an answer of ``wanted`` parameters: intact, and that
    many parameters, or none with a refusal (an error number)."""
    frames = Framer(2, expect="status").frames(status)
    if len(frames) != 1 or not frames[0].intact or wanted is None:
        return False
    got = (status[5] | status[6] << 8) - 4
    return got == wanted or (got == 0 and bool(status[8] & 0x7F))


def _answer(status: bytes) -> bytes:
    """What a Protocol 2.0 status tells the host: its ERR byte and parameters."""
    return status[8:-2]


class _Taps:
    """What the soak observes, through the two public hooks only: the emulated network's events
    (:mod:`pantilt.sim.events`: each host instruction before the wire corrupts it, each corrupted instruction, each
    status sent with the faults that hit it, each status the host begins to read) and the bus's
    (:mod:`pantilt.bus.events`: each retry, each exchange that fails for good). The ledger gets them as they come."""

    def __init__(self, ledger: _Ledger) -> None:
        self.ledger = ledger
        # status transmissions on their way: token -> (attempt, servo id, faults done to it, bytes as queued)
        self.tags: dict[int, tuple[int, int, tuple[str, ...], bytes]] = {}
        self.sent: dict[tuple[int, int], bytes] = {}  # (attempt, servo id) -> its status as sent, the latest
        self.bus_free = -math.inf  # the end of the last transmission seen, network clock

    def network(self, event: NetworkEvent) -> None:
        led = self.ledger
        if isinstance(event, HostWrite):
            stale = tuple((tag[0], tag[1]) for token in event.queued if (tag := self.tags.get(token)) is not None)
            led.instruction(event.data, event.time, stale, event.start - event.time)
            self.bus_free = max(self.bus_free, event.end)
        elif isinstance(event, InstructionCorrupted):
            led.instruction_corrupted()
        elif isinstance(event, StatusSent):
            kinds = [k for k, hit in (("stall", event.stalled), ("drop", event.dropped), ("corrupt", event.corrupted))
                     if hit]
            if not event.dropped:
                faults = tuple(k for k in kinds if k != "drop")
                self.tags[event.token] = (led.seq, event.servo_id, faults, event.received)
            self.sent[(led.seq, event.servo_id)] = event.data
            self.sent.pop((led.seq - 64, event.servo_id), None)
            self.bus_free = max(self.bus_free, event.end)
            if kinds:
                led.status_fault(event.servo_id, kinds, event.end)
        elif isinstance(event, StatusRead):
            tag = self.tags.pop(event.token, None)
            if tag is not None and tag[0] != led.seq:
                led.stale_read(tag[0], tag[1], tag[2], tag[3], self.sent.get((led.seq, tag[1])))
        elif isinstance(event, StatusDiscarded):
            for token in event.tokens:
                self.tags.pop(token, None)
        elif isinstance(event, HardwareErrorInjected):
            for bit in HardwareErrorStatus(event.status):
                led.injected[f"{(bit.name or 'hardware error').lower()} servo {event.servo_id}"] += 1

    def bus(self, event: BusEvent) -> None:
        if isinstance(event, Retry):
            self.ledger.report(event.kind, event.servo_id, "retry")
            return
        if not event.final:
            return  # a retry follows: reported by its Retry event
        for servo_id, outcome in event.outcomes.items():
            kind = _outcome_kind(outcome)
            if kind is not None:
                self.ledger.report(kind, servo_id, "error")


def _outcome_kind(outcome: str) -> str | None:
    """The report an exchange's failed outcome makes: timeout, corrupt, crc or status (None: not a failure)."""
    if outcome in ("timeout", "corrupt"):
        return outcome
    if outcome.startswith("error "):
        return "crc" if int(outcome.split()[1]) == StatusErrorNumber.CRC else "status"
    return None  # ok, sent, alert (a hardware error is the overload's report, counted apart)


class _WarningCount(logging.Handler):
    """Counts the warnings other than the bus's retries (those come through the bus's hook)."""

    def __init__(self, other: Counter[str]) -> None:
        super().__init__(logging.WARNING)
        self.other = other

    def emit(self, record: logging.LogRecord) -> None:
        if record.name != "pantilt.bus":
            self.other[f"{record.name}: {record.getMessage()[:70]}"] += 1


# --------------------------------------------------------------------------- the targets


def _targets(seed: int, cycles: int) -> Iterator[object]:
    """An endless stream of targets: two slow sweeps that overrun both axes' limits (pan ±200°, tilt ±110°), and
    now and then a jump held for a while to a random pose, often beyond the limits; every third one as a world
    orientation (a quaternion), the others as joint angles (radians)."""
    rng = random.Random(seed ^ 0x5EED)
    # slow enough for the goals to follow within the max speed (at ~150 cycles/s), so they reach the limits
    period = max(2000, min(20_000, cycles // 3))
    k = 0
    jump: tuple[float, float] | None = None
    jump_left = 0
    while True:
        if jump_left == 0 and rng.random() < 0.01:
            jump = (math.radians(rng.uniform(-250.0, 250.0)), math.radians(rng.uniform(-130.0, 130.0)))
            jump_left = rng.randrange(20, 200)
        if jump_left:
            assert jump is not None
            pan, tilt = jump
            jump_left -= 1
        else:
            phase = 2.0 * math.pi * k / period
            pan = math.radians(200.0) * math.sin(phase)
            tilt = math.radians(110.0) * math.sin(1.7 * phase + 0.5)
        if k % 3 == 1:
            # tilt up is a negative pitch of the boresight (CONVENTIONS: x forward, z up)
            yield Quaternion.from_euler(pan, -tilt, 0.0)
        else:
            yield (pan, tilt)
        k += 1


# --------------------------------------------------------------------------- the run


class _Watchdog:
    """Interrupts the main thread (KeyboardInterrupt) when the run takes longer than its budget."""

    def __init__(self, budget_s: float) -> None:
        self.fired = False
        self._timer = threading.Timer(budget_s, self._fire)
        self._timer.daemon = True

    def _fire(self) -> None:
        self.fired = True
        _thread.interrupt_main()

    def __enter__(self) -> _Watchdog:
        self._timer.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._timer.cancel()


def _config(opts: SoakOptions) -> RigConfig:
    data = default_config().to_data()
    data["bus"].update(port=PORT, retries=opts.retries, latency_ms=opts.latency_ms)
    data["safety"].update(on_exit=opts.on_exit, reboot_on_alert=False)
    return parse_config(data, source="<soak>")


class _Soak:
    def __init__(self, opts: SoakOptions, progress: Any = None) -> None:
        self._last_step_time: float | None = None
        self.opts = opts
        self.progress = progress
        self.report = SoakReport(options=asdict(opts))
        self.config = _config(opts)
        joints = {self.config.pan.id: self.config.pan.joint(), self.config.tilt.id: self.config.tilt.joint()}
        self.joints = joints
        self.limits = (self.config.pan.joint().limits, self.config.tilt.joint().limits)  # radians
        goal = joints[self.config.pan.id].model.item("Goal Position")
        self.other: Counter[str] = Counter()
        self.ledger = _Ledger(goal.address, {i: j.tick_limits for i, j in joints.items()}, self.report)
        self.taps = _Taps(self.ledger)
        # the emulated rig behind the bus's port: set when the port opens (run)
        self.network: SimNetwork | None = None
        self.servos: dict[int, SimServo] = {}
        self.errors: Counter[str] = Counter()
        self.taken = 0  # targets taken = cycles started
        self.pending = False  # a cycle started and not settled
        self.vanish_cycle = round(opts.vanish_at * opts.cycles)
        self.overload_cycle = round(opts.overload_at * opts.cycles)
        self.vanish_end: float | None = None
        self.vanish_started: int | None = None
        self.after_reboot: int | None = None  # the first cycle after the reboot
        self.overload_t: float | None = None
        self.cycle_t0 = 0.0
        self.overload_ok: list[str] = []
        self.overload_bad: list[str] = []

    # ------------------------------------------------------------------ the stream the controller tracks

    def quiet(self) -> bool:
        """Nothing on its way to the host and the bus free, and no stall for a while (no late answers pending)."""
        assert self.network is not None
        now = self.network.clock.now()
        return self.network.pending() == 0 and self.taps.bus_free <= now and now - self.ledger.last_stall_end > 0.1

    def stream(self) -> Iterator[object]:
        opts = self.opts
        network = self.network
        assert network is not None
        targets = _targets(opts.seed, opts.cycles)
        while self.taken < opts.cycles:
            k = self.taken
            now = network.clock.now()
            if k == self.vanish_cycle:
                network.remove(self.servos[opts.vanish_id])
                self.ledger.vanished.add(opts.vanish_id)
                self.ledger.injected[f"vanish servo {opts.vanish_id}"] += 1
                self.vanish_end = now + opts.vanish_s
                self.vanish_started = k
            elif self.vanish_end is not None and now >= self.vanish_end:
                network.add(self.servos[opts.vanish_id])
                self.ledger.vanished.discard(opts.vanish_id)
                self.vanish_end = None
                self.ledger.fault_ended("vanish", k)
                assert self.vanish_started is not None
                self.report.vanish_failed_cycles = k - self.vanish_started
            if k >= self.overload_cycle and self.overload_t is None and self.quiet():
                # On a quiet bus: with a stall's late answers still coming, the alert's Hardware Error Status read
                # can take one of them for its answer (the stale-status bug the soak reports), and decode it.
                network.inject_hardware_error(opts.overload_id, HardwareErrorStatus.OVERLOAD)
                self.overload_t = now
                self.overload_cycle = k
            self.taken += 1
            self.pending = True
            if self.progress is not None and self.taken % max(1, opts.cycles // 10) == 0:
                self.progress(self.taken, self.report)
            self.ledger.cycle_started(k, now)
            self.cycle_t0 = time.perf_counter()
            target = next(targets)
            if isinstance(target, tuple) and not (
                self.limits[0][0] <= target[0] <= self.limits[0][1]
                and self.limits[1][0] <= target[1] <= self.limits[1][1]
            ):
                self.report.targets_beyond_limits += 1
            yield target

    def settle(self, ok: bool) -> None:
        if not self.pending:
            return
        self.pending = False
        r = self.report
        if ok:
            r.cycles_ok += 1
        else:
            r.cycles_failed += 1
        r.longest_cycle_s = max(r.longest_cycle_s, time.perf_counter() - self.cycle_t0)
        assert self.network is not None
        self.ledger.cycle_finished(ok, self.network.clock.now())

    # ------------------------------------------------------------------ the run

    def run(self) -> SoakReport:
        opts, r = self.opts, self.report
        logger = logging.getLogger("pantilt")
        tap = _WarningCount(self.other)
        old_level, old_propagate = logger.level, logger.propagate
        logger.addHandler(tap)
        logger.setLevel(logging.WARNING)
        logger.propagate = False  # tens of thousands of retry warnings: counted, not printed
        start = time.perf_counter()
        rig: PanTiltController | None = None
        try:
            with _Watchdog(opts.watchdog_budget_s) as watchdog:
                try:
                    bus = DynamixelBus(
                        _port(opts), baudrate=BAUD, protocol=2, latency_ms=opts.latency_ms, retries=opts.retries
                    )
                    self.network = bus.serial.network  # the port's other end: the emulated rig
                    assert self.network is not None
                    self.servos = {servo.id: servo for servo in self.network.servos}
                    self.network.add_observer(self.taps.network)
                    bus.add_observer(self.taps.bus)
                    rig = PanTiltController(self.config, bus=bus)
                    self._connect(rig)
                    self._track(rig)
                    # The live loop follows the last target until told otherwise: end its thread here, so that
                    # every exchange of the tracking phase is over (and accounted) before the phase is closed.
                    rig.loop.close()
                    self.ledger.finish()
                    self.ledger.phase = "close"
                    rig.close()
                    self.ledger.finish()
                    r.exit_torque = {f"servo {i}": s.value("Torque Enable") for i, s in sorted(self.servos.items())}
                except KeyboardInterrupt:
                    if not watchdog.fired:
                        raise
                    r.hang = True
                    r.crash = f"watchdog: the run took longer than {opts.watchdog_budget_s:.0f} s"
                    r.samples["hang"] = traceback.format_exc().splitlines()[-12:]
                except Exception as exc:  # a crash is a finding: record it, fail the check
                    r.crash = f"{type(exc).__name__}: {exc}"
                    r.samples["crash"] = traceback.format_exc().splitlines()[-16:]
        finally:
            if rig is not None and r.crash is not None:
                try:
                    rig.close()
                except Exception as exc:  # the run has failed already; say so, and carry on to the report
                    r.samples.setdefault("close after the crash", []).append(f"{type(exc).__name__}: {exc}")
            logger.removeHandler(tap)
            logger.setLevel(old_level)
            logger.propagate = old_propagate
        r.elapsed_s = time.perf_counter() - start
        r.cycles = r.cycles_ok + r.cycles_failed
        self._summarise()
        self._check()
        return r

    def _connect(self, rig: PanTiltController) -> None:
        for attempt in range(5):
            try:
                rig.connect()
                return
            except HardwareAlert:
                raise
            except BusError as exc:  # under these faults even 7 tries can all fail, now and then
                self._error(exc)
                if attempt == 4:
                    raise

    def _error(self, exc: BaseException) -> None:
        """An error out of the controller (its report to the ledger came with the bus's exchange that failed)."""
        servo_id = getattr(exc, "servo_id", None)
        who = "?" if servo_id is None else str(servo_id)
        self.errors[f"{type(exc).__name__} servo {who}"] += 1

    def _track(self, rig: PanTiltController) -> None:
        opts = self.opts
        self.ledger.phase = "track"
        stream = self.stream()
        followed_after = opts.cycles - max(10, opts.cycles // 20)  # the last 5 % of the run
        while self.taken < opts.cycles or self.pending:
            try:
                for step in rig.track(stream, rate_hz=opts.rate_hz, finish=False):
                    self.settle(True)
                    self._follow(step, late=self.after_reboot is not None and self.taken > followed_after)
                if self.taken >= opts.cycles:
                    break
            except HardwareAlert as alert:
                self._error(alert)
                self.settle(False)
                self._overload(rig, alert)
            except BusError as exc:
                self._error(exc)
                self.settle(False)

    def _follow(self, step: TrackStep, *, late: bool) -> None:
        previous, self._last_step_time = self._last_step_time, step.time_s
        state = step.state
        if state is None:
            return
        error = max(abs(state.pan - step.goal[0]), abs(state.tilt - step.goal[1]))
        deg = math.degrees(error)
        r = self.report
        r.max_follow_error_deg = max(r.max_follow_error_deg, deg)
        if late:
            # The servos trail a goal by up to the two steps of their profile horizon at max speed: a host that
            # was slow to run a step (a loaded machine) lets the goal run that much further ahead. What counts is
            # the lag beyond that, which no scheduling explains.
            step_s = 0.0 if previous is None else max(0.0, step.time_s - previous)
            excused = 2.0 * step_s * max(math.degrees(a.max_speed_rad_s) for a in (self.config.pan, self.config.tilt))
            r.max_follow_error_after_reboot_deg = max(r.max_follow_error_after_reboot_deg, deg - excused)

    # ------------------------------------------------------------------ the persistent fault

    def _overload(self, rig: PanTiltController, alert: HardwareAlert) -> None:
        """The persistent fault: check the safe state it leaves, then reboot (recover) and resume."""
        opts, r = self.opts, self.report
        ok, bad = self.overload_ok, self.overload_bad
        r.overload["alert"] = alert.message_for_user
        r.overload["cycle injected"] = self.overload_cycle
        r.overload["cycle reported"] = self.ledger.cycle
        (ok if alert.servo_id == opts.overload_id else bad).append(f"the alert names servo {alert.servo_id}")
        (ok if rig.fault is alert else bad).append("the controller holds the fault")
        if self.overload_t is None:
            bad.append("an alert before the overload was injected")
        elif self.ledger.cycle - self.overload_cycle > opts.max_recovery_cycles:
            bad.append(f"reported {self.ledger.cycle - self.overload_cycle} cycles after the overload")
        self.ledger.finish()
        self.ledger.phase = "safe state"
        writes = self.ledger.writes
        refused = tries = 0
        commands = (
            lambda: next(iter(rig.track(self.stream(), rate_hz=opts.rate_hz))),
            lambda: rig.move_joints(0.0, 0.0),
            lambda: rig.nudge(0.1, 0.1),
        )
        deadline = time.perf_counter() + opts.hold_s
        while True:
            for command in commands:
                tries += 1
                try:
                    command()
                except HardwareAlert as again:
                    refused += again.servo_id == opts.overload_id
            if time.perf_counter() >= deadline:
                break
            time.sleep(opts.hold_s / 20)
        r.overload["commands refused"] = f"{refused} of {tries}"
        (ok if refused == tries else bad).append(f"{refused} of {tries} commands refused")
        silent = self.ledger.writes == writes
        (ok if silent else bad).append(
            "nothing written while faulted" if silent else f"{self.ledger.writes - writes} packets while faulted"
        )
        # The cause: decoded with the alert (the bus reads Hardware Error Status). When that read failed too
        # (a stall outlasts every retry of one exchange), the bus logged it naming the servo and the alert says
        # "status not read": the cause is then asked of the controller, as an application would.
        cause = alert.status
        if HardwareErrorStatus.OVERLOAD not in cause:
            axis = "pan" if opts.overload_id == self.config.pan.id else "tilt"
            for _ in range(5):
                try:
                    cause = rig.hardware_errors()[axis]
                    break
                except CommunicationError as exc:
                    self._error(exc)
            r.overload["cause read afterwards (hardware_errors)"] = repr(cause)
        (ok if HardwareErrorStatus.OVERLOAD in cause else bad).append(f"cause {cause!r}")
        # The other servo was braked (when the brake got through the faults) or goes on to its last tracking goal,
        # a few cycles ahead: either way it comes to rest, held. Its state is read from the emulator, not the wire.
        faulted, other = self.servos[opts.overload_id], self.servos[3 - opts.overload_id]
        settle = time.perf_counter() + 2.0
        while True:
            faulted.update()
            other.update()
            if not other.value("Moving") or time.perf_counter() > settle:
                break
            time.sleep(0.01)
        state = {
            "torque": faulted.value("Torque Enable"),
            "error": faulted.value("Hardware Error Status"),
            "other torque": other.value("Torque Enable"),
            "other moving": other.value("Moving"),
        }
        r.overload["safe state"] = state
        (ok if state["torque"] == 0 else bad).append("the servo in alert has dropped torque")
        (ok if state["error"] & HardwareErrorStatus.OVERLOAD else bad).append("it reads overload")
        (ok if state["other torque"] == 1 and state["other moving"] == 0 else bad).append("the other is held at rest")
        # the reboot: recover() reboots the servo in alert and sets it up again
        self.ledger.phase = "recover"
        calls = 0
        while calls < 5:
            calls += 1
            try:
                rig.recover()
                break
            except HardwareAlert as exc:
                self._error(exc)
                bad.append(f"recover: {exc}")
                break
            except BusError as exc:  # the faults go on: a recover can fail like any exchange; try again
                self._error(exc)
        r.overload["recover calls"] = calls
        self.ledger.finish()
        after = {}
        for servo_id, servo in sorted(self.servos.items()):
            servo.update()
            after[f"servo {servo_id} torque, error"] = (
                servo.value("Torque Enable"),
                servo.value("Hardware Error Status"),
            )
        r.overload["after the reboot"] = after
        (ok if rig.fault is None else bad).append("the fault is cleared")
        (ok if all(v == (1, 0) for v in after.values()) else bad).append("both servos hold torque after the reboot")
        self.ledger.phase = "track"
        self.after_reboot = self.taken
        self.ledger.fault_ended("reboot", self.taken)

    # ------------------------------------------------------------------ summary and checks

    def _summarise(self) -> None:
        r, led = self.report, self.ledger
        r.injected = dict(led.injected)
        r.reported = dict(led.reported)
        r.errors = dict(self.errors)
        r.matrix = dict(led.matrix)
        r.recovery_cycles = dict(led.worst)
        r.recovery_histogram = {str(k): v for k, v in sorted(led.histogram.items())}
        r.stall_failed_cycles_max = led.stall_cost
        r.warnings_other = dict(self.other)
        late = led.unrecovered(r.cycles - 1, self.opts.max_recovery_cycles)
        r.faults_unrecovered = len(late)
        if late:
            r.samples["not recovered"] = [f"{kind} ended in cycle {end} (injected in {i})" for kind, end, i in late[:8]]
        if self.overload_bad:
            r.overload["problems"] = list(self.overload_bad)

    def _check(self) -> None:
        opts, r = self.opts, self.report
        checks = r.checks
        checks.append(
            Check(
                "no crash or hang",
                r.crash is None and not r.hang and r.cycles == opts.cycles,
                r.crash
                or f"{r.cycles} of {opts.cycles} cycles, longest {r.longest_cycle_s * 1000:.0f} ms, watchdog "
                f"{opts.watchdog_budget_s:.0f} s",
            )
        )
        checks.append(
            Check(
                "no goal position outside the joint limits",
                r.goals_out_of_limits == 0 and r.goals_checked >= opts.cycles // 2,
                f"{r.goals_checked} goals checked, {r.goals_out_of_limits} outside",
            )
        )
        wanted = {
            "drop": opts.drop,
            "corrupt": opts.corrupt,
            "stall": opts.stall,
            "corrupt_instruction": opts.corrupt_instruction,
            "vanish": 1.0,
            "overload": 1.0,
        }
        missing = [k for k, p in wanted.items() if p > 0 and not any(n.split()[0] == k for n in r.injected)]
        faithful = (
            r.unreported == 0
            and r.unexplained == 0
            and r.misattributed == 0
            and r.reports_without_id == 0
            and not missing
        )
        checks.append(
            Check(
                "every fault reported with servo id and kind",
                faithful,
                f"{r.attempts_faulted} faulted attempts: {r.unreported} unreported, {r.unexplained} reports "
                f"unexplained, {r.misattributed} naming a servo the fault did not hit, {r.reports_without_id} "
                "without servo id" + (f"; never injected: {', '.join(missing)}" if missing else ""),
            )
        )
        checks.append(
            Check(
                "no answer taken from a late status of another instruction",
                r.stale_misreads == 0,
                f"{r.stale_misreads} such statuses read by the host as an answer ({r.stale_statuses_read} late "
                f"statuses read in all, {r.attempts_lagging} attempts answered by one, "
                f"{r.stale_refusals_asked_again} late refusals the bus asked again about)",
            )
        )
        worst = max(r.recovery_cycles.values(), default=0)
        checks.append(
            Check(
                f"transient faults recovered within {opts.max_recovery_cycles} cycles",
                worst <= opts.max_recovery_cycles and r.faults_unrecovered == 0 and r.faults_recovered > 0,
                f"{r.faults_recovered} faults, worst {worst} failed cycles after the fault ended, "
                f"{r.faults_unrecovered} not recovered",
            )
        )
        follow_ok = r.max_follow_error_after_reboot_deg <= _FOLLOW_LIMIT_DEG
        checks.append(
            Check(
                "the overload ends in the safe state, and the reboot resumes",
                bool(self.overload_ok)
                and not self.overload_bad
                and r.reboots >= 1
                and follow_ok
                and self.after_reboot is not None,
                "; ".join(self.overload_ok + [f"PROBLEM {b}" for b in self.overload_bad])
                + f"; {r.reboots} reboot(s); following within {r.max_follow_error_after_reboot_deg:.1f}° at the end",
            )
        )
        want = 1 if opts.on_exit == "hold" else 0
        checks.append(
            Check(
                f"exit behaviour (on_exit = {opts.on_exit})",
                bool(r.exit_torque) and all(v == want for v in r.exit_torque.values()),
                f"torque after close {r.exit_torque}",
            )
        )


#: After the reboot the servos must follow their goals again: the goal leads the position by about a profile
#: horizon (two cycles) at up to the max speed, and by up to two failed cycles' worth after a failure.
_FOLLOW_LIMIT_DEG = 10.0


def _port(opts: SoakOptions) -> str:
    """The rig's port with the soak's wire faults (the emulator's own WireFaults) and their seed."""
    faults = (
        f"drop:{opts.drop!r},corrupt:{opts.corrupt!r},corrupt_instruction:{opts.corrupt_instruction!r},"
        f"stall:{opts.stall!r}:{opts.stall_s!r}"
    )
    return f"{PORT}&faults={faults}&seed={opts.seed}"


def run_soak(opts: SoakOptions, progress: Any = None) -> SoakReport:
    """Run the soak with ``opts``; the report says what was counted and which checks held."""
    return _Soak(opts, progress).run()


# --------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    d = SoakOptions()
    p = argparse.ArgumentParser(
        prog="soak.py",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--cycles", type=int, default=d.cycles, help="control cycles to run")
    p.add_argument("--quick", action="store_true", help="10 000 cycles, the servo off the bus for 0.5 s")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the faults and of the targets")
    p.add_argument("--json", type=Path, help="write the report as JSON to this file")
    p.add_argument("--drop", type=float, default=d.drop, help="probability a status packet is lost")
    p.add_argument("--corrupt", type=float, default=d.corrupt, help="probability a status byte has a bit flipped")
    p.add_argument(
        "--corrupt-instruction",
        type=float,
        default=d.corrupt_instruction,
        help="probability an instruction byte has a bit flipped",
    )
    p.add_argument("--stall", type=float, default=d.stall, help="probability a status is held back")
    p.add_argument("--stall-s", type=float, default=d.stall_s, help="how long a stalled status is held back")
    p.add_argument("--vanish-s", type=float, default=d.vanish_s, help="how long a servo is off the bus")
    p.add_argument("--hold-s", type=float, default=d.hold_s, help="how long the rig stays faulted before the reboot")
    p.add_argument("--retries", type=int, default=d.retries, help="bus.retries")
    p.add_argument("--on-exit", choices=("hold", "release"), default=d.on_exit, help="safety.on_exit")
    p.add_argument("--watchdog-s", type=float, help="call the run hung after this long (default: from the cycles)")
    p.add_argument(
        "--live",
        action="store_true",
        help="the live soak instead: the live loop and the MAVLink endpoint, two ground stations contending for "
        "control and a vehicle's attitude at 50 Hz, on a manual clock (see tools/soak_live.py); needs pymavlink",
    )
    p.add_argument("--seconds", type=float, help="--live: seconds of the manual clock (default 60, --quick 15)")
    return p


def _main_live(args: argparse.Namespace) -> int:
    from soak_live import LiveSoakOptions, run_live_soak

    defaults = LiveSoakOptions()
    seconds = args.seconds if args.seconds is not None else 15.0 if args.quick else defaults.seconds
    try:
        opts = LiveSoakOptions(
            seconds=seconds,
            seed=args.seed,
            drop=args.drop,
            corrupt=args.corrupt,
            corrupt_instruction=args.corrupt_instruction,
            retries=args.retries,
        )
    except ValueError as exc:
        print(f"soak.py: {exc}", file=sys.stderr)
        return 2
    print(f"live soak: {opts.seconds:g} s of the manual clock, seed {opts.seed}, drop {opts.drop:g}, corrupt "
          f"{opts.corrupt:g} (status bytes) and {opts.corrupt_instruction:g} (instruction bytes)", flush=True)
    report = run_live_soak(opts)
    print(report.format())
    if args.json:
        args.json.write_text(json.dumps(report.as_dict(), indent=2, default=str) + "\n")
    return 0 if report.ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.live:
        return _main_live(args)
    cycles = 10_000 if args.quick and args.cycles == SoakOptions().cycles else args.cycles
    vanish_s = 0.5 if args.quick and args.vanish_s == SoakOptions().vanish_s else args.vanish_s
    try:
        opts = SoakOptions(
            cycles=cycles,
            seed=args.seed,
            drop=args.drop,
            corrupt=args.corrupt,
            corrupt_instruction=args.corrupt_instruction,
            stall=args.stall,
            stall_s=args.stall_s,
            vanish_s=vanish_s,
            hold_s=args.hold_s,
            retries=args.retries,
            on_exit=args.on_exit,
            watchdog_s=args.watchdog_s,
        )
    except ValueError as exc:
        print(f"soak.py: {exc}", file=sys.stderr)
        return 2
    # A last resort should the watchdog's KeyboardInterrupt never be delivered (a hang inside C code).
    faulthandler.dump_traceback_later(opts.watchdog_budget_s + 60.0, exit=True)
    print(
        f"soak: {opts.cycles} cycles, seed {opts.seed}, 1 Mbps wire timing, drop {opts.drop:g}, corrupt "
        f"{opts.corrupt:g} (status bytes) and {opts.corrupt_instruction:g} (instruction bytes), stall "
        f"{opts.stall:g} x {opts.stall_s * 1000:g} ms, servo {opts.vanish_id} off the bus {opts.vanish_s:g} s at "
        f"{opts.vanish_at:.0%}, overload of servo {opts.overload_id} at {opts.overload_at:.0%}, retries {opts.retries}",
        flush=True,
    )
    started = time.perf_counter()

    def progress(done: int, report: SoakReport) -> None:
        elapsed = time.perf_counter() - started
        print(
            f"  {done}/{opts.cycles} cycles, {report.cycles_failed} failed, {elapsed:.0f} s, "
            f"{done / elapsed if elapsed else 0:.0f} cycles/s",
            file=sys.stderr,
            flush=True,
        )

    report = run_soak(opts, progress)
    faulthandler.cancel_dump_traceback_later()
    print(report.format())
    if args.json:
        args.json.write_text(json.dumps(report.as_dict(), indent=2, default=str) + "\n")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
