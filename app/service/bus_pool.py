"""One bus object per I2C bus, shared by its sensors, and the LPn address bring-up.

Several sensors on one bus (each with an LPn line) all answer at 0x29 after power-up, so
each must be moved to its own address before it can be used, and again whenever it lost
power (the address change is volatile). :meth:`BusPool.ensure_address` does that for one
sensor at a time: it holds the bus, lowers the LPn of every other sensor on the bus so
only this chip listens, moves it with ST's sequence (``drivers.buses.assign_addresses``),
and raises the others again. Because it runs inside that sensor's (re-)initialisation,
start-up and recovery after a power loss use the same path.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from typing import Any

from app.config import SensorConfig
from drivers.buses import DEFAULT_ADDRESS, AddressPlan, LpnLine, assign_addresses
from drivers.errors import DriverError, SensorNotFound

log = logging.getLogger(__name__)

BusOpener = Callable[[int], Any]
LpnOpener = Callable[[SensorConfig], LpnLine]


class SharedBus:
    """An smbus2-like bus behind a re-entrant lock: one transaction (or bring-up) at a time."""

    def __init__(self, bus: Any, label: str) -> None:
        self.bus = bus
        self.label = label
        self.lock = threading.RLock()

    def i2c_rdwr(self, *msgs: Any) -> None:
        with self.lock:
            self.bus.i2c_rdwr(*msgs)

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        with self.lock:
            return int(self.bus.read_byte_data(i2c_addr, register))

    def write_byte_data(self, i2c_addr: int, register: int, value: int,
                        force: bool | None = None) -> None:
        with self.lock:
            self.bus.write_byte_data(i2c_addr, register, value)

    def close(self) -> None:
        """Closing is the pool's job: sensors re-initialise on the same bus object."""


class BusPool:
    """Opens each bus once and keeps the LPn lines of the sensors that have one."""

    def __init__(self, sensors: Iterable[SensorConfig], open_bus: BusOpener,
                 open_lpn: LpnOpener, sleep: Callable[[float], None] | None = None) -> None:
        self._sensors = list(sensors)
        self._open_bus = open_bus
        self._open_lpn = open_lpn
        self._sleep = sleep
        self._buses: dict[int, SharedBus] = {}
        self._lpn: dict[str, LpnLine] = {}
        self._lock = threading.Lock()

    def bus(self, number: int) -> SharedBus:
        """The shared bus object for ``/dev/i2c-<number>``, opened on first use."""
        with self._lock:
            if number not in self._buses:
                self._buses[number] = SharedBus(self._open_bus(number), str(number))
            return self._buses[number]

    def lpn(self, cfg: SensorConfig) -> LpnLine:
        """This sensor's LPn line, requested from the GPIO chip on first use."""
        with self._lock:
            if cfg.id not in self._lpn:
                self._lpn[cfg.id] = self._open_lpn(cfg)
            return self._lpn[cfg.id]

    def ensure_address(self, cfg: SensorConfig, make_driver: Callable[[Any, int], Any]) -> None:
        """Make sure ``cfg``'s chip answers at its configured address (see module doc).

        ``make_driver(bus, address)`` builds a driver for presence checks.
        """
        if cfg.lpn_gpio is None:
            return
        bus = self.bus(cfg.bus)
        peers = [s for s in self._sensors
                 if s.bus == cfg.bus and s.id != cfg.id and s.lpn_gpio is not None]
        with bus.lock:
            mine = self.lpn(cfg)
            mine.set_value(1)
            # A chip already at its own address (moved before, not power-cycled since) is
            # found without disturbing the others; 0x29 is only trusted with the peers
            # silenced, since every unmoved chip answers there.
            if cfg.address != DEFAULT_ADDRESS:
                try:
                    make_driver(bus, cfg.address).check_device()
                    return
                except SensorNotFound:
                    pass
            for peer in peers:
                self.lpn(peer).set_value(0)
            try:
                kwargs: dict[str, Any] = {"bus_label": bus.label,
                                          "make_driver": lambda a: make_driver(bus, a)}
                if self._sleep is not None:
                    kwargs["sleep"] = self._sleep
                assign_addresses(bus, [AddressPlan(cfg.id, mine, cfg.address)], **kwargs)
            finally:
                for peer in peers:
                    self.lpn(peer).set_value(1)
            log.info("bus %s: sensor %s moved to 0x%02x", bus.label, cfg.id, cfg.address)

    def close(self) -> None:
        """Close every bus and release every LPn line (service shutdown)."""
        with self._lock:
            for shared in self._buses.values():
                try:
                    shared.bus.close()
                except (OSError, DriverError) as exc:
                    log.debug("closing bus %s: %s", shared.label, exc)
            for line in self._lpn.values():
                release = getattr(line, "close", None)
                if callable(release):
                    release()
            self._buses.clear()
            self._lpn.clear()
