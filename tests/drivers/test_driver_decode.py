"""Decoding hand-built frames: the bytes are worked out here from ST's documented layout."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from driver_support import expected_distance_mm, next_frame

from drivers.emulator import EmulatedBus
from drivers.errors import DataError
from drivers.vl53l7cx import VL53L7CX, frame_layout


def _minimal_4x4_frame(frame_id_footer: int = 0x0102) -> bytes:
    """A ULD 1.x 4x4 frame with only distance, target status and target count (124 bytes).

    data_read_size = start 4 + metadata 4+12 + common 4+4 + nb_target 4+16
                     + distance 4+32 + status 4+16 + 20 = 124
    Wire layout: 0-3 status word, 10-11 frame id (host bytes 9, 8), 12 START header,
    16 METADATA, 32 COMMON, 40 NB_TARGET, 60 DISTANCE, 96 STATUS, 116-123 footer whose last
    two bytes repeat the frame id. Per-zone order inside a payload (4-byte word swap):
    uint8 zone 4m+j is wire byte 4m+3-j; int16 zone 2m is the big-endian halfword at 4m+2,
    zone 2m+1 the one at 4m.
    """
    f = bytearray(124)
    f[0:4] = bytes((7, 0x05, 0x05, 0x10))           # stream count 7, frame complete
    f[10], f[11] = 0x02, 0x01                       # frame id 0x0102
    f[12:16] = bytes((0x00, 0x00, 0x00, 0x0D))      # START
    f[16:20] = bytes((0x54, 0xB4, 0x00, 0xC0))      # METADATA, 12 bytes
    f[31] = 0xE7                                    # host payload byte 8: int8 -25 degC
    f[32:36] = bytes((0x54, 0xC0, 0x00, 0x40))      # COMMON, 4 bytes
    f[40:44] = bytes((0xCF, 0x7C, 0x01, 0x01))      # NB_TARGET (1.x idx), 16 x uint8
    f[44 + 3], f[44 + 2], f[44 + 1] = 1, 1, 1       # zones 0, 1, 2 have a target; 3 none
    f[44 + 4 + 3] = 2                               # zone 4: two targets
    f[60:64] = bytes((0xD3, 0x3C, 0x01, 0x02))      # DISTANCE, 16 x int16 quarter-mm
    f[64 + 2:64 + 4] = (4001).to_bytes(2, "big")    # zone 0: 1000.25 mm
    f[64 + 0:64 + 2] = (1000).to_bytes(2, "big")    # zone 1: 250 mm
    f[64 + 6:64 + 8] = (-20).to_bytes(2, "big", signed=True)   # zone 2: -5 mm -> 0
    f[64 + 4:64 + 6] = (2).to_bytes(2, "big")       # zone 3: 0.5 mm
    f[96:100] = bytes((0xD4, 0x7C, 0x01, 0x01))     # TARGET_STATUS, 16 x uint8
    f[100 + 3], f[100 + 2], f[100 + 1], f[100 + 0] = 5, 9, 6, 5
    f[122], f[123] = frame_id_footer & 0xFF, frame_id_footer >> 8
    return bytes(f)


@pytest.fixture
def decoder() -> tuple[VL53L7CX, object]:
    drv = VL53L7CX(object(), bus_label="x", outputs=())
    return drv, frame_layout("1.x", 16, (), 20)


def test_layout_of_the_minimal_4x4_frame(decoder):
    _drv, layout = decoder
    assert layout.size == 124
    assert list(layout.header_offsets) == [16, 32, 40, 60, 96]
    assert layout.enables == (0x7 | 0x20 | 0x100 | 0x400, 0, 0, 0xC0000000)


def test_decode_hand_built_frame(decoder):
    drv, layout = decoder
    result = drv.decode(_minimal_4x4_frame(), layout)
    assert result.stream_count == 7 and result.frame_id == 0x0102
    assert result.silicon_temp_degc == -25
    assert result.distance_mm[:5].tolist() == [1000.25, 250.0, 0.0, 0.5, 0.0]
    assert result.nb_target_detected[:5].tolist() == [1, 1, 1, 0, 2]
    # zone 3 has no target: the ULD reports status 255 whatever the chip sent (5);
    # zone 4 has targets, so its status is the byte the chip sent (0)
    assert result.target_status[:5].tolist() == [5, 9, 6, 255, 0]
    assert result.range_sigma_mm is None and result.ambient_per_spad is None
    with pytest.raises(ValueError):
        result.distance_mm[0] = 1.0          # read-only


def test_frame_id_mismatch_is_a_corrupted_frame(decoder):
    drv, layout = decoder
    with pytest.raises(DataError, match="header id 258 != footer id 259"):
        drv.decode(_minimal_4x4_frame(frame_id_footer=0x0103), layout)


def test_wrong_frame_size_is_a_data_error(decoder):
    drv, layout = decoder
    with pytest.raises(DataError, match="frame of 120 bytes, expected 124"):
        drv.decode(_minimal_4x4_frame()[:120], layout)


def test_stream_count_jump_beyond_what_time_allows(decoder):
    drv, layout = decoder
    drv._freq_hz = 10
    frame = bytearray(_minimal_4x4_frame())
    drv.decode(bytes(frame), layout, now_s=0.0)
    frame[0] = 8                              # next frame, 0.1 s later: fine
    assert drv.decode(bytes(frame), layout, now_s=0.1).frames_skipped == 0
    frame[0] = 11                             # 3 frames on after 0.3 s: 2 skipped
    assert drv.decode(bytes(frame), layout, now_s=0.4).frames_skipped == 2
    frame[0] = 60                             # 49 frames in 0.1 s at 10 Hz: impossible
    with pytest.raises(DataError, match="stream count jumped from 11 to 60"):
        drv.decode(bytes(frame), layout, now_s=0.5)


def test_decode_8x8_element_order_matches_the_word_swap():
    # 8x8 distance block alone: zone k = k * 4 quarter-mm (k mm). Build the payload by the
    # rule, not by the driver's code: halfword for zone 2m at wire 4m+2, zone 2m+1 at 4m.
    layout = frame_layout("2.x", 64, (), 24)
    drv = VL53L7CX(object(), outputs=())
    f = bytearray(layout.size)
    f[0:4] = bytes((1, 5, 5, 0x10))
    words = {16: 0x54B400C0, 32: 0x54C00040}
    for off, word in words.items():
        f[off:off + 4] = word.to_bytes(4, "big")
    offs = list(layout.header_offsets)
    for off, value in zip(offs[2:], layout.header_values[2:], strict=True):
        f[off:off + 4] = int(value).to_bytes(4, "big")
    dist = layout.blocks["distance_mm"]
    for k in range(64):
        m, odd = divmod(k, 2)
        pos = dist + 4 * m + (0 if odd else 2)
        f[pos:pos + 2] = (4 * k).to_bytes(2, "big")
    nb = layout.blocks["nb_target_detected"]
    for k in range(64):
        m, j = divmod(k, 4)
        f[nb + 4 * m + 3 - j] = 1
    result = drv.decode(bytes(f), layout)
    np.testing.assert_array_equal(result.distance_mm, np.arange(64, dtype=float))


def test_headers_are_walked_and_an_unknown_block_is_skipped(decoder):
    # A firmware that adds an 8-byte block (idx 0x9999) after COMMON: every later block
    # moves by 12 bytes, so the fixed offsets no longer match and the driver walks the
    # headers by their own type and size fields, as ST's get_ranging_data does.
    drv, layout = decoder
    f = bytearray(_minimal_4x4_frame())
    extra = bytes((0x99, 0x99, 0x00, 0x80)) + bytes(8)       # type 0, size 8
    f[40:40] = extra
    moved = layout.with_size(len(f))
    moved = dataclasses.replace(moved, blocks_end=layout.blocks_end + len(extra))
    result = drv.decode(bytes(f), moved)
    assert result.distance_mm[:2].tolist() == [1000.25, 250.0]
    assert result.target_status[:5].tolist() == [5, 9, 6, 255, 0]
    assert drv.stats.unknown_blocks == 1


def test_a_header_walk_past_the_end_is_a_data_error(decoder):
    drv, layout = decoder
    f = bytearray(_minimal_4x4_frame())
    f[60:64] = bytes((0xD3, 0x3C, 0x08, 0x02))       # DISTANCE claims 128 zones
    with pytest.raises(DataError, match="at byte 60 runs past the blocks' end"):
        drv.decode(bytes(f), layout)


def test_the_chips_frame_size_wins_over_the_table(scene, clock, fw1, synthetic_2x,
                                                  make_driver):
    # An unknown 2.x image is first guessed at the L7CX footer (24); this chip frames with
    # 28: the driver reads the chip's size at start and decodes with it.
    bus = EmulatedBus(scene, "left", clock=clock, footer_bytes=28)
    drv = make_driver(bus, firmware=synthetic_2x)
    drv.init()
    drv.start_ranging()
    assert drv.bytes_per_frame == 276 + 28
    result = next_frame(drv, clock, 1)
    np.testing.assert_array_equal(result.distance_mm, expected_distance_mm(scene, "left", 16))
