"""DynamixelBus on the wire: byte stuffing (the SDK's behaviour beside pantilt's), timeouts, retries, latency.

The stuffing cases drive the SDK's packet handlers and pantilt's subclasses over a scripted port object, so
the exact bytes can be compared; the bus-level cases open a DynamixelBus on such a port (``_open_serial``
replaced)
to inject drops, corruption and CRC complaints deterministically.
"""

from __future__ import annotations

import itertools
import logging
import os

import pytest
from _fakes import ScriptedPort
from dynamixel_sdk import COMM_SUCCESS, PortHandler, Protocol2PacketHandler
from hypothesis import given
from hypothesis import strategies as st

import pantilt.bus.dynamixel as dxl
from pantilt.bus.dynamixel import (
    DEFAULT_LATENCY_MS,
    RETURN_DELAY_MAX_MS,
    DynamixelBus,
    _Protocol2,
    _UrlPortHandler,
    check_latency_timer,
)
from pantilt.errors import CorruptPacket, InputError, NoSuchServo, PortError, ServoStatusError, Timeout
from pantilt.protocol import (
    Framer,
    Instruction,
    crc16,
    decode_instruction,
    encode_instruction,
    encode_status,
    stuff,
)

STUFF = b"\xff\xff\xfd"


class ToyServos:
    """A few Protocol 2.0 register files behind a ScriptedPort, with scripted faults. Enough for the wire."""

    def __init__(self, ids: tuple[int, ...] = (1, 2), model_number: int = 1020) -> None:
        self.regs = {i: bytearray(256) for i in ids}
        for regs in self.regs.values():
            regs[0:2] = model_number.to_bytes(2, "little")
            regs[6] = 52
        self.drop = 0  # answer nothing to the next N instructions
        self.corrupt = 0  # flip a CRC bit in the next N statuses
        self.crc_complaints = 0  # answer the next N with status error 3 (CRC)
        self.error = 0  # ERR byte of every status
        self.refuse = 0  # refuse the next N instructions (error 4, Data Limit), doing nothing
        self.hold = 0  # hold back the next N answers: each comes late, in front of the next instruction's answer
        self.held = b""
        self.received: list[bytes] = []

    def _status(self, servo_id: int, params: bytes = b"", error: int | None = None) -> bytes:
        raw = bytearray(encode_status(servo_id, self.error if error is None else error, params))
        if self.corrupt:
            self.corrupt -= 1
            raw[-1] ^= 0x01
        return bytes(raw)

    def __call__(self, raw: bytes) -> bytes:
        late, self.held = self.held, b""
        answer = self._answer(raw)
        if self.hold and answer:
            self.hold -= 1
            self.held, answer = answer, b""
        return late + answer

    def _answer(self, raw: bytes) -> bytes:
        self.received.append(raw)
        frames = Framer(2).frames(raw)
        assert len(frames) == 1 and frames[0].intact, f"the bus sent a bad packet: {raw.hex(' ')}"
        packet = decode_instruction(raw)
        if self.drop:
            self.drop -= 1
            return b""
        if self.crc_complaints and packet.id in self.regs:
            self.crc_complaints -= 1
            return self._status(packet.id, error=3)
        if self.refuse and packet.id in self.regs:
            self.refuse -= 1
            return self._status(packet.id, error=4)
        p = packet.params
        if packet.instruction == Instruction.PING:
            ids = sorted(self.regs) if packet.id == 0xFE else [packet.id]
            return b"".join(
                self._status(i, bytes(self.regs[i][0:2]) + bytes([self.regs[i][6]])) for i in ids if i in self.regs
            )
        if packet.instruction == Instruction.READ and packet.id in self.regs:
            address, length = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
            return self._status(packet.id, bytes(self.regs[packet.id][address : address + length]))
        if packet.instruction == Instruction.WRITE and packet.id in self.regs:
            address = int.from_bytes(p[0:2], "little")
            self.regs[packet.id][address : address + len(p) - 2] = p[2:]
            return self._status(packet.id)
        if packet.instruction == Instruction.SYNC_READ:
            address, length = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
            return b"".join(
                self._status(i, bytes(self.regs[i][address : address + length])) for i in p[4:] if i in self.regs
            )
        if packet.instruction == Instruction.BULK_READ:
            out = b""
            for k in range(0, len(p), 5):
                i, address, length = (
                    p[k],
                    int.from_bytes(p[k + 1 : k + 3], "little"),
                    int.from_bytes(p[k + 3 : k + 5], "little"),
                )
                if i in self.regs:
                    out += self._status(i, bytes(self.regs[i][address : address + length]))
            return out
        if packet.instruction == Instruction.SYNC_WRITE:
            address, length = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
            body = p[4:]
            for k in range(0, len(body), length + 1):
                if body[k] in self.regs:
                    self.regs[body[k]][address : address + length] = body[k + 1 : k + 1 + length]
            return b""
        return b""


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> ToyServos:
    servos = ToyServos()
    monkeypatch.setattr(dxl, "_open_serial", lambda port, baudrate: ScriptedPort(servos))
    return servos


@pytest.fixture
def bus(toy: ToyServos) -> DynamixelBus:
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=2) as b:
        b.attach(1, "xm430-w350")
        b.attach(2, "xm430-w350")
        yield b


def _sdk_port(scripted: ScriptedPort) -> PortHandler:
    """The SDK's own PortHandler, given a scripted port object instead of opening a device."""
    port = PortHandler("scripted")
    port.ser = scripted
    port.is_open = True
    port.baudrate = 1_000_000
    port.tx_time_per_byte = 0.01
    return port


def _our_port(scripted: ScriptedPort) -> _UrlPortHandler:
    port = _UrlPortHandler("scripted", baudrate=1_000_000, latency_ms=0.0, margin_ms=1.0, timeout_ms=None)
    port.ser = scripted
    port.is_open = True
    port.tx_time_per_byte = 0.01
    return port


# --------------------------------------------------------------------------- stuffing: instruction packets


def test_sdk_sends_ff_ff_fd_unstuffed_while_pantilt_stuffs_it() -> None:
    # Goal Position (116) of servo 1 written with the bytes FF FF FD 00: a payload holding the header pattern.
    data = [0xFF, 0xFF, 0xFD, 0x00]
    params = bytes([116, 0, *data])
    sdk_wire, our_wire = ScriptedPort(), ScriptedPort()
    assert Protocol2PacketHandler().writeTxOnly(_sdk_port(sdk_wire), 1, 116, 4, data) == COMM_SUCCESS
    assert _Protocol2().writeTxOnly(_our_port(our_wire), 1, 116, 4, data) == COMM_SUCCESS
    (sdk_bytes,), (our_bytes,) = sdk_wire.written, our_wire.written

    # The SDK: unstuffed, with the unstuffed LEN and a CRC over the unstuffed bytes.
    assert sdk_bytes == encode_instruction(1, Instruction.WRITE, params, stuffing=False)
    assert STUFF + b"\xfd" not in sdk_bytes
    # pantilt: FF FF FD FD, LEN one larger, CRC over the stuffed bytes: what the e-manual asks for.
    assert our_bytes == encode_instruction(1, Instruction.WRITE, params)
    assert our_bytes[7:-2] == bytes([0x03]) + stuff(params)
    assert STUFF + b"\xfd" in our_bytes[7:]
    assert our_bytes[5] | our_bytes[6] << 8 == (sdk_bytes[5] | sdk_bytes[6] << 8) + 1
    assert crc16(our_bytes[:-2]) == our_bytes[-2] | our_bytes[-1] << 8
    # A receiver that follows the spec reads pantilt's packet back exactly.
    assert decode_instruction(our_bytes).params == params


def test_unstuffed_sdk_packet_loses_a_byte_at_a_spec_receiver_when_data_holds_ff_ff_fd_fd() -> None:
    data = [0xFF, 0xFF, 0xFD, 0xFD]  # e.g. Homing Offset bytes; the SDK sends them as they are
    sdk_wire, our_wire = ScriptedPort(), ScriptedPort()
    Protocol2PacketHandler().writeTxOnly(_sdk_port(sdk_wire), 1, 20, 4, data)
    _Protocol2().writeTxOnly(_our_port(our_wire), 1, 20, 4, data)
    # De-stuffing per the spec drops the FD the SDK meant as data: the servo sees 3 data bytes, not 4.
    assert decode_instruction(sdk_wire.written[0]).params == bytes([20, 0, 0xFF, 0xFF, 0xFD])
    assert decode_instruction(our_wire.written[0]).params == bytes([20, 0, *data])


def test_packets_without_the_pattern_are_byte_identical_to_the_sdks() -> None:
    for data in ([0, 2, 0, 0], [0xFF, 0xFF, 0x00, 0xFD], [0xFD, 0xFF, 0xFF, 0xFF]):
        sdk_wire, our_wire = ScriptedPort(), ScriptedPort()
        Protocol2PacketHandler().writeTxOnly(_sdk_port(sdk_wire), 7, 116, 4, data)
        _Protocol2().writeTxOnly(_our_port(our_wire), 7, 116, 4, data)
        assert sdk_wire.written == our_wire.written


def test_emanual_sync_write_example_goes_out_byte_exact() -> None:
    # e-manual: Sync Write Goal Position, ID 1 <- 150, ID 2 <- 170.
    wire = ScriptedPort()
    param = [1, 150, 0, 0, 0, 2, 170, 0, 0, 0]
    _Protocol2().syncWriteTxOnly(_our_port(wire), 116, 4, param, len(param))
    assert wire.written == [bytes.fromhex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")]


# --------------------------------------------------------------------------- stuffing: status packets


def _read_through(handler: Protocol2PacketHandler, port: PortHandler, params: bytes) -> bytes:
    """Read len(params) bytes from servo 1 whose status (as a servo sends it: stuffed) carries ``params``."""
    port.ser.respond = lambda _raw: encode_status(1, 0, params)
    data, result, error = handler.readTxRx(port, 1, 0, len(params))
    assert result == COMM_SUCCESS and error == 0
    return bytes(data)


def _small_payloads() -> list[bytes]:
    return [bytes(p) for n in range(7) for p in itertools.product((0x00, 0xFD, 0xFF), repeat=n)]


def test_every_stuffed_status_payload_is_destuffed_exactly() -> None:
    sdk, ours = Protocol2PacketHandler(), _Protocol2()
    sdk_port, our_port = _sdk_port(ScriptedPort()), _our_port(ScriptedPort())
    sdk_wrong = []
    for params in _small_payloads():
        assert _read_through(ours, our_port, params) == params, params.hex(" ")
        if _read_through(sdk, sdk_port, params) != params:
            sdk_wrong.append(params)
    # The SDK side by side: of the 1093 payloads of up to 6 bytes from {00, FD, FF}, it garbles exactly the
    # one docs/protocol.md names (two stuffing sites close together).
    assert sdk_wrong == [bytes.fromhex("FF FF FD FF FD FD")]
    garbled = _read_through(sdk, sdk_port, sdk_wrong[0])
    # one data FD is lost, and the SDK hands out a CRC byte as the sixth data byte
    assert garbled[:5] == bytes.fromhex("FF FF FD FF FD")
    assert garbled[5] == encode_status(1, 0, sdk_wrong[0])[-2]


@given(
    st.lists(
        st.sampled_from([b"\xff", b"\xfd", b"\x00", b"\xff\xff\xfd", b"\xff\xff\xfd\xfd", b"\x12"]),
        max_size=40,
    )
)
def test_status_destuffing_round_trips_longer_payloads(parts: list[bytes]) -> None:
    params = b"".join(parts)
    assert _read_through(_Protocol2(), _our_port(ScriptedPort()), params) == params


def test_bus_reads_a_stuffed_span_through_bulk_read(bus: DynamixelBus, toy: ToyServos) -> None:
    # Homing Offset -1 (FF FF FF FF) followed by Moving Threshold 253 (FD 00 00 00): one span, stuffed once.
    toy.regs[1][20:28] = bytes.fromhex("FF FF FF FF FD 00 00 00")
    got = bus.bulk_read([(1, "Homing Offset"), (1, "Moving Threshold")])
    assert got == {(1, "Homing Offset"): -1, (1, "Moving Threshold"): 253}


def test_bus_writes_stuffed_values_that_the_servo_stores_exactly(bus: DynamixelBus, toy: ToyServos) -> None:
    bus.write(1, "Homing Offset", int.from_bytes(b"\xff\xff\xfd\xfd", "little", signed=True))
    assert bytes(toy.regs[1][20:24]) == b"\xff\xff\xfd\xfd"
    assert STUFF + b"\xfd\xfd" in toy.received[-1]  # stuffed on the wire: FF FF FD [FD] FD
    assert bus.read(1, "Homing Offset") == int.from_bytes(b"\xff\xff\xfd\xfd", "little", signed=True)


# --------------------------------------------------------------------------- timeouts and retries


def test_timeout_is_sized_from_baud_rate_packet_length_and_latency(toy: ToyServos) -> None:
    with DynamixelBus("toy://", baudrate=57_600, latency_ms=0, margin_ms=1.0) as bus:
        # Time stands still (the toy answers at once): the timeout is then exactly what is still to cross the line.
        bus._port.getCurrentTime = lambda: 1000.0  # type: ignore[method-assign]
        bus.attach(1, "xm430-w350")
        bus.read(1, "Present Position")
        byte_ms = 10_000 / 57_600
        # a Read is 14 bytes out; the SDK asks for 11 + 4 back
        expected = (14 + 15) * byte_ms + RETURN_DELAY_MAX_MS + 1.0
        assert bus._port.last_timeout_ms == pytest.approx(expected)
        bus.sync_read("Present Position", [1, 2])
        sync_expected = (16 + 2 * 15) * byte_ms + 2 * RETURN_DELAY_MAX_MS + 1.0
        assert bus._port.last_timeout_ms == pytest.approx(sync_expected)
        # A Sync Write gets no status: its 24 bytes are still on the line when the next read goes out, and the
        # read's status can only come after both (at 57600 bps that is 4 ms, longer than the status itself).
        bus.attach(2, "xm430-w350")
        bus.sync_write("Goal Position", {1: 2048, 2: 2048})
        bus.sync_read("Present Position", [1, 2])
        assert bus._port.last_timeout_ms == pytest.approx(sync_expected + 24 * byte_ms)
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=16, margin_ms=1.0) as fast:
        fast._port.getCurrentTime = lambda: 1000.0  # type: ignore[method-assign]
        fast.attach(1, "xm430-w350")
        fast.read(1, "Present Position")
        assert fast._port.last_timeout_ms == pytest.approx((14 + 15) * 0.01 + RETURN_DELAY_MAX_MS + 32 + 1.0)
        assert fast._port.last_timeout_ms < expected + 32  # faster wire, shorter timeout for the same latency


def test_fixed_timeout_overrides_the_computed_one(toy: ToyServos) -> None:
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, timeout_ms=7.5) as bus:
        bus.attach(1, "xm430-w350")
        bus.read(1, "Present Position")
        assert bus._port.last_timeout_ms == 7.5


def test_default_latency_is_16_ms_for_an_unknown_adapter_and_0_for_the_emulator() -> None:
    assert dxl._default_latency_ms("socket://localhost:1", "/nonexistent") == DEFAULT_LATENCY_MS
    assert dxl._default_latency_ms("dxlsim://?ids=1", "/nonexistent") == 0.0


def test_timeout_after_retries_each_logged(bus: DynamixelBus, toy: ToyServos, caplog: pytest.LogCaptureFixture) -> None:
    bus.read(1, "Present Position")  # servo 1 has answered: silence now is a Timeout, not NoSuchServo
    toy.drop = 3
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"), pytest.raises(Timeout) as info:
        bus.read(1, "Present Position")
    assert info.value.servo_id == 1
    assert info.value.instruction == "read Present Position"
    assert info.value.port == "toy://"
    assert isinstance(info.value, TimeoutError)
    retries = [r for r in caplog.records if "retry" in r.getMessage()]
    assert len(retries) == 2
    assert all("servo 1" in r.getMessage() and "read Present Position" in r.getMessage() for r in retries)


def test_a_dropped_status_is_retried_and_the_value_comes_through(
    bus: DynamixelBus, toy: ToyServos, caplog: pytest.LogCaptureFixture
) -> None:
    toy.regs[1][132:136] = (-1234).to_bytes(4, "little", signed=True)
    toy.drop = 1
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
        assert bus.read(1, "Present Position") == -1234
    assert len([r for r in caplog.records if "retry 1 of 2" in r.getMessage()]) == 1


def test_silence_from_a_servo_never_heard_is_no_such_servo(toy: ToyServos) -> None:
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=1) as bus:
        with pytest.raises(NoSuchServo) as info:
            bus.ping(9)
        assert info.value.servo_id == 9
        assert "baud rate" in str(info.value)
        bus.attach(9, "xm430-w350")
        with pytest.raises(NoSuchServo):
            bus.read(9, "Present Position")


def test_corrupt_status_retried_then_corrupt_packet(
    bus: DynamixelBus, toy: ToyServos, caplog: pytest.LogCaptureFixture
) -> None:
    toy.regs[2][132:136] = (77).to_bytes(4, "little")
    toy.corrupt = 1
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
        assert bus.read(2, "Present Position") == 77
    assert any("servo 2" in r.getMessage() and "retry 1 of 2" in r.getMessage() for r in caplog.records)
    toy.corrupt = 3
    with pytest.raises(CorruptPacket) as info:
        bus.read(2, "Present Position")
    assert info.value.servo_id == 2 and "read Present Position" in str(info.value)


def test_a_servo_that_saw_a_bad_crc_is_asked_again(
    bus: DynamixelBus, toy: ToyServos, caplog: pytest.LogCaptureFixture
) -> None:
    toy.crc_complaints = 1
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
        bus.write(1, "Goal Position", 1000)
    assert bytes(toy.regs[1][116:120]) == (1000).to_bytes(4, "little")
    assert any("corrupt instruction" in r.getMessage() for r in caplog.records)
    toy.crc_complaints = 3
    with pytest.raises(ServoStatusError) as info:
        bus.write(1, "Goal Position", 1000)
    assert int(info.value.error) == 3


def test_a_late_refusal_of_another_instruction_is_not_taken_for_the_answer(
    toy: ToyServos, caplog: pytest.LogCaptureFixture
) -> None:
    # A refusal carries no parameters, so it fits any question: a stalled one, coming behind its time, was read
    # as the next read's answer (the soak saw it: a Write's late Data Limit Error raised by a recover's read).
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=0) as bus:
        bus.attach(1, "xm430-w350")
        toy.regs[1][132:136] = (2048).to_bytes(4, "little")
        assert bus.read(1, "Present Position") == 2048
        toy.refuse, toy.hold = 1, 1
        with pytest.raises(Timeout):
            bus.write(1, "Goal Position", 100)  # refused, and its status is late
        assert toy.held  # on its way
        with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
            assert bus.read(1, "Present Position") == 2048  # retries=0, yet asked once more
        assert any("late status" in r.getMessage() for r in caplog.records)
        # A refusal of its own is believed on the second ask, and only one second ask is made.
        toy.refuse, toy.hold = 1, 1
        with pytest.raises(Timeout):
            bus.write(1, "Goal Position", 100)
        toy.refuse = 2
        sent = len(toy.received)
        with pytest.raises(ServoStatusError) as info:
            bus.read(1, "Present Position")
        assert int(info.value.error) == 4 and info.value.servo_id == 1
        assert len(toy.received) - sent == 2


def test_a_late_crc_complaint_of_another_instruction_is_asked_again_even_without_retries(toy: ToyServos) -> None:
    # The soak saw it: a Write corrupted on the way got a CRC complaint that came late, and a recover's read with no
    # retries left took it for its own answer. A late CRC complaint is the same question of whose answer it is.
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=0) as bus:
        bus.attach(1, "xm430-w350")
        toy.regs[1][132:136] = (2048).to_bytes(4, "little")
        assert bus.read(1, "Present Position") == 2048
        toy.crc_complaints, toy.hold = 1, 1
        with pytest.raises(Timeout):
            bus.write(1, "Goal Position", 100)  # complained about, and the complaint is late
        assert toy.held
        sent = len(toy.received)
        assert bus.read(1, "Present Position") == 2048  # retries=0, yet asked once more
        assert len(toy.received) - sent == 2


def test_a_refusal_long_after_a_timeout_is_believed_at_once(
    toy: ToyServos, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("pantilt.bus.base.LATE_STATUS_S", -1.0)  # the late window has passed at once
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=2) as bus:
        bus.attach(1, "xm430-w350")
        bus.read(1, "Present Position")
        toy.drop = 3
        with pytest.raises(Timeout):
            bus.read(1, "Present Position")
        toy.refuse = 1
        sent = len(toy.received)
        with pytest.raises(ServoStatusError):
            bus.read(1, "Present Position")
        assert len(toy.received) - sent == 1


def test_sync_read_timeout_names_the_silent_servo(bus: DynamixelBus, toy: ToyServos) -> None:
    assert bus.sync_read("Present Position", [1, 2]) == {1: 0, 2: 0}
    del toy.regs[2]
    with pytest.raises(Timeout) as info:
        bus.sync_read("Present Position", [1, 2])
    assert info.value.servo_id == 2 and info.value.instruction == "sync read Present Position"


def test_retries_zero_means_one_try(toy: ToyServos, caplog: pytest.LogCaptureFixture) -> None:
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, retries=0) as bus:
        bus.attach(1, "xm430-w350")
        bus.read(1, "Present Position")
        toy.drop = 1
        with caplog.at_level(logging.WARNING, logger="pantilt.bus"), pytest.raises(Timeout):
            bus.read(1, "Present Position")
        assert not [r for r in caplog.records if "retry" in r.getMessage()]
        assert bus.read(1, "Present Position") == 0


def test_late_bytes_are_read_before_the_timeout_fires() -> None:
    # The process was not scheduled while the answer arrived: the deadline has passed but the bytes are there.
    wire = ScriptedPort()
    port = _our_port(wire)
    port.setPacketTimeoutMillis(0.0)
    wire.rx += encode_status(1, 0, b"\x01\x02")
    assert port.isPacketTimeout() is False  # one grace period while bytes wait
    rx, result = _Protocol2().rxPacket(port, False)
    assert result == COMM_SUCCESS and bytes(rx[9:11]) == b"\x01\x02"
    port.setPacketTimeoutMillis(0.0)
    assert port.isPacketTimeout() is True  # nothing waiting: a timeout


def test_broadcast_ping_scan_finds_every_servo_and_stops_early(toy: ToyServos) -> None:
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0) as bus:
        found = bus.scan(range(0, 3))
        assert [(r.id, r.model_number, r.firmware, r.model) for r in found] == [
            (1, 1020, 52, "xm430_w350"),
            (2, 1020, 52, "xm430_w350"),
        ]
        # only one packet went out: one broadcast ping, not a ping per id
        assert len(toy.received) == 1 and toy.received[0][4] == 0xFE


# --------------------------------------------------------------------------- opening ports, latency timer


def test_missing_port_directory_and_bad_baud_rate_say_what_to_do(tmp_path: os.PathLike[str]) -> None:
    with pytest.raises(PortError, match="no such serial device"):
        DynamixelBus(os.path.join(tmp_path, "ttyUSB9"), baudrate=1_000_000)
    with pytest.raises(PortError, match="directory"):
        DynamixelBus(str(tmp_path), baudrate=1_000_000)
    with pytest.raises(InputError, match="baudrate"):
        DynamixelBus("loop://", baudrate=0)
    with pytest.raises(PortError, match="bps"):
        dxl._open_serial("loop://", -5)
    with pytest.raises(PortError):
        DynamixelBus("nosuchscheme://x", baudrate=57_600)


def test_opens_a_real_tty_by_path_and_closes_twice() -> None:
    master, slave = os.openpty()
    try:
        bus = DynamixelBus(os.ttyname(slave), baudrate=57_600, latency_ms=0, retries=0)
        assert bus.baudrate == 57_600 and bus.serial.is_open
        bus.close()
        bus.close()
        assert bus.closed
        with pytest.raises(PortError, match="closed"):
            bus.ping(1)
    finally:
        os.close(master)
        os.close(slave)


def _fake_sysfs(root: os.PathLike[str], tty: str, value: str) -> None:
    folder = os.path.join(root, "bus", "usb-serial", "devices", tty)
    os.makedirs(folder)
    with open(os.path.join(folder, "latency_timer"), "w") as handle:
        handle.write(value + "\n")


def test_latency_timer_above_1_ms_warns_once_with_the_fix(
    tmp_path: os.PathLike[str], caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(dxl, "_WARNED_LATENCY", set())
    _fake_sysfs(tmp_path, "ttyUSB7", "16")
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
        assert check_latency_timer("/dev/ttyUSB7", sysfs_root=tmp_path) == 16.0
        assert check_latency_timer("/dev/ttyUSB7", sysfs_root=tmp_path) == 16.0
    warnings = [r.getMessage() for r in caplog.records if "latency timer" in r.getMessage()]
    assert len(warnings) == 1
    assert 'ATTR{latency_timer}="1"' in warnings[0] and "16 ms" in warnings[0]


def test_latency_timer_of_1_ms_or_none_is_quiet(
    tmp_path: os.PathLike[str], caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(dxl, "_WARNED_LATENCY", set())
    _fake_sysfs(tmp_path, "ttyUSB3", "1")
    with caplog.at_level(logging.WARNING, logger="pantilt.bus"):
        assert check_latency_timer("/dev/ttyUSB3", sysfs_root=tmp_path) == 1.0
        assert check_latency_timer("/dev/ttyACM0", sysfs_root=tmp_path) is None
    assert not caplog.records


def test_bus_reads_the_adapters_latency_for_its_timeouts(
    tmp_path: os.PathLike[str], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(dxl, "_WARNED_LATENCY", set())
    monkeypatch.setattr(dxl.sys, "platform", "linux")
    master, slave = os.openpty()
    try:
        device = os.ttyname(slave)
        _fake_sysfs(tmp_path, os.path.basename(device), "16")
        with (
            caplog.at_level(logging.WARNING, logger="pantilt.bus"),
            DynamixelBus(device, baudrate=1_000_000, sysfs_root=tmp_path) as bus,
        ):
            assert bus.latency_ms == 16.0
        assert any("udev" in r.getMessage() for r in caplog.records)
    finally:
        os.close(master)
        os.close(slave)


def test_a_port_that_fails_mid_exchange_is_a_port_error(bus: DynamixelBus, toy: ToyServos) -> None:
    import serial

    def unplugged(data: bytes) -> int:
        raise serial.SerialException("device reports readiness to read but returned no data")

    bus.serial.write = unplugged
    with pytest.raises(PortError, match="check the cable") as info:
        bus.read(1, "Present Position")
    assert isinstance(info.value, OSError)
    assert bus._port.is_using is False  # the SDK's busy flag is not left set


def test_broadcast_ping_window_is_sized_from_baud_rate_and_highest_id(toy: ToyServos) -> None:
    for baud in (57_600, 1_000_000):
        with DynamixelBus("toy://", baudrate=baud, latency_ms=0, margin_ms=1.0) as bus:
            byte_ms = 10_000 / baud
            bus.scan(range(0, 41))  # nobody at 40: the whole window for ids 0..40 is waited
            assert bus._port.last_timeout_ms == pytest.approx(10 * byte_ms + 41 * (14 * byte_ms + 0.508) + 1.0)
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, margin_ms=1.0) as bus:
        bus.scan(range(0, 253))
        full = bus._port.last_timeout_ms
        assert full == pytest.approx(0.1 + 253 * (0.14 + RETURN_DELAY_MAX_MS) + 1.0)
    # the SDK's broadcastPing waits 252 × 14 bytes + 3 ms per id + 16 ms, whatever the ids asked for
    assert full < 252 * 14 * (10_000 / 1_000_000) + 3.0 * 252 + 16.0
    with DynamixelBus("toy://", baudrate=1_000_000, latency_ms=0, broadcast_slot_ms=3.0) as slow:
        slow.scan(range(0, 10))
        assert slow._port.last_timeout_ms == pytest.approx(0.1 + 10 * 3.0 + 1.0)


def test_reconfigure_changes_baud_rate_and_protocol_without_reopening() -> None:
    with DynamixelBus("dxlsim://?ids=1:xm430-w350,2:ax-12a&baud=1000000", baudrate=57_600, latency_ms=0) as bus:
        network = bus.serial.network
        assert bus.scan(range(4)) == []  # the servos are at 1 Mbps
        bus.reconfigure(baudrate=1_000_000)
        assert [r.id for r in bus.scan(range(4))] == [1]
        bus.reconfigure(protocol=1)
        assert bus.protocol == 1 and [(r.id, r.model) for r in bus.scan(range(4))] == [(2, "ax_12a")]
        assert bus.serial.network is network  # the same port and emulated servos throughout
        with pytest.raises(InputError):
            bus.reconfigure(protocol=3)


def test_a_tty_held_by_another_bus_is_refused_with_the_reason() -> None:
    master, slave = os.openpty()
    try:
        with DynamixelBus(os.ttyname(slave), baudrate=57_600, latency_ms=0) as first:
            assert first.serial.is_open
            with pytest.raises(PortError, match="another program holds the port"):
                DynamixelBus(os.ttyname(slave), baudrate=57_600, latency_ms=0)
    finally:
        os.close(master)
        os.close(slave)
