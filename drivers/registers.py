"""VL53L7CX register map and ULD protocol constants, as the host sees them.

Facts from ST's public ULD sources (L5CX 1.x, L7CX 1.2.3 and 2.0.0) collected in
``vl53l7cx-protocol.md``; the names follow ST's so a reader can check them against the ULD.
Two ULD generations exist: they speak the same boot protocol but some DCI ids and result
block ids moved, so everything that differs is keyed by :data:`Generation`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Generation = Literal["1.x", "2.x"]
GENERATIONS: tuple[Generation, ...] = ("1.x", "2.x")

DEFAULT_ADDRESS = 0x29
"""7-bit I2C address after power-up (ST writes the 8-bit form 0x52)."""

DEVICE_ID = 0xF0
REVISION_ID = 0x02
"""Page 0 registers 0x0000 / 0x0001; the L5CX answers the same values."""

# --- I2C / paging ---------------------------------------------------------------------
PAGE_SELECT = 0x7FFF
PAGE_BOOT = 0x00
PAGE_MCU = 0x01
PAGE_MAIN = 0x02
FIRMWARE_PAGES = ((0x09, 0x0000, 0x8000), (0x0A, 0x8000, 0x8000), (0x0B, 0x10000, 0x5000))
"""(page, offset into the image, length): the three download windows."""

MAX_I2C_MESSAGE = 8192
"""Linux i2c-dev refuses a single I2C_RDWR message longer than this (EINVAL)."""

# page 0
REG_DEVICE_ID = 0x0000
REG_REVISION_ID = 0x0001
REG_I2C_ADDRESS = 0x0004
REG_GO2_STATUS0 = 0x0006
REG_GO2_STATUS1 = 0x0007
REG_POWER = 0x0009
POWER_WAKEUP = 0x04
POWER_SLEEP = 0x02
POWER_RANGING = 0x05
"""0x0009 = 0x05 is ST's "xshut bypass (interrupt mode)" written by start_ranging."""
# page 1
REG_FW_STATUS = 0x0021
FW_ACCESS_READY = 0x10

# page 2: UI mailbox
UI_CMD_STATUS = 0x2C00
UI_CMD_START = 0x2C04
UI_CMD_END = 0x2FFF
UI_CMD_WORD = 0x2FFC
NVM_CMD_ADDRESS = 0x2FD8
OFFSET_ADDRESS = 0x2E18
XTALK_ADDRESS = 0x2CF8
CONFIG_ADDRESS = 0x2C34
START_RANGING_CMD = bytes((0x00, 0x03, 0x00, 0x00))
MCU_ERROR_MIN = 0x7F
"""Byte 2 of the UI status word at or above this means the firmware reports an error."""

# blob sizes (all ULD generations)
FIRMWARE_SIZE = 0x15000
CONFIG_SIZE = 972
XTALK_SIZE = 776
NVM_CMD_SIZE = 40
NVM_DATA_SIZE = 492
OFFSET_SIZE = 488

DCI_FOOTER_TERMINATOR = bytes((0x00, 0x00, 0x00, 0x0F))

# --- DCI ids common to both generations ----------------------------------------------
DCI_ZONE_CONFIG = 0x5450
DCI_FREQ_HZ = 0x5458
DCI_INT_TIME = 0x545C
DCI_FW_NB_TARGET = 0x5478
DCI_RANGING_MODE = 0xAD30
DCI_DSS_CONFIG = 0xAD38
DCI_TARGET_ORDER = 0xAE64
DCI_SHARPENER = 0xAED8
DCI_GLARE_FILTER = 0xE108
DCI_UI_RANGE_DATA = 0x5440
"""12 bytes; host uint16 at [8] = bytes per frame the firmware will stream."""

RANGING_MODE_CONTINUOUS = 1
RANGING_MODE_AUTONOMOUS = 3
TARGET_ORDER_CLOSEST = 1
TARGET_ORDER_STRONGEST = 2

FREQ_LIMITS_HZ = {16: (1, 60), 64: (1, 15)}
"""ST user manual: 1-60 Hz at 4x4, 1-15 Hz at 8x8 (the ULD does not enforce it)."""
INT_TIME_LIMITS_MS = (2, 1000)


@dataclass(frozen=True)
class GenerationIds:
    """What moved between ULD 1.x and 2.x."""

    single_range: int
    output_config: int
    output_enables: int
    output_list: int
    pipe_control: int
    nb_target_idx: int
    signal_idx: int
    sigma_idx: int
    distance_idx: int
    reflectance_idx: int
    status_idx: int
    motion_idx: int
    glare_filter: bool
    """Only the L7CX 2.0.0 ULD switches the glare filter on at the end of init."""


GEN_IDS: dict[str, GenerationIds] = {
    "1.x": GenerationIds(0xCD5C, 0xCD60, 0xCD68, 0xCD78, 0xCF78,
                         0xCF7C, 0xCFBC, 0xD2BC, 0xD33C, 0xD43C, 0xD47C, 0xCC50, False),
    "2.x": GenerationIds(0xD964, 0xD968, 0xD970, 0xD980, 0xDB80,
                         0xDB84, 0xDBC4, 0xDEC4, 0xDF44, 0xE044, 0xE084, 0xD858, True),
}

# --- result blocks ---------------------------------------------------------------------
METADATA_IDX = 0x54B4
COMMONDATA_IDX = 0x54C0
AMBIENT_IDX = 0x54D0
SPAD_IDX = 0x55D0
PER_ZONE_IDX_RANGE = (0x54D0, 0x54D0 + 960)
"""Blocks in this idx range carry one value per zone, the rest one per target."""

OUTPUTS = ("ambient_per_spad", "nb_spads_enabled", "nb_target_detected", "signal_per_spad",
           "range_sigma_mm", "distance_mm", "reflectance", "target_status", "motion_indicator")
"""Optional output-list entries 3..11, in the order of the ULD's output list."""

MANDATORY_OUTPUTS = ("distance_mm", "target_status", "nb_target_detected")
SERVICE_OUTPUTS = ("distance_mm", "target_status", "nb_target_detected", "range_sigma_mm",
                   "ambient_per_spad", "signal_per_spad")
"""What the tracking reads: the default output set of the service."""
ALL_OUTPUTS = OUTPUTS


def output_list(generation: str) -> tuple[int, ...]:
    """The 12 block headers (host order, size fields as in ST's header) of a generation."""
    g = GEN_IDS[generation]
    return (
        0x0000000D,                      # START
        (METADATA_IDX << 16) | 0x00C0,   # metadata, 12 bytes
        (COMMONDATA_IDX << 16) | 0x0040,  # common data, 4 bytes
        (AMBIENT_IDX << 16) | 0x0104,    # ambient_per_spad, uint32 per zone
        (SPAD_IDX << 16) | 0x0404,       # nb_spads_enabled, uint32 per zone
        (g.nb_target_idx << 16) | 0x0401,   # nb_target_detected, uint8
        (g.signal_idx << 16) | 0x0404,      # signal_per_spad, uint32
        (g.sigma_idx << 16) | 0x0402,       # range_sigma_mm, uint16
        (g.distance_idx << 16) | 0x0402,    # distance_mm, int16
        (g.reflectance_idx << 16) | 0x0401,  # reflectance, uint8
        (g.status_idx << 16) | 0x0401,      # target_status, uint8
        (g.motion_idx << 16) | 0x08C0,      # motion indicator, 140 bytes
    )
