"""The emulator's time model: what a transfer costs on the wire and how long the chip takes.

Every constant names its source. Where no public source gives a figure, it is marked
*assumption* and chosen so that ST's own ULD works against it (the emulator must never be
stricter than silicon that ST's code is known to drive), while a host that skips ST's waits
does not.

Wire (I2C specification UM10204, section 3.1): every byte is 8 data bits plus the
acknowledge bit, so **9 bit times a byte**, the address byte included. START, repeated START
and STOP each take about one bit time at Fast-mode Plus (UM10204 table 10: tSU;STA,
tHD;STA and tSU;STO are 0.26 µs at 1 MHz, tBUF 0.5 µs): counted as **1 bit time each**.
Each ``I2C_RDWR`` call also costs the host a fixed overhead (the ioctl, the controller's
set-up and its completion interrupt): **50 µs**, an *assumption* (typical of a Linux
i2c-dev transfer on a Pi; not measured here). With these, the 86016-byte firmware upload in
4096-byte messages is 0.78 s of wire at 1 MHz and 7.75 s at 100 kHz, and a whole boot about
1 s and 8 s, which matches what users of the PyPI ``vl53l5cx`` port report for its
"Initialised" time (protocol notes section 10: 8-10 s at 100 kHz, about 1 s at 1 MHz).

Chip (all *assumptions*: ST publishes no latencies). ST's ``_vl53l7cx_poll_for_answer``
reads the status, waits 10 ms and only then looks at what it read, so ST's code is correct
on silicon only if a command finishes well inside those 10 ms, whatever the status word
showed before. The emulator therefore keeps the previous command's status and answer
readable for a latency of a few milliseconds (below 10 ms) after each mailbox command; a
host that acts on the first matching read sees that stale answer. The boot ROM, the
firmware check and the MCU boot have latencies of the same kind, each shorter than the wait
ST's sequence puts in front of its poll (100 ms after the reboot; 1 ms steps for the MCU).

Frames come on the chip's own oscillator: period = 1 / frequency x (1 + ``oscillator_ppm``
x 1e-6), counted from the moment the start command completes. A frame not read before the
next one lands is overwritten (the stream count advances past it), and the chip writes a
new frame into the same buffer the host reads from, so a read that is still running when a
frame lands returns the new frame's bytes from that point on: the frame id in the header
then differs from the one in the footer, which is what ST's corruption check is for
(*assumption*: a single result buffer).
"""

from __future__ import annotations

from dataclasses import dataclass

BITS_PER_BYTE = 9
"""8 data bits + ACK (UM10204 section 3.1)."""
CONDITION_BITS = 1
"""START, repeated START or STOP: about one bit time each at 1 MHz (UM10204 table 10)."""


@dataclass(frozen=True)
class BusTiming:
    """What an I2C transfer costs at ``clock_hz`` (see module doc)."""

    clock_hz: float = 1_000_000.0
    """The Pi's ``i2c_arm_baudrate``; the README tells users to set 1 MHz."""
    transfer_overhead_s: float = 50e-6
    """Per ``I2C_RDWR`` call (*assumption*)."""

    def __post_init__(self) -> None:
        if not 1_000 <= self.clock_hz <= 3_400_000:
            raise ValueError(f"bus clock {self.clock_hz:g} Hz: must be 1 kHz-3.4 MHz")

    @property
    def byte_s(self) -> float:
        """Seconds one byte occupies the wire."""
        return BITS_PER_BYTE / self.clock_hz

    def message_s(self, nbytes: int) -> float:
        """One message: (repeated) START, address byte, ``nbytes`` bytes."""
        return (CONDITION_BITS + BITS_PER_BYTE * (1 + nbytes)) / self.clock_hz

    def transfer_s(self, lengths: list[int]) -> float:
        """One ``I2C_RDWR`` call with messages of these lengths, the STOP included."""
        return (self.transfer_overhead_s + sum(self.message_s(n) for n in lengths)
                + CONDITION_BITS / self.clock_hz)


@dataclass(frozen=True)
class ChipTiming:
    """How long the emulated chip takes (all *assumptions*, see module doc)."""

    boot_rom_s: float = 0.005
    """SW reboot -> GO2 status 0x06 reads 0x01 (ST waits 100 ms before it polls)."""
    fw_access_s: float = 0.001
    """Page-2 0x03 = 0x0D -> page-1 0x21 bit 4 (enable FW access)."""
    fw_check_s: float = 0.002
    """Same write after the download -> bit 4 once the image is complete (check FW)."""
    mcu_boot_s: float = 0.004
    """MCU reset (0x0B = 1) -> GO2 bit 0 (ST polls it in 1 ms steps, up to 500)."""
    command_s: float = 0.001
    """A DCI read or write (the UI mailbox command word at 0x2FFC)."""
    table_command_s: float = 0.003
    """The NVM read and the offset, crosstalk and configuration uploads (bigger tables)."""
    start_s: float = 0.003
    """The start-ranging command."""
    oscillator_ppm: float = 0.0
    """The chip's frame clock against the host's (0: exact; real parts drift)."""

    def latency_s(self, kind: int, op: int, body_len: int) -> float:
        """Mailbox command latency from its command word ``[kind, op, len]``."""
        if op == 0x03:
            return self.start_s
        if kind == 0x02 or body_len > 64:     # NVM read (kind 2), tables of 488-972 bytes
            return self.table_command_s
        return self.command_s

    @classmethod
    def instant(cls) -> ChipTiming:
        """No latencies at all: the old, lenient model (only for decoding benchmarks)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
