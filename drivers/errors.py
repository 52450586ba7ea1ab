"""Typed driver errors: each names the bus and address, so a log line says which sensor.

OSErrors from the bus are turned into these in one place, :func:`from_oserror`.
"""

from __future__ import annotations

import errno


class DriverError(Exception):
    """A VL53L7CX problem on one bus/address; ``str()`` is ``"bus B address 0xAA: ..."``."""

    def __init__(self, bus: str, address: int, message: str) -> None:
        self.bus = bus
        self.address = address
        self.detail = message
        super().__init__(f"bus {bus} address 0x{address:02x}: {message}")


class SensorNotFound(DriverError):
    """Nothing acknowledges the address (Linux: ENXIO / EREMOTEIO)."""


class WrongDevice(DriverError):
    """Something answers but its device/revision id is not a VL53L7CX's."""


class BootTimeout(DriverError):
    """A boot-sequence poll never saw the value ST's ULD waits for."""


class FirmwareError(DriverError):
    """Firmware missing, invalid, or rejected by the chip."""


class DataError(DriverError):
    """A frame failed a consistency check (block header, frame id, stream count, size)."""


class DuplicateFrame(DriverError):
    """The frame read carries the stream count of the last one: nothing new, dropped."""


class BusError(DriverError):
    """The bus itself failed (timeout, I/O error, bad transfer size)."""


class RangingTimeout(DriverError):
    """No new frame within the allowed time while ranging."""


_NOT_FOUND = {errno.ENXIO, errno.EREMOTEIO, errno.ENODEV}


def from_oserror(bus: str, address: int, exc: OSError, doing: str) -> DriverError:
    """The one mapping from a bus OSError to a typed error (``doing`` says what failed)."""
    code = exc.errno
    name = errno.errorcode.get(code, str(code)) if code is not None else "?"
    if code in _NOT_FOUND:
        return SensorNotFound(
            bus, address,
            f"no acknowledge while {doing} ({name}): check wiring, power, LPn high and the "
            "address (tof-tracker probe)")
    if code == errno.ETIMEDOUT:
        return BusError(bus, address, f"bus timeout while {doing} (ETIMEDOUT)")
    return BusError(bus, address, f"I/O error while {doing}: {exc}")
