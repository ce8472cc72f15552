"""The abstract :class:`Bus`: servos reached by control-table item names, on any backend.

Template methods (python-can's ``BusABC`` pattern): the public calls here validate their input, resolve item
names through each servo's model, encode and range-check values, retry transient failures, decode status
errors and hardware alerts, and raise the pantilt error tree. A backend implements only small primitives that
move raw bytes (``_txrx_read(id, address, length) -> (data, error byte)`` and friends) and raise
:class:`WireFailure` when the wire fails. So retries, timeouts-to-errors and error decoding live once, here.

Conventions: servo ids 0..252; item names as the model files spell them (``"Goal Position"``, matched ignoring
case); values are the registers' raw integers (ticks and register units), signed items signed. Time in
seconds.
"""

from __future__ import annotations

import abc
import enum
import itertools
import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Final, Self, TypeVar

from pantilt.bus.events import BusEvent, BusObserver, Exchange, Retry, RetryKind, exchange_event, outcome_of
from pantilt.clock import Clock
from pantilt.errors import (
    BusError,
    CommunicationError,
    CorruptPacket,
    HardwareAlert,
    HardwareErrorStatus,
    InputError,
    NoSuchServo,
    PortError,
    ServoMismatch,
    ServoStatusError,
    StatusErrorNumber,
    Timeout,
    UnknownModel,
    WatchdogExpired,
)
from pantilt.models import Item, ServoModel, get_model
from pantilt.protocol.constants import (
    ALERT_BIT,
    BROADCAST_ID,
    ERROR_NUMBER_MASK,
    MAX_ID,
    P1_HARDWARE_BITS,
    P1_STATUS_BITS,
    P1Error,
)

__all__ = ["BROADCAST_ID", "MAX_ID", "Bus", "ScanResult", "WireFailure", "WireFailureKind"]

logger = logging.getLogger("pantilt.bus")

# Protocol 2.0 ERR byte: bit 7 alert, low 7 bits the error number. Protocol 1.0 ERR bits: the hardware conditions
# (at the bit positions of Hardware Error Status) and the refusals (P1_STATUS_BITS, most telling first).
_P2_ALERT: Final = ALERT_BIT
_P1_HARDWARE: Final = int(P1_HARDWARE_BITS)

_T = TypeVar("_T")

#: How long after a servo's status failed to come in time (bus clock seconds) a refusal from it is asked again:
#: its late status may still arrive, and a refusal (no parameters, an error number) is the one status shape that
#: fits any question, so the late refusal of an earlier instruction would be read as this one's answer.
LATE_STATUS_S: Final = 0.5


class WireFailureKind(enum.Enum):
    """What a backend primitive saw go wrong on the wire."""

    TIMEOUT = "timeout"  # no (complete) status packet in time
    CORRUPT = "corrupt"  # a status packet with a bad CRC/checksum, header, id or length


class WireFailure(Exception):
    """Raised by a backend primitive; the base turns it into Timeout, CorruptPacket or NoSuchServo.

    ``servo_id`` is the servo whose status was missing or bad (for a sync read, the first one), ``detail``
    says what was seen (``"no status within 1.2 ms"``). ``answered``: for a group read, the ``(data, ERR byte)``
    of the servos that answered before it (what observers see of the exchange).
    """

    def __init__(
        self,
        kind: WireFailureKind,
        servo_id: int | None,
        detail: str = "",
        *,
        answered: Mapping[int, tuple[bytes, int]] | None = None,
    ) -> None:
        super().__init__(f"{kind.value}: {detail}" if detail else kind.value)
        self.kind = kind
        self.servo_id = servo_id
        self.detail = detail
        self.answered: Mapping[int, tuple[bytes, int]] = answered if answered is not None else {}


@dataclass(frozen=True, slots=True)
class ScanResult:
    """One servo found by a scan.

    ``model`` is pantilt's name for the model number (None when pantilt has no table for it); ``firmware`` the
    Firmware Version register (None when it could not be read); ``baud`` in bits per second; ``alert`` whether
    the servo reported a hardware error when it answered.
    """

    id: int
    model: str | None
    model_number: int
    firmware: int | None
    protocol: int
    baud: int
    alert: bool = False

    def as_dict(self) -> dict[str, Any]:
        """The keys ``pantilt scan --json`` prints: id, model, model_number, firmware, protocol, baud."""
        return {
            "id": self.id,
            "model": self.model,
            "model_number": self.model_number,
            "firmware": self.firmware,
            "protocol": self.protocol,
            "baud": self.baud,
        }


@dataclass(frozen=True, slots=True)
class _Plan:
    """A precomputed group transfer: one item at one address for a tuple of ids (the hot path's lookups)."""

    item: Item
    ids: tuple[int, ...]
    instruction: str


@dataclass(frozen=True, slots=True)
class _BlockPlan:
    """A precomputed sync write of a contiguous run of items: per address layout, its ids (hot path)."""

    names: tuple[str, ...]
    groups: tuple[tuple[int, int, tuple[Item, ...], tuple[int, ...]], ...]  # (start, length, items, ids)
    instruction: str


def _check_id(servo_id: object) -> int:
    if isinstance(servo_id, bool) or not isinstance(servo_id, int):
        raise InputError(f"a servo id is an integer 0..{MAX_ID}, not {type(servo_id).__name__} {servo_id!r}")
    if not 0 <= servo_id <= MAX_ID:
        raise InputError(f"servo id {servo_id} is out of range 0..{MAX_ID}")
    return servo_id


def _check_ids(ids: Iterable[int], what: str) -> tuple[int, ...]:
    if isinstance(ids, int | str | bytes):
        raise InputError(f"{what}: give the servo ids as a sequence, not {type(ids).__name__} {ids!r}")
    result = tuple(_check_id(i) for i in ids)
    if not result:
        raise InputError(f"{what}: no servo ids given")
    if len(set(result)) != len(result):
        dupes = sorted({i for i in result if result.count(i) > 1})
        raise InputError(f"{what}: servo id(s) {dupes} given more than once")
    return result


class Bus(abc.ABC):
    """Servos on one port, reached by item name. Use as a context manager; :meth:`close` is safe twice.

    The bus knows each servo's model, from :meth:`ping` (done on first use of an id) or given with
    :meth:`attach`, and resolves item names through it. Transient failures (no status, a corrupt status, a
    servo that saw a bad CRC) are retried up to ``retries`` times, each retry logged as a WARNING on the
    ``pantilt.bus`` logger with the servo id and the instruction. Errors carry the port, the servo id and the
    instruction:

    - :class:`~pantilt.errors.Timeout` — a servo that answered before did not answer;
    - :class:`~pantilt.errors.NoSuchServo` — no servo has ever answered at that id on this bus;
    - :class:`~pantilt.errors.CorruptPacket` — the answers kept failing their CRC/checksum;
    - :class:`~pantilt.errors.ServoStatusError` — the servo refused the instruction (its error number);
    - :class:`~pantilt.errors.HardwareAlert` — the servo reports a hardware error (the Hardware Error Status
      read and decoded); it has dropped torque and needs a :meth:`reboot`.
    - :class:`~pantilt.errors.InputError` — bad ids, unknown items, values that do not fit an item, a write
      to a read-only item: refused before anything goes on the wire.

    Status Return Level 2 (the factory default: every instruction answered) is assumed. A bus is not
    thread-safe: one thread talks on it at a time.
    """

    def __init__(self, *, port_name: str, protocol: int, retries: int = 2) -> None:
        if protocol not in (1, 2):
            raise InputError(f"protocol must be 1 or 2, not {protocol!r}")
        self._port_name = port_name
        self._protocol = protocol
        self.retries = retries
        self._models: dict[int, ServoModel] = {}
        self._answered: set[int] = set()
        self._items: dict[tuple[int, str], Item] = {}
        self._plans: dict[tuple[str, str, tuple[int, ...]], _Plan] = {}
        self._blocks: dict[tuple[tuple[str, ...], tuple[int, ...]], _BlockPlan] = {}
        self._closed = False
        self._observers: tuple[BusObserver, ...] = ()
        self._late_until: dict[int, float] = {}  # servo id -> bus clock time until which its late status may come

    # ------------------------------------------------------------------ properties and lifecycle

    @property
    def port_name(self) -> str:
        """The port this bus talks on (a device path or a pyserial URL)."""
        return self._port_name

    @property
    def protocol(self) -> int:
        """The Dynamixel protocol version, 1 or 2."""
        return self._protocol

    @property
    @abc.abstractmethod
    def baudrate(self) -> int:
        """The bus's baud rate in bits per second."""

    @property
    def clock(self) -> Clock | None:
        """The clock the servos at the far end run on, when they have one of their own (emulated servos: the
        emulator's clock, which may be manual or accelerated); None for real servos, which live in real time.
        A controller on this bus times its waits with it."""
        return None

    @property
    def retries(self) -> int:
        """How many times a transient failure is retried (0: never)."""
        return self._retries

    @retries.setter
    def retries(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(f"retries must be an integer >= 0, not {value!r}")
        self._retries = value

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed

    @property
    def models(self) -> Mapping[int, ServoModel]:
        """The model the bus knows for each servo id (a copy)."""
        return dict(self._models)

    def close(self) -> None:
        """Release the port. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self._port_name!r} protocol {self._protocol} {state}>"

    # ------------------------------------------------------------------ observers

    def add_observer(self, observer: BusObserver) -> None:
        """Call ``observer(event)`` with every :class:`~pantilt.bus.events.Exchange` and
        :class:`~pantilt.bus.events.Retry` from now on (see :mod:`pantilt.bus.events`)."""
        if not callable(observer):
            raise InputError(f"an observer is a callable taking one event, not {observer!r}")
        self._observers = (*self._observers, observer)

    def remove_observer(self, observer: BusObserver) -> None:
        """Stop calling ``observer``; InputError when it is not observing."""
        if observer not in self._observers:
            raise InputError(f"{observer!r} is not observing this bus")
        found = self._observers.index(observer)
        self._observers = self._observers[:found] + self._observers[found + 1 :]

    def _clock_now(self) -> float:
        """The bus's clock for its events, in seconds (a backend with a clock of its own overrides it)."""
        return time.monotonic()

    def _notify(self, event: BusEvent) -> None:
        for observer in self._observers:
            observer(event)

    # ------------------------------------------------------------------ models and items

    def attach(self, servo_id: int, model: str | int | ServoModel) -> ServoModel:
        """Tell the bus which model the servo ``servo_id`` is (a name, a model number or a ServoModel).

        Nothing goes on the wire. Returns the model. A later :meth:`ping` that finds another model number
        raises ServoMismatch.
        """
        _check_id(servo_id)
        resolved = model if isinstance(model, ServoModel) else get_model(model)
        if resolved.protocol != self._protocol:
            raise InputError(
                f"servo {servo_id}: {resolved.name} speaks Protocol {resolved.protocol}.0, "
                f"but this bus speaks Protocol {self._protocol}.0"
            )
        self._models[servo_id] = resolved
        self._forget(servo_id)
        return resolved

    def model_of(self, servo_id: int) -> ServoModel:
        """The model of ``servo_id``: the attached one, or learned by pinging it now."""
        model = self._models.get(servo_id)
        if model is not None:
            return model
        _check_id(servo_id)
        number = self.ping(servo_id)
        model = self._models.get(servo_id)
        if model is None:
            raise UnknownModel(
                f"servo {servo_id} on {self._port_name} is model number {number}, which pantilt has no "
                f"control table for: attach a model with bus.attach({servo_id}, MODEL)"
            )
        return model

    def item(self, servo_id: int, name: str) -> Item:
        """The control-table item ``name`` of the servo ``servo_id`` (UnknownItem if its model lacks it)."""
        key = (servo_id, name)
        found = self._items.get(key)
        if found is None:
            found = self.model_of(servo_id).item(name)
            self._items[key] = found
        return found

    def _forget(self, servo_id: int) -> None:
        for item_key in [k for k in self._items if k[0] == servo_id]:
            del self._items[item_key]
        for plan_key in [k for k, plan in self._plans.items() if servo_id in plan.ids]:
            del self._plans[plan_key]
        for block_key in [k for k in self._blocks if servo_id in k[1]]:
            del self._blocks[block_key]

    def _plan(self, kind: str, name: str, ids: tuple[int, ...]) -> _Plan | None:
        """The precomputed group transfer, or None when the servos' items differ (different models)."""
        key = (kind, name, ids)
        plan = self._plans.get(key)
        if plan is None:
            items = [self.item(i, name) for i in ids]
            if kind == "sync write":
                for servo_id, it in zip(ids, items, strict=True):
                    if not it.writable:
                        raise InputError(f"servo {servo_id}: {it.name!r} is read-only; it cannot be written")
            first = items[0]
            if any(it.address != first.address or it.size != first.size for it in items[1:]):
                return None
            plan = _Plan(first, ids, f"{kind} {first.name}")
            self._plans[key] = plan
        return plan

    # ------------------------------------------------------------------ the public calls

    def ping(self, servo_id: int) -> int:
        """Ping ``servo_id`` and return its model number; the bus then knows its model (if pantilt does).

        A hardware alert does not make ping fail (ping asks who is there): read Hardware Error Status.
        Raises ServoMismatch when the servo was attached as another model.
        """
        return self.identify(servo_id).model_number

    def identify(self, servo_id: int) -> ScanResult:
        """Ping ``servo_id``: its model number, model name, firmware, protocol and baud rate."""
        self._check_open()
        _check_id(servo_id)
        number, firmware, error = self._run("ping", servo_id, self._txrx_ping, servo_id)
        self._answered.add(servo_id)
        self._check_error(error, servo_id, "ping", allow_alert=True)
        return self._learn(servo_id, number, firmware, error)

    def read(self, servo_id: int, item: str) -> int:
        """The value of ``item`` of servo ``servo_id`` (signed items signed)."""
        self._check_open()
        _check_id(servo_id)
        it = self._items.get((servo_id, item)) or self.item(servo_id, item)
        instruction = f"read {it.name}"
        data, error = self._run(instruction, servo_id, self._txrx_read, servo_id, it.address, it.size)
        self._answered.add(servo_id)
        if error:
            # Reading Hardware Error Status is how one learns what an alert is about: never refused for one.
            self._check_error(error, servo_id, instruction, allow_alert=it.name == "Hardware Error Status")
        return self._decode(it, data, servo_id, instruction)

    def write(self, servo_id: int, item: str, value: int) -> None:
        """Write ``value`` to ``item`` of servo ``servo_id`` and check the servo's status.

        InputError before the wire for a read-only item or a value that does not fit the item; the servo's own
        refusals (an EEPROM item while torque is on, a value beyond a limit) raise ServoStatusError.
        """
        self._check_open()
        _check_id(servo_id)
        it = self._items.get((servo_id, item)) or self.item(servo_id, item)
        data = self._encode(it, value, servo_id)
        instruction = f"write {it.name}"
        error = self._run(instruction, servo_id, self._txrx_write, servo_id, it.address, data)
        self._answered.add(servo_id)
        if error:
            if self._watchdog_refused(error, servo_id, it.name):
                raise WatchdogExpired(port=self._port_name, servo_id=servo_id, instruction=instruction)
            self._check_error(error, servo_id, instruction)

    def _watchdog_refused(self, error: int, servo_id: int, item: str) -> bool:
        """Whether a data-range refusal of a goal write is the Bus Watchdog's (it expired): read it to tell, since
        the status says only "data range" either way."""
        if self._protocol != 2 or error & ERROR_NUMBER_MASK != StatusErrorNumber.DATA_RANGE:
            return False
        if not item.startswith("Goal ") or not self.model_of(servo_id).has("Bus Watchdog"):
            return False
        try:
            value = self.read(servo_id, "Bus Watchdog")
        except BusError:
            return False  # cannot tell: the servo's own refusal stands
        return value in (-1, 255)  # expired (the 1-byte item of the X series reads 255 unsigned)

    def sync_read(self, item: str, ids: Sequence[int]) -> dict[int, int]:
        """``{id: value}`` of ``item`` for every id, in one exchange where the protocol allows.

        Protocol 2.0: one Sync Read (servos of different models whose items lie at different addresses: one
        Bulk Read). Protocol 1.0 has no Sync Read: one read per servo.
        """
        self._check_open()
        key = ids if type(ids) is tuple else tuple(ids)
        plan = self._plans.get(("sync read", item, key))
        if plan is None:
            key = _check_ids(key, f"sync read {item!r}")
            if not self._supports_sync_read:
                return {i: self.read(i, item) for i in key}
            plan = self._plan("sync read", item, key)
            if plan is None:  # items at different addresses: a bulk read does it in one exchange
                found = self.bulk_read([(i, item) for i in key])
                return {i: found[(i, item)] for i in key}
        it = plan.item
        raw = self._run(plan.instruction, None, self._txrx_sync_read, it.address, it.size, plan.ids)
        self._answered.update(plan.ids)
        out: dict[int, int] = {}
        for servo_id in plan.ids:
            data, error = raw[servo_id]
            if error:
                self._check_error(error, servo_id, plan.instruction)
            out[servo_id] = self._decode(it, data, servo_id, plan.instruction)
        return out

    def sync_write(self, item: str, values: Mapping[int, int]) -> None:
        """Write ``values[id]`` to ``item`` of every servo in one Sync Write (no status packets come back).

        Every value is checked before anything goes on the wire. Servos of different models whose items lie at
        different addresses get one Sync Write per address.
        """
        self._check_open()
        if not isinstance(values, Mapping):
            raise InputError(f"sync write {item!r}: give the values as a mapping {{id: value}}, not {values!r}")
        key = tuple(values)
        plan = self._plans.get(("sync write", item, key))
        if plan is None:
            key = _check_ids(key, f"sync write {item!r}")
            plan = self._plan("sync write", item, key)
            if plan is None:
                self._sync_write_mixed(item, values)
                return
        it = plan.item
        encode = it.encode
        try:
            payload = {i: encode(values[i]) for i in plan.ids}
        except InputError:
            for i in plan.ids:  # say which servo's value is wrong
                self._encode(it, values[i], i)
            raise
        self._run(plan.instruction, None, self._tx_sync_write, it.address, it.size, payload)

    def sync_write_items(self, items: Sequence[str], values: Mapping[int, Sequence[int]]) -> None:
        """Write a contiguous run of items in one Sync Write: ``values[id]`` holds one value per item, in order.

        ``items`` must lie back to back in each servo's control table, in ascending address order (Profile
        Acceleration 108, Profile Velocity 112, Goal Position 116 on the X series; Goal Position 30 and Moving
        Speed 32 on the AX), so that each servo takes all of them from one packet, at once. Every value is
        checked against its item before anything goes on the wire. Servos whose models place the run at
        different addresses get one Sync Write per address. No status packets come back.
        """
        self._check_open()
        if not isinstance(values, Mapping):
            raise InputError(f"sync write items: give the values as a mapping {{id: values}}, not {values!r}")
        if type(items) is tuple:
            names: tuple[str, ...] = items
        elif isinstance(items, str | bytes) or not isinstance(items, Sequence):
            raise InputError(f"sync write items: give the item names as a sequence, not {items!r}")
        else:
            names = tuple(items)
        key = tuple(values)
        block = self._blocks.get((names, key))
        if block is None:
            block = self._block_plan(names, _check_ids(key, f"sync write {', '.join(map(str, names))}"))
            self._blocks[(names, key)] = block
        payloads = []
        for start, length, its, ids in block.groups:
            payload: dict[int, bytes] = {}
            for servo_id in ids:
                row = values[servo_id]
                if isinstance(row, str | bytes) or not isinstance(row, Sequence) or len(row) != len(its):
                    raise InputError(
                        f"servo {servo_id}: a sync write of {', '.join(it.name for it in its)} takes "
                        f"{len(its)} values (one per item, in order), not {row!r}"
                    )
                payload[servo_id] = b"".join([self._encode(it, v, servo_id) for it, v in zip(its, row, strict=True)])
            payloads.append((start, length, payload))
        for start, length, payload in payloads:  # every value was checked before the first packet
            self._run(block.instruction, None, self._tx_sync_write, start, length, payload)

    def _block_plan(self, names: tuple[str, ...], ids: tuple[int, ...]) -> _BlockPlan:
        if not names:
            raise InputError("sync write items: no item names given")
        groups: dict[tuple[int, ...], tuple[tuple[Item, ...], list[int]]] = {}
        for servo_id in ids:
            its = tuple(self.item(servo_id, name) for name in names)
            for it in its:
                if not it.writable:
                    raise InputError(f"servo {servo_id}: {it.name!r} is read-only; it cannot be written")
            for a, b in itertools.pairwise(its):
                if a.address + a.size != b.address:
                    model = self.model_of(servo_id).name
                    raise InputError(
                        f"servo {servo_id} ({model}): {a.name!r} (address {a.address}, {a.size} bytes) and "
                        f"{b.name!r} (address {b.address}) are not contiguous: a block sync write needs items "
                        "back to back in ascending address order"
                    )
            layout = tuple(x for it in its for x in (it.address, it.size))
            groups.setdefault(layout, (its, []))[1].append(servo_id)
        plans = tuple(
            (its[0].address, its[-1].address + its[-1].size - its[0].address, its, tuple(members))
            for its, members in groups.values()
        )
        first = plans[0][2]
        return _BlockPlan(names, plans, f"sync write {', '.join(it.name for it in first)}")

    def _sync_write_mixed(self, item: str, values: Mapping[int, int]) -> None:
        groups: dict[tuple[int, int], dict[int, bytes]] = {}
        names: dict[tuple[int, int], str] = {}
        for servo_id, value in values.items():
            it = self.item(servo_id, item)
            groups.setdefault((it.address, it.size), {})[servo_id] = self._encode(it, value, servo_id)
            names[(it.address, it.size)] = it.name
        for (address, size), payload in groups.items():
            self._run(f"sync write {names[(address, size)]}", None, self._tx_sync_write, address, size, payload)

    def bulk_read(self, requests: Iterable[tuple[int, str]]) -> dict[tuple[int, str], int]:
        """Read mixed items of several servos: ``{(id, item): value}`` for every ``(id, item)`` requested.

        Protocol 2.0: one Bulk Read, each servo's items read as one span of its table (from the lowest to the
        highest address asked for). Protocol 1.0: one read per servo.
        """
        self._check_open()
        wanted = list(requests)
        if not wanted:
            raise InputError("bulk read: no (id, item) pairs given")
        spans: dict[int, list[tuple[str, Item]]] = {}
        for pair in wanted:
            if not (isinstance(pair, tuple) and len(pair) == 2):
                raise InputError(f"bulk read: each request is an (id, item) pair, not {pair!r}")
            servo_id, name = pair
            _check_id(servo_id)
            spans.setdefault(servo_id, []).append((name, self.item(servo_id, name)))
        layout = []
        for servo_id, items in spans.items():
            start = min(it.address for _, it in items)
            end = max(it.address + it.size for _, it in items)
            layout.append((servo_id, start, end - start))
        names = ", ".join(sorted({it.name for items in spans.values() for _, it in items}))
        instruction = f"bulk read {names}"
        if self._supports_bulk_read:
            raw = self._run(instruction, None, self._txrx_bulk_read, layout)
        else:
            raw = {
                servo_id: self._run(instruction, servo_id, self._txrx_read, servo_id, start, length)
                for servo_id, start, length in layout
            }
        out: dict[tuple[int, str], int] = {}
        for servo_id, start, length in layout:
            self._answered.add(servo_id)
            data, error = raw[servo_id]
            if error:
                allow = all(it.name == "Hardware Error Status" for _, it in spans[servo_id])
                self._check_error(error, servo_id, instruction, allow_alert=allow)
            if len(data) != length:
                raise CorruptPacket(
                    f"expected {length} data bytes, got {len(data)}",
                    port=self._port_name,
                    servo_id=servo_id,
                    instruction=instruction,
                )
            for name, it in spans[servo_id]:
                offset = it.address - start
                out[(servo_id, name)] = it.decode(data[offset : offset + it.size])
        return out

    def reboot(self, servo_id: int) -> None:
        """Reboot ``servo_id`` (Protocol 2.0): clears a hardware error; torque is off afterwards.

        The servo is unavailable for a short time after it answers (the e-manual does not give the time; poll
        with :meth:`ping`).
        """
        self._check_open()
        _check_id(servo_id)
        if self._protocol != 2:
            raise BusError(
                "Protocol 1.0 has no Reboot instruction: power-cycle the servo instead",
                port=self._port_name,
                servo_id=servo_id,
                instruction="reboot",
            )
        error = self._run("reboot", servo_id, self._txrx_reboot, servo_id)
        self._answered.add(servo_id)
        self._check_error(error, servo_id, "reboot", allow_alert=True)

    def scan(
        self,
        ids: Iterable[int] = range(MAX_ID + 1),
        *,
        progress: Callable[[int, int], None] | None = None,
    ) -> list[ScanResult]:
        """Every servo among ``ids`` that answers at this bus's baud rate and protocol, by ascending id.

        Protocol 2.0 uses one broadcast Ping whose wait is sized from the baud rate and the highest id asked
        for; Protocol 1.0 pings each id once (no retries: a missing servo is the common case). ``progress``
        is called as ``progress(done, total)``. Found servos become known to the bus (their models attached).
        """
        self._check_open()
        wanted = sorted(set(_check_ids(ids, "scan")))
        total = len(wanted)
        found: dict[int, tuple[int, int | None, int]] = {}
        if self._supports_broadcast_ping and total > 1:
            start = self._clock_now() if self._observers else 0.0
            try:
                answers = self._txrx_broadcast_ping(wanted[-1])
            except WireFailure as failure:
                logger.warning("%s: broadcast ping: %s", self._port_name, failure)
                answers = {}
            if self._observers:
                outcomes = {i: outcome_of(answers[i][2]) for i in sorted(answers)}
                self._notify(Exchange("broadcast_ping", "broadcast ping", tuple(outcomes), start, self._clock_now(),
                                      outcomes=outcomes))
            found = {i: answers[i] for i in wanted if i in answers}
            if progress is not None:
                progress(total, total)
        else:
            for done, servo_id in enumerate(wanted, 1):
                start = self._clock_now() if self._observers else 0.0
                try:
                    found[servo_id] = self._txrx_ping(servo_id)
                    if self._observers:
                        self._observe("ping", self._txrx_ping, (servo_id,), start, 0, True, found[servo_id], None)
                except WireFailure as failure:
                    if self._observers:
                        self._observe("ping", self._txrx_ping, (servo_id,), start, 0, True, None, failure)
                    if failure.kind is WireFailureKind.CORRUPT:
                        logger.warning("%s, servo %d: corrupt answer to a scan ping", self._port_name, servo_id)
                if progress is not None:
                    progress(done, total)
        results = []
        for servo_id, (number, firmware, error) in sorted(found.items()):
            self._answered.add(servo_id)
            try:
                results.append(self._learn(servo_id, number, firmware, error))
            except ServoMismatch:
                self._models.pop(servo_id, None)
                self._forget(servo_id)
                results.append(self._learn(servo_id, number, firmware, error))
        return results

    # ------------------------------------------------------------------ the machinery

    def _check_open(self) -> None:
        if self._closed:
            raise PortError("the bus is closed", port=self._port_name)

    def _learn(self, servo_id: int, number: int, firmware: int | None, error: int) -> ScanResult:
        """Record what a ping told: attach the model (or raise ServoMismatch against the attached one)."""
        attached = self._models.get(servo_id)
        name: str | None
        if attached is not None:
            if attached.number != number:
                raise ServoMismatch(
                    f"answers as model number {number}, but it was attached as {attached.name} "
                    f"(model number {attached.number}): check the id and the configuration",
                    port=self._port_name,
                    servo_id=servo_id,
                    instruction="ping",
                )
            name = attached.name
        else:
            try:
                model = get_model(number, firmware=firmware)
            except UnknownModel:
                name = None
            else:
                name = model.name
                if model.protocol == self._protocol:
                    self._models[servo_id] = model
                    self._forget(servo_id)
        alert = bool(error & _P2_ALERT) if self._protocol == 2 else bool(error & _P1_HARDWARE)
        return ScanResult(servo_id, name, number, firmware, self._protocol, self.baudrate, alert)

    def _encode(self, item: Item, value: int, servo_id: int) -> bytes:
        if not item.writable:
            raise InputError(f"servo {servo_id}: {item.name!r} is read-only; it cannot be written")
        try:
            return item.encode(value)
        except InputError as exc:
            raise InputError(f"servo {servo_id}: {exc}") from None

    def _decode(self, item: Item, data: bytes, servo_id: int, instruction: str) -> int:
        if len(data) != item.size:
            raise CorruptPacket(
                f"expected {item.size} data bytes, got {len(data)}",
                port=self._port_name,
                servo_id=servo_id,
                instruction=instruction,
            )
        return item.decode(data)

    def _run(self, instruction: str, servo_id: int | None, call: Callable[..., _T], *args: Any) -> _T:
        """Do one exchange with retries. ``servo_id`` is the servo addressed (None for group instructions)."""
        attempt = 0
        observed = self._observers
        while True:
            start = self._clock_now() if observed else 0.0
            try:
                result = call(*args)
            except WireFailure as failure:
                who = failure.servo_id if failure.servo_id is not None else servo_id
                final = attempt >= self._retries
                if failure.kind is WireFailureKind.TIMEOUT and who is not None:
                    self._late_until[who] = self._clock_now() + LATE_STATUS_S
                if observed:
                    self._observe(instruction, call, args, start, attempt, final, None, failure)
                if final:
                    raise self._wire_error(failure, who, instruction) from None
                attempt += 1
                if observed:
                    kind: RetryKind = "timeout" if failure.kind is WireFailureKind.TIMEOUT else "corrupt"
                    now = self._clock_now()
                    self._notify(Retry(instruction, who, kind, attempt, self._retries, now, failure.detail))
                logger.warning(
                    "%s, servo %s, %s: %s; retry %d of %d",
                    self._port_name,
                    "?" if who is None else who,
                    instruction,
                    failure,
                    attempt,
                    self._retries,
                )
                continue
            # A refusal that may be a late status is asked once more whatever the retries: it is no failure of
            # the wire, only a question of whose answer it is. That includes a CRC complaint: the late status may
            # be the servo's complaint about an earlier, corrupted instruction.
            stale_from = self._stale_refusal(result, servo_id) if self._late_until else None
            # A servo that saw a corrupt instruction (CRC/checksum error) is a transient wire fault too.
            crc_from = self._crc_complaint(result, servo_id)
            final = stale_from is None and (crc_from is None or attempt >= self._retries)
            if observed:
                self._observe(instruction, call, args, start, attempt, final, result, None)
            if final:
                return result
            attempt += 1
            if stale_from is not None:
                # Asked once more: a late status is consumed by now, and the same instruction's own answer, should
                # it come behind, answers the retry rightly. A second refusal is the servo's own.
                del self._late_until[stale_from]
                if observed:
                    now = self._clock_now()
                    # What the servo said: a CRC complaint is reported as one (it may be this instruction's own).
                    why: RetryKind = "crc" if crc_from == stale_from else "stale"
                    self._notify(Retry(instruction, stale_from, why, attempt, self._retries, now, "refusal"))
                logger.warning(
                    "%s, servo %d, %s: a refusal just after a late status of this servo (it may be that status, "
                    "of an earlier instruction); retry %d of %d",
                    self._port_name,
                    stale_from,
                    instruction,
                    attempt,
                    self._retries,
                )
                continue
            if observed:
                now = self._clock_now()
                self._notify(Retry(instruction, crc_from, "crc", attempt, self._retries, now, "CRC error"))
            logger.warning(
                "%s, servo %d, %s: the servo reports a corrupt instruction (CRC); retry %d of %d",
                self._port_name,
                crc_from,
                instruction,
                attempt,
                self._retries,
            )

    def _observe(
        self,
        label: str,
        call: Callable[..., Any],
        args: tuple[Any, ...],
        start: float,
        attempt: int,
        final: bool,
        result: Any,
        failure: WireFailure | None,
    ) -> None:
        """Tell the observers about one attempt of the primitive ``call(*args)`` (its result, or its failure)."""
        failed = None if failure is None else (failure.kind.value, failure.servo_id, failure.answered)
        event = exchange_event(
            self._models, label, getattr(call, "__name__", ""), args, result, failed, start, self._clock_now(), attempt,
            final,
        )
        if event is not None:
            self._notify(event)

    def _crc_complaint(self, result: object, servo_id: int | None) -> int | None:
        """The id of a servo whose status in ``result`` reports a CRC/checksum error, else None."""
        if type(result) is int:  # a write's or reboot's error byte
            return servo_id if result and self._is_crc_error(result) else None
        if type(result) is tuple:  # (data, error) of a read, (number, firmware, error) of a ping
            error = result[-1]
            return servo_id if error and self._is_crc_error(error) else None
        if type(result) is dict:  # {id: (data, error)} of a sync or bulk read ({id: outcome} of a sync write)
            for sid, entry in result.items():
                if type(entry) is tuple and entry[1] and self._is_crc_error(entry[1]):
                    return int(sid)
        return None

    def _stale_refusal(self, result: object, servo_id: int | None) -> int | None:
        """The id of a servo refusing in ``result`` (an error number; Protocol 1.0: a refusal bit) within
        :data:`LATE_STATUS_S` of a status of it that did not come in time, else None."""
        now = self._clock_now()
        late = self._late_until
        for sid in [sid for sid, until in late.items() if until < now]:
            del late[sid]
        if type(result) is int:  # a write's or reboot's error byte
            refused = servo_id if result and self._is_refusal(result) else None
        elif type(result) is tuple:  # a read's or ping's, error last
            refused = servo_id if result[-1] and self._is_refusal(result[-1]) else None
        elif type(result) is dict:  # {id: (data, error)} of a sync or bulk read
            refused = next(
                (
                    int(sid)
                    for sid, entry in result.items()
                    if type(entry) is tuple and entry[1] and self._is_refusal(entry[1]) and sid in late
                ),
                None,
            )
        else:
            refused = None
        return refused if refused is not None and refused in late else None

    def _is_refusal(self, error: int) -> bool:
        if self._protocol == 2:
            return bool(error & ERROR_NUMBER_MASK)
        return bool(error & 0x7F & ~_P1_HARDWARE)

    def _is_crc_error(self, error: int) -> bool:
        if self._protocol == 2:
            return error & ERROR_NUMBER_MASK == StatusErrorNumber.CRC
        return bool(error & P1Error.CHECKSUM)

    def _wire_error(self, failure: WireFailure, servo_id: int | None, instruction: str) -> CommunicationError:
        port = self._port_name
        detail = f" ({failure.detail})" if failure.detail else ""
        if failure.kind is WireFailureKind.CORRUPT:
            return CorruptPacket(
                f"corrupt status packet{detail}: check the wiring, termination, grounding and baud rate",
                port=port,
                servo_id=servo_id,
                instruction=instruction,
            )
        tries = f" after {self._retries + 1} tries" if self._retries else ""
        if servo_id is not None and servo_id not in self._answered:
            return NoSuchServo(
                f"no servo answers{tries}{detail} at {self.baudrate} bps, Protocol {self._protocol}.0: check "
                "the id, the baud rate, the protocol, power and wiring (pantilt scan finds servos)",
                port=port,
                servo_id=servo_id,
                instruction=instruction,
            )
        return Timeout(
            f"no status packet{tries}{detail}: check power and wiring; if it happens now and then, "
            "raise the adapter latency (latency_ms) or the retries",
            port=port,
            servo_id=servo_id,
            instruction=instruction,
        )

    def _check_error(self, error: int, servo_id: int, instruction: str, *, allow_alert: bool = False) -> None:
        """Raise the decoded error of a status ERR byte (nothing when it is 0)."""
        if not error:
            return
        port = self._port_name
        if self._protocol == 2:
            if error & _P2_ALERT and not allow_alert:
                raise HardwareAlert(
                    self._hardware_status(servo_id), port=port, servo_id=servo_id, instruction=instruction
                )
            number = error & ERROR_NUMBER_MASK
            if number:
                raise ServoStatusError(number, port=port, servo_id=servo_id, instruction=instruction)
            return
        hardware = error & _P1_HARDWARE
        if hardware and not allow_alert:
            raise HardwareAlert(HardwareErrorStatus(hardware), port=port, servo_id=servo_id, instruction=instruction)
        for bit, number in P1_STATUS_BITS:
            if error & bit:
                raise ServoStatusError(number, port=port, servo_id=servo_id, instruction=instruction)

    def _hardware_status(self, servo_id: int) -> HardwareErrorStatus:
        """Read and decode Hardware Error Status for an alert; empty when it cannot be read."""
        model = self._models.get(servo_id)
        if model is None or not model.has("Hardware Error Status"):
            return HardwareErrorStatus(0)
        it = model.item("Hardware Error Status")
        try:
            data, _ = self._run("read Hardware Error Status", servo_id, self._txrx_read, servo_id, it.address, it.size)
        except CommunicationError as exc:
            logger.warning("%s: could not read Hardware Error Status to decode an alert: %s", self._port_name, exc)
            return HardwareErrorStatus(0)
        if len(data) != it.size:
            return HardwareErrorStatus(0)
        return HardwareErrorStatus(it.decode(data))

    # ------------------------------------------------------------------ what a backend implements

    @property
    def _supports_sync_read(self) -> bool:
        """Whether the backend has a one-exchange Sync Read (Protocol 2.0)."""
        return self._protocol == 2

    @property
    def _supports_bulk_read(self) -> bool:
        """Whether the backend has a one-exchange Bulk Read of mixed items (Protocol 2.0)."""
        return self._protocol == 2

    @property
    def _supports_broadcast_ping(self) -> bool:
        """Whether a broadcast Ping gets answers (Protocol 2.0)."""
        return self._protocol == 2

    @abc.abstractmethod
    def _txrx_ping(self, servo_id: int) -> tuple[int, int | None, int]:
        """Ping one servo: ``(model number, firmware or None, ERR byte)``; WireFailure on no/bad answer."""

    @abc.abstractmethod
    def _txrx_broadcast_ping(self, max_id: int) -> dict[int, tuple[int, int | None, int]]:
        """Broadcast Ping: ``{id: (model number, firmware, ERR byte)}`` of every answer, waiting no longer
        than the answers of ids up to ``max_id`` can take."""

    @abc.abstractmethod
    def _txrx_read(self, servo_id: int, address: int, length: int) -> tuple[bytes, int]:
        """Read ``length`` bytes at ``address``: ``(data, ERR byte)`` (data may be short when ERR is set)."""

    @abc.abstractmethod
    def _txrx_write(self, servo_id: int, address: int, data: bytes) -> int:
        """Write ``data`` at ``address`` and return the status's ERR byte."""

    @abc.abstractmethod
    def _tx_sync_write(self, address: int, length: int, data: Mapping[int, bytes]) -> Mapping[int, str] | None:
        """Sync Write ``data[id]`` (``length`` bytes each) at ``address``; no status comes back. A backend that can
        tell what became of each servo's part returns it (``{id: "ok" | "lost" | "error N"}``, for the observers);
        one that cannot (a real wire) returns None."""

    @abc.abstractmethod
    def _txrx_sync_read(self, address: int, length: int, ids: tuple[int, ...]) -> dict[int, tuple[bytes, int]]:
        """Sync Read: ``{id: (data, ERR byte)}`` of every id; WireFailure names the first that failed."""

    @abc.abstractmethod
    def _txrx_bulk_read(self, layout: Sequence[tuple[int, int, int]]) -> dict[int, tuple[bytes, int]]:
        """Bulk Read of ``(id, address, length)`` spans (one per id): ``{id: (data, ERR byte)}``."""

    @abc.abstractmethod
    def _txrx_reboot(self, servo_id: int) -> int:
        """Reboot one servo; the status's ERR byte."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the backend's resources (called once)."""
