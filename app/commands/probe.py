"""``tof-tracker probe``: find the configured sensors on the I2C buses and say what is wrong.

Lists ``/dev/i2c-*``, reads the device/revision ids at each configured (and the default)
address, and prints a fix for the usual problems: I2C disabled, permissions, wiring, bus
speed. Exit status 0 when every configured sensor answers, 1 when any is missing.
``--sim`` probes emulated chips instead (to see what success looks like).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.config import Settings
from drivers.buses import I2C_DISABLED_HINT, list_i2c_devices, open_bus
from drivers.errors import DriverError, SensorNotFound, WrongDevice
from drivers.registers import DEFAULT_ADDRESS

SPEED_HINT = ("add 'dtparam=i2c_arm_baudrate=1000000' to /boot/firmware/config.txt (the "
              "VL53L7CX runs I2C at up to 1 MHz; the 86 kB firmware upload takes ~9 s at "
              "100 kHz, ~1 s at 1 MHz)")


@dataclass(frozen=True)
class Finding:
    """One line of the probe report."""

    sensor_id: str
    found: bool
    text: str


def register(sub: Any) -> None:
    parser = sub.add_parser("probe", help="look for the configured sensors on the I2C buses",
                            description="List I2C buses, read the sensor ids at the configured "
                            "addresses and print fixes for common problems.")
    add_config_options(parser)
    parser.add_argument("--sim", action="store_true",
                        help="probe emulated sensors instead of the real buses")
    parser.set_defaults(func=_probe)


def bus_clock_hz(number: int) -> int | None:
    """The bus clock from the device tree, when the kernel exposes it."""
    node = Path(f"/sys/class/i2c-adapter/i2c-{number}/of_node/clock-frequency")
    try:
        raw = node.read_bytes()
    except OSError:
        return None
    return int.from_bytes(raw[:4], "big") if len(raw) >= 4 else None


def probe_sensors(settings: Settings, devices: list[str],
                  open_bus_fn: Callable[[int], Any]) -> list[Finding]:
    """Probe each configured sensor; the I/O is injected so tests can use emulated buses."""
    from drivers.vl53l7cx import VL53L7CX

    findings: list[Finding] = []
    buses: dict[int, Any] = {}
    for cfg in settings.sensors:
        node = f"/dev/i2c-{cfg.bus}"
        if node not in devices:
            hint = I2C_DISABLED_HINT if cfg.bus in (0, 1) else "check the bus number"
            findings.append(Finding(cfg.id, False, f"{cfg.id}: {node} does not exist: {hint}"))
            continue
        try:
            bus = buses.get(cfg.bus) or open_bus_fn(cfg.bus)
        except DriverError as exc:
            findings.append(Finding(cfg.id, False, f"{cfg.id}: {exc}"))
            continue
        buses[cfg.bus] = bus
        addresses = [cfg.address] + ([DEFAULT_ADDRESS] if cfg.address != DEFAULT_ADDRESS
                                     else [])
        for address in addresses:
            driver = VL53L7CX(bus, address, bus_label=str(cfg.bus))
            where = f"{cfg.id}: bus {cfg.bus} address 0x{address:02x}"
            try:
                driver.check_device()
            except SensorNotFound:
                if address == addresses[-1]:
                    findings.append(Finding(
                        cfg.id, False,
                        f"{where}: nothing answers: check SDA/SCL/3V3/GND wiring, that LPn is "
                        "high (or unconnected), and the address (i2cdetect -y "
                        f"{cfg.bus})"))
                continue
            except WrongDevice as exc:
                findings.append(Finding(cfg.id, False, f"{cfg.id}: {exc}"))
                break
            except DriverError as exc:
                findings.append(Finding(cfg.id, False, f"{cfg.id}: {exc}"))
                break
            note = ""
            if address != cfg.address:
                note = (f" (configured 0x{cfg.address:02x}: the service moves it there at start "
                        "when lpn_gpio is set)")
            findings.append(Finding(cfg.id, address == cfg.address or cfg.lpn_gpio is not None,
                                    f"{where}: VL53L7CX found (device id 0xf0, revision 0x02)"
                                    f"{note}"))
            break
    for number, bus in buses.items():
        clock = bus_clock_hz(number)
        if clock is not None and clock < 1_000_000:
            findings.append(Finding("", True, f"bus {number} runs at {clock // 1000} kHz: "
                                    f"{SPEED_HINT}"))
        close = getattr(bus, "close", None)
        if callable(close):
            close()
    return findings


def _sim_opener(settings: Settings) -> tuple[list[str], Callable[[int], Any]]:
    from drivers.emulator import EmulatedBus
    from drivers.sim.scene import Scene

    scene = Scene.paper_rig()
    by_bus: dict[int, list[str]] = {}
    for cfg in settings.sensors:
        by_bus.setdefault(cfg.bus, []).append(cfg.id)

    def opener(number: int) -> Any:
        return EmulatedBus(scene, sensor_ids=tuple(by_bus[number]), bus_label=f"sim{number}")

    return [f"/dev/i2c-{n}" for n in by_bus], opener


def _probe(args: argparse.Namespace) -> int:
    settings = settings_from_args(args).settings
    if args.sim:
        devices, opener = _sim_opener(settings)
        print("I2C buses (emulated): " + ", ".join(devices))
    else:
        devices, opener = list_i2c_devices(), open_bus
        print("I2C buses: " + (", ".join(devices) if devices else "none (no /dev/i2c-*)"))
        if not devices:
            print(f"  I2C looks disabled: {I2C_DISABLED_HINT}")
    findings = probe_sensors(settings, devices, opener)
    for finding in findings:
        print(("  ok   " if finding.found else "  FAIL ") + finding.text)
    sensors = [f for f in findings if f.sensor_id]
    found = sum(f.found for f in sensors)
    print(f"{found} of {len(settings.sensors)} configured sensors found")
    return 0 if found == len(settings.sensors) and found > 0 else 1
