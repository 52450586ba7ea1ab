"""The chip's side of the VL53L7CX protocol: one emulated sensor behind an I2C address.

Written from ST's documented ULD sequence (``vl53l7cx-protocol.md``), not from our driver:
each behaviour below names the ULD step it serves. The bus (:mod:`drivers.emulator`) hands
this class whole I2C messages with the time each one starts on the wire; the chip keeps the
16-bit register pointer, the page register, the boot state, emulated firmware RAM, the UI
mailbox, a DCI store and the result stream. Everything the chip does takes time
(:mod:`drivers.emulator_timing`): an event queue runs each state change when it is due, at
the first bus access at or after that time.

Like silicon, the chip runs any 86016-byte image that was written completely: its boot
check is that every byte of the three download windows arrived since the reboot, not a list
of hashes. Which ULD dialect the image speaks (DCI ids and block ids moved between ULD 1.x
and 2.x) is known for ST's published images; for any other image it is inferred from the
first generation-specific DCI id the host writes (ULD init writes PIPE_CONTROL).

Where ST's sources leave a detail open, the choice is marked *assumption*:

* the UI status word after a mailbox command is ``[command kind, 0x03, 0x00, 0x00]`` (ST
  polls byte 1 == 3 after writes, byte 0 == 2 after the NVM command, whose kind is 2); until
  a command completes, the previous status and answer stay readable;
* a command word written while the previous command is still running is ignored;
* GO2 status 0x0006 reads 0x00 while the MCU boots and 0x01 ("booted") afterwards, which
  satisfies both ST's newer boot loop and the older "== 0" poll;
* a frame is ``[status word][8 bytes, frame id at 10-11][START header]`` then the enabled
  blocks, then ``footer - 12`` bytes ending in the frame id (so the ULD's header/footer id
  check passes); the footer length belongs to the firmware: 20 bytes for ST's L5CX ULD 1.x
  images, 24 for every L7CX ULD and every 2.x image, and 24 for an unknown image;
* ranging frequencies above the chip's maximum are paced at that maximum.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drivers import registers as R
from drivers.emulator_timing import ChipTiming
from tracking.frames import ZoneFrame

SceneMeasure = Callable[[str, int, float, str, int], ZoneFrame]
"""(sensor_id, resolution, t_s, target_order, seq) -> ZoneFrame."""


@dataclass(frozen=True)
class ChipImage:
    """What the firmware image makes the chip do differently: its dialect and footer."""

    generation: str | None
    """``None``: not known from the image; inferred from the host's DCI ids."""
    footer_bytes: int


PUBLISHED_IMAGES: dict[str, ChipImage] = {
    # sha256[:16] of ST's published images -> how that firmware behaves (protocol notes
    # sections 3 and 4: the L5CX 1.x ULDs size frames with a 20-byte footer, L7CX with 24)
    "c60c61742a138934": ChipImage("1.x", 20),
    "fc5e0c9b712e483b": ChipImage("1.x", 20),
    "8983309c54e00f78": ChipImage("1.x", 24),
    "c4befc0fe154bcea": ChipImage("2.x", 24),
}
UNKNOWN_IMAGE_FOOTER = 24
"""Every L7CX ULD (1.2.3, 2.0.0) and every 2.x image frames with 24 bytes after the blocks."""

_MAX_HZ = {16: 60, 64: 15}
_GEN_SPECIFIC_IDS: dict[int, str] = {
    dci: gen for gen, ids in R.GEN_IDS.items()
    for dci in (ids.single_range, ids.output_config, ids.output_enables, ids.output_list,
                ids.pipe_control)
}
_WINDOWS = {page: (offset, length) for page, offset, length in R.FIRMWARE_PAGES}
_CACHED_FRAMES = 4


def swap_words(data: bytes) -> bytes:
    """Reverse every 4-byte group: ST's ``SwapBuffer`` between wire and host order."""
    arr = np.frombuffer(data, dtype=np.uint8)
    return arr.reshape(-1, 4)[:, ::-1].tobytes()


def _block_size(header: int) -> int:
    """Payload bytes behind a block header (ULD rule: type x size for types 2..12)."""
    btype, size = header & 0xF, (header >> 4) & 0xFFF
    return btype * size if 1 < btype < 0xD else size


def _factory_nvm(seed: int) -> dict[int, bytes]:
    """Per-chip calibration blocks the NVM command returns (wire order), made up but stable.

    Sizes follow ST's GET_NVM_CMD: 0x5400(4) 0x9E14(12) 0x9E20(20) 0x9E34(4) 0x9E38(64 x u32
    signal grid) 0x9F38(64 x i16 range offsets) 0x9FB8(16) 0x9FC8(16).
    """
    rng = np.random.default_rng(seed)
    signal = rng.integers(4000, 6000, 64).astype(">u4").tobytes()
    offsets = rng.integers(-40, 40, 64).astype(np.int16).astype("<i2").tobytes()
    return {0x5400: bytes(4), 0x9E14: bytes(12), 0x9E20: bytes(20), 0x9E34: bytes(4),
            0x9E38: signal, 0x9F38: swap_words(offsets), 0x9FB8: bytes(16),
            0x9FC8: bytes(16)}


@dataclass
class FrameFaults:
    """Frame-level faults armed by the bus's fault controller (counts in frames)."""

    stuck: int | None = 0
    corrupt_header: int | None = 0
    stream_jump: int = 0
    boot_hang: bool = False


@dataclass
class _Layout:
    headers: list[int]
    size: int
    resolution: int


@dataclass
class EmulatedChip:
    """One VL53L7CX: register file, boot state machine, mailbox, DCI store, result stream."""

    sensor_id: str
    measure: SceneMeasure
    scene_time: Callable[[float], float]
    """Bus time -> scene time (what ``scene.measure`` is asked for)."""
    timing: ChipTiming = field(default_factory=ChipTiming)
    images: dict[str, ChipImage] = field(default_factory=lambda: dict(PUBLISHED_IMAGES))
    footer_bytes: int | None = None
    """Overrides the footer of every image (tests of hosts that must adapt to it)."""
    device_id: int = R.DEVICE_ID
    revision_id: int = R.REVISION_ID
    nvm_seed: int = 0
    address: int = R.DEFAULT_ADDRESS
    lpn_high: bool = True
    faults: FrameFaults = field(default_factory=FrameFaults)

    def __post_init__(self) -> None:
        self._nvm = _factory_nvm(self.nvm_seed)
        self._order = itertools.count()
        self.render_s = 0.0
        """Wall time spent rendering frames (scene and encoding) since the chip was made:
        the emulator's own cost, which the bus keeps off the chip's clock."""
        self.power_on()

    # --- power ---------------------------------------------------------------------------
    def power_on(self) -> None:
        """Power-on reset: address back to 0x29, firmware RAM and configuration lost."""
        self.address = R.DEFAULT_ADDRESS
        self.page = R.PAGE_BOOT
        self.pointer = 0
        self.regs: dict[tuple[int, int], int] = {}
        self.now_s = getattr(self, "now_s", 0.0)   # time goes on through a power cycle
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self.go2 = 0x00
        self.go2_1 = 0x00
        self.fw_status = 0x00
        self.reboot_pulse = False
        self.rom_booted = False
        self._reset_firmware()
        self.mailbox = bytearray(R.UI_CMD_END + 1 - R.UI_CMD_STATUS)
        self.busy_until_s = 0.0
        self.commands_ignored = 0

    def _reset_firmware(self) -> None:
        self.fw_ram = bytearray(R.FIRMWARE_SIZE)
        self.fw_seen = np.zeros(R.FIRMWARE_SIZE, dtype=bool)
        self.image: ChipImage | None = None
        self.inferred_generation: str | None = None
        self.mcu_running = False
        self.dci: dict[int, bytes] = {}
        self.ranging = False
        self.t_start = 0.0
        self.period_s = 1.0
        self.layout: _Layout | None = None
        self.frames: dict[int, bytes] = {}
        self.identities: dict[int, tuple[int, bool]] = {}
        self.last_k = -1
        self.stream_offset = 0
        self.stuck_at: int | None = None
        self.frames_built = 0

    @property
    def generation(self) -> str | None:
        """The ULD dialect the running firmware speaks (None: not known yet)."""
        if self.image is None:
            return None
        return self.image.generation or self.inferred_generation

    @property
    def footer(self) -> int:
        if self.footer_bytes is not None:
            return self.footer_bytes
        return self.image.footer_bytes if self.image else UNKNOWN_IMAGE_FOOTER

    # --- time ------------------------------------------------------------------------------
    def _after(self, delay_s: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._events, (self.now_s + delay_s, next(self._order), action))

    def settle(self, now_s: float) -> None:
        """Run every state change due by ``now_s``, in order, each at its own time."""
        while self._events and self._events[0][0] <= now_s:
            due, _, action = heapq.heappop(self._events)
            self.now_s = max(self.now_s, due)
            action()
        self.now_s = max(self.now_s, now_s)

    # --- I2C message interface (called by the bus) ----------------------------------------
    def write(self, data: bytes, now_s: float) -> None:
        """A write message: 2 index bytes (big-endian, sets the pointer) then data."""
        self.settle(now_s)
        if len(data) < 2:
            # A 1-byte write cannot form a 16-bit index; the chip latches the high byte.
            if data:
                self.pointer = (data[0] << 8) | (self.pointer & 0xFF)
            return
        index = (data[0] << 8) | data[1]
        payload = data[2:]
        self.pointer = index
        if not payload:
            return
        if index == R.PAGE_SELECT:
            # ULD: every API call switches pages through 0x7FFF.
            self.page = payload[-1]
            self.pointer = index + len(payload)
            return
        if self.page in _WINDOWS:
            self._firmware_write(index, payload)
        elif self.page == R.PAGE_MAIN and index >= R.UI_CMD_STATUS:
            self._mailbox_write(index, payload)
        else:
            for k, value in enumerate(payload):
                self._register_write(self.page, index + k, value)
        self.pointer = index + len(payload)

    def read(self, length: int, now_s: float, byte_s: float = 0.0) -> bytes:
        """A read message: bytes from the pointer on; the pointer keeps counting afterwards.

        ``byte_s`` is the wire time of one byte: a result-stream read that is still running
        when a new frame lands returns that frame's bytes from there on.
        """
        self.settle(now_s)
        start = self.pointer
        self.pointer = (start + length) & 0xFFFF
        if start == R.PAGE_SELECT:
            return bytes([self.page]) + bytes(length - 1)
        if self.page == R.PAGE_MAIN:
            if start >= R.UI_CMD_STATUS:
                lo = start - R.UI_CMD_STATUS
                chunk = bytes(self.mailbox[lo:lo + length])
                return chunk + bytes(length - len(chunk))
            return self._stream_read(start, length, now_s, byte_s)
        return bytes(self._register_read(self.page, start + k) for k in range(length))

    # --- registers on pages 0 and 1 -------------------------------------------------------
    def _register_read(self, page: int, reg: int) -> int:
        if page == R.PAGE_BOOT:
            if reg == R.REG_DEVICE_ID:
                return self.device_id          # ULD is_alive
            if reg == R.REG_REVISION_ID:
                return self.revision_id        # ULD is_alive
            if reg == R.REG_I2C_ADDRESS:
                return self.address
            if reg == R.REG_GO2_STATUS0:
                return self.go2                # boot polls, stop_ranging poll
            if reg == R.REG_GO2_STATUS1:
                return self.go2_1              # stop_ranging: 0x84 = stopped
        if page == R.PAGE_MCU and reg == R.REG_FW_STATUS:
            return self.fw_status              # "enable FW access" / "check FW" polls
        return self.regs.get((page, reg), 0)

    def _register_write(self, page: int, reg: int, value: int) -> None:
        self.regs[(page, reg)] = value
        if page == R.PAGE_BOOT:
            self._boot_register_write(reg, value)
        elif page == R.PAGE_MCU and reg == 0x0020 and value == 0x06:
            # ULD step 7 (wake up MCU): the boot ROM now waits for a firmware download.
            self.fw_status = 0x00
        elif page == R.PAGE_MAIN and reg == 0x0003 and value == 0x0D and self.rom_booted:
            # ULD steps 4 and 9 ("enable FW access", "check FW"): bit 4 of page-1 0x21 says
            # the boot ROM is ready / the downloaded image checked out.
            if not self.fw_seen.any():
                self._after(self.timing.fw_access_s, self._fw_access_ready)
            else:
                self._after(self.timing.fw_check_s, self._check_image)

    def _fw_access_ready(self) -> None:
        self.fw_status = R.FW_ACCESS_READY

    def _boot_register_write(self, reg: int, value: int) -> None:
        if reg == 0x000F and value == 0x43:
            # ULD step 1 (SW reboot): 0x0F pulses 0x43 -> 0x40, then 0x0A = 0x01.
            self.reboot_pulse = True
        elif reg == 0x000A and value == 0x01 and self.reboot_pulse:
            self._software_reboot()
        elif reg == R.REG_I2C_ADDRESS:
            # ULD set_i2c_address: the chip answers at the new 7-bit address from now on.
            self.address = value & 0x7F
        elif reg == 0x000B and value == 0x00 and self.rom_booted:
            self.go2 = 0x00                    # ULD step 11: MCU held in reset
        elif reg == 0x000B and value == 0x01 and self.image is not None and self.rom_booted:
            # ULD step 11 (reset MCU): the firmware starts after its boot time.
            self.go2 = 0x00
            self._after(self.timing.mcu_boot_s, self._mcu_booted)
        elif reg == 0x0014:
            if value == 0x01 and self.mcu_running:
                # ULD stop_ranging "provoke MCU stop": GO2 bit 7, status1 0x84.
                self._after(self.timing.command_s, self._mcu_stopped)
            elif value == 0x00:
                self.go2 &= 0x7F              # "undo MCU stop"

    def _mcu_booted(self) -> None:
        self.mcu_running = True
        self.go2 = 0x01
        self.mailbox[0:4] = bytes(4)

    def _mcu_stopped(self) -> None:
        self.ranging = False
        self.go2 |= 0x80
        self.go2_1 = 0x84

    def _software_reboot(self) -> None:
        """ULD step 1-2: boot ROM restarts; firmware RAM must be reloaded."""
        self.reboot_pulse = False
        self._events.clear()
        self._reset_firmware()
        self.rom_booted = False
        self.go2 = 0x00
        self.fw_status = 0x00
        if self.faults.boot_hang:
            return                             # fault: the boot ROM never comes up
        self._after(self.timing.boot_rom_s, self._rom_ready)

    def _rom_ready(self) -> None:
        self.rom_booted = True
        self.go2 = 0x01

    def _firmware_write(self, index: int, payload: bytes) -> None:
        """ULD step 8: pages 0x09/0x0A/0x0B are windows onto the 86016-byte firmware RAM."""
        base, length = _WINDOWS[self.page]
        end = min(index + len(payload), length)
        if index < end:
            self.fw_ram[base + index:base + end] = payload[:end - index]
            self.fw_seen[base + index:base + end] = True

    def _check_image(self) -> None:
        """ULD step 9: the boot ROM accepts an image once every byte of it has arrived."""
        if not self.fw_seen.all():
            self.fw_status = 0x00
            return
        sha = hashlib.sha256(self.fw_ram).hexdigest()[:16]
        self.image = self.images.get(sha, ChipImage(None, UNKNOWN_IMAGE_FOOTER))
        self.fw_status = R.FW_ACCESS_READY

    # --- UI mailbox (page 2, 0x2C00-0x2FFF) ---------------------------------------------
    def _mailbox_write(self, index: int, payload: bytes) -> None:
        lo = index - R.UI_CMD_STATUS
        hi = min(lo + len(payload), len(self.mailbox))
        self.mailbox[lo:hi] = payload[:hi - lo]
        if index + len(payload) - 1 >= R.UI_CMD_END and self.mcu_running:
            self._command_written()

    def _command_written(self) -> None:
        """A write ending at 0x2FFF hands the command ``[kind, op, len]`` to the MCU."""
        if self.now_s < self.busy_until_s:
            self.commands_ignored += 1         # assumption: the MCU is busy; lost
            return
        word = bytes(self.mailbox[-4:])
        kind, op, length = word[0], word[1], (word[2] << 8) | word[3]
        body_lo = len(self.mailbox) - 4 - length
        body = bytes(self.mailbox[max(body_lo, 0):len(self.mailbox) - 4])
        delay = self.timing.latency_s(kind, op, length)
        self.busy_until_s = self.now_s + delay
        self._after(delay, lambda: self._execute(word, body, body_lo))

    def _set_status(self, kind: int, error: int = 0) -> None:
        self.mailbox[0:4] = bytes((kind, 0x03, error, 0x00))

    def _execute(self, word: bytes, body: bytes, body_lo: int) -> None:
        kind, op = word[0], word[1]
        if op == 0x03:
            self._start_ranging()              # ULD start_ranging step 5
            self._set_status(kind)
            return
        if body_lo < 4 or op not in (0x01, 0x02):
            self._set_status(kind, error=0xFF)  # malformed command: MCU error
            return
        blocks = self._parse_blocks(body, with_data=(op == 0x01))
        if blocks is None:
            self._set_status(kind, error=0xFF)
            return
        if op == 0x01:
            # DCI write, offset data, xtalk data, default configuration: lists of blocks.
            for idx, _header, data in blocks:
                self.dci[idx] = data
                if self.inferred_generation is None and idx in _GEN_SPECIFIC_IDS:
                    self.inferred_generation = _GEN_SPECIFIC_IDS[idx]
        else:
            # DCI read and the NVM command: answer header + data per block at 0x2C04.
            out = bytearray()
            for idx, header, _data in blocks:
                size = _block_size(header)
                out += header.to_bytes(4, "big") + self._dci_value(idx, size)
            out += R.DCI_FOOTER_TERMINATOR + word
            self.mailbox[4:4 + len(out)] = out
        self._set_status(kind)

    @staticmethod
    def _parse_blocks(body: bytes, with_data: bool) -> list[tuple[int, int, bytes]] | None:
        """Blocks ``[idx16][size12|type4]`` (+ data when writing) up to ``00 00 00 0F``."""
        blocks: list[tuple[int, int, bytes]] = []
        pos = 0
        while pos + 4 <= len(body):
            header = int.from_bytes(body[pos:pos + 4], "big")
            if header == 0x0000000F:
                return blocks
            size = _block_size(header)
            data = b""
            pos += 4
            if with_data:
                if pos + size > len(body):
                    return None
                data = body[pos:pos + size]
                pos += size
            blocks.append((header >> 16, header, data))
        return None

    def _dci_value(self, idx: int, size: int) -> bytes:
        if idx == R.DCI_UI_RANGE_DATA:
            # ULD start_ranging step 6: host uint16 at [8] = bytes per frame.
            host = bytearray(12)
            host[8:10] = self._layout().size.to_bytes(2, "little")
            return swap_words(bytes(host))[:size].ljust(size, b"\0")
        value = self._nvm.get(idx) if idx not in self.dci else self.dci[idx]
        return (value or b"")[:size].ljust(size, b"\0")

    def _host(self, idx: int, size: int) -> bytes:
        """A DCI value in host order (after the ULD's swap)."""
        return swap_words(self._dci_value(idx, size))

    # --- ranging ---------------------------------------------------------------------------
    def _resolution(self) -> int:
        zone = self._host(R.DCI_ZONE_CONFIG, 8)
        res = zone[0] * zone[1]
        return res if res in (16, 64) else 16

    def _layout(self) -> _Layout:
        """The frame layout from what the host wrote into OUTPUT_LIST / OUTPUT_ENABLES."""
        ids = R.GEN_IDS[self.generation or "1.x"]
        resolution = self._resolution()
        if ids.output_list in self.dci:
            words = np.frombuffer(self._dci_value(ids.output_list, 48), ">u4")
            enables = np.frombuffer(self._dci_value(ids.output_enables, 16), ">u4")
            if ids.output_config in self.dci:
                # OUTPUT_CONFIG word 1 = list entries + 1 (ULD start_ranging writes 13)
                config = np.frombuffer(swap_words(self._dci_value(ids.output_config, 8)), "<u4")
                words = words[:max(0, min(int(config[1]) - 1, len(words)))]
        else:
            words = np.array(R.output_list(self.generation or "1.x"), dtype=np.uint32)
            enables = np.array([0xFFF, 0, 0, 0xC0000000], dtype=np.uint32)
        headers = [int(w) for i, w in enumerate(words)
                   if w != 0 and (int(enables[i // 32]) >> (i % 32)) & 1 and (w & 0xF) != 0xD]
        size = 16 + sum(4 + _block_size(h) for h in headers) + self.footer - 12
        return _Layout(headers, size, resolution)

    def _start_ranging(self) -> None:
        self.layout = self._layout()
        freq = self._host(R.DCI_FREQ_HZ, 4)[1] or 1
        self.period_s = (1.0 + self.timing.oscillator_ppm * 1e-6) / min(
            freq, _MAX_HZ[self.layout.resolution])
        self.t_start = self.now_s
        self.ranging = True
        self.frames.clear()
        self.identities.clear()
        self.last_k = -1
        self.stuck_at = None

    def _k_at(self, t_s: float) -> int:
        """Index of the newest frame completed by ``t_s`` (-1: none yet)."""
        return int((t_s - self.t_start) / self.period_s) - 1

    def _frame_index(self, now_s: float) -> int:
        """The newest frame as the host sees it now (faults applied; -1: none yet)."""
        if not self.ranging:
            return self.last_k
        k = self._k_at(now_s)
        faults = self.faults
        if faults.stuck is None or faults.stuck > 0:
            # Fault: data-ready stuck (stream count frozen at the frame seen when armed);
            # the count is in result-stream reads.
            if faults.stuck:
                faults.stuck -= 1
            if self.stuck_at is None:
                self.stuck_at = self.last_k if self.last_k >= 0 else max(k, -1)
            return self.stuck_at
        self.stuck_at = None
        return k

    def _stream_read(self, start: int, length: int, now_s: float, byte_s: float) -> bytes:
        """Result stream at page-2 0x0000: status word, then the frame (ULD data ready).

        A read of the status word alone (every data-ready poll) never renders the frame:
        on silicon that word is a register, and the emulator's rendering is its own cost.
        """
        k = self._frame_index(now_s)
        if k < 0 or self.layout is None:
            head = bytes((0xFF, 0x00, 0x00, 0x00))
            return (head[start:] + bytes(length))[:length]
        status_only = start + length <= 4
        last_k = k if self.stuck_at is not None or not self.ranging else self._k_at(
            now_s + (length - 1) * byte_s)
        if last_k == k:
            self.last_k = k
            frame = self._status_word(k) if status_only else self._frame(k)
            chunk = frame[start:start + length]
            return chunk + bytes(length - len(chunk))
        # A frame landed during the read: from that byte on the host gets the new one.
        times = now_s + np.arange(length) * byte_s
        ks = ((times - self.t_start) / self.period_s).astype(np.int64) - 1
        out = np.zeros(length, dtype=np.uint8)
        for kk in np.unique(ks):
            source = self._status_word(int(kk)) if status_only else self._frame(int(kk))
            landed = np.frombuffer(source, dtype=np.uint8)
            sel = np.flatnonzero(ks == kk)
            src = sel + start
            ok = src < len(landed)
            out[sel[ok]] = landed[src[ok]]
        self.last_k = int(ks[-1])
        return out.tobytes()

    def _identity(self, k: int) -> tuple[int, bool]:
        """Frame ``k``'s stream count and whether a fault damages it, fixed when first seen.

        Frame faults count frames the host saw (by a poll or a read), as they did when the
        emulator rendered every frame it was asked about.
        """
        known = self.identities.get(k)
        if known is not None:
            return known
        faults = self.faults
        if faults.stream_jump:
            self.stream_offset += faults.stream_jump
            faults.stream_jump = 0
        corrupt = faults.corrupt_header is None or faults.corrupt_header > 0
        if faults.corrupt_header:
            faults.corrupt_header -= 1
        known = ((k + self.stream_offset) % 255, corrupt)
        self.identities[k] = known
        while len(self.identities) > _CACHED_FRAMES:
            del self.identities[min(self.identities)]
        return known

    def _status_word(self, k: int) -> bytes:
        """The 4 bytes ULD check_data_ready reads: stream count and the 'complete' pattern."""
        return bytes((self._identity(k)[0], 0x05, 0x05, 0x10))

    def _frame(self, k: int) -> bytes:
        cached = self.frames.get(k)
        if cached is not None:
            return cached
        stream, corrupt = self._identity(k)
        started = time.perf_counter()
        frame = self._build_frame(k, stream, corrupt)
        self.render_s += time.perf_counter() - started
        self.frames[k] = frame
        while len(self.frames) > _CACHED_FRAMES:
            del self.frames[min(self.frames)]
        return frame

    def _build_frame(self, k: int, stream: int, corrupt: bool) -> bytes:
        """One frame in wire order from the scene (value encodings per ST's ULD).

        Distances are the scene's, which follow the axial convention of contracts.md
        (along the optical axis, as ST states the chip reports).
        """
        assert self.layout is not None
        layout = self.layout
        res = layout.resolution
        ids = R.GEN_IDS[self.generation or "1.x"]
        order = "closest" if self._host(R.DCI_TARGET_ORDER, 4)[0] == 1 else "strongest"
        # the scene as it was when frame k completed, not when the host got round to it
        done_s = self.t_start + (k + 1) * self.period_s
        zf = self.measure(self.sensor_id, res, max(0.0, self.scene_time(done_s)), order, k)
        self.frames_built += 1
        nb = np.asarray(zf.nb_target_detected, dtype=np.int64)
        status = np.where(nb > 0, np.asarray(zf.target_status, dtype=np.int64), 0)
        per_zone: dict[int, tuple[np.ndarray, str]] = {
            # idx -> (values already scaled to the chip's integer encoding, dtype)
            ids.distance_idx: (np.round(np.asarray(zf.distance_mm) * 4.0), "<i2"),
            ids.status_idx: (status, "u1"),
            ids.nb_target_idx: (nb, "u1"),
            ids.sigma_idx: (_scaled(zf.range_sigma_mm, 128.0, res), "<u2"),
            ids.signal_idx: (_scaled(zf.signal_per_spad, 2048.0, res), "<u4"),
            R.AMBIENT_IDX: (_scaled(zf.ambient_per_spad, 2048.0, res), "<u4"),
            ids.reflectance_idx: (_scaled(zf.reflectance, 2.0, res), "u1"),
            R.SPAD_IDX: (np.full(res, 8192.0), "<u4"),
        }
        frame_id = (k + 1) & 0xFFFF
        out = bytearray((stream, 0x05, 0x05, 0x10))
        out += bytes(6) + bytes((frame_id & 0xFF, frame_id >> 8))
        out += (0x0000000D).to_bytes(4, "big")
        for n, header in enumerate(layout.headers):
            idx = header >> 16
            size = _block_size(header)
            # fault: the first header's size field is damaged, so a walk goes astray
            wire_header = header ^ 0x00000F00 if corrupt and n == 0 else header
            out += wire_header.to_bytes(4, "big")
            if idx == R.METADATA_IDX:
                out += _metadata(size)
                continue
            spec = per_zone.get(idx)
            if spec is None:
                out += bytes(size)             # common data, motion indicator: zeros
                continue
            values, dtype = spec
            width = np.dtype(dtype).itemsize
            count = size // width
            host_vals = np.zeros(count, dtype=np.float64)
            per = max(count // res, 1)
            host_vals[::per][:res] = values[:res]
            info = np.iinfo(np.dtype(dtype))
            encoded = np.clip(host_vals, info.min, info.max).astype(dtype).tobytes()
            out += swap_words(encoded)
        trailer = bytearray(max(self.footer - 12, 2))
        trailer[-2:] = bytes((frame_id & 0xFF, frame_id >> 8))
        out += trailer
        return bytes(out)


SILICON_TEMP_DEGC = 31


def _metadata(size: int) -> bytes:
    """METADATA payload: silicon temperature int8 at host byte 8 of the payload (ULD i+12)."""
    host = bytearray(size)
    if len(host) > 8:
        host[8] = SILICON_TEMP_DEGC & 0xFF
    return swap_words(bytes(host))


def _scaled(values: np.ndarray | None, scale: float, res: int) -> np.ndarray:
    if values is None:
        return np.zeros(res)
    return np.round(np.asarray(values, dtype=np.float64) * scale)
