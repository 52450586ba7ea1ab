"""``EmulatedBus``: a stand-in for ``smbus2.SMBus`` with emulated VL53L7CX chips on it.

The bus behaves like Linux i2c-dev where a host could tell the difference: ``i2c_rdwr``
takes real ``smbus2.i2c_msg`` objects, a message over 8192 bytes (or more than 42 messages)
is refused with ``OSError(EINVAL)``, and an address nobody acknowledges raises ``OSError``
with ``EREMOTEIO`` (121, what the Pi's controller reports; ``nack_errno=errno.ENXIO`` for
adapters that say ENXIO). Chips come from :mod:`drivers.emulator_chip`; their zone values
from the simulated scene (``scene.measure``). Several chips may share one bus, each with an
LPn pin (``bus.lpn(sensor_id).set_value(0|1)``; low = the chip ignores I2C), as in ST's
address-change procedure. If two chips answer the same address their read data is ANDed,
as open-drain lines would.

Time (:mod:`drivers.emulator_timing`): every transfer costs its wire time at the configured
bus clock (``bus_timing``), and the chips take time for what they do (``chip_timing``).
With a :class:`ManualClock` (tests) the bus moves that clock on by each transfer's time, so
a whole boot takes its real virtual second in microseconds of CPU; with the default
``time.monotonic`` the call blocks for that long, as ``i2c_rdwr`` does on a Pi (a wait under
:data:`MIN_WAIT_S` is skipped: the wire stays busy, so the next transfer starts later).
``scene_clock`` gives the scene time passed to ``scene.measure`` (default: seconds since
the bus was made, on ``clock``). Rendering a frame (the scene and its encoding) is the
emulator's cost, not the chip's: a data-ready poll never renders, and in real time the
render time a transfer spends beyond its wire time is kept off the chips' clock
(:attr:`EmulatedBus.render_credit_s`), so a slow renderer never tears or loses a frame that
silicon, computing on its own MCU, would have delivered.

Besides the smbus2 methods the bus offers CircuitPython's ``busio.I2C`` ones
(``try_lock``, ``unlock``, ``writeto``, ``readfrom_into``, ``writeto_then_readfrom``,
``scan``), so Blinka/CircuitPython ports run against it unchanged too.

Faults (:class:`FaultController`, ``bus.faults``) for the reliability work; each is armed
for N events or, with ``count=None``, until cleared.
"""

from __future__ import annotations

import ctypes
import errno
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from drivers.emulator_chip import PUBLISHED_IMAGES, ChipImage, EmulatedChip
from drivers.emulator_timing import BusTiming, ChipTiming
from drivers.registers import MAX_I2C_MESSAGE

I2C_M_RD = 0x0001
MAX_MSGS = 42
"""Linux ``I2C_RDWR_IOCTL_MAX_MSGS``."""


class ManualClock:
    """A clock that only moves when told: ``clock.advance(s)`` or as a ``sleep`` stand-in."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now_s = start_s

    def __call__(self) -> float:
        return self.now_s

    def advance(self, seconds: float) -> None:
        self.now_s += max(0.0, seconds)

    sleep = advance


MIN_WAIT_S = 0.001
"""In real time, a transfer that would leave the caller less than this to wait returns at
once; the wire stays busy until its end, so the next transfer starts no earlier. A data-
ready poll (about 0.13 ms at 1 MHz) then costs no thread wake-up, which on a busy machine
can come late by more than the poll itself; the time on the wire is the same."""


def _spender(clock: Callable[[], float]) -> Callable[[float, float], None]:
    """How the bus spends a transfer's time: move a virtual clock, or block in real time."""
    advance = getattr(clock, "advance", None)
    if callable(advance):
        return lambda _start_s, seconds: advance(seconds)

    def block(start_s: float, seconds: float) -> None:
        left = start_s + seconds - clock()
        if left >= MIN_WAIT_S:
            time.sleep(left)
    return block


@dataclass
class _Armed:
    kind: str
    sensor_id: str | None
    remaining: int | None


class FaultController:
    """Arms faults on the bus or on one chip.

    Kinds (count unit in brackets):

    * ``nack_read`` [read transactions]: the chip NACKs (OSError EREMOTEIO);
    * ``nack`` [transactions]: every transaction to the chip NACKs;
    * ``timeout`` [transactions]: the bus times out (OSError ETIMEDOUT);
    * ``stuck_data_ready`` [result-stream reads]: the stream count stops advancing;
    * ``stream_jump`` [once, ``by=`` frames]: the stream count skips ahead;
    * ``corrupt_header`` [frames]: the first block header of a frame is damaged;
    * ``boot_hang`` [until cleared]: after a reboot the boot ROM never reports ready;
    * ``power_loss`` [transactions while off]: the chip loses power now, NACKs while off,
      and comes back in its reset state (0x29, no firmware): a full re-init is needed;
      ``count=None`` is a sensor that never comes back.
    """

    KINDS = ("nack_read", "nack", "timeout", "stuck_data_ready", "stream_jump",
             "corrupt_header", "boot_hang", "power_loss")

    def __init__(self, bus: EmulatedBus) -> None:
        self._bus = bus
        self._armed: list[_Armed] = []

    def arm(self, kind: str, sensor_id: str | None = None, count: int | None = 1, *,
            by: int = 37) -> None:
        """Arm ``kind`` for ``count`` events (None: until :meth:`clear`)."""
        if kind not in self.KINDS:
            raise ValueError(f"unknown fault {kind!r}; known: {', '.join(self.KINDS)}")
        chips = self._bus._chips_for(sensor_id)
        if kind in ("stuck_data_ready", "corrupt_header", "stream_jump", "boot_hang"):
            for chip in chips:
                if kind == "boot_hang":
                    chip.faults.boot_hang = True
                elif kind == "stuck_data_ready":
                    chip.faults.stuck = count
                elif kind == "corrupt_header":
                    chip.faults.corrupt_header = count
                else:
                    chip.faults.stream_jump = by
            return
        if kind == "power_loss":
            for chip in chips:
                chip.power_on()
        self._armed.append(_Armed(kind, sensor_id, count))

    def clear(self, kind: str | None = None, sensor_id: str | None = None) -> None:
        """Disarm faults (all, or one kind / one sensor)."""
        self._armed = [a for a in self._armed
                       if not ((kind is None or a.kind == kind)
                               and (sensor_id is None or a.sensor_id == sensor_id))]
        for chip in self._bus._chips_for(sensor_id):
            if kind in (None, "stuck_data_ready"):
                chip.faults.stuck = 0
            if kind in (None, "corrupt_header"):
                chip.faults.corrupt_header = 0
            if kind in (None, "boot_hang"):
                chip.faults.boot_hang = False

    def active(self) -> list[str]:
        """Armed bus-level faults, for logs and tests."""
        return [f"{a.kind}@{a.sensor_id or 'bus'}" for a in self._armed]

    def check(self, chip: EmulatedChip, is_read: bool) -> int | None:
        """Called per transaction touching ``chip``: the errno to raise, or None."""
        for armed in self._armed:
            if armed.sensor_id not in (None, chip.sensor_id):
                continue
            if armed.kind == "nack_read" and not is_read:
                continue
            if armed.remaining is not None:
                armed.remaining -= 1
            if armed.remaining is not None and armed.remaining < 0:
                continue
            if armed.kind == "timeout":
                return errno.ETIMEDOUT
            return errno.EREMOTEIO
        self._armed = [a for a in self._armed if a.remaining is None or a.remaining > 0]
        return None


class LpnPin:
    """The LPn line of one chip (gpiod-like ``set_value``): low disables its I2C."""

    def __init__(self, chip: EmulatedChip) -> None:
        self._chip = chip

    def set_value(self, value: int) -> None:
        self._chip.lpn_high = bool(value)

    def get_value(self) -> int:
        return int(self._chip.lpn_high)


class EmulatedBus:
    """smbus2- and busio-compatible bus holding emulated VL53L7CX chips (see module doc)."""

    def __init__(self, scene: Any, sensor_id: str = "left", *,
                 sensor_ids: Iterable[str] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 scene_clock: Callable[[], float] | None = None,
                 bus_timing: BusTiming | None = None,
                 chip_timing: ChipTiming | None = None,
                 images: dict[str, ChipImage] | None = None,
                 footer_bytes: int | None = None,
                 device_id: int = 0xF0, revision_id: int = 0x02,
                 nack_errno: int = errno.EREMOTEIO, bus_label: str = "emulated") -> None:
        self.scene = scene
        self.timing = bus_timing or BusTiming()
        self.render_credit_s = 0.0
        """Real time the emulator spent rendering frames beyond the wire time of the
        transfers that asked for them, kept off the chips' clock (see :meth:`_transfer`)."""
        self._virtual = callable(getattr(clock, "advance", None))
        self.clock: Callable[[], float] = (
            clock if self._virtual else lambda: clock() - self.render_credit_s)
        """The chips' time: ``clock`` less the render credit (a virtual clock as it is)."""
        self._spend = _spender(self.clock)
        self._wire_free_s = self.clock()
        """When the last transfer's bytes leave the wire (on the chips' clock)."""
        t0 = clock()
        self.scene_clock = scene_clock or (lambda: clock() - t0)
        self.nack_errno = nack_errno
        self.bus_label = bus_label
        known = dict(PUBLISHED_IMAGES)
        known.update(images or {})
        ids = tuple(sensor_ids) if sensor_ids is not None else (sensor_id,)
        self.chips: dict[str, EmulatedChip] = {}
        for n, sid in enumerate(ids):
            self.chips[sid] = EmulatedChip(
                sid, self._measure, self._scene_time, timing=chip_timing or ChipTiming(),
                images=known, footer_bytes=footer_bytes, device_id=device_id,
                revision_id=revision_id, nvm_seed=n + 1)
        self.faults = FaultController(self)
        self.transactions = 0
        self.bytes_written = 0
        self.bytes_read = 0
        self.busy_s = 0.0
        """Wire time spent so far (all transfers)."""
        self.closed = False
        self._lock = threading.Lock()
        self._busio_locked = False

    # --- scene ------------------------------------------------------------------------------
    def _scene_time(self, at_s: float) -> float:
        """Scene time at bus time ``at_s`` (the scene clock is read now, then shifted)."""
        return float(self.scene_clock()) - (self.clock() - at_s)

    def _measure(self, sensor_id: str, resolution: int, t_s: float, order: str,
                 seq: int) -> Any:
        try:
            return self.scene.measure(sensor_id, resolution, t_s, target_order=order, seq=seq)
        except TypeError:
            return self.scene.measure(sensor_id, resolution, t_s, target_order=order)

    def _chips_for(self, sensor_id: str | None) -> list[EmulatedChip]:
        if sensor_id is None:
            return list(self.chips.values())
        if sensor_id not in self.chips:
            raise KeyError(f"no emulated chip {sensor_id!r} on this bus; have "
                           f"{', '.join(self.chips)}")
        return [self.chips[sensor_id]]

    def chip(self, sensor_id: str) -> EmulatedChip:
        """The emulated chip (for tests that look inside), brought up to the bus's time."""
        chip = self._chips_for(sensor_id)[0]
        with self._lock:
            chip.settle(self.clock())
        return chip

    def lpn(self, sensor_id: str) -> LpnPin:
        """The LPn pin of ``sensor_id``'s chip."""
        return LpnPin(self.chip(sensor_id))

    # --- one transfer: the only place that talks to the chips -----------------------------
    def _transfer(self, parts: list[tuple[int, bool, bytes | int]]) -> list[bytes]:
        """Messages ``(address, is_read, data or length)`` as one I2C transfer.

        Each message reaches the chip at the time its bytes are on the wire, which is free
        once the previous transfer's last byte has left it; the transfer's time is spent
        (virtual clock moved on, or a real-time wait of all but :data:`MIN_WAIT_S`) before
        returning.
        """
        if self.closed:
            raise OSError(errno.EBADF, "bus is closed")
        start_s = max(self.clock(), self._wire_free_s)
        rendered_s = self._rendered_s()
        lengths = [p[2] if isinstance(p[2], int) else len(p[2]) for p in parts]
        total_s = self.timing.transfer_s(lengths)
        self.transactions += 1
        self.busy_s += total_s
        try:
            self._check_faults([(addr, is_read) for addr, is_read, _ in parts])
            out: list[bytes] = []
            at_s = start_s + self.timing.transfer_overhead_s
            for (addr, is_read, data), n in zip(parts, lengths, strict=True):
                chips = self._responders(addr)
                first_byte_s = at_s + self.timing.message_s(0)
                if is_read:
                    got = chips[0].read(n, first_byte_s, self.timing.byte_s)
                    for other in chips[1:]:   # open drain: several answering chips AND
                        got = bytes(a & b for a, b in zip(
                            got, other.read(n, first_byte_s, self.timing.byte_s),
                            strict=True))
                    out.append(got)
                    self.bytes_read += n
                else:
                    assert not isinstance(data, int)
                    for chip in chips:
                        chip.write(data, first_byte_s)
                    self.bytes_written += n
                at_s += self.timing.message_s(n)
            return out
        finally:
            if not self._virtual:
                self._credit_render(start_s, total_s, self._rendered_s() - rendered_s)
            self._wire_free_s = start_s + total_s
            self._spend(start_s, total_s)

    def _rendered_s(self) -> float:
        return sum(chip.render_s for chip in self.chips.values())

    def _credit_render(self, start_s: float, wire_s: float, render_s: float) -> None:
        """Keep the emulator's rendering off the chips' clock.

        A real chip computes its frames on its own MCU while it ranges; the emulator renders
        a frame (scene and encoding) inside the transfer that first reads it. When that
        makes the transfer outlast its wire time, the excess (at most the render time, so a
        stall of the host elsewhere still counts) is credited: the chips' clock stands
        still for it, and the host never sees the emulator's slowness as a torn or an
        overwritten frame. A virtual clock needs none of this: rendering costs it nothing.
        """
        if render_s <= 0:
            return
        over_s = self.clock() - start_s - wire_s
        if over_s > 0:
            self.render_credit_s += min(render_s, over_s)

    def _check_faults(self, parts: list[tuple[int, bool]]) -> None:
        """Armed faults count transfers: each chip addressed is checked once."""
        reads: dict[int, bool] = {}
        for addr, is_read in parts:
            reads[addr] = reads.get(addr, False) or is_read
        for chip in self.chips.values():
            if chip.lpn_high and chip.address in reads:
                code = self.faults.check(chip, reads[chip.address])
                if code is not None:
                    raise OSError(code, f"emulated fault on {chip.sensor_id}: "
                                  f"{errno.errorcode.get(code, code)}")

    def _responders(self, addr: int) -> list[EmulatedChip]:
        chips = [c for c in self.chips.values() if c.address == addr and c.lpn_high]
        if not chips:
            raise OSError(self.nack_errno, f"no device acknowledges address 0x{addr:02x}")
        return chips

    # --- smbus2 interface ----------------------------------------------------------------------
    def i2c_rdwr(self, *msgs: Any) -> None:
        """Run messages in order like Linux ``I2C_RDWR`` (one transaction, repeated starts)."""
        if not msgs or len(msgs) > MAX_MSGS:
            raise OSError(errno.EINVAL, f"I2C_RDWR takes 1-{MAX_MSGS} messages")
        for msg in msgs:
            if msg.len > MAX_I2C_MESSAGE:
                raise OSError(errno.EINVAL, f"message of {msg.len} bytes: i2c-dev refuses "
                              f"more than {MAX_I2C_MESSAGE}")
        parts: list[tuple[int, bool, bytes | int]] = [
            (m.addr, True, m.len) if m.flags & I2C_M_RD
            else (m.addr, False, ctypes.string_at(m.buf, m.len)) for m in msgs]
        with self._lock:    # one transaction at a time, as the kernel serialises a bus
            answers = iter(self._transfer(parts))
        for msg in msgs:
            if msg.flags & I2C_M_RD:
                ctypes.memmove(msg.buf, next(answers), msg.len)

    def write_byte_data(self, i2c_addr: int, register: int, value: int,
                        force: bool | None = None) -> None:
        """SMBus byte write: the chip sees 2 bytes, i.e. a bare 16-bit index."""
        with self._lock:
            self._transfer([(i2c_addr, False, bytes((register & 0xFF, value & 0xFF)))])

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        """SMBus byte read: 1-byte index (latches the high byte), then one byte."""
        with self._lock:
            got = self._transfer([(i2c_addr, False, bytes((register & 0xFF,))),
                                  (i2c_addr, True, 1)])
        return got[0][0]

    def read_byte(self, i2c_addr: int, force: bool | None = None) -> int:
        """A one-byte read (what i2cdetect -r does to probe)."""
        with self._lock:
            return self._transfer([(i2c_addr, True, 1)])[0][0]

    # --- CircuitPython busio.I2C interface (Blinka ports) -----------------------------------
    def try_lock(self) -> bool:
        """busio: take the bus for a sequence of transfers (always granted here)."""
        if self._busio_locked:
            return False
        self._busio_locked = True
        return True

    def unlock(self) -> None:
        self._busio_locked = False

    def writeto(self, address: int, buffer: Any, *, start: int = 0,
                end: int | None = None) -> None:
        """busio: one write message."""
        data = bytes(memoryview(buffer)[start:end])
        self._check_size(len(data))
        with self._lock:
            self._transfer([(address, False, data)])

    def readfrom_into(self, address: int, buffer: Any, *, start: int = 0,
                      end: int | None = None) -> None:
        """busio: one read message into ``buffer[start:end]``."""
        view = memoryview(buffer)[start:end]
        self._check_size(len(view))
        with self._lock:
            view[:] = self._transfer([(address, True, len(view))])[0]

    def writeto_then_readfrom(self, address: int, out_buffer: Any, in_buffer: Any, *,
                              out_start: int = 0, out_end: int | None = None,
                              in_start: int = 0, in_end: int | None = None) -> None:
        """busio: a write then a read with a repeated start."""
        data = bytes(memoryview(out_buffer)[out_start:out_end])
        view = memoryview(in_buffer)[in_start:in_end]
        self._check_size(max(len(data), len(view)))
        with self._lock:
            view[:] = self._transfer([(address, False, data), (address, True, len(view))])[0]

    def scan(self) -> list[int]:
        """busio: addresses that acknowledge."""
        return sorted({c.address for c in self.chips.values() if c.lpn_high})

    @staticmethod
    def _check_size(n: int) -> None:
        if n > MAX_I2C_MESSAGE:
            raise OSError(errno.EINVAL, f"message of {n} bytes: i2c-dev refuses more than "
                          f"{MAX_I2C_MESSAGE}")

    def close(self) -> None:
        self.closed = True

    def deinit(self) -> None:
        """busio name for close."""
        self.close()

    def __enter__(self) -> EmulatedBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
