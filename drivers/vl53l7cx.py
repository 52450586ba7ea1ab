"""VL53L7CX driver over any smbus2-compatible bus (``smbus2.SMBus`` or ``EmulatedBus``).

Follows ST's ULD sequence (``vl53l7cx-protocol.md`` sections 2, 5, 6), in its own code. All
bus traffic goes through :meth:`VL53L7CX._write` and :meth:`VL53L7CX._read` (``i2c_rdwr``
with a 16-bit big-endian register index); writes are split into ``chunk_bytes`` messages
because Linux i2c-dev refuses one over 8192 bytes. OSErrors become typed errors in one place
(:func:`drivers.errors.from_oserror`). Every poll is bounded and timed as ST's: read, wait
10 ms, then look at what was read (200 tries), so a status word still showing the previous
command's answer is never acted on before the chip had its 10 ms. Reads, page selects and
single firmware chunks are idempotent, so a NACK or timeout there is retried
(``retries`` times, 1 ms apart) before it becomes an error; mailbox commands are not.

Frames: the stream count is taken from each frame read (ST: ``streamcount = buf[0]``), so a
frame that lands between data-ready and the read is not read twice; a frame whose stream
count equals the last one's is a duplicate (:class:`DuplicateFrame`, counted). The frame
size is the chip's own answer at start (DCI 0x5440), and decoding walks the block headers
as ST does when they are not where the enabled outputs put them (unknown blocks are skipped
and logged once).

The driver speaks the dialect of the firmware it uploads (``FirmwareBundle.generation``:
DCI ids and result block ids) and enables only the result blocks in ``outputs``, so a frame
carries as few bytes as possible (:attr:`VL53L7CX.bytes_per_frame`).
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from smbus2 import i2c_msg

from drivers import registers as R
from drivers.errors import (
    BootTimeout,
    DataError,
    DriverError,
    DuplicateFrame,
    FirmwareError,
    RangingTimeout,
    WrongDevice,
    from_oserror,
)
from drivers.firmware import HOW_TO_GET, FirmwareBundle
from tracking.frames import ZoneFrame

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
"""``progress(bytes_done, bytes_total)`` during the firmware download."""

# ST's 4x4 patches for the NVM offset table and the default crosstalk table (wire order).
_OFFSET_DSS_4X4 = bytes((0x0F, 0x04, 0x04, 0x00, 0x08, 0x10, 0x10, 0x07))
_OFFSET_FOOTER = bytes((0x00, 0x00, 0x00, 0x0F, 0x03, 0x01, 0x01, 0xE4))
_XTALK_RES_4X4 = bytes((0x0F, 0x04, 0x04, 0x17, 0x08, 0x10, 0x10, 0x07))
_XTALK_DSS_4X4 = bytes((0x00, 0x78, 0x00, 0x08, 0x00, 0x00, 0x00, 0x08))
_XTALK_PROFILE_4X4 = bytes((0xA0, 0xFC, 0x01, 0x00))

_ENTRY = {name: 3 + i for i, name in enumerate(R.OUTPUTS)}
"""Output name -> position in the 12-entry output list (0-2: start, metadata, common)."""
_DTYPE = {"ambient_per_spad": "<u4", "nb_spads_enabled": "<u4", "nb_target_detected": "u1",
          "signal_per_spad": "<u4", "range_sigma_mm": "<u2", "distance_mm": "<i2",
          "reflectance": "u1", "target_status": "u1"}
_SCALE = {"ambient_per_spad": 1 / 2048, "signal_per_spad": 1 / 2048, "range_sigma_mm": 1 / 128,
          "reflectance": 0.5}
"""ULD conversions; powers of two, so multiplying is exact (same result as ST's division)."""
_RETRY_ERRNOS = {errno.EREMOTEIO, errno.ENXIO, errno.ETIMEDOUT, errno.EIO, errno.EAGAIN}
_NO_TARGET = np.uint8(255)
MAX_FOOTER_BYTES = 64
"""A frame footer longer than this means the firmware sizes frames another way (wrong
dialect): every ULD uses 20 or 24."""
MIN_FOOTER_BYTES = 8
"""The footer must at least hold the frame id word."""


@dataclass
class DriverStats:
    """What the driver absorbed or dropped instead of failing (health, selftest)."""

    retries: int = 0
    """Reads, page selects and firmware chunks repeated after a NACK or bus timeout."""
    duplicates: int = 0
    """Frames read twice (same stream count), dropped."""
    corrupt: int = 0
    """Frames that failed a consistency check (header walk, frame ids, stream count)."""
    unknown_blocks: int = 0
    """Result blocks with an idx the driver does not know, skipped."""


def swap_words(data: bytes | bytearray) -> bytes:
    """ST's ``SwapBuffer``: reverse each 4-byte group (wire <-> host order)."""
    return np.frombuffer(bytes(data), dtype=np.uint8).reshape(-1, 4)[:, ::-1].tobytes()


def _grid_4x4_from_8x8(grid: NDArray[Any]) -> NDArray[Any]:
    """ST's 4x4 extrapolation: each 4x4 cell is the mean of its 2x2 block of the 8x8 grid
    (C integer division, truncating toward zero)."""
    sums = grid.astype(np.int64).reshape(4, 2, 4, 2).sum(axis=(1, 3)).ravel()
    return np.sign(sums) * (np.abs(sums) // 4)


@dataclass(frozen=True, eq=False)
class RangingResult:
    """One decoded frame, first target per zone, chip zone order, read-only arrays."""

    resolution: int
    stream_count: int
    frame_id: int
    seq: int
    silicon_temp_degc: int
    distance_mm: NDArray[np.float64]
    target_status: NDArray[np.uint8]
    nb_target_detected: NDArray[np.uint8]
    range_sigma_mm: NDArray[np.float64] | None = None
    signal_per_spad: NDArray[np.float64] | None = None
    ambient_per_spad: NDArray[np.float64] | None = None
    reflectance: NDArray[np.float64] | None = None
    nb_spads_enabled: NDArray[np.uint32] | None = None
    frames_skipped: int = 0

    def to_zone_frame(self, sensor_id: str, t_s: float) -> ZoneFrame:
        """The tracking's view of this frame."""
        return ZoneFrame(
            sensor_id=sensor_id, t_s=t_s, seq=self.seq, distance_mm=self.distance_mm,
            target_status=self.target_status, nb_target_detected=self.nb_target_detected,
            range_sigma_mm=self.range_sigma_mm, signal_per_spad=self.signal_per_spad,
            ambient_per_spad=self.ambient_per_spad, reflectance=self.reflectance,
            meta={"silicon_temp_degc": float(self.silicon_temp_degc),
                  "stream_count": float(self.stream_count)})


@dataclass(frozen=True)
class FrameLayout:
    """Where each enabled block sits in a frame (host-order offsets) and the frame size."""

    resolution: int
    size: int
    output_list: tuple[int, ...]
    enables: tuple[int, int, int, int]
    header_offsets: NDArray[np.int64]
    header_values: NDArray[np.uint32]
    blocks: dict[str, int] = field(default_factory=dict)
    """output name -> payload offset (``metadata`` included)."""
    blocks_end: int = 0
    """Offset of the first byte after the last block (the footer runs from there)."""
    idx_names: dict[int, str] = field(default_factory=dict)
    """block idx -> output name, for walking headers that are not where expected."""

    @property
    def footer_bytes(self) -> int:
        """ST's "+20 / +24": the frame size minus the block headers and payloads."""
        return self.size - self.blocks_end + 12

    def with_size(self, size: int) -> FrameLayout:
        """The same blocks with another total size (the chip's answer at start)."""
        return dataclasses.replace(self, size=size)

    @functools.cached_property
    def header_words(self) -> NDArray[np.int64]:
        return self.header_offsets // 4

    @functools.cached_property
    def header_bytes(self) -> bytes:
        """The enabled headers as host-order words: one bytes compare checks them all."""
        return self.header_values.astype("<u4").tobytes()


def frame_layout(generation: str, resolution: int, outputs: Iterable[str],
                 footer_bytes: int) -> FrameLayout:
    """The output list, enables and frame layout the ULD's start_ranging would build."""
    wanted = set(outputs) | set(R.MANDATORY_OUTPUTS)
    entries = list(R.output_list(generation))
    enable0 = 0x7
    for name in wanted:
        enable0 |= 1 << _ENTRY[name]
    offsets, values, blocks = [], [], {}
    pos = 16
    size = 0
    names = ["start", "metadata", "common", *R.OUTPUTS]
    idx_names = {int(h) >> 16: n for h, n in zip(entries, names, strict=True) if h >> 16}
    for i, header in enumerate(entries):
        if not (enable0 >> i) & 1:
            continue
        btype = header & 0xF
        idx = header >> 16
        if 1 <= btype < 0xD:
            count = resolution  # one target per zone, so per-zone and per-target agree
            header = (header & 0xFFFF000F) | (count << 4)
            entries[i] = header
            payload = btype * count
        else:
            payload = (header >> 4) & 0xFFF
        size += payload + 4
        if idx != 0:
            offsets.append(pos)
            values.append(header)
            blocks[names[i]] = pos + 4
            pos += 4 + payload
    return FrameLayout(resolution, size + footer_bytes, tuple(entries),
                       (enable0, 0, 0, 0xC0000000), np.array(offsets, dtype=np.int64),
                       np.array(values, dtype=np.uint32), blocks, blocks_end=size + 12,
                       idx_names=idx_names)


class VL53L7CX:
    """One sensor at ``address`` on ``bus`` (see module doc)."""

    def __init__(self, bus: Any, address: int = R.DEFAULT_ADDRESS, *, bus_label: str = "1",
                 firmware: FirmwareBundle | None = None,
                 outputs: Iterable[str] = R.SERVICE_OUTPUTS,
                 sleep: Callable[[float], None] = time.sleep,
                 monotonic: Callable[[], float] = time.monotonic,
                 chunk_bytes: int = 4096, poll_tries: int = 200,
                 poll_interval_s: float = 0.010, retries: int = 2) -> None:
        unknown = sorted(set(outputs) - set(R.OUTPUTS))
        if unknown:
            raise ValueError(f"unknown output {unknown[0]!r}; known: {', '.join(R.OUTPUTS)}")
        if not 0x08 <= address <= 0x77:
            raise ValueError(f"address 0x{address:02x}: must be a 7-bit address 0x08-0x77")
        if not 3 <= chunk_bytes <= R.MAX_I2C_MESSAGE:
            raise ValueError(f"chunk_bytes = {chunk_bytes}: must be 3-{R.MAX_I2C_MESSAGE}")
        self.bus = bus
        self.address = address
        self.bus_label = bus_label
        self.firmware = firmware
        self.outputs = tuple(sorted(set(outputs) | set(R.MANDATORY_OUTPUTS),
                                    key=R.OUTPUTS.index))
        self._sleep = sleep
        self._monotonic = monotonic
        self._chunk = chunk_bytes
        self._poll_tries = poll_tries
        self._poll_interval_s = poll_interval_s
        self._offset_data = b""
        self._resolution = 16
        self._freq_hz = 1
        self._layout: FrameLayout | None = None
        self._stream_count = 255
        self._last_stream: int | None = None
        self._last_frame_s = 0.0
        self._seq = 0
        self._retries = retries
        self._unknown_logged: set[int] = set()
        self._plans: dict[tuple[int, int], tuple[dict[str, int], list[Any]]] = {}
        self.stats = DriverStats()
        self.ranging = False

    # --- errors / raw I/O ---------------------------------------------------------------------
    def _err(self, cls: type[DriverError], message: str) -> DriverError:
        return cls(self.bus_label, self.address, message)

    def _transfer(self, what: str, index: int, size: int, retry: bool, *msgs: Any) -> None:
        """One ``i2c_rdwr``; an idempotent one is repeated on NACK/timeout (bounded).

        ``what`` ("reading"/"writing"), ``index`` and ``size`` name the transfer in errors.
        """
        attempts = 1 + (self._retries if retry else 0)
        for attempt in range(attempts):
            try:
                self.bus.i2c_rdwr(*msgs)
                return
            except OSError as exc:
                doing = f"{what} {size} bytes at 0x{index:04x}"
                if attempt + 1 >= attempts or exc.errno not in _RETRY_ERRNOS:
                    raise from_oserror(self.bus_label, self.address, exc, doing) from exc
                self.stats.retries += 1
                log.debug("bus %s 0x%02x: %s failed (%s); retrying", self.bus_label,
                          self.address, doing, exc)
                self._sleep(0.001)

    def _write(self, index: int, data: bytes | bytearray, *, retry: bool = False) -> None:
        """Write ``data`` from ``index`` on, in chunks with the index advanced per chunk.

        ``retry``: the write is idempotent (page select, a firmware window), so a failed
        chunk is sent again on its own.
        """
        step = self._chunk - 2
        for pos in range(0, max(len(data), 1), step):
            at = index + pos
            self._transfer("writing", index, len(data), retry,
                           i2c_msg.write(self.address, bytes((at >> 8 & 0xFF, at & 0xFF))
                                         + data[pos:pos + step]))

    def _read(self, index: int, length: int) -> bytes:
        """Read ``length`` bytes from ``index`` (index write + read, repeated start)."""
        if length <= R.MAX_I2C_MESSAGE:     # every read the driver makes
            msg = i2c_msg.read(self.address, length)
            self._transfer("reading", index, length, True,
                           i2c_msg.write(self.address, bytes((index >> 8, index & 0xFF))), msg)
            return bytes(msg)
        out = bytearray()
        for pos in range(0, length, R.MAX_I2C_MESSAGE):
            out += self._read(index + pos, min(R.MAX_I2C_MESSAGE, length - pos))
        return bytes(out)

    def _wr(self, index: int, value: int) -> None:
        self._write(index, bytes((value,)))

    def _rd(self, index: int) -> int:
        return self._read(index, 1)[0]

    def _page(self, page: int) -> None:
        self._write(R.PAGE_SELECT, bytes((page,)), retry=True)

    def _poll(self, size: int, pos: int, index: int, mask: int, expected: int, what: str,
              error: type[DriverError] = BootTimeout) -> None:
        """ST's ``_poll_for_answer``: read, wait ``poll_interval_s``, then judge that read.

        The wait comes before the verdict, as in ST's ULD: a status word that still shows
        the previous command's answer is only trusted once the chip has had the interval
        to replace it.
        """
        tries = 0
        while True:
            data = self._read(index, size)
            self._sleep(self._poll_interval_s)
            if tries >= self._poll_tries:
                raise self._err(error, f"timed out while {what}: register 0x{index:04x} "
                                f"byte {pos} read 0x{data[pos]:02x}, waited for "
                                f"0x{expected:02x} (mask 0x{mask:02x}) over "
                                f"{self._poll_tries} polls")
            if size >= 4 and data[2] >= R.MCU_ERROR_MIN:
                raise self._err(FirmwareError, f"firmware reported error 0x{data[2]:02x} "
                                f"while {what}")
            tries += 1
            if data[pos] & mask == expected:
                return

    # --- presence -------------------------------------------------------------------------------
    def read_ids(self) -> tuple[int, int]:
        """(device id, revision id) from page 0."""
        self._page(R.PAGE_BOOT)
        ids = self._read(R.REG_DEVICE_ID, 2)
        self._page(R.PAGE_MAIN)
        return ids[0], ids[1]

    def is_alive(self) -> bool:
        """ULD is_alive: device id 0xF0 and revision 0x02 (raises SensorNotFound on NACK)."""
        return self.read_ids() == (R.DEVICE_ID, R.REVISION_ID)

    def check_device(self) -> None:
        """Raise WrongDevice unless the ids are a VL53L7CX's."""
        dev, rev = self.read_ids()
        if (dev, rev) != (R.DEVICE_ID, R.REVISION_ID):
            raise self._err(WrongDevice, f"device id 0x{dev:02x} revision 0x{rev:02x}; a "
                            f"VL53L7CX answers 0x{R.DEVICE_ID:02x}/0x{R.REVISION_ID:02x}: "
                            "another device uses this address")

    # --- boot -----------------------------------------------------------------------------------
    def init(self, progress: Progress | None = None) -> None:
        """ST's init: reboot, firmware download, NVM, offsets, xtalk, config, pipe control."""
        fw = self.firmware
        if fw is None:
            raise self._err(FirmwareError, f"no firmware to upload; {HOW_TO_GET}")
        self.ranging = False
        self._layout = None
        self.check_device()
        wr, rd, page = self._wr, self._rd, self._page
        # 1. SW reboot
        page(0x00)
        for reg, value in ((0x0009, 0x04), (0x000F, 0x40), (0x000A, 0x03)):
            wr(reg, value)
        rd(R.PAGE_SELECT)
        for reg, value in ((0x000C, 0x01), (0x0101, 0x00), (0x0102, 0x00), (0x010A, 0x01),
                           (0x4002, 0x01), (0x4002, 0x00), (0x010A, 0x03), (0x0103, 0x01),
                           (0x000C, 0x00), (0x000F, 0x43)):
            wr(reg, value)
        self._sleep(0.001)
        wr(0x000F, 0x40)
        wr(0x000A, 0x01)
        self._sleep(0.100)
        # 2.-3. wait for the boot ROM
        page(0x00)
        self._poll(1, 0, R.REG_GO2_STATUS0, 0xFF, 0x01, "waiting for the boot ROM (GO2 == 1)")
        wr(0x000E, 0x01)
        page(0x02)
        # 4. enable FW access
        wr(0x0003, 0x0D)
        page(0x01)
        self._poll(1, 0, R.REG_FW_STATUS, R.FW_ACCESS_READY, R.FW_ACCESS_READY,
                   "enabling firmware access")
        page(0x00)
        # 5. host access to GO1
        rd(R.PAGE_SELECT)
        wr(0x000C, 0x01)
        # 6. power-on status
        page(0x00)
        for reg, value in ((0x0101, 0x00), (0x0102, 0x00), (0x010A, 0x01), (0x4002, 0x01),
                           (0x4002, 0x00), (0x010A, 0x03), (0x0103, 0x01), (0x400F, 0x00),
                           (0x021A, 0x43), (0x021A, 0x03), (0x021A, 0x01), (0x021A, 0x00),
                           (0x0219, 0x00), (0x021B, 0x00)):
            wr(reg, value)
        # 7. wake up the MCU
        page(0x00)
        rd(R.PAGE_SELECT)
        wr(0x000C, 0x00)
        page(0x01)
        wr(0x0020, 0x07)
        wr(0x0020, 0x06)
        # 8. firmware download
        self._download(fw.image, progress)
        # 9. check the firmware
        page(0x02)
        wr(0x0003, 0x0D)
        page(0x01)
        self._poll(1, 0, R.REG_FW_STATUS, R.FW_ACCESS_READY, R.FW_ACCESS_READY,
                   f"checking the uploaded firmware ({fw.name}, sha256 {fw.sha256[:16]}): "
                   "the chip did not accept it", error=FirmwareError)
        # 10.-11. reset the MCU and wait for it to boot
        page(0x00)
        rd(R.PAGE_SELECT)
        wr(0x000C, 0x01)
        page(0x00)
        for reg, value in ((0x0114, 0x00), (0x0115, 0x00), (0x0116, 0x42), (0x0117, 0x00),
                           (0x000B, 0x00)):
            wr(reg, value)
        rd(R.PAGE_SELECT)
        wr(0x000C, 0x00)
        wr(0x000B, 0x01)
        self._poll_mcu_boot()
        page(0x02)
        # 13. NVM calibration data
        self._write(R.NVM_CMD_ADDRESS, fw.nvm_cmd)
        self._poll(4, 0, R.UI_CMD_STATUS, 0xFF, 0x02, "reading NVM calibration")
        self._offset_data = self._read(R.UI_CMD_START, R.NVM_DATA_SIZE)[:R.OFFSET_SIZE]
        # 14.-16. offsets and crosstalk for 4x4, then the default configuration
        self._send_offsets(16)
        self._send_xtalk(16)
        self._write(R.CONFIG_ADDRESS, fw.default_config)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, "uploading the default configuration")
        ids = R.GEN_IDS[fw.generation]
        # 17. pipe control: one target per zone; 19. autonomous single-range default
        self.dci_write(ids.pipe_control, bytes((1, 0, 1, 0)))
        self.dci_write(ids.single_range, (1).to_bytes(4, "little"))
        # 20. L7CX 2.x ULD: glare filter on (two separate replaces, as ST does)
        if ids.glare_filter:
            self.dci_replace(R.DCI_GLARE_FILTER, 40, 0x26, b"\x01")
            self.dci_replace(R.DCI_GLARE_FILTER, 40, 0x25, b"\x01")
        self._resolution = 16
        self._freq_hz = 1

    def _download(self, image: bytes, progress: Progress | None) -> None:
        done = 0
        for page, offset, length in R.FIRMWARE_PAGES:
            self._page(page)
            step = self._chunk - 2
            for pos in range(0, length, step):
                n = min(step, length - pos)
                self._write(pos, image[offset + pos:offset + pos + n], retry=True)
                done += n
                if progress is not None:
                    progress(done, len(image))
        self._page(0x01)

    def _poll_mcu_boot(self) -> None:
        """ST's newer MCU-boot loop: GO2 bit 7 -> status1 must be 0; bit 0 -> booted."""
        for _ in range(500):
            go2 = self._rd(R.REG_GO2_STATUS0)
            if go2 & 0x80:
                status1 = self._rd(R.REG_GO2_STATUS1)
                if status1:
                    raise self._err(BootTimeout, f"MCU boot failed (GO2 status1 0x{status1:02x})")
                return
            self._sleep(0.001)
            if go2 & 0x01:
                return
        log.debug("bus %s 0x%02x: MCU boot bit never set; continuing as ST's ULD does",
                  self.bus_label, self.address)

    def _send_offsets(self, resolution: int) -> None:
        """ST's send_offset_data: 4x4 extrapolation, drop 8 bytes, footer, upload."""
        buf = bytearray(self._offset_data)
        if resolution == 16:
            buf[0x10:0x18] = _OFFSET_DSS_4X4
            host = bytearray(swap_words(buf))
            signal = np.frombuffer(bytes(host), "<u4", 64, 0x3C)
            ranges = np.frombuffer(bytes(host), "<i2", 64, 0x140)
            sig4 = np.zeros(64, "<u4")
            sig4[:16] = _grid_4x4_from_8x8(signal)
            rng4 = np.zeros(64, "<i2")
            rng4[:16] = _grid_4x4_from_8x8(ranges)
            host[0x3C:0x13C] = sig4.tobytes()
            host[0x140:0x1C0] = rng4.tobytes()
            buf = bytearray(swap_words(host))
        out = bytes(buf[8:R.OFFSET_SIZE]) + _OFFSET_FOOTER
        self._write(R.OFFSET_ADDRESS, out)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, "uploading offset calibration")

    def _send_xtalk(self, resolution: int) -> None:
        """ST's send_xtalk_data: 4x4 patch of the default crosstalk table, upload."""
        assert self.firmware is not None
        buf = bytearray(self.firmware.xtalk)
        if resolution == 16:
            buf[0x08:0x10] = _XTALK_RES_4X4
            buf[0x20:0x28] = _XTALK_DSS_4X4
            host = bytearray(swap_words(buf))
            signal = np.frombuffer(bytes(host), "<u4", 64, 0x34)
            sig4 = np.zeros(64, "<u4")
            sig4[:16] = _grid_4x4_from_8x8(signal)
            host[0x34:0x134] = sig4.tobytes()
            buf = bytearray(swap_words(host))
            buf[0x134:0x138] = _XTALK_PROFILE_4X4
            buf[0x78:0x7C] = bytes(4)
        self._write(R.XTALK_ADDRESS, buf)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, "uploading crosstalk table")

    # --- DCI -------------------------------------------------------------------------------------
    def dci_write(self, index: int, data: bytes) -> None:
        """Write a DCI value given in host order (ULD dci_write_data)."""
        size = len(data)
        if size % 4 or not 0 < size <= 0xFFF:
            raise ValueError(f"DCI 0x{index:04x}: {size} bytes, must be a multiple of 4")
        cmd = (bytes((index >> 8, index & 0xFF, (size & 0xFF0) >> 4, (size & 0xF) << 4))
               + swap_words(data)
               + bytes((0, 0, 0, 0x0F, 0x05, 0x01, (size + 8) >> 8, (size + 8) & 0xFF)))
        self._write(R.UI_CMD_END + 1 - len(cmd), cmd)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, f"writing DCI 0x{index:04x}")

    def dci_read(self, index: int, size: int) -> bytes:
        """Read a DCI value, returned in host order (ULD dci_read_data)."""
        if size % 4 or not 0 < size <= 0xFFF:
            raise ValueError(f"DCI 0x{index:04x}: {size} bytes, must be a multiple of 4")
        cmd = bytes((index >> 8, index & 0xFF, (size & 0xFF0) >> 4, (size & 0xF) << 4,
                     0, 0, 0, 0x0F, 0x00, 0x02, 0x00, 0x08))
        self._write(R.UI_CMD_END - 11, cmd)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, f"reading DCI 0x{index:04x}")
        return swap_words(self._read(R.UI_CMD_START, size + 12))[4:4 + size]

    def dci_replace(self, index: int, size: int, pos: int, new: bytes) -> None:
        """Read, patch ``new`` at ``pos``, write back (ULD dci_replace_data)."""
        data = bytearray(self.dci_read(index, size))
        data[pos:pos + len(new)] = new
        self.dci_write(index, bytes(data))

    # --- configuration --------------------------------------------------------------------------
    @property
    def resolution(self) -> int:
        return self._resolution

    def set_resolution(self, resolution: int) -> None:
        """16 (4x4) or 64 (8x8); offsets and crosstalk are re-sent for the new grid."""
        if resolution not in (16, 64):
            raise ValueError(f"resolution = {resolution}: must be 16 (4x4) or 64 (8x8)")
        dss = bytearray(self.dci_read(R.DCI_DSS_CONFIG, 16))
        dss[4], dss[6], dss[9] = (64, 64, 4) if resolution == 16 else (16, 16, 1)
        self.dci_write(R.DCI_DSS_CONFIG, bytes(dss))
        zone = bytearray(self.dci_read(R.DCI_ZONE_CONFIG, 8))
        zone[0], zone[1], zone[4], zone[5] = (4, 4, 8, 8) if resolution == 16 else (8, 8, 4, 4)
        self.dci_write(R.DCI_ZONE_CONFIG, bytes(zone))
        self._send_offsets(resolution)
        self._send_xtalk(resolution)
        self._resolution = resolution
        high = R.FREQ_LIMITS_HZ[resolution][1]
        if self._freq_hz > high:
            log.info("bus %s 0x%02x: %d Hz is above the %d Hz limit at %d zones; using %d Hz",
                     self.bus_label, self.address, self._freq_hz, high, resolution, high)
            self.set_ranging_frequency_hz(high)

    def get_resolution(self) -> int:
        zone = self.dci_read(R.DCI_ZONE_CONFIG, 8)
        return zone[0] * zone[1]

    def set_ranging_frequency_hz(self, hz: int) -> None:
        """1-60 Hz at 4x4, 1-15 Hz at 8x8 (ST user manual)."""
        low, high = R.FREQ_LIMITS_HZ[self._resolution]
        if isinstance(hz, bool) or not isinstance(hz, int) or not low <= hz <= high:
            grid = "4x4" if self._resolution == 16 else "8x8"
            raise ValueError(f"ranging frequency {hz} Hz: at {grid} the chip allows "
                             f"{low}-{high} Hz")
        self.dci_replace(R.DCI_FREQ_HZ, 4, 1, bytes((hz,)))
        self._freq_hz = hz

    def get_ranging_frequency_hz(self) -> int:
        return self.dci_read(R.DCI_FREQ_HZ, 4)[1]

    def set_integration_time_ms(self, ms: int) -> None:
        """2-1000 ms (used in autonomous mode)."""
        low, high = R.INT_TIME_LIMITS_MS
        if not low <= ms <= high:
            raise ValueError(f"integration time {ms} ms: the chip allows {low}-{high} ms")
        self.dci_replace(R.DCI_INT_TIME, 20, 0, int(ms * 1000).to_bytes(4, "little"))

    def get_integration_time_ms(self) -> int:
        return int.from_bytes(self.dci_read(R.DCI_INT_TIME, 20)[0:4], "little") // 1000

    def set_ranging_mode(self, mode: str) -> None:
        """``continuous`` or ``autonomous`` (the ULD default)."""
        assert self.firmware is not None
        ids = R.GEN_IDS[self.firmware.generation]
        data = bytearray(self.dci_read(R.DCI_RANGING_MODE, 8))
        if mode == "continuous":
            data[1], data[3], single = 0x01, 0x03, 0
        elif mode == "autonomous":
            data[1], data[3], single = 0x03, 0x02, 1
        else:
            raise ValueError(f"ranging mode {mode!r}: must be 'continuous' or 'autonomous'")
        self.dci_write(R.DCI_RANGING_MODE, bytes(data))
        self.dci_write(ids.single_range, single.to_bytes(4, "little"))

    def get_ranging_mode(self) -> str:
        return "continuous" if self.dci_read(R.DCI_RANGING_MODE, 8)[1] == 1 else "autonomous"

    def set_sharpener_percent(self, percent: int) -> None:
        """0-99 % (how much a zone's signal is kept out of its neighbours)."""
        if not 0 <= percent < 100:
            raise ValueError(f"sharpener {percent} %: must be 0-99")
        self.dci_replace(R.DCI_SHARPENER, 16, 0x0D, bytes((percent * 255 // 100,)))

    def get_sharpener_percent(self) -> int:
        return self.dci_read(R.DCI_SHARPENER, 16)[0x0D] * 100 // 255

    def set_target_order(self, order: str) -> None:
        """``closest`` or ``strongest`` (ULD default) target reported first."""
        codes = {"closest": R.TARGET_ORDER_CLOSEST, "strongest": R.TARGET_ORDER_STRONGEST}
        if order not in codes:
            raise ValueError(f"target order {order!r}: must be 'closest' or 'strongest'")
        self.dci_replace(R.DCI_TARGET_ORDER, 4, 0, bytes((codes[order],)))

    def get_target_order(self) -> str:
        return "closest" if self.dci_read(R.DCI_TARGET_ORDER, 4)[0] == 1 else "strongest"

    def set_i2c_address(self, new_address: int) -> None:
        """Move the chip to ``new_address`` (7-bit; volatile, lost at power-off or LPn reset)."""
        if not 0x08 <= new_address <= 0x77:
            raise ValueError(f"address 0x{new_address:02x}: must be 0x08-0x77")
        self._page(0x00)
        self._wr(R.REG_I2C_ADDRESS, new_address)
        self.address = new_address
        self._page(0x02)

    # --- ranging ---------------------------------------------------------------------------------
    def _make_layout(self) -> FrameLayout:
        fw = self.firmware
        if fw is None:
            raise self._err(FirmwareError, f"no firmware; {HOW_TO_GET}")
        return frame_layout(fw.generation, self._resolution, self.outputs, fw.footer_bytes)

    @property
    def bytes_per_frame(self) -> int:
        """Bytes read per frame with this resolution and output set."""
        return (self._layout or self._make_layout()).size

    def start_ranging(self) -> None:
        """ULD start_ranging: output list, config and enables, the start command, then the
        frame size the chip itself will stream (DCI 0x5440), which the driver adopts."""
        assert self.firmware is not None
        ids = R.GEN_IDS[self.firmware.generation]
        self._resolution = self.get_resolution()
        layout = self._make_layout()
        self.dci_write(ids.output_list,
                       np.array(layout.output_list, dtype="<u4").tobytes())
        self.dci_write(ids.output_config,
                       np.array([layout.size, len(layout.output_list) + 1], "<u4").tobytes())
        self.dci_write(ids.output_enables, np.array(layout.enables, "<u4").tobytes())
        self._page(0x00)
        self._wr(R.REG_POWER, R.POWER_RANGING)
        self._page(0x02)
        self._write(R.UI_CMD_WORD, R.START_RANGING_CMD)
        self._poll(4, 1, R.UI_CMD_STATUS, 0xFF, 0x03, "starting ranging")
        check = self.dci_read(R.DCI_UI_RANGE_DATA, 12)
        chip_size = int.from_bytes(check[8:10], "little")
        self._layout = self._adopt_chip_size(layout, chip_size)
        self._stream_count = 255
        self._last_stream = None
        self._seq = 0
        self.ranging = True

    def _adopt_chip_size(self, layout: FrameLayout, chip_size: int) -> FrameLayout:
        """The chip's frame size wins over the image table's footer; nonsense is fatal."""
        assert self.firmware is not None
        footer = chip_size - layout.blocks_end + 12
        if chip_size == layout.size:
            return layout
        if not MIN_FOOTER_BYTES <= footer <= MAX_FOOTER_BYTES:
            raise self._err(FirmwareError, (
                f"the chip will stream {chip_size}-byte frames, but the blocks the driver "
                f"enabled take {layout.blocks_end - 12} bytes (footer {footer}): the "
                f"firmware ({self.firmware.name}) does not speak ULD "
                f"{self.firmware.generation}; re-import it with the other --generation"))
        log.info("bus %s 0x%02x: the chip frames %d bytes (a %d-byte footer, %d expected "
                 "for %s); using the chip's size", self.bus_label, self.address, chip_size,
                 footer, layout.footer_bytes, self.firmware.name)
        return layout.with_size(chip_size)

    def stop_ranging(self) -> None:
        """ULD stop_ranging: request an MCU stop unless it stopped by itself, then undo."""
        auto_stop = self._read(R.UI_CMD_WORD, 4)
        if int.from_bytes(auto_stop, "little") != 0x4FF:
            self._page(0x00)
            self._wr(0x0015, 0x16)
            self._wr(0x0014, 0x01)
            for _ in range(500):
                if self._rd(R.REG_GO2_STATUS0) & 0x80:
                    break
                self._sleep(self._poll_interval_s)
            else:
                raise self._err(RangingTimeout, "the chip did not stop ranging within 5 s")
        go2 = self._rd(R.REG_GO2_STATUS0)
        if go2 & 0x80:
            status1 = self._rd(R.REG_GO2_STATUS1)
            if status1 not in (0x84, 0x85, 0x00):
                log.warning("bus %s 0x%02x: stop status 0x%02x", self.bus_label, self.address,
                            status1)
        self._page(0x00)
        self._wr(0x0014, 0x00)
        self._wr(0x0015, 0x00)
        self._wr(R.REG_POWER, R.POWER_WAKEUP)
        self._page(0x02)
        self.ranging = False

    def check_data_ready(self) -> bool:
        """ULD check_data_ready: a new stream count with the 'frame complete' pattern."""
        head = self._read(0x0000, 4)
        if (head[0] != self._stream_count and head[0] != 0xFF and head[1] == 0x05
                and head[2] & 0x05 == 0x05 and head[3] & 0x10 == 0x10):
            self._stream_count = head[0]
            return True
        if head[3] & 0x80:
            raise self._err(DataError, f"chip reports GO2 error 0x{head[2]:02x}")
        return False

    def wait_for_frame(self, timeout_s: float | None = None, poll_s: float = 0.001) -> None:
        """Poll data-ready until a frame is there (default: 3 frame periods, at least 2 s)."""
        limit = timeout_s if timeout_s is not None else max(2.0, 3.0 / self._freq_hz)
        deadline = self._monotonic() + limit
        while not self.check_data_ready():
            if self._monotonic() >= deadline:
                raise self._err(RangingTimeout, f"no new frame within {limit:.2f} s")
            self._sleep(poll_s)

    def get_ranging_data(self) -> RangingResult:
        """Read and decode the current frame (one read of :attr:`bytes_per_frame` bytes).

        Raises :class:`DuplicateFrame` when the chip still holds the frame read last time,
        and :class:`DataError` for a frame that fails a check (both counted in ``stats``;
        the driver stays usable).
        """
        layout = self._layout
        if layout is None:
            raise self._err(DataError, "get_ranging_data before start_ranging")
        started_s = self._monotonic()
        raw = self._read(0x0000, layout.size)
        # ST: the stream count is the frame's own. A frame that landed between the
        # data-ready poll and this read is this one, and the next poll must not see it again.
        self._stream_count = raw[0]
        if raw[0] == self._last_stream:
            self.stats.duplicates += 1
            raise self._err(DuplicateFrame, f"frame with stream count {raw[0]} read twice")
        now = self._monotonic()
        try:
            result = self.decode(raw, layout, now)
        except DataError:
            self.stats.corrupt += 1
            raise
        # The next stream-jump check measures from before this read: a thread stalled
        # between the chip's answer and the clock must not shrink the interval (issue 6).
        self._last_frame_s = started_s
        return result

    def decode(self, raw: bytes, layout: FrameLayout, now_s: float = 0.0) -> RangingResult:
        """Vectorised decode of one wire-order frame, with the ULD's consistency checks.

        Fast path: the block headers are exactly where the enabled outputs put them (one
        bytes compare). Otherwise the headers are walked as ST's ``get_ranging_data`` does.
        """
        size = layout.size
        if len(raw) != size:
            raise self._err(DataError, f"frame of {len(raw)} bytes, expected {size}")
        # ULD's corruption check: frame id in the header (wire 10-11) == footer (last 2)
        if raw[10:12] != raw[size - 2:size]:
            raise self._err(DataError, f"corrupted frame: header id {raw[11] << 8 | raw[10]} "
                            f"!= footer id {raw[size - 1] << 8 | raw[size - 2]}")
        words = np.frombuffer(raw, dtype=np.uint32).byteswap()   # ST's SwapBuffer
        host = words.view(np.uint8)
        if words[layout.header_words].tobytes() == layout.header_bytes:
            blocks = layout.blocks
        else:
            blocks = self._walk_blocks(host, layout)
        skipped = self._check_stream(raw[0], now_s)
        res = layout.resolution
        arrays: dict[str, Any] = {}
        for name, start, stop, dtype, kind, scale in self._plan(blocks, res):
            values = host[start:stop].view(dtype)
            if kind == 0:                       # distance: quarter-mm, negatives clamped
                values = np.maximum(values, 0) * 0.25
            elif kind == 1:
                values = values * scale
            else:
                values = values.copy()
            values.setflags(write=False)
            arrays[name] = values
        # ULD: status 255 where no target was detected
        status = np.where(arrays["nb_target_detected"], arrays["target_status"], _NO_TARGET)
        status.setflags(write=False)
        arrays["target_status"] = status
        meta_off = blocks.get("metadata")
        # int8 at host byte meta+8, i.e. wire byte (meta+8) ^ 3 (the 4-byte word swap)
        temp = 0 if meta_off is None else raw[(meta_off + 8) ^ 3]
        return RangingResult(
            resolution=res, stream_count=raw[0], frame_id=raw[11] << 8 | raw[10],
            seq=self._seq, silicon_temp_degc=temp - 256 if temp > 127 else temp,
            frames_skipped=skipped, **arrays)

    def _plan(self, blocks: dict[str, int], res: int) -> list[tuple[str, int, int, str, int,
                                                                      float]]:
        """Per output: where its values are, their dtype and conversion (cached per layout)."""
        key = (id(blocks), res)
        plan = self._plans.get(key)
        if plan is None or plan[0] is not blocks:
            steps = []
            for name in self.outputs:
                off = blocks.get(name)
                if off is None or name == "motion_indicator":
                    continue
                dtype = _DTYPE[name]
                kind = 0 if name == "distance_mm" else 1 if name in _SCALE else 2
                steps.append((name, off, off + res * np.dtype(dtype).itemsize, dtype, kind,
                              _SCALE.get(name, 1.0)))
            plan = (blocks, steps)
            if len(self._plans) > 8:
                self._plans.clear()
            self._plans[key] = plan
        return plan[1]

    def _walk_blocks(self, host: NDArray[np.uint8], layout: FrameLayout) -> dict[str, int]:
        """ST's header walk: from byte 16, ``[idx16 | size12 | type4]`` then the payload.

        Known blocks must carry one value per zone; unknown ones are skipped (logged once
        per idx). A header that runs past the blocks' end, a block of the wrong zone count
        or a missing mandatory output is a :class:`DataError`.
        """
        blocks: dict[str, int] = {}
        pos, end, res = 16, layout.blocks_end, layout.resolution
        while pos < end:
            word = int(host[pos:pos + 4].view("<u4")[0]) if pos + 4 <= end else -1
            btype, count, idx = word & 0xF, (word >> 4) & 0xFFF, word >> 16
            payload = btype * count if 1 < btype < 0xD else count
            if word < 0 or pos + 4 + payload > end:
                raise self._err(DataError, f"block header 0x{max(word, 0):08x} at byte {pos} "
                                f"runs past the blocks' end at byte {end}")
            name = layout.idx_names.get(idx)
            if name is None:
                if idx and idx not in self._unknown_logged:
                    self._unknown_logged.add(idx)
                    log.info("bus %s 0x%02x: skipping unknown result block 0x%04x (%d bytes)",
                             self.bus_label, self.address, idx, payload)
                self.stats.unknown_blocks += bool(idx)
            elif name in _DTYPE and count != res:
                raise self._err(DataError, f"block {name} at byte {pos} holds {count} "
                                f"values, expected {res}")
            else:
                blocks[name] = pos + 4
            pos += 4 + payload
        missing = [n for n in R.MANDATORY_OUTPUTS if n not in blocks]
        if missing:
            raise self._err(DataError, f"frame has no {', '.join(missing)} block")
        return blocks

    def _check_stream(self, stream: int, now_s: float) -> int:
        """Frames skipped since the last read; DataError if more than time allows."""
        last, self._last_stream = self._last_stream, stream
        last_s, self._last_frame_s = self._last_frame_s, now_s
        if last is None:
            self._seq += 1
            return 0
        # Fix by the reliability work (issue 6): the stream count runs 0..254 and skips 0xFF
        # ("no frame yet"), so it wraps modulo 255; modulo 256 counted one phantom skipped
        # frame at every 254 -> 0 wrap (tests/reliability/test_stream_counter.py).
        delta = (stream - last) % 255
        allowed = int((now_s - last_s) * self._freq_hz * 1.5) + 2
        if delta > allowed:
            self._last_stream = None
            raise self._err(DataError, f"stream count jumped from {last} to {stream} in "
                            f"{now_s - last_s:.3f} s; at {self._freq_hz} Hz at most "
                            f"{allowed} frames fit")
        self._seq += max(delta, 1)
        return max(delta - 1, 0)
