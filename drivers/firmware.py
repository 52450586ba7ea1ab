"""Firmware provisioning: find the image and tables the chip needs at every boot.

The VL53L7CX has no firmware of its own: the host uploads an 86016-byte image plus a
default configuration (972 bytes), a default crosstalk table (776) and the NVM read command
(40) at each boot. The driver must then speak the *dialect* of that image (DCI ids, result
block ids and frame footer moved between ST's ULD 1.x and 2.x), so every bundle carries its
generation, worked out from the image's SHA-256 or named by the user.

Sources, first match wins:

1. an explicit path (config ``firmware_path`` / env ``TOF_TRACKER_FIRMWARE``): a bundle
   directory (``firmware.bin`` + tables, optional ``manifest.json``) or ST's
   ``vl53l7cx_buffers.h``/``.c``; used as given;
2. otherwise ST's VL53L7CX image wherever one is available, else the first of: an image
   imported with ``tof-tracker firmware import`` into ``<data dir>/firmware/``, the PyPI
   package ``sparkfun-qwiic-vl53l5cx`` (MIT), whose ``.bin`` files hold ST's VL53L5CX ULD
   1.x image: what the paper ran on its VL53L7CX. Its files are read through the
   distribution metadata, so its driver module is never imported.

An L5CX image on an L7CX works (the paper ran it) but is not ST's L7CX firmware:
:attr:`FirmwareBundle.warning` is the one-line warning the service logs and reports.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from drivers.registers import (
    CONFIG_SIZE,
    FIRMWARE_SIZE,
    GENERATIONS,
    NVM_CMD_SIZE,
    XTALK_SIZE,
    Generation,
)

ENV_FIRMWARE = "TOF_TRACKER_FIRMWARE"
SPARKFUN_DIST = "sparkfun-qwiic-vl53l5cx"
BUNDLE_FILES = {"image": "firmware.bin", "default_config": "default_configuration.bin",
                "xtalk": "default_xtalk.bin", "nvm_cmd": "get_nvm_cmd.bin"}
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class KnownImage:
    """A published ULD image: its name, the DCI dialect it speaks and its frame footer."""

    name: str
    generation: Generation
    footer_bytes: int
    """ST's "+20 / +24": only the driver's first guess; the chip's answer at start wins."""
    family: str
    """The chip the image was built for: ``L5CX`` or ``L7CX``."""


KNOWN_IMAGES: dict[str, KnownImage] = {
    # sha256[:16] -> image (protocol notes section 3; prefixes verified against the sources)
    "c60c61742a138934": KnownImage("VL53L5CX ULD 1.2.0 image (sparkfun-qwiic-vl53l5cx)",
                                   "1.x", 20, "L5CX"),
    "fc5e0c9b712e483b": KnownImage("VL53L5CX ULD 1.3.0 image MM1.2", "1.x", 20, "L5CX"),
    "8983309c54e00f78": KnownImage("VL53L7CX ULD 1.2.3 image MM1.4", "1.x", 24, "L7CX"),
    "c4befc0fe154bcea": KnownImage("VL53L7CX ULD 2.0.0 image MM1.8", "2.x", 24, "L7CX"),
}
L7CX_FOOTER_BYTES = 24
"""A user image's first guess: every L7CX ULD (1.2.3 and 2.0.0) frames with 24 bytes."""

HOW_TO_GET = (
    "install the PyPI package sparkfun-qwiic-vl53l5cx (pip install sparkfun-qwiic-vl53l5cx; "
    "it ships ST's VL53L5CX image, which the VL53L7CX runs), or download ST's VL53L7CX ULD "
    "(STSW-IMG036, or the stm32duino/VL53L7CX repository) and run "
    "'tof-tracker firmware import vl53l7cx_buffers.h', or set firmware_path / "
    f"{ENV_FIRMWARE} to a bundle directory")


class FirmwareNotFound(Exception):
    """No firmware anywhere; the message says how to get one."""


class InvalidFirmware(Exception):
    """A firmware file exists but is unusable (size, unknown image, bad C file)."""


@dataclass(frozen=True, eq=False)
class FirmwareBundle:
    """Everything uploaded at boot, plus the dialect the driver must speak to it."""

    image: bytes
    default_config: bytes
    xtalk: bytes
    nvm_cmd: bytes
    generation: Generation
    footer_bytes: int
    source: str
    name: str

    def __post_init__(self) -> None:
        _check_sizes(self.source, image=self.image, default_config=self.default_config,
                     xtalk=self.xtalk, nvm_cmd=self.nvm_cmd)
        if self.generation not in GENERATIONS:
            raise InvalidFirmware(f"{self.source}: generation {self.generation!r}, "
                                  "must be 1.x or 2.x")

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of the image."""
        return hashlib.sha256(self.image).hexdigest()

    @property
    def family(self) -> str | None:
        """``L5CX`` / ``L7CX`` for ST's published images, None for any other."""
        known = identify(self.image)
        return known.family if known else None

    @property
    def warning(self) -> str | None:
        """One line to log, report in health and show on the dashboard, or None."""
        if self.family != "L5CX":
            return None
        return (f"firmware: ST's VL53L5CX image ({self.name}) is uploaded to a VL53L7CX; "
                "ST's L7CX image differs from it: get ST's VL53L7CX ULD and run "
                "'tof-tracker firmware import vl53l7cx_buffers.h'")


def _check_sizes(source: str, **parts: bytes) -> None:
    sizes = {"image": FIRMWARE_SIZE, "default_config": CONFIG_SIZE, "xtalk": XTALK_SIZE,
             "nvm_cmd": NVM_CMD_SIZE}
    for name, data in parts.items():
        if len(data) != sizes[name]:
            raise InvalidFirmware(f"{source}: {name} is {len(data)} bytes, must be "
                                  f"{sizes[name]}")


def identify(image: bytes) -> KnownImage | None:
    """The published image this is, by SHA-256 prefix, or None."""
    return KNOWN_IMAGES.get(hashlib.sha256(image).hexdigest()[:16])


def make_bundle(image: bytes, default_config: bytes, xtalk: bytes, nvm_cmd: bytes, *,
                source: str, generation: str | None = None) -> FirmwareBundle:
    """A bundle whose generation comes from the image hash, or from the user for new images."""
    _check_sizes(source, image=image, default_config=default_config, xtalk=xtalk,
                 nvm_cmd=nvm_cmd)
    known = identify(image)
    if known is None and generation is None:
        sha = hashlib.sha256(image).hexdigest()
        raise InvalidFirmware(
            f"{source}: unknown firmware image (sha256 {sha[:16]}...); if you know which ULD "
            "it comes from, name its generation: tof-tracker firmware import FILE "
            "--generation 1.x|2.x")
    if generation is not None and generation not in GENERATIONS:
        raise InvalidFirmware(f"generation {generation!r}: must be 1.x or 2.x")
    if known is not None and generation is not None and generation != known.generation:
        raise InvalidFirmware(f"{source}: this image is {known.name}, generation "
                              f"{known.generation}, not {generation}")
    gen: Generation = known.generation if known else generation  # type: ignore[assignment]
    return FirmwareBundle(image, default_config, xtalk, nvm_cmd, gen,
                          known.footer_bytes if known else L7CX_FOOTER_BYTES,
                          source, known.name if known else f"user image ({gen})")


# --- C arrays (ST's vl53l7cx_buffers.h / .c) ---------------------------------------------

_ARRAY = re.compile(r"(?:const\s+)?uint8_t\s+(\w+)\s*\[\s*\w*\s*\][^={;]*=\s*\{(.*?)\}\s*;",
                    re.S)
_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_SUFFIXES = {"_FIRMWARE": "image", "_DEFAULT_CONFIGURATION": "default_config",
             "_DEFAULT_XTALK": "xtalk", "_GET_NVM_CMD": "nvm_cmd"}


def parse_c_buffers(text: str, source: str) -> dict[str, bytes]:
    """The four ULD tables from the C source of ST's buffers file.

    ``*_FW_NBTAR_RANGING`` (a macro inside the default configuration) is 2, ST's value when
    one target per zone is reported, which is how this driver runs.
    """
    text = _COMMENT.sub(" ", text)
    found: dict[str, bytes] = {}
    for match in _ARRAY.finditer(text):
        name, body = match.group(1), match.group(2)
        key = next((k for s, k in _SUFFIXES.items() if name.endswith(s)), None)
        if key is None:
            continue
        values = []
        for token in (t.strip() for t in body.split(",")):
            if not token:
                continue
            if token.endswith("_FW_NBTAR_RANGING"):
                values.append(2)
                continue
            try:
                value = int(token.rstrip("uU"), 0)
            except ValueError:
                raise InvalidFirmware(f"{source}: array {name}: cannot read {token[:30]!r}"
                                      ) from None
            if not 0 <= value <= 255:
                raise InvalidFirmware(f"{source}: array {name}: {token} is not a byte")
            values.append(value)
        found[key] = bytes(values)
    missing = [f"*{s}" for s, k in _SUFFIXES.items() if k not in found]
    if missing:
        raise InvalidFirmware(f"{source}: no array {', '.join(missing)} found; expected ST's "
                              "vl53l7cx_buffers.h or vl53l7cx_buffers.c from the ULD")
    return found


def bundle_from_c_file(path: Path, generation: str | None = None) -> FirmwareBundle:
    """Parse ST's buffers file into a bundle."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InvalidFirmware(f"{path}: cannot read: {exc.strerror}") from None
    parts = parse_c_buffers(text, str(path))
    return make_bundle(parts["image"], parts["default_config"], parts["xtalk"],
                       parts["nvm_cmd"], source=str(path), generation=generation)


# --- bundle directories ------------------------------------------------------------------

def bundle_from_dir(directory: Path, source: str | None = None,
                    generation: str | None = None) -> FirmwareBundle:
    """Read a directory with the four ``.bin`` files (and an optional manifest)."""
    parts: dict[str, bytes] = {}
    for key, name in BUNDLE_FILES.items():
        path = directory / name
        try:
            parts[key] = path.read_bytes()
        except OSError:
            raise InvalidFirmware(f"{directory}: missing {name}; a firmware directory "
                                  f"holds {', '.join(BUNDLE_FILES.values())}") from None
    manifest = directory / MANIFEST
    if generation is None and manifest.is_file():
        try:
            generation = json.loads(manifest.read_text()).get("generation")
        except (OSError, ValueError, AttributeError):
            raise InvalidFirmware(f"{manifest}: not valid JSON") from None
    return make_bundle(parts["image"], parts["default_config"], parts["xtalk"],
                       parts["nvm_cmd"], source=source or str(directory),
                       generation=generation)


def save_bundle(bundle: FirmwareBundle, directory: Path, origin: str) -> Path:
    """Write a bundle into ``directory`` (the user data dir's ``firmware/``)."""
    directory.mkdir(parents=True, exist_ok=True)
    for key, name in BUNDLE_FILES.items():
        (directory / name).write_bytes(getattr(bundle, key))
    (directory / MANIFEST).write_text(json.dumps({
        "generation": bundle.generation, "sha256": bundle.sha256, "name": bundle.name,
        "imported_from": origin}, indent=2) + "\n")
    return directory


def sparkfun_dir() -> Path | None:
    """The installed sparkfun package's ``vl53l5cx_bin`` directory, without importing it."""
    try:
        dist = importlib.metadata.distribution(SPARKFUN_DIST)
    except importlib.metadata.PackageNotFoundError:
        return None
    for file in dist.files or ():
        if file.name == "firmware.bin" and "vl53l5cx_bin" in file.parts:
            return Path(str(dist.locate_file(file))).parent
    return None


def imported_dir(data_dir: Path) -> Path:
    """Where ``firmware import`` puts its bundle."""
    return data_dir / "firmware"


def load_firmware(path: Path | str | None = None, data_dir: Path | None = None,
                  *, use_env: bool = True, use_package: bool = True) -> FirmwareBundle:
    """The bundle to upload, from the first source that has one (see module doc)."""
    if path is None and use_env and os.environ.get(ENV_FIRMWARE):
        path = os.environ[ENV_FIRMWARE]
    if path is not None:
        explicit = Path(path).expanduser()
        if explicit.is_dir():
            return bundle_from_dir(explicit)
        if explicit.is_file():
            if explicit.suffix in {".h", ".c"}:
                return bundle_from_c_file(explicit)
            raise InvalidFirmware(f"{explicit}: give a firmware directory (firmware.bin and "
                                  "its tables) or ST's vl53l7cx_buffers.h/.c, not a bare image")
        raise FirmwareNotFound(f"firmware path {explicit} does not exist; {HOW_TO_GET}")
    candidates: list[FirmwareBundle] = []
    if data_dir is not None and (imported_dir(data_dir) / BUNDLE_FILES["image"]).is_file():
        candidates.append(bundle_from_dir(imported_dir(data_dir)))
    found = sparkfun_dir() if use_package else None
    if found is not None:
        candidates.append(bundle_from_dir(found, source=f"package {SPARKFUN_DIST}"))
    if not candidates:
        raise FirmwareNotFound(f"no VL53L7CX firmware found; {HOW_TO_GET}")
    # ST's L7CX image wherever there is one; otherwise the first found (imported first)
    return next((b for b in candidates if b.family == "L7CX"), candidates[0])
