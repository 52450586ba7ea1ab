"""A second, independent VL53L7CX host, written straight from ST's published ULD sequence.

It exists to show the emulator is not a mirror of ``drivers/vl53l7cx.py``: it shares no code
with the driver (own constants, own byte handling with ``struct``, its own result parser
that walks block headers the way ST's ``get_ranging_data`` does, Arduino-style chunked
reads that rely on the chip's read pointer carrying on across transactions, 1024-byte write
chunks, and ST's default output set including the motion block). Only ``smbus2.i2c_msg``
and the blob bytes are shared.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from smbus2 import i2c_msg

ADDR = 0x29
WRITE_CHUNK = 1024
READ_CHUNK = 240

# ST ULD DCI ids: (1.x, 2.x)
SINGLE_RANGE = {"1.x": 0xCD5C, "2.x": 0xD964}
OUT_CONFIG = {"1.x": 0xCD60, "2.x": 0xD968}
OUT_ENABLES = {"1.x": 0xCD68, "2.x": 0xD970}
OUT_LIST = {"1.x": 0xCD78, "2.x": 0xD980}
PIPE_CTRL = {"1.x": 0xCF78, "2.x": 0xDB80}
ZONE_CFG, FREQ, DSS = 0x5450, 0x5458, 0xAD38
BLOCKS = {
    "1.x": [0x0000000D, 0x54B400C0, 0x54C00040, 0x54D00104, 0x55D00404, 0xCF7C0401,
            0xCFBC0404, 0xD2BC0402, 0xD33C0402, 0xD43C0401, 0xD47C0401, 0xCC5008C0],
    "2.x": [0x0000000D, 0x54B400C0, 0x54C00040, 0x54D00104, 0x55D00404, 0xDB840401,
            0xDBC40404, 0xDEC40402, 0xDF440402, 0xE0440401, 0xE0840401, 0xD85808C0],
}
FOOTER = {"1.x": 20, "2.x": 24}
NAMES_BY_SLOT = {5: "nb_target_detected", 6: "signal_per_spad", 7: "range_sigma_mm",
                 8: "distance_mm", 9: "reflectance", 10: "target_status"}


class ClientError(Exception):
    pass


def swap(buf: bytes) -> bytes:
    out = bytearray(buf)
    for i in range(0, len(out) - 3, 4):
        out[i:i + 4] = out[i:i + 4][::-1]
    return bytes(out)


@dataclass
class Frame:
    stream: int
    zones: dict[str, list[float]]


class Client:
    def __init__(self, bus: object, generation: str, footer: int | None = None,
                 sleep: object = None) -> None:
        self.bus = bus
        self.gen = generation
        self.footer = FOOTER[generation] if footer is None else footer
        self.sleep = sleep or (lambda s: None)
        self.size = 0
        self.stream = 255
        self.res = 16

    # platform layer (stm32duino style)
    def wr(self, reg: int, data: bytes) -> None:
        for k in range(0, len(data), WRITE_CHUNK):
            at = reg + k
            self.bus.i2c_rdwr(i2c_msg.write(ADDR, struct.pack(">H", at)
                                            + data[k:k + WRITE_CHUNK]))

    def rd(self, reg: int, n: int) -> bytes:
        self.bus.i2c_rdwr(i2c_msg.write(ADDR, struct.pack(">H", reg)))
        got = b""
        while len(got) < n:          # the index is NOT re-sent between these reads
            m = i2c_msg.read(ADDR, min(READ_CHUNK, n - len(got)))
            self.bus.i2c_rdwr(m)
            got += bytes(m)
        return got

    def wb(self, reg: int, v: int) -> None:
        self.wr(reg, bytes([v]))

    def poll(self, n: int, pos: int, reg: int, mask: int, want: int) -> None:
        # ST's order: read, wait 10 ms, and only then judge what was read
        for _ in range(200):
            b = self.rd(reg, n)
            self.sleep(0.01)
            if n >= 4 and b[2] >= 0x7F:
                raise ClientError(f"MCU error {b[2]:#x}")
            if b[pos] & mask == want:
                return
        raise ClientError(f"poll {reg:#06x} timeout")

    # DCI
    def dci_w(self, idx: int, host: bytes) -> None:
        n = len(host)
        msg = (struct.pack(">HBB", idx, n >> 4, (n & 0xF) << 4) + swap(host)
               + bytes([0, 0, 0, 0x0F, 5, 1]) + struct.pack(">H", n + 8))
        self.wr(0x3000 - len(msg), msg)
        self.poll(4, 1, 0x2C00, 0xFF, 3)

    def dci_r(self, idx: int, n: int) -> bytes:
        self.wr(0x2FF4, struct.pack(">HBB", idx, n >> 4, (n & 0xF) << 4)
                + bytes([0, 0, 0, 0x0F, 0, 2, 0, 8]))
        self.poll(4, 1, 0x2C00, 0xFF, 3)
        return swap(self.rd(0x2C04, n + 12))[4:4 + n]

    # ST vl53l7cx_init, 8x8 offsets/xtalk left as the chip's NVM/default (resolution 8x8
    # needs no extrapolation, which keeps this client short)
    def boot(self, image: bytes, config: bytes, xtalk: bytes, nvm_cmd: bytes) -> None:
        wb, rd = self.wb, self.rd
        wb(0x7FFF, 0)
        ident = rd(0x0000, 2)
        if ident != b"\xf0\x02":
            raise ClientError(f"not a VL53L7CX: {ident.hex()}")
        for r, v in [(0x9, 4), (0xF, 0x40), (0xA, 3)]:
            wb(r, v)
        rd(0x7FFF, 1)
        for r, v in [(0xC, 1), (0x101, 0), (0x102, 0), (0x10A, 1), (0x4002, 1), (0x4002, 0),
                     (0x10A, 3), (0x103, 1), (0xC, 0), (0xF, 0x43), (0xF, 0x40), (0xA, 1)]:
            wb(r, v)
        wb(0x7FFF, 0)
        self.poll(1, 0, 0x06, 0xFF, 1)
        wb(0xE, 1)
        wb(0x7FFF, 2)
        wb(0x3, 0xD)
        wb(0x7FFF, 1)
        self.poll(1, 0, 0x21, 0x10, 0x10)
        wb(0x7FFF, 0)
        rd(0x7FFF, 1)
        wb(0xC, 1)
        for r, v in [(0x7FFF, 0), (0x101, 0), (0x102, 0), (0x10A, 1), (0x4002, 1),
                     (0x4002, 0), (0x10A, 3), (0x103, 1), (0x400F, 0), (0x21A, 0x43),
                     (0x21A, 3), (0x21A, 1), (0x21A, 0), (0x219, 0), (0x21B, 0), (0x7FFF, 0)]:
            wb(r, v)
        rd(0x7FFF, 1)
        wb(0xC, 0)
        wb(0x7FFF, 1)
        wb(0x20, 7)
        wb(0x20, 6)
        for page, lo, n in [(9, 0, 0x8000), (10, 0x8000, 0x8000), (11, 0x10000, 0x5000)]:
            wb(0x7FFF, page)
            self.wr(0, image[lo:lo + n])
        wb(0x7FFF, 1)
        wb(0x7FFF, 2)
        wb(0x3, 0xD)
        wb(0x7FFF, 1)
        self.poll(1, 0, 0x21, 0x10, 0x10)
        wb(0x7FFF, 0)
        rd(0x7FFF, 1)
        wb(0xC, 1)
        for r, v in [(0x7FFF, 0), (0x114, 0), (0x115, 0), (0x116, 0x42), (0x117, 0),
                     (0xB, 0)]:
            wb(r, v)
        rd(0x7FFF, 1)
        wb(0xC, 0)
        wb(0xB, 1)
        self.poll(1, 0, 0x06, 0xFF, 0)   # the older ULD's MCU boot poll (AH does this)
        wb(0x7FFF, 2)
        self.wr(0x2FD8, nvm_cmd)
        self.poll(4, 0, 0x2C00, 0xFF, 2)
        nvm = rd(0x2C04, 492)[:488]
        self.wr(0x2E18, nvm[8:] + bytes([0, 0, 0, 0x0F, 3, 1, 1, 0xE4]))
        self.poll(4, 1, 0x2C00, 0xFF, 3)
        self.wr(0x2CF8, xtalk)
        self.poll(4, 1, 0x2C00, 0xFF, 3)
        self.wr(0x2C34, config)
        self.poll(4, 1, 0x2C00, 0xFF, 3)
        self.dci_w(PIPE_CTRL[self.gen], bytes([1, 0, 1, 0]))
        self.dci_w(SINGLE_RANGE[self.gen], struct.pack("<I", 1))

    def configure(self, res: int, hz: int) -> None:
        dss = bytearray(self.dci_r(DSS, 16))
        zc = bytearray(self.dci_r(ZONE_CFG, 8))
        if res == 64:
            dss[4] = dss[6] = 16
            dss[9] = 1
            zc[0] = zc[1] = 8
            zc[4] = zc[5] = 4
        else:
            dss[4] = dss[6] = 64
            dss[9] = 4
            zc[0] = zc[1] = 4
            zc[4] = zc[5] = 8
        self.dci_w(DSS, bytes(dss))
        self.dci_w(ZONE_CFG, bytes(zc))
        f = bytearray(self.dci_r(FREQ, 4))
        f[1] = hz
        self.dci_w(FREQ, bytes(f))
        self.res = self.dci_r(ZONE_CFG, 8)[0] * self.dci_r(ZONE_CFG, 8)[1]

    def start(self) -> None:
        heads = list(BLOCKS[self.gen])
        self.size = 0
        for i, bh in enumerate(heads):
            typ, idx = bh & 0xF, bh >> 16
            if 1 <= typ <= 0xC:
                size = self.res
                heads[i] = (idx << 16) | (size << 4) | typ
                self.size += typ * size
            else:
                self.size += (bh >> 4) & 0xFFF
            self.size += 4
        self.size += self.footer
        self.dci_w(OUT_LIST[self.gen], struct.pack("<12I", *heads))
        self.dci_w(OUT_CONFIG[self.gen], struct.pack("<II", self.size, 13))
        self.dci_w(OUT_ENABLES[self.gen], struct.pack("<4I", 0xFFF, 0, 0, 0xC0000000))
        self.wb(0x7FFF, 0)
        self.wb(0x9, 5)
        self.wb(0x7FFF, 2)
        self.wr(0x2FFC, bytes([0, 3, 0, 0]))
        self.poll(4, 1, 0x2C00, 0xFF, 3)
        check = self.dci_r(0x5440, 12)
        if struct.unpack_from("<H", check, 8)[0] != self.size:
            raise ClientError("data size mismatch")
        self.stream = 255

    def ready(self) -> bool:
        b = self.rd(0, 4)
        if b[0] != self.stream and b[0] != 255 and b[1] == 5 and b[2] & 5 == 5 \
                and b[3] & 0x10:
            self.stream = b[0]
            return True
        return False

    def frame(self) -> Frame:
        raw = self.rd(0, self.size)
        buf = swap(raw)
        zones: dict[str, list[float]] = {}
        i = 16
        slot_of = {bh >> 16: n for n, bh in enumerate(BLOCKS[self.gen])}
        while i < self.size:
            (word,) = struct.unpack_from("<I", buf, i)
            typ, size, idx = word & 0xF, (word >> 4) & 0xFFF, word >> 16
            msize = typ * size if 1 < typ < 0xD else size
            slot = slot_of.get(idx)
            if slot in NAMES_BY_SLOT:
                fmt = {1: "B", 2: "h" if slot == 8 else "H", 4: "I"}[typ]
                vals = struct.unpack_from(f"<{size}{fmt}", buf, i + 4)
                zones[NAMES_BY_SLOT[slot]] = list(vals[:self.res])
            elif slot == 3:
                zones["ambient_per_spad"] = list(struct.unpack_from(f"<{size}I", buf, i + 4))
            i += msize + 4
        hid = (buf[8] << 8) | buf[9]
        fid = (buf[self.size - 4] << 8) | buf[self.size - 3]
        if hid != fid:
            raise ClientError("corrupted frame")
        out = {
            "distance_mm": [max(v / 4.0, 0.0) for v in zones["distance_mm"]],
            "range_sigma_mm": [v / 128.0 for v in zones["range_sigma_mm"]],
            "signal_per_spad": [v / 2048.0 for v in zones["signal_per_spad"]],
            "ambient_per_spad": [v / 2048.0 for v in zones["ambient_per_spad"]],
            "reflectance": [v / 2.0 for v in zones["reflectance"]],
            "nb_target_detected": [float(v) for v in zones["nb_target_detected"]],
            "target_status": [255.0 if n == 0 else float(s) for s, n in
                              zip(zones["target_status"], zones["nb_target_detected"],
                                  strict=True)],
        }
        return Frame(raw[0], out)
