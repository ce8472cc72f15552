"""Fuzzing: random and mutated inputs at every place where data enters pantilt.

Each property feeds random input, or valid input (packets, status replies, configs, stream lines, targets)
mutated byte by byte (flips, drops, duplicates, insertions, truncations, garbage around it) or with its values
swapped for values of other types, into one entry point, and asserts that only the project's documented errors
come out (``pantilt.errors``), that nothing hangs (pytest-timeout is on), and where it matters that the result is
still right: a valid packet after garbage is still answered, a status that passed its CRC carries the true value,
a solved target is within the limits, and no Goal Position outside a joint's tick limits ever reaches the bus.

Example counts are small so that each property takes a few seconds at most; ``HYPOTHESIS_PROFILE=thorough``
runs the profile's count instead. Inputs that hit a known bug of another module are kept out of the broad
properties and pinned by a test of their own, marked ``xfail(strict=True)`` with the bug in its reason: when the
bug is fixed, that test passes, fails as XPASS, and the marker (and the exclusion here) should go.
"""

from __future__ import annotations

import contextlib
import datetime
import itertools
import json
import math
import os
import random
import string
import struct
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import pytest
from _fakes import ScriptedPort
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import pantilt.bus.dynamixel as dxl
from pantilt.bus import MockBus
from pantilt.bus.dynamixel import DynamixelBus
from pantilt.clock import ManualClock
from pantilt.config import RigConfig, default_config, load_config, loads_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.errors import (
    ConfigError,
    CorruptPacket,
    HardwareAlert,
    InputError,
    NoSuchServo,
    ServoMismatch,
    ServoStatusError,
    Timeout,
)
from pantilt.kinematics import JointTarget, PanTiltGeometry
from pantilt.models import get_model
from pantilt.protocol import (
    BROADCAST_ID,
    Framer,
    Instruction,
    StatusPacket,
    decode_fast_status,
    decode_instruction,
    decode_status,
    encode_fast_status,
    encode_instruction,
    encode_status,
    stuff,
    unstuff,
)
from pantilt.quaternion import Quaternion
from pantilt.sim.network import SimNetwork, WireFaults, build_network, parse_ids
from pantilt.sim.servo import SimServo
from pantilt.sim.urlhandler.protocol_dxlsim import network_from_url, parse_url

REPO = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO / "config"

THOROUGH = os.environ.get("HYPOTHESIS_PROFILE") == "thorough"


def fuzz(examples: int) -> settings:
    """``examples`` per property by default (a few seconds); the profile's count when it is ``thorough``."""
    return settings(
        max_examples=settings().max_examples if THOROUGH else examples,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# =========================================================================== mutations


MUTATION_KINDS = ("flip", "set", "drop", "dup", "insert", "truncate", "splice", "prefix", "append", "swap", "repeat")


@st.composite
def mutations(draw: st.DrawFn, max_ops: int = 3) -> list[tuple[str, int, int, bytes]]:
    """A list of byte-level edits, applied by :func:`mutate` (positions wrap around the data's length)."""
    ops = []
    for _ in range(draw(st.integers(1, max_ops))):
        kind = draw(st.sampled_from(MUTATION_KINDS))
        ops.append((kind, draw(st.integers(0, 1 << 16)), draw(st.integers(1, 255)), draw(st.binary(max_size=24))))
    return ops


def mutate(data: bytes, ops: list[tuple[str, int, int, bytes]]) -> bytes:
    out = bytearray(data)
    for kind, pos, value, blob in ops:
        if not out:
            out = bytearray(blob)
            continue
        i = pos % len(out)
        if kind == "flip":
            out[i] ^= value  # value != 0: the byte changes
        elif kind == "set":
            out[i] = value
        elif kind == "drop":
            del out[i]
        elif kind == "dup":
            out.insert(i, out[i])
        elif kind == "insert":
            out.insert(i, value)
        elif kind == "truncate":
            del out[i:]
        elif kind == "splice":
            out[i : i + len(blob)] = blob
        elif kind == "prefix":
            out[:0] = blob
        elif kind == "append":
            out += blob
        elif kind == "swap":
            j = value % len(out)
            out[i], out[j] = out[j], out[i]
        elif kind == "repeat":
            out += bytes(out)
    return bytes(out)


def chunked(data: bytes, cuts: list[int]) -> Iterator[bytes]:
    """``data`` split at the given positions (taken modulo its length), as a host's reads would split it."""
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    for a, b in itertools.pairwise(points):
        yield data[a:b]


# Header-like fragments: garbage that looks like the start of a packet is the hard case for a framer.
P2_FRAGMENTS = [b"\xff", b"\xff\xff", b"\xff\xff\xfd", b"\xff\xff\xfd\x00", b"\xff\xff\xfd\x00\x01", b"\xfd\xfd"]
P1_FRAGMENTS = [b"\xff", b"\xff\xff", b"\xff\xff\x01", b"\xff\xff\x01\x04"]

ids_p2 = st.sampled_from([0, 1, 2, 3, 0x7F, 0xFC, BROADCAST_ID]) | st.integers(0, 0xFC)
ids_p1 = st.sampled_from([0, 1, 2, 3, 0xFD, BROADCAST_ID]) | st.integers(0, 0xFD)
instruction_codes = st.sampled_from([int(i) for i in Instruction]) | st.integers(0, 255)
params = st.binary(max_size=40) | st.sampled_from([b"\xff\xff\xfd", b"\xff\xff\xfd\xfd", b"\xff\xff\xfd\x00\x01"])


@st.composite
def valid_instruction(draw: st.DrawFn, protocol: int) -> bytes:
    servo_id = draw(ids_p2 if protocol == 2 else ids_p1)
    # 0x55 is the status "instruction": in Protocol 2.0 such a packet is a status, not an instruction
    code = draw(instruction_codes.filter(lambda c: protocol == 1 or c != Instruction.STATUS))
    return encode_instruction(servo_id, code, draw(params), protocol=protocol)


@st.composite
def valid_status(draw: st.DrawFn, protocol: int) -> bytes:
    servo_id = draw(st.integers(0, 0xFC if protocol == 2 else 0xFD))
    error = draw(st.integers(0, 0xFF if protocol == 2 else 0x7F))
    return encode_status(servo_id, error, draw(params), protocol=protocol)


# =========================================================================== the packet codec


@fuzz(300)
@given(st.binary(max_size=80), st.sampled_from([1, 2]), st.booleans())
def test_decoding_arbitrary_bytes_gives_a_packet_or_corrupt_packet(data: bytes, protocol: int, status: bool) -> None:
    decode = decode_status if status else decode_instruction
    try:
        packet = decode(data, protocol=protocol)
    except CorruptPacket:
        return
    # Whatever decoded re-encodes to exactly these bytes (nothing was invented or dropped).
    if status:
        assert isinstance(packet, StatusPacket)
        if not packet.is_fast:
            assert decode_status(encode_status(packet.id, packet.error, packet.params, protocol=protocol),
                                 protocol=protocol) == packet
    else:
        assert decode_instruction(
            encode_instruction(packet.id, packet.instruction, packet.params, protocol=protocol), protocol=protocol
        ) == packet


@fuzz(300)
@given(st.data(), st.sampled_from([1, 2]), st.booleans(), mutations())
def test_mutated_packets_decode_or_raise_corrupt_packet(
    data: st.DataObject, protocol: int, status: bool, ops: list[tuple[str, int, int, bytes]]
) -> None:
    raw = data.draw(valid_status(protocol) if status else valid_instruction(protocol))
    bad = mutate(raw, ops)
    with contextlib.suppress(CorruptPacket):
        packet = (decode_status if status else decode_instruction)(bad, protocol=protocol)
        if protocol == 2:
            # what still decodes is a whole packet whose CRC holds over exactly these bytes
            assert len(bad) == 7 + (bad[5] | bad[6] << 8)
            assert isinstance(packet, StatusPacket) == status


@fuzz(300)
@given(st.data(), st.sampled_from([1, 2]), st.booleans(), st.integers(0, 1 << 16), st.integers(1, 255))
def test_a_changed_byte_is_always_detected(
    data: st.DataObject, protocol: int, status: bool, pos: int, xor: int
) -> None:
    # One byte changed anywhere (header, id, LEN, payload, CRC/checksum) is never taken for a good packet: the
    # CRC-16 catches any error burst up to 16 bits, the Protocol 1.0 sum any single changed byte, and a changed
    # header or LEN no longer frames exactly this packet.
    raw = bytearray(data.draw(valid_status(protocol) if status else valid_instruction(protocol)))
    raw[pos % len(raw)] ^= xor
    with pytest.raises(CorruptPacket):
        (decode_status if status else decode_instruction)(bytes(raw), protocol=protocol)


@fuzz(300)
@given(st.binary(max_size=64) | st.lists(st.sampled_from([b"\xff", b"\xfd", b"\x00", b"\x01"])).map(b"".join))
def test_unstuff_inverts_stuff_for_any_payload(payload: bytes) -> None:
    stuffed = stuff(payload)
    assert unstuff(stuffed) == payload
    i = 0  # every FF FF FD, read left to right as a receiver does, is followed by its stuffed FD
    while (hit := stuffed.find(b"\xff\xff\xfd", i)) >= 0:
        assert stuffed[hit + 3 : hit + 4] == b"\xfd"
        i = hit + 4


@st.composite
def garbage(draw: st.DrawFn, protocol: int) -> bytes:
    """Noise for a framer: random bytes, header-like fragments, truncated and mutated packets."""
    pieces = []
    for _ in range(draw(st.integers(0, 4))):
        kind = draw(st.sampled_from(["random", "fragment", "truncated", "mutated"]))
        if kind == "random":
            pieces.append(draw(st.binary(max_size=30)))
        elif kind == "fragment":
            pieces.append(draw(st.sampled_from(P2_FRAGMENTS if protocol == 2 else P1_FRAGMENTS)))
        else:
            raw = draw(valid_instruction(protocol))
            if kind == "truncated":
                pieces.append(raw[: draw(st.integers(0, len(raw) - 1))])
            else:
                pieces.append(mutate(raw, draw(mutations(max_ops=2))))
    return b"".join(pieces)


@fuzz(120)
@given(st.data(), st.lists(st.integers(0, 1 << 12), max_size=8))
def test_framer_finds_every_valid_p2_packet_among_garbage(data: st.DataObject, cuts: list[int]) -> None:
    packets = data.draw(st.lists(valid_instruction(2), min_size=1, max_size=4))
    stream = b"".join(data.draw(garbage(2)) + p for p in packets) + data.draw(garbage(2))
    framer = Framer(2)
    frames = []
    for chunk in chunked(stream, cuts):
        framer.feed(chunk)
        frames.extend(framer)
    intact = [f.raw for f in frames if f.intact]
    # Every valid packet comes out intact, in order (garbage may add frames of its own, never hide one).
    it = iter(intact)
    assert all(any(raw == p for raw in it) for p in packets), (stream.hex(" "), [f.raw.hex(" ") for f in frames])


@fuzz(120)
@given(st.data(), st.lists(st.integers(0, 1 << 12), max_size=8))
def test_framer_finds_every_valid_p1_packet_after_noise_and_a_gap(data: st.DataObject, cuts: list[int]) -> None:
    # Protocol 1.0's one-byte checksum cannot tell a fragment from a packet, so garbage that claims a long LEN
    # holds the framer until the inter-byte timeout: a receiver then calls clear(), as a servo does.
    packets = data.draw(st.lists(valid_instruction(1), min_size=1, max_size=4))
    framer = Framer(1)
    found = []
    for packet in packets:
        noise = data.draw(garbage(1))
        for chunk in chunked(noise, cuts):
            framer.feed(chunk)
            list(framer)  # whatever the noise frames (a 1-byte checksum passes now and then) is not the point
        framer.clear()  # the gap before the next packet
        for chunk in chunked(packet, cuts):
            framer.feed(chunk)
            found.extend(f.raw for f in framer if f.intact)
    assert found == packets


@fuzz(200)
@given(st.binary(max_size=200), st.sampled_from([1, 2]), st.sampled_from(["instruction", "status"]),
       st.lists(st.integers(0, 1 << 12), max_size=8))
def test_framer_never_raises_and_frames_only_bytes_it_was_fed(
    data: bytes, protocol: int, expect: str, cuts: list[int]
) -> None:
    kind = "status" if expect == "status" else "instruction"
    framer = Framer(protocol, expect=kind)
    frames = []
    for chunk in chunked(data, cuts):
        framer.feed(chunk)
        frames.extend(framer)
    assert framer.pending <= len(data)
    for frame in frames:
        assert frame.raw in data  # a frame is a run of received bytes, nothing invented
        length = frame.raw[5] | frame.raw[6] << 8 if protocol == 2 else frame.raw[3]
        assert len(frame.raw) == (7 if protocol == 2 else 4) + length
        if frame.intact and not (kind == "status" and protocol == 2 and frame.packet.id == BROADCAST_ID):
            decode = decode_status if kind == "status" else decode_instruction
            if protocol == 1 or isinstance(frame.packet, StatusPacket) == (kind == "status"):
                assert decode(frame.raw, protocol=protocol) == frame.packet


@fuzz(200)
@given(
    st.lists(st.tuples(st.integers(0, 0xFC), st.integers(0, 255), st.binary(max_size=8)), min_size=1, max_size=4),
    st.one_of(st.integers(-4, 12), st.lists(st.integers(-4, 12), max_size=5)),
    mutations(max_ops=2),
    st.booleans(),
)
def test_fast_status_decoding_gives_entries_or_documented_errors(
    parts: list[tuple[int, int, bytes]], lengths: int | list[int], ops: list[tuple[str, int, int, bytes]], bad: bool
) -> None:
    raw = encode_fast_status(parts)
    if bad:
        raw = mutate(raw, ops)
    try:
        entries = decode_fast_status(raw, lengths)
    except (CorruptPacket, InputError):
        return
    sizes = [lengths] * len(entries) if isinstance(lengths, int) else lengths
    assert [len(e.data) for e in entries] == list(sizes)
    if not bad and sizes == [len(d) for _, _, d in parts]:
        assert [(e.id, e.error, e.data, e.intact) for e in entries] == [(i, err, d, True) for i, err, d in parts]


def test_fast_status_decoding_refuses_a_negative_length_in_a_list() -> None:
    raw = encode_fast_status([(1, 0, b"abcd"), (2, 0, b"efgh")])
    with pytest.raises(InputError):
        decode_fast_status(raw, [-4, 12])


# =========================================================================== the emulator's instruction parser


def _le16(value: int) -> bytes:
    return bytes((value & 0xFF, value >> 8))


P2_MODELS = ("xm430-w350", "xl430-w250", "xl320", "xc330-t181")
P1_MODELS = ("ax-12a", "ax-18a")
addresses = st.integers(0, 150) | st.integers(0, 0xFFFF)
read_lengths = st.integers(0, 160) | st.integers(0, 0xFFFF)
some_ids = st.sampled_from([0, 1, 2, 3, BROADCAST_ID])


@st.composite
def structured_p2(draw: st.DrawFn, harmless: bool = False) -> bytes:
    """A valid Protocol 2.0 instruction with plausible parameters (reads only, when ``harmless``)."""
    choices = ["ping", "read", "sync_read", "bulk_read"]
    if not harmless:
        choices += ["write", "sync_write", "bulk_write", "other"]
    kind = draw(st.sampled_from(choices))
    if kind == "ping":
        return encode_instruction(draw(some_ids), Instruction.PING)
    if kind == "read":
        return encode_instruction(draw(some_ids), Instruction.READ, _le16(draw(addresses)) + _le16(draw(read_lengths)))
    if kind == "sync_read":
        code = draw(st.sampled_from([Instruction.SYNC_READ, Instruction.FAST_SYNC_READ]))
        ids = bytes(draw(st.lists(some_ids, max_size=1 if code == Instruction.FAST_SYNC_READ else 4)))
        return encode_instruction(BROADCAST_ID, code, _le16(draw(addresses)) + _le16(draw(read_lengths)) + ids)
    if kind == "bulk_read":
        code = draw(st.sampled_from([Instruction.BULK_READ, Instruction.FAST_BULK_READ]))
        rows = draw(st.lists(st.tuples(some_ids, addresses, read_lengths), max_size=3))
        if code == Instruction.FAST_BULK_READ:
            rows = rows[:1]
        body = b"".join(bytes([i]) + _le16(a) + _le16(n) for i, a, n in rows)
        return encode_instruction(BROADCAST_ID, code, body)
    if kind == "write":
        code = draw(st.sampled_from([Instruction.WRITE, Instruction.REG_WRITE]))
        return encode_instruction(draw(some_ids), code, _le16(draw(addresses)) + draw(st.binary(max_size=8)))
    if kind == "sync_write":
        size = draw(st.integers(0, 6))
        rows = draw(st.lists(st.tuples(some_ids, st.binary(min_size=size, max_size=size)), max_size=3))
        body = _le16(draw(addresses)) + _le16(size) + b"".join(bytes([i]) + d for i, d in rows)
        return encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, body)
    if kind == "bulk_write":
        rows = draw(st.lists(st.tuples(some_ids, addresses, st.binary(max_size=6)), max_size=3))
        body = b"".join(bytes([i]) + _le16(a) + _le16(len(d)) + d for i, a, d in rows)
        return encode_instruction(BROADCAST_ID, Instruction.BULK_WRITE, body)
    code = draw(st.sampled_from([Instruction.ACTION, Instruction.FACTORY_RESET, Instruction.REBOOT,
                                 Instruction.CLEAR, Instruction.CONTROL_TABLE_BACKUP]) | st.integers(0, 255))
    return encode_instruction(draw(some_ids), code, draw(st.binary(max_size=8)))


@st.composite
def structured_p1(draw: st.DrawFn, harmless: bool = False) -> bytes:
    """A valid Protocol 1.0 instruction with plausible parameters (ping and read only, when ``harmless``)."""
    kind = draw(st.sampled_from(["ping", "read"] if harmless else ["ping", "read", "write", "sync_write", "other"]))
    sid = draw(st.sampled_from([0, 1, 2, 3, BROADCAST_ID]))
    if kind == "ping":
        return encode_instruction(sid, Instruction.PING, protocol=1)
    if kind == "read":
        return encode_instruction(sid, Instruction.READ, bytes([draw(st.integers(0, 255)), draw(st.integers(0, 255))]),
                                  protocol=1)
    if kind == "write":
        code = draw(st.sampled_from([Instruction.WRITE, Instruction.REG_WRITE]))
        return encode_instruction(sid, code, bytes([draw(st.integers(0, 60))]) + draw(st.binary(max_size=6)),
                                  protocol=1)
    if kind == "sync_write":
        size = draw(st.integers(0, 4))
        rows = draw(st.lists(st.tuples(some_ids, st.binary(min_size=size, max_size=size)), max_size=3))
        body = bytes([draw(st.integers(0, 60)), size]) + b"".join(bytes([i]) + d for i, d in rows)
        return encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, body, protocol=1)
    return encode_instruction(sid, draw(st.integers(0, 255)), draw(st.binary(max_size=8)), protocol=1)


def _drain(net: SimNetwork, clock: ManualClock) -> None:
    """Step the clock until every byte on its way to the host has arrived (wire timing)."""
    pending = net.pending()
    if pending:
        wait = net.time_until(pending)
        assert wait is not None
        clock.advance(wait + 1e-9)


def _all_status_frames(net: SimNetwork, protocol: int) -> list[Any]:
    framer = Framer(protocol, expect="status", max_length=0xFFFF if protocol == 2 else None)
    frames = framer.frames(net.read(1 << 20))
    assert framer.discarded == 0 and framer.pending == 0, "the emulator sent bytes that are not a status packet"
    return frames


@fuzz(150)
@given(
    st.data(),
    st.sampled_from(P2_MODELS + P1_MODELS),
    st.sampled_from(["instant", "wire"]),
    st.floats(0.0, 0.3),
)
def test_emulator_executes_random_valid_instructions_without_raising(
    data: st.DataObject, model: str, timing: str, dt: float
) -> None:
    protocol = get_model(model).protocol
    clock = ManualClock()
    net = _network(model, clock, timing="wire" if timing == "wire" else "instant")
    strategy = structured_p2() if protocol == 2 else structured_p1()
    for raw in data.draw(st.lists(strategy, min_size=1, max_size=8)):
        assert net.write(raw) == len(raw)
        clock.advance(dt)
        _drain(net, clock)
        # Without wire faults every answer is a whole, intact status packet.
        assert all(frame.intact for frame in _all_status_frames(net, protocol))


def _network(model: str, clock: ManualClock, **options: Any) -> SimNetwork:
    """Servos 1 and 2 of ``model``; X-series firmware 46, which knows Fast Sync/Bulk Read."""
    firmware = 46 if get_model(model).protocol == 2 else None
    return build_network("1,2", model=model, clock=clock, firmware=firmware, **options)


def _still_answers(net: SimNetwork, clock: ManualClock, protocol: int, *, in_property: bool = True) -> None:
    """After whatever came before, a Ping to servo 1 is answered (unless the noise reconfigured servo 1)."""
    servo = net.servos[0]
    if in_property:
        assume(servo.id == 1 and servo.protocol == protocol and sum(s.id == 1 for s in net.servos) == 1)
    net.reset_input_buffer()
    ping = encode_instruction(1, Instruction.PING, protocol=protocol)
    assert net.write(ping) == len(ping)
    clock.advance(0.01)
    frames = _all_status_frames(net, protocol)
    answers = [f for f in frames if f.intact and f.packet.id == 1]
    assert answers, f"servo 1 did not answer a valid Ping after noise (frames: {[f.raw.hex(' ') for f in frames]})"
    if protocol == 2:
        model_number, firmware = servo.ping()
        assert answers[-1].packet.params == bytes((model_number & 0xFF, model_number >> 8, firmware))


@fuzz(150)
@given(st.data(), st.sampled_from(P2_MODELS), st.lists(st.integers(0, 1 << 12), max_size=10))
def test_emulator_answers_a_valid_p2_packet_right_after_garbage(
    data: st.DataObject, model: str, cuts: list[int]
) -> None:
    clock = ManualClock()
    net = _network(model, clock)
    pieces = data.draw(st.lists(garbage(2) | structured_p2(harmless=True), max_size=5))
    noise = b"".join(pieces)
    for chunk in chunked(noise, cuts):
        assert net.write(chunk) == len(chunk)
        _all_status_frames(net, 2)
    # No pause: Protocol 2.0 framing must not let the noise swallow the next packet.
    _still_answers(net, clock, 2)


@fuzz(150)
@given(st.data(), st.sampled_from(P1_MODELS), st.lists(st.integers(0, 1 << 12), max_size=10))
def test_emulator_answers_a_valid_p1_packet_after_garbage_and_a_gap(
    data: st.DataObject, model: str, cuts: list[int]
) -> None:
    clock = ManualClock()
    net = _network(model, clock)
    pieces = data.draw(st.lists(garbage(1) | structured_p1(harmless=True), max_size=5))
    for chunk in chunked(b"".join(pieces), cuts):
        assert net.write(chunk) == len(chunk)
        _all_status_frames(net, 1)
    clock.advance(0.002)  # more than the 1.5 ms inter-byte timeout: a partial instruction is dropped
    _still_answers(net, clock, 1)


@fuzz(100)
@given(st.binary(min_size=1, max_size=300), st.sampled_from(P2_MODELS + P1_MODELS), st.floats(0.0, 0.01))
def test_emulator_never_raises_on_raw_noise(noise: bytes, model: str, dt: float) -> None:
    protocol = get_model(model).protocol
    clock = ManualClock()
    net = _network(model, clock, timing="wire")
    for i in range(0, len(noise), 17):
        assert net.write(noise[i : i + 17]) == len(noise[i : i + 17])
        clock.advance(dt)
    _drain(net, clock)
    _all_status_frames(net, protocol)


@pytest.mark.parametrize(
    "code", [Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ], ids=["fast-sync-read", "fast-bulk-read"]
)
def test_fast_read_longer_than_a_packet_does_not_raise(code: Instruction) -> None:
    clock = ManualClock()
    net = _network("xm430-w350", clock)
    if code == Instruction.FAST_SYNC_READ:
        raw = encode_instruction(BROADCAST_ID, code, _le16(132) + _le16(0xFFFF) + bytes([1]))
    else:
        raw = encode_instruction(BROADCAST_ID, code, bytes([1]) + _le16(132) + _le16(0xFFFF))
    assert net.write(raw) == len(raw)
    # servo 1 refuses it as it refuses any read past its table: an Access error, no data; nothing else comes
    frames = _all_status_frames(net, 2)
    assert [(f.packet.id, f.packet.error, f.packet.params) for f in frames] == [(1, 7, b"")]
    _still_answers(net, clock, 2, in_property=False)


# =========================================================================== the emulator's options


option_text = st.text(alphabet=string.printable, max_size=40) | st.sampled_from(
    ["1,2", "1-3", "1:xm430-w350,2:xl430-w250", "1,1", "3-1", "300", "", "drop:0.1", "drop:2", "stall:0.1",
     "vanish:1:2:1", "hwerror:1:1:overload", "hwerror:1:1:nope", "nan", "inf", "-1", "1e400"]
)


@fuzz(200)
@given(option_text)
def test_fault_specs_parse_or_raise_input_error(spec: str) -> None:
    try:
        faults = WireFaults.parse(spec)
    except InputError:
        return
    for p in (faults.drop, faults.corrupt, faults.corrupt_instruction, faults.stall):
        assert 0.0 <= p <= 1.0
    assert math.isfinite(faults.stall_s) and faults.stall_s >= 0.0


@fuzz(200)
@given(option_text)
def test_id_specs_parse_or_raise_input_error(spec: str) -> None:
    try:
        ids = parse_ids(spec, "xm430-w350")
    except InputError:
        return
    assert ids and all(0 <= i <= 0xFC for i in ids)


url_keys = st.sampled_from(
    ["ids", "model", "protocol", "baud", "firmware", "timing", "faults", "seed", "clock", "speed", "bogus", "IDS"]
)
url_values = st.sampled_from(
    ["1", "2", "1,2", "1-3", "xm430-w350", "ax-12a", "nope", "57600", "1000000", "12345", "0", "-5", "46", "wire",
     "instant", "manual", "real", "drop:0.5", "2.5", "nan", "x"]
) | st.text(alphabet=string.ascii_letters + string.digits + ",:-.", max_size=12)


@fuzz(150)
@given(st.lists(st.tuples(url_keys, url_values), max_size=5), st.sampled_from([None, 57600, 1_000_000]))
def test_dxlsim_urls_build_a_network_or_raise_input_error(options: list[tuple[str, str]], baud: int | None) -> None:
    url = "dxlsim://?" + "&".join(f"{k}={v}" for k, v in options)
    try:
        parse_url(url)
        net = network_from_url(url, port_baud=baud)
    except InputError:
        return
    assert net.servos


# =========================================================================== the driver's status parsing


class FakePort(ScriptedPort):
    """A pyserial-like port whose other end is a SimNetwork; each reply passes through ``self.mangle``."""

    def __init__(self, net: SimNetwork, clock: ManualClock) -> None:
        super().__init__(self._answer)
        self.net = net
        self.clock = clock
        self.mangle: Callable[[bytes], bytes] = lambda b: b

    def _answer(self, data: bytes) -> bytes:
        self.net.write(data)
        self.clock.advance(0.001)
        return self.mangle(self.net.read(1 << 20))


BUS_ERRORS = (CorruptPacket, Timeout, NoSuchServo, ServoStatusError, HardwareAlert, ServoMismatch)


def _bus_on_fake_port(model: str) -> tuple[DynamixelBus, FakePort]:
    clock = ManualClock()
    net = _network(model, clock)
    port = FakePort(net, clock)
    with mock.patch.object(dxl, "_open_serial", lambda name, baudrate: port):
        protocol = get_model(model).protocol
        # A short fixed timeout: a mangled reply that never completes costs 2 ms, not the computed wait.
        bus = DynamixelBus("fake://", baudrate=1_000_000, protocol=protocol, latency_ms=0, retries=0, timeout_ms=2)
    bus.attach(1, model)
    bus.attach(2, model)
    return bus, port


BUS_OPS = ("ping", "identify", "read", "read_byte", "write", "sync_read", "sync_write", "bulk_read", "reboot")


def _bus_op(bus: DynamixelBus, op: str) -> object:
    position = "Present Position"
    if op == "ping":
        return bus.ping(1)
    if op == "identify":
        return bus.identify(2).model_number
    if op == "read":
        return bus.read(1, position)
    if op == "read_byte":
        return bus.read(2, "Moving")
    if op == "write":
        return bus.write(1, "LED", 1)
    if op == "sync_read":
        return bus.sync_read(position, [1, 2])
    if op == "sync_write":
        return bus.sync_write("Goal Position", {1: 500, 2: 600})
    if op == "bulk_read":
        return bus.bulk_read([(1, position), (2, "Moving")])
    return bus.reboot(1)


def _truth(port: FakePort, op: str) -> object:
    servo1, servo2 = port.net.servos
    position = "Present Position"
    return {
        "ping": servo1.model.number,
        "identify": servo2.model.number,
        "read": servo1.value(position),
        "read_byte": servo2.value("Moving"),
        "sync_read": {1: servo1.value(position), 2: servo2.value(position)},
        "bulk_read": {(1, position): servo1.value(position), (2, "Moving"): servo2.value("Moving")},
    }.get(op)


@pytest.mark.parametrize("model", ["xm430-w350", "ax-12a"])
def test_driver_parses_mutated_status_packets_into_values_or_bus_errors(model: str) -> None:
    bus, port = _bus_on_fake_port(model)
    protocol = bus.protocol
    ops = [op for op in BUS_OPS if protocol == 2 or op not in ("reboot",)]

    @fuzz(150)
    @given(st.sampled_from(ops), mutations(max_ops=2))
    def run(op: str, edits: list[tuple[str, int, int, bytes]]) -> None:
        port.mangle = lambda reply: mutate(reply, edits) if reply else reply
        port.rx.clear()
        try:
            result = _bus_op(bus, op)
        except BUS_ERRORS:
            return
        finally:
            port.mangle = lambda b: b
        truth = _truth(port, op)
        single_change = len(edits) == 1 and edits[0][0] == "flip"
        # A CRC-16 catches one changed byte for certain, so a status that got through carries the truth.
        if protocol == 2 and single_change and truth is not None:
            assert result == truth

    run()
    bus.close()


@pytest.mark.parametrize("model", ["xm430-w350", "ax-12a"])
def test_driver_parses_arbitrary_replies_into_bus_errors(model: str) -> None:
    bus, port = _bus_on_fake_port(model)
    ops = [op for op in BUS_OPS if bus.protocol == 2 or op != "reboot"]

    @fuzz(100)
    @given(st.sampled_from(ops), st.binary(max_size=60))
    def run(op: str, reply: bytes) -> None:
        port.mangle = lambda _: reply
        port.rx.clear()
        try:
            _bus_op(bus, op)
        except BUS_ERRORS:
            pass
        finally:
            port.mangle = lambda b: b

    run()
    bus.close()


@pytest.mark.parametrize("protocol", [2, 1])
def test_driver_decodes_any_status_error_byte_into_the_error_tree(protocol: int) -> None:
    # Well-formed statuses (valid CRC) from the right servo with any ERR byte and any data length.
    model = "xm430-w350" if protocol == 2 else "ax-12a"
    bus, port = _bus_on_fake_port(model)
    ops = [op for op in BUS_OPS if protocol == 2 or op != "reboot"]

    @fuzz(100)
    @given(st.sampled_from(ops), st.integers(0, 0xFF if protocol == 2 else 0x7F), st.binary(max_size=6))
    def run(op: str, error: int, data: bytes) -> None:
        def replace(reply: bytes) -> bytes:
            framer = Framer(protocol, expect="status")
            out = b""
            for frame in framer.frames(reply):
                out += encode_status(frame.packet.id, error, data, protocol=protocol)
            return out

        port.mangle = replace
        port.rx.clear()
        try:
            _bus_op(bus, op)
        except BUS_ERRORS:
            pass
        finally:
            port.mangle = lambda b: b

    run()
    bus.close()


# =========================================================================== the config loader


_SIM_TEXT = (REPO / "pantilt" / "data" / "sim.toml").read_text(encoding="utf-8")
# The built-in rig with the round's other tables filled in (landmarks; a geo preset; a random tour; tracking; a
# camera given by its intrinsics and distortion), so that their lines get mutated too.
_SIM_WITH_EVERYTHING = (_SIM_TEXT + """
[landmarks.mast]
geo = [51.4869, -0.0015, 120.0]
pan_deg = 12.5
tilt_deg = 3.0

[landmarks.chimney]
geo = [51.478, 0.01, 30.0]
altitude = "msl"
pan_deg = -80.0
tilt_deg = 1.0

[presets.tower]
geo = [51.4869, -0.0015, 120.0]

[tours.night]
steps = [{ preset = "tower", dwell_s = 2.0 }, { pan_deg = 30, tilt_deg = 0, dwell_s = 1.0, speed = 0.5 }]
repeat = "forever"
order = "random"
seed = 3

[tracking]
lost_after_s = 0.5
hold_s = 2.0
on_lost = "home"

[mavlink]
connection = "udpin:127.0.0.1:14560"
system_id = 2
component_id = 154
gimbal_device_id = 1
status_rate_hz = 20.0
allowed_systems = [255, 1]
control_timeout_s = 5.0
""").replace("hfov_deg = 70.0", "fx_px = 900.0\nfy_px = 901.0\ncx_px = 640.5\ncy_px = 359.0\n"
            "distortion = [-0.2, 0.05, 0.001, -0.001, 0.0]")
CONFIG_TEXTS = [_SIM_TEXT, _SIM_WITH_EVERYTHING] + [
    p.read_text(encoding="utf-8") for p in sorted(CONFIG_DIR.glob("*.toml"))
]

toml_literals = st.sampled_from(
    ["1", "0", "-1", "1.5", "nan", "inf", "-inf", "true", "false", '"x"', '""', "[]", "[1, 2, 3]", "[nan, 0, 0]",
     "{}", "{ a = 1 }", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "1" + "0" * 30, "0x10", "1e400",
     '"dxlsim://?ids=1,1"', '"/dev/nope"', '"nope://x"', '"xm430-w350"', '"ax-12a"', '"xl320"', "4096", "57600",
     "[1.0, 0.0, 0.0, 0.0]", "[0, 0, 0, 0]", "[2, 0, 0, 0]", "=", "[", '"',
     '"forever"', '"random"', '"msl"', '"relative"', "[91, 0, 0]", "[0, 181, 0]", "[0.0, 0.0]",
     '[{ preset = "nope" }]', '[{ preset = "home", dwell_s = 0 }]', "[{}]", '[{ pan_deg = 1e9, tilt_deg = 0 }]',
     '"udpout:0.0.0.0:1"', '"tcp:nope"', "[256]", "[0]", "[-1, 2]", "300", "7"],
)


@st.composite
def mutated_toml(draw: st.DrawFn) -> str:
    lines = draw(st.sampled_from(CONFIG_TEXTS)).splitlines()
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "duplicate", "value", "key", "char", "insert", "swap", "table"]))
        i = draw(st.integers(0, len(lines) - 1))
        line = lines[i]
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, line)
        elif kind == "value" and "=" in line:
            key = line.split("=", 1)[0]
            lines[i] = f"{key}= {draw(toml_literals)}"
        elif kind == "key" and "=" in line:
            key, value = line.split("=", 1)
            new_key = draw(st.sampled_from(["max_degs", "id", "model", "baud", "porrt", "quat", "x", '"a b"']))
            lines[i] = f"{new_key} ={value}"
        elif kind == "char" and line:
            j = draw(st.integers(0, len(line) - 1))
            lines[i] = line[:j] + draw(st.characters(codec="utf-8")) + line[j + 1 :]
        elif kind == "insert":
            lines.insert(i, draw(st.text(max_size=30)))
        elif kind == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "table":
            lines.insert(i, draw(st.sampled_from(["[pan]", "[bogus]", "[presets.x]", "[presets]", "[[pan]]",
                                                  "[control.park]", "[safety]", "[site]", "[landmarks.x]",
                                                  "[landmarks]", "[tours.x]", "[tours]", "[[tours.x.steps]]",
                                                  "[camera]", "[tracking]", "[mavlink]"])))
        if not lines:
            lines = [""]
    return "\n".join(lines)


def _check_rig(config: RigConfig) -> None:
    # A config that loads is usable: its joints and geometry build, and its limits are inside the servos' reach.
    for jc in (config.pan, config.tilt):
        joint = jc.joint()
        lo, hi = joint.tick_limits
        rlo, rhi = joint.reachable_ticks
        assert rlo <= lo <= hi <= rhi
    config.geometry()
    assert config.pan.id != config.tilt.id


@fuzz(250)
@given(mutated_toml())
def test_mutated_toml_text_gives_a_rig_config_or_config_error(text: str) -> None:
    try:
        config = loads_config(text, source="<fuzz>")
    except ConfigError as exc:
        assert str(exc).startswith("<fuzz>")  # it names the file
        return
    _check_rig(config)


toml_values = st.recursive(
    st.integers(-(1 << 70), 1 << 70)
    | st.integers(-5, 5000)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.booleans()
    | st.text(max_size=12)
    | st.sampled_from(["xm430-w350", "ax-12a", "dxlsim://?ids=1,2", "/dev/ttyUSB0", "home", "hold", "release"])
    | st.dates()
    | st.times()
    | st.datetimes(timezones=st.just(datetime.UTC)),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)


def _paths(tree: Mapping[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in tree.items():
        out.append((*prefix, key))
        if isinstance(value, dict):
            out.extend(_paths(value, (*prefix, key)))
    return out


@fuzz(250)
@given(st.data(), st.sampled_from(range(len(CONFIG_TEXTS))))
def test_mutated_config_data_gives_a_rig_config_or_config_error(data: st.DataObject, which: int) -> None:
    tree = json.loads(json.dumps(loads_config(CONFIG_TEXTS[which]).to_data()))  # a deep copy, lists for arrays
    for _ in range(data.draw(st.integers(1, 3))):
        paths = _paths(tree)
        path = data.draw(st.sampled_from(paths)) if paths else ()
        parent = tree
        for key in path[:-1]:
            parent = parent[key]
        kind = data.draw(st.sampled_from(["replace", "delete", "add", "element"]))
        if not path:
            break
        key = path[-1]
        if kind == "replace":
            parent[key] = data.draw(toml_values)
        elif kind == "delete":
            del parent[key]
        elif kind == "add":
            target = parent[key] if isinstance(parent[key], dict) else parent
            target[data.draw(st.sampled_from(["max_degs", "idd", "extra", "quat", "ypr_deg", "park"]))] = data.draw(
                toml_values
            )
        elif isinstance(parent[key], list) and parent[key]:
            items = parent[key]
            items[data.draw(st.integers(0, len(items) - 1))] = data.draw(toml_values)
    try:
        config = parse_config(tree, source="<fuzz>")
    except ConfigError:
        return
    _check_rig(config)


@pytest.mark.parametrize(
    "blob", [b"\xff\xfe[bus]\n", b"[bus]\nport = \"\xc3\x28\"\n", b"\x00" * 10, "\ufeff[bus".encode()]
)
def test_a_config_file_of_odd_bytes_is_a_config_error(tmp_path: Path, blob: bytes) -> None:
    path = tmp_path / "rig.toml"
    path.write_bytes(blob)
    with pytest.raises(ConfigError, match=r"rig\.toml"):
        load_config(path)


def test_random_config_files_load_or_raise_config_error(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"

    @fuzz(100)
    @given(st.sampled_from(CONFIG_TEXTS), mutations(max_ops=3))
    def run(text: str, edits: list[tuple[str, int, int, bytes]]) -> None:
        path.write_bytes(mutate(text.encode("utf-8"), edits))
        try:
            _check_rig(load_config(path))
        except ConfigError as exc:
            assert str(path) in str(exc)

    run()


# =========================================================================== the track stream parser


def _parse_target_line() -> Callable[[str], Any]:
    module = pytest.importorskip("pantilt.targets")
    return module.parse_target_line  # type: ignore[no-any-return]


json_numbers = (
    st.floats(allow_nan=False, allow_infinity=False, width=64)
    | st.integers(-(10**6), 10**6)
    | st.sampled_from([0, 0.0, -0.0, 1e-300, 5e-324, 1e300, 1e308, 360, 1e6, 2**1024, -(10**400)])
)
json_values = st.recursive(
    st.none() | st.booleans() | json_numbers | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=10,
)
target_keys = st.sampled_from(
    ["quat", "quat_xyzw", "ypr_deg", "dir", "point", "pan_deg", "tilt_deg", "pan_rad", "tilt_rad", "current_deg",
     "preset", "t_s", "Quat", "x", "geo", "altitude", "pixel", "bbox", "anchor", "lost", "age_s", "t", "range_m",
     "id", "seen_at_deg"]
)


@st.composite
def target_objects(draw: st.DrawFn) -> dict[str, Any]:
    obj: dict[str, Any] = {}
    for key in draw(st.lists(target_keys, min_size=0, max_size=3, unique=True)):
        if draw(st.booleans()):
            size = {"quat": 4, "quat_xyzw": 4, "current_deg": 2, "pixel": 2, "bbox": 4, "anchor": 2,
                    "seen_at_deg": 2}.get(key, 3)  # geo: [lat, lon, h]
            obj[key] = draw(st.lists(json_numbers, min_size=size - 1, max_size=size + 1))
        else:
            obj[key] = draw(json_values)
    return obj


VALID_LINES = [
    '{"quat": [1, 0, 0, 0]}',
    '{"quat_xyzw": [0, 0, 0.3826834, 0.9238795]}',
    '{"ypr_deg": [30, -10, 5]}',
    '{"dir": [1, 1, 0.2]}',
    '{"point": [2, -1, 0.5]}',
    '{"pan_deg": 45, "tilt_deg": 10}',
    '{"pan_rad": 0.5, "tilt_rad": -0.1, "current_deg": [10, 0]}',
    '{"geo": [51.4869, -0.0015, 120.0]}',
    '{"geo": [51.478, 0.01, 30.0], "altitude": "msl"}',
    '{"geo": [51.4778, -0.0010, 5.0], "altitude": "relative"}',
]
#: Detections in the built-in rig's 1280×720 image (issue 14): read by the stream parser with its camera.
DETECTION_LINES = [
    '{"pixel": [640, 360]}',
    '{"pixel": [1279, 0], "age_s": 0.1, "id": 3}',
    '{"bbox": [100, 50, 40, 80], "anchor": [0.5, 0.2], "range_m": 12.5}',
    '{"pixel": [10, 700], "seen_at_deg": [30, -10]}',
    '{"lost": true}',
]


@st.composite
def stream_lines(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["text", "object", "mutated", "json"]))
    if kind == "text":
        return draw(st.text(max_size=60))
    if kind == "object":
        return json.dumps(draw(target_objects()))
    if kind == "json":
        return json.dumps(draw(json_values))
    line = draw(st.sampled_from(VALID_LINES))
    edited = mutate(line.encode(), draw(mutations(max_ops=2)))
    return edited.decode("utf-8", errors="replace")


GEOMETRIES = [
    PanTiltGeometry(),
    PanTiltGeometry(
        pan_limits=(-1.2, 0.8), tilt_limits=(-0.4, 1.0), camera_offset=(0.03, 0.01, 0.02),
        mount=Quaternion.from_euler(0.3, 0.2, 0.1), position=(0.5, -0.2, 1.0),
    ),
    default_config().geometry(),  # the built-in rig: its [site] gives places on the globe a meaning
    PanTiltGeometry(pan_limits=(-4 * math.pi, 4 * math.pi), tilt_limits=(-math.pi, math.pi),
                    mount=Quaternion.from_axis_angle((1, 0, 0), math.pi)),
]


def _check_target(result: JointTarget, geometry: PanTiltGeometry) -> None:
    plo, phi = geometry.pan_limits
    tlo, thi = geometry.tilt_limits
    assert isinstance(result, JointTarget)
    assert plo <= result.pan <= phi and tlo <= result.tilt <= thi, result
    assert math.isfinite(result.roll_residual) and -math.pi <= result.roll_residual <= math.pi, result
    assert math.isfinite(result.pointing_error) and 0.0 <= result.pointing_error <= math.pi + 1e-12, result
    assert isinstance(result.clamped, bool)
    if not result.clamped:
        assert result.pointing_error <= 1e-6


@fuzz(300)
@given(stream_lines(), st.sampled_from(range(len(GEOMETRIES))), st.booleans())
def test_stream_lines_parse_into_targets_or_input_errors(line: str, which: int, strict: bool) -> None:
    parse_target_line = _parse_target_line()
    try:
        target = parse_target_line(line)
    except InputError:
        return
    geometry = GEOMETRIES[which]
    try:
        result = target.solve(geometry, current=(0.1, -0.1), strict=strict)
    except InputError:
        return  # unreachable (strict), or a point at the optical centre
    _check_target(result, geometry)


@st.composite
def detection_lines(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["object", "mutated"]))
    if kind == "object":
        obj = draw(target_objects())
        obj.setdefault(draw(st.sampled_from(["pixel", "bbox", "lost"])), draw(json_values))
        return json.dumps(obj)
    line = draw(st.sampled_from(DETECTION_LINES))
    return mutate(line.encode(), draw(mutations(max_ops=2))).decode("utf-8", errors="replace")


@fuzz(300)
@given(detection_lines(), st.floats(-3.0, 3.0), st.floats(-1.5, 1.5))
def test_detection_lines_parse_into_detections_or_input_errors(line: str, pan: float, tilt: float) -> None:
    from pantilt.targets import parse_stream_line
    from pantilt.vision.detection import Detection, world_aim

    config = default_config()
    camera, geometry = config.camera.intrinsics, config.geometry()
    assert camera is not None
    try:
        parsed = parse_stream_line(line, camera=camera)
    except InputError:
        return
    if not isinstance(parsed, Detection) or parsed.lost:
        return
    kind, vector = world_aim(parsed, camera, geometry, pan, tilt)
    assert kind in ("dir", "point") and all(math.isfinite(c) for c in vector), (line, vector)
    if kind == "dir":
        assert math.isclose(math.hypot(*vector), 1.0, abs_tol=1e-9)  # a unit ray


@pytest.mark.parametrize(
    "line", ['{"dir": [1' + "0" * 400 + ', 0, 0]}', '{"pan_deg": -1' + "0" * 400 + ', "tilt_deg": 0}']
)
def test_a_huge_json_integer_is_an_input_error(line: str) -> None:
    parse_target_line = _parse_target_line()
    with pytest.raises(InputError):
        parse_target_line(line)


def test_an_integer_beyond_the_digit_limit_is_an_input_error() -> None:
    parse_target_line = _parse_target_line()
    with pytest.raises(InputError):
        parse_target_line('{"dir": [1' + "0" * 5000 + ", 0, 0]}")


# =========================================================================== solve


floats_any = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 1e-300, 5e-324, 1e-12, 1e-160, 1e150, 1e300, 1.7e308, math.pi, -math.pi, math.nan, math.inf]
)
# Quaternion components: any float, and the magnitudes where the squared norm (1.3e154) or its square (1.2e77)
# would overflow without care.
floats_quat = floats_any | st.sampled_from([1.2e77, -1.2e77, 1.4e154, 1e200, 1e300, -1.7e308])


@st.composite
def geometries(draw: st.DrawFn) -> PanTiltGeometry:
    lo = draw(st.floats(-30.0, 3.0))
    span = draw(st.floats(1e-6, 30.0) | st.sampled_from([0.0, math.tau, 2.0 * math.tau]))
    tlo = draw(st.floats(-math.pi, math.pi))
    thi = draw(st.floats(tlo, math.pi))
    mount = Quaternion(*draw(st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(c * c for c in q) > 1e-3)))
    small = st.floats(-0.1, 0.1)
    return PanTiltGeometry(
        pan_limits=(lo, lo + span),
        tilt_limits=(tlo, thi),
        mount=mount,
        camera_offset=draw(st.tuples(small, small, small) | st.just((0.0, 0.0, 0.0))),
        position=draw(st.tuples(small, small, small)),
        tilt_axis_offset=draw(st.tuples(small, small, small) | st.just((0.0, 0.0, 0.0))),
    )


def _solved_or_input_error(
    call: Callable[[], JointTarget], geometry: PanTiltGeometry, wanted: tuple[float, float, float] | None = None
) -> None:
    """``call()`` is an InputError or a target within the limits; with ``wanted`` (the requested boresight,
    world frame), its pointing error is the angle between that and the boresight achieved."""
    try:
        result = call()
    except InputError:
        return
    _check_target(result, geometry)
    if wanted is not None:
        scale = max(abs(c) for c in wanted)
        w = np.array(wanted) / scale
        b = geometry.boresight(result.pan, result.tilt)
        angle = math.atan2(float(np.linalg.norm(np.cross(b, w))), float(np.dot(b, w)))
        assert angle == pytest.approx(result.pointing_error, abs=1e-6), (result, angle)


currents = st.none() | st.tuples(floats_any, floats_any) | st.tuples(st.floats(-10, 10), st.floats(-3, 3))


@fuzz(300)
@given(geometries(), st.tuples(floats_quat, floats_quat, floats_quat, floats_quat), currents, st.booleans())
def test_solve_gives_a_target_within_the_limits_or_input_error(
    geometry: PanTiltGeometry, wxyz: tuple[float, float, float, float], current: Any, strict: bool
) -> None:
    try:
        q = Quaternion(*wxyz)
    except InputError:
        assert not all(math.isfinite(c) for c in wxyz)
        return
    wanted = None
    if max(abs(c) for c in wxyz) > 1e-100:
        scale = max(abs(c) for c in wxyz)
        bx, by, bz = Quaternion(*(c / scale for c in wxyz)).rotate((1.0, 0.0, 0.0))
        wanted = (float(bx), float(by), float(bz))
    _solved_or_input_error(lambda: geometry.solve(q, current=current, strict=strict), geometry, wanted)


@fuzz(300)
@given(geometries(), st.tuples(floats_any, floats_any, floats_any), currents, st.booleans(), st.booleans())
def test_solve_direction_and_point_give_targets_within_the_limits_or_input_error(
    geometry: PanTiltGeometry, xyz: tuple[float, float, float], current: Any, strict: bool, point: bool
) -> None:
    if point:
        _solved_or_input_error(lambda: geometry.solve_point(xyz, current=current, strict=strict), geometry)
        return
    finite = all(math.isfinite(c) for c in xyz) and max(abs(c) for c in xyz) > 1e-100
    wanted = xyz if finite else None
    _solved_or_input_error(lambda: geometry.solve_direction(xyz, current=current, strict=strict), geometry, wanted)


@pytest.mark.parametrize("limited", [False, True], ids=["default-limits", "tight-limits"])
def test_solve_of_a_huge_direction_is_right_or_refused(limited: bool) -> None:
    geometry = (
        PanTiltGeometry(pan_limits=(0.0, 1.0), tilt_limits=(0.0, 0.0)) if limited else PanTiltGeometry()
    )
    big = 1.7e308
    try:
        result = geometry.solve_direction((0.0, big, big))
    except InputError:
        return
    expected = geometry.solve_direction((0.0, 1.0, 1.0))
    assert (result.pan, result.tilt) == pytest.approx((expected.pan, expected.tilt))
    assert result.pointing_error == pytest.approx(expected.pointing_error)


@fuzz(200)
@given(geometries(), floats_any, floats_any, st.booleans())
def test_solve_joints_gives_a_target_within_the_limits_or_input_error(
    geometry: PanTiltGeometry, pan: float, tilt: float, strict: bool
) -> None:
    _solved_or_input_error(lambda: geometry.solve_joints(pan, tilt, strict=strict), geometry)


@fuzz(150)
@given(
    geometries(),
    st.one_of(
        st.lists(st.tuples(floats_quat, floats_quat, floats_quat, floats_quat).map(list), max_size=30),
        st.lists(st.lists(floats_quat, max_size=6), max_size=4),
        st.sampled_from([[], [[]], [1, 2, 3, 4], "abcd", [["a", 0, 0, 0]], [[1j, 0, 0, 0]], None, {1: 2}]),
    ),
    currents,
)
def test_solve_many_gives_targets_within_the_limits_or_input_error(
    geometry: PanTiltGeometry, rows: Any, current: Any
) -> None:
    try:
        trajectory = geometry.solve_many(rows, current=current)
    except InputError:
        return
    plo, phi = geometry.pan_limits
    tlo, thi = geometry.tilt_limits
    assert len(trajectory) == len(rows)
    assert np.all((trajectory.pan >= plo) & (trajectory.pan <= phi))
    assert np.all((trajectory.tilt >= tlo) & (trajectory.tilt <= thi))
    assert np.all(np.isfinite(trajectory.roll_residual)) and np.all(np.isfinite(trajectory.pointing_error))


geometry_args = st.one_of(floats_any, st.tuples(floats_any, floats_any), st.tuples(floats_any), st.text(max_size=3),
                          st.none(), st.tuples(floats_any, floats_any, floats_any))


@fuzz(200)
@given(geometry_args, geometry_args, geometry_args, geometry_args)
def test_geometry_construction_gives_a_geometry_or_input_error(pan: Any, tilt: Any, offset: Any, position: Any) -> None:
    try:
        geometry = PanTiltGeometry(pan_limits=pan, tilt_limits=tilt, camera_offset=offset, position=position)
    except InputError:
        return
    plo, phi = geometry.pan_limits
    tlo, thi = geometry.tilt_limits
    assert plo <= phi and -math.pi <= tlo <= thi <= math.pi


@pytest.mark.parametrize(
    ("scale", "wxyz", "limits"),
    [
        (1e100, (0.3, 0.1, 0.2, 0.5), ((0.0, 3.0), (0.0, 0.0))),
        (1e300, (0.5, 0.5, 0.5, 0.5), ((-math.pi, math.pi), (-math.pi / 2, math.pi / 2))),
    ],
    ids=["1e100-clamped", "1e300"],
)
def test_solve_of_a_huge_finite_quaternion_is_right_or_refused(
    scale: float, wxyz: tuple[float, float, float, float], limits: tuple[tuple[float, float], tuple[float, float]]
) -> None:
    geometry = PanTiltGeometry(pan_limits=limits[0], tilt_limits=limits[1])
    try:
        result = geometry.solve(Quaternion(*(c * scale for c in wxyz)))
    except InputError:
        return
    expected = geometry.solve(Quaternion(*wxyz))
    assert (result.pan, result.tilt, result.clamped) == (
        pytest.approx(expected.pan), pytest.approx(expected.tilt), expected.clamped
    )
    assert result.pointing_error == pytest.approx(expected.pointing_error)


@pytest.mark.parametrize("limited", [False, True], ids=["default-limits", "tight-limits"])
def test_solve_point_of_a_huge_point_is_right_or_refused(limited: bool) -> None:
    geometry = (
        PanTiltGeometry(pan_limits=(0.0, 1.0), tilt_limits=(0.0, 0.0)) if limited else PanTiltGeometry()
    )
    try:
        result = geometry.solve_point((1e200, 1e200, 1e200))
    except InputError:
        return
    expected = geometry.solve_direction((1.0, 1.0, 1.0))
    assert (result.pan, result.tilt, result.clamped) == (
        pytest.approx(expected.pan), pytest.approx(expected.tilt), expected.clamped
    )
    assert result.pointing_error == pytest.approx(expected.pointing_error)


# =========================================================================== never a goal outside the limits


def _rig_configs() -> dict[str, RigConfig]:
    base = default_config().to_data()
    narrow = json.loads(json.dumps(base))
    narrow["pan"].update(min_deg=-100.0, max_deg=60.0, direction=-1, zero_ticks=2500)
    narrow["tilt"].update(min_deg=-30.0, max_deg=45.0, zero_ticks=1800)
    narrow["presets"] = {"home": {"pan_deg": 0.0, "tilt_deg": 0.0}}
    narrow["tours"] = {}  # the built-in tour visits the presets replaced above
    multi = json.loads(json.dumps(base))
    multi["pan"].update(multi_turn=True, min_deg=-720.0, max_deg=720.0)
    geared = json.loads(json.dumps(base))
    geared["pan"].update(gear_ratio=2.5, min_deg=-60.0, max_deg=60.0, max_speed_dps=40.0, max_accel_dps2=200.0)
    geared["tilt"].update(gear_ratio=0.5, min_deg=-90.0, max_deg=90.0, zero_ticks=1024)
    geared["presets"] = {"home": {"pan_deg": 0.0, "tilt_deg": 0.0}, "up": {"ypr_deg": [10.0, -30.0, 0.0]}}
    geared["tours"] = {}
    ax = loads_config((CONFIG_DIR / "ax12a-phantomx.toml").read_text(encoding="utf-8"), source="ax12a").to_data()
    return {
        "sim": parse_config(base, source="sim"),
        "narrow": parse_config(narrow, source="narrow"),
        "multi_turn": parse_config(multi, source="multi_turn"),
        "geared": parse_config(geared, source="geared"),
        "ax12a": parse_config(ax, source="ax12a"),
    }


RIG_NAMES = ("sim", "narrow", "multi_turn", "geared", "ax12a")
_RIG_CACHE: dict[str, RigConfig] = {}


def rig_config(name: str) -> RigConfig:
    if not _RIG_CACHE:
        _RIG_CACHE.update(_rig_configs())
    return _RIG_CACHE[name]


def _rig(config: RigConfig) -> tuple[PanTiltController, MockBus]:
    clock = ManualClock()
    servos = [
        SimServo(get_model(jc.model), jc.id, clock=clock, firmware=None if "ax" in jc.model else 46)
        for jc in (config.pan, config.tilt)
    ]
    bus = MockBus(servos, clock=clock, advance_s=0.0005)
    rig = PanTiltController(config, bus=bus, clock=clock)
    rig.connect()
    return rig, bus


def goal_writes_within_tick_limits(rig: PanTiltController, bus: MockBus) -> int:
    """Assert every Goal Position the bus carried is within its joint's tick limits; the number checked."""
    limits = {a.servo_id: a.joint.tick_limits for a in rig._axes}
    count = 0
    for t in bus.writes(item="Goal Position"):
        for servo_id, value in t.values.items():
            lo, hi = limits[servo_id]
            assert lo <= value <= hi, f"Goal Position {value} for servo {servo_id} is outside {lo}..{hi}: {t}"
            count += 1
    assert all(t.item is not None for t in bus.writes()), "a write that is not one whole item"
    return count


raw_numbers = floats_any | st.integers(-(10**6), 10**6) | st.sampled_from([True, None, "1", [1.0]])
quat_like = st.tuples(floats_quat, floats_quat, floats_quat, floats_quat)


@st.composite
def controller_ops(draw: st.DrawFn) -> tuple[str, Any]:
    kind = draw(st.sampled_from(["aim", "aim_ypr", "point", "look_at", "move_joints", "nudge", "preset", "track"]))
    if kind == "aim":
        return kind, draw(quat_like)
    if kind in ("aim_ypr", "point", "look_at"):
        return kind, draw(st.tuples(raw_numbers, raw_numbers, raw_numbers))
    if kind in ("move_joints", "nudge"):
        return kind, draw(st.tuples(raw_numbers, raw_numbers))
    if kind == "preset":
        return kind, draw(st.sampled_from(["home", "left", "up", "nope", ""]))
    items = st.one_of(
        quat_like.map(lambda q: ("quat", q)),
        target_objects(),
        st.tuples(raw_numbers, raw_numbers),
        st.sampled_from([None, "home", 3, b"x", object()]),
    )
    return kind, draw(st.lists(items, max_size=6))


def _run_op(rig: PanTiltController, kind: str, arg: Any, strict: bool) -> None:
    if kind == "aim":
        rig.aim(Quaternion(*arg), strict=strict)
    elif kind == "aim_ypr":
        rig.aim_ypr(*arg, strict=strict)
    elif kind == "point":
        rig.point(arg, strict=strict)
    elif kind == "look_at":
        rig.look_at(arg, strict=strict)
    elif kind == "move_joints":
        rig.move_joints(*arg, strict=strict)
    elif kind == "nudge":
        rig.nudge(*arg, strict=strict)
    elif kind == "preset":
        rig.goto_preset(arg)
    else:
        stream = []
        for item in arg:
            if isinstance(item, tuple) and len(item) == 2 and item[0] == "quat":
                stream.append(Quaternion(*item[1]))
            else:
                stream.append(item)
        for _ in rig.track(stream, rate_hz=50.0, state_every=2):
            pass


@pytest.mark.parametrize("name", RIG_NAMES)
def test_the_controller_never_writes_a_goal_outside_the_joint_limits(name: str) -> None:
    rig, bus = _rig(rig_config(name))

    @fuzz(40)
    @given(st.lists(controller_ops(), min_size=1, max_size=6), st.booleans())
    def run(ops: list[tuple[str, Any]], strict: bool) -> None:
        for kind, arg in ops:
            try:
                if kind == "aim":
                    Quaternion(*arg)
            except InputError:
                continue
            # bad or unreachable input is refused (UnreachableTarget and ConfigError are InputErrors)
            with contextlib.suppress(InputError):
                _run_op(rig, kind, arg, strict)
            bus.advance(0.05)
        goal_writes_within_tick_limits(rig, bus)

    run()
    # the check was not vacuous: moves went out (sync writes of goals), and every one was checked
    assert [t for t in bus.writes(item="Goal Position") if t.instruction == "sync_write"]
    assert goal_writes_within_tick_limits(rig, bus) > 2
    rig.close()


@pytest.mark.parametrize(
    "call",
    [
        lambda rig: rig.move_joints(10**400, 0.0),
        lambda rig: rig.nudge(10**400, 0.0),
        lambda rig: list(rig.track([{"dir": [10**400, 0, 0]}])),
        lambda rig: rig.point((10**400, 0, 0)),
    ],
    ids=["move_joints", "nudge", "track-mapping", "point"],
)
def test_a_huge_integer_target_is_an_input_error_and_writes_nothing(call: Callable[[PanTiltController], Any]) -> None:
    rig, bus = _rig(rig_config("sim"))
    bus.clear_transactions()
    try:
        with pytest.raises(InputError):
            call(rig)
        assert not bus.writes(item="Goal Position")
    finally:
        rig.close()


# =========================================================================== small parsers of the CLI


@fuzz(200)
@given(st.lists(st.text(max_size=12) | st.sampled_from(["nan", "inf", "-inf", "1e400", "0x10", "1_000", "  2 "]),
                max_size=4))
def test_cli_number_parsing_gives_finite_floats_or_a_usage_error(values: list[str]) -> None:
    from pantilt.cli import UsageError
    from pantilt.cli._common import finite_floats

    try:
        numbers = finite_floats(values, "--x")
    except UsageError as exc:
        assert "--x" in str(exc)
        return
    assert len(numbers) == len(values) and all(math.isfinite(n) for n in numbers)


@fuzz(200)
@given(st.text(alphabet="0123456789-, x", max_size=16))
def test_scan_id_specs_give_ids_or_a_usage_error(spec: str) -> None:
    from pantilt.cli import UsageError
    from pantilt.cli.scan import parse_ids as parse_scan_ids

    try:
        ids = parse_scan_ids(spec)
    except UsageError:
        return
    assert ids == sorted(set(ids)) and all(0 <= i <= 252 for i in ids)


def test_fuzz_helpers_mutate_and_chunk_as_documented() -> None:
    # The helpers above must do what they say, or the properties test less than they claim.
    rng = random.Random(7)
    data = bytes(rng.randrange(256) for _ in range(32))
    assert mutate(data, [("flip", 3, 0x10, b"")])[3] == data[3] ^ 0x10
    assert mutate(data, [("drop", 0, 1, b"")]) == data[1:]
    assert mutate(data, [("truncate", 5, 1, b"")]) == data[:5]
    assert mutate(data, [("prefix", 0, 1, b"ab")]) == b"ab" + data
    assert b"".join(chunked(data, [5, 40, 3])) == data
    assert [len(c) for c in chunked(data, [5, 3])] == [3, 2, 27]


# --------------------------------------------------------------------------- MAVLink messages (issue 15)

mav_floats = (
    st.floats(-3.5, 3.5, width=32)
    | st.floats(allow_nan=True, allow_infinity=True, width=32)
    | st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e9, -1e9, 3.4e38, math.nan, math.inf, -math.inf, 0.5, math.pi])
)
mav_ids = st.sampled_from([0, 1, 154, 255, 2, 99]) | st.integers(0, 255)
mav_u32 = st.sampled_from([0, 1, 2, 4, 8, 16, 32, 64, 127, 0xFFFFFFFF]) | st.integers(0, 0xFFFFFFFF)
mav_q = st.lists(mav_floats, min_size=4, max_size=4) | st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(
    lambda v: [c / (math.sqrt(sum(x * x for x in v)) or 1.0) for c in v]  # unit (or zero) quaternions too
) | st.sampled_from(
    [[1.0, 0.0, 0.0, 0.0], [0.0] * 4, [math.nan] * 4, [0.9239, 0.0, 0.0, 0.3827], [1e6, 0, 0, 0]]
)
_COMMANDS = [1000, 1001, 195, 197, 512, 511, 205, 12345, 0, 400]  # pitchyaw, configure, ROI, ROI none, ...


@st.composite
def mavlink_messages(draw: st.DrawFn) -> tuple[str, tuple[Any, ...]]:
    """(the message's name in pymavlink, its fields): every message the endpoint handles, fields at random."""
    # mostly this gimbal (system 1, component 154), also broadcasts and others
    target = draw(st.sampled_from([(1, 154)] * 6 + [(0, 0), (1, 0), (0, 154)]) | st.tuples(mav_ids, mav_ids))
    kind = draw(st.sampled_from(["set_attitude", "set_pitchyaw", "manual", "device", "vehicle", "attitude_q",
                                 "command_long", "command_int", "heartbeat"]))
    f = lambda: draw(mav_floats)  # noqa: E731
    device = st.sampled_from([0, 1, 1, 154]) | mav_ids
    if kind == "set_attitude":
        return "gimbal_manager_set_attitude", (*target, draw(mav_u32), draw(device), draw(mav_q), f(), f(), f())
    if kind == "set_pitchyaw":
        return "gimbal_manager_set_pitchyaw", (*target, draw(mav_u32), draw(device), f(), f(), f(), f())
    if kind == "manual":
        return "gimbal_manager_set_manual_control", (*target, draw(mav_u32), draw(device), f(), f(), f(), f())
    if kind == "device":
        return "gimbal_device_set_attitude", (*target, draw(st.integers(0, 0xFFFF)), draw(mav_q), f(), f(), f())
    if kind == "vehicle":
        return "autopilot_state_for_gimbal_device", (
            *target, draw(st.integers(0, 2**63)), draw(mav_q), draw(st.integers(0, 0xFFFFFFFF)), f(), f(), f(),
            draw(st.integers(0, 0xFFFFFFFF)), f(), draw(st.integers(0, 0xFFFF)), draw(st.integers(0, 255)), f(),
        )
    if kind == "attitude_q":
        return "attitude_quaternion", (draw(st.integers(0, 0xFFFFFFFF)), f(), f(), f(), f(), f(), f(), f(),
                                       [f(), f(), f(), f()])
    if kind == "command_long":
        return "command_long", (*target, draw(st.sampled_from(_COMMANDS) | st.integers(0, 0xFFFF)),
                                draw(st.integers(0, 255)), *(f() for _ in range(7)))
    if kind == "command_int":
        return "command_int", (*target, draw(st.integers(0, 255)), draw(st.sampled_from(_COMMANDS)), 0, 0,
                               f(), f(), f(), f(), draw(st.integers(-(2**31), 2**31 - 1)),
                               draw(st.integers(-(2**31), 2**31 - 1)), f())
    return "heartbeat", (draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                         draw(mav_u32), draw(st.integers(0, 255)))


@pytest.fixture(scope="module")
def mav_rig() -> Iterator[tuple[Any, Any, Any, Any]]:
    """The built-in rig on a MockBus and a manual clock, the endpoint around it, and a ground station's link."""
    pytest.importorskip("pymavlink")
    from pantilt.mavlink import GimbalEndpoint, load_mavutil

    mavutil = load_mavutil()
    clock = ManualClock()
    servos = [SimServo(get_model("xm430-w350"), i, clock=clock, firmware=46) for i in (1, 2)]
    bus = MockBus(servos, clock=clock, advance_s=0.0005)
    rig = PanTiltController(default_config(), bus=bus, clock=clock)
    rig.connect()
    link = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    endpoint = GimbalEndpoint(rig, connection=f"udpout:127.0.0.1:{link.port.getsockname()[1]}")
    endpoint.start()
    while link.recv_match(blocking=False) is not None:
        pass  # the first heartbeat: the link learns where the endpoint is
    yield endpoint, rig, bus, link
    print("mavlink fuzz:", endpoint.stats.summary(), "applied", dict(endpoint.stats.applied))  # shown with -s
    endpoint.stop()
    rig.close()
    link.close()
    bus.close()


@fuzz(300)
@given(st.lists(mavlink_messages(), min_size=1, max_size=4), st.sampled_from([(255, 190), (1, 1), (250, 190)]))
def test_mavlink_messages_with_random_fields_never_raise_nor_move_beyond_the_limits(
    mav_rig: tuple[Any, Any, Any, Any], messages: list[tuple[str, tuple[Any, ...]]], source: tuple[int, int]
) -> None:
    endpoint, rig, bus, link = mav_rig
    sender = link.mav.__class__(link, srcSystem=source[0], srcComponent=source[1])
    for name, fields in messages:
        try:
            getattr(sender, f"{name}_send")(*fields)
        except (struct.error, OverflowError, ValueError):
            assume(False)  # a value pymavlink cannot pack is not a message anyone can send
    endpoint.run_for(0.03)  # polls, runs three cycles, sends what is due: never raises
    failed = {k: v for k, v in endpoint.stats.ignored.items() if k == "internal error" or k.startswith("failed:")}
    assert failed == {}, failed
    pan, tilt = rig.config.pan.joint(), rig.config.tilt.joint()
    for servo_id, joint in ((rig.config.pan.id, pan), (rig.config.tilt.id, tilt)):
        lo, hi = joint.tick_limits
        for value in bus.written_values(servo_id, "Goal Position"):
            assert lo <= value <= hi, (servo_id, value, (lo, hi))
    assert rig.loop.fatal is None and rig.fault is None
