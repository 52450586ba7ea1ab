"""The recording format of contracts.md: JSON Lines, optionally gzip-compressed.

Reading streams line by line (constant memory on long files) and validates strictly: every
problem raises :class:`RecordingError` naming the line number and the field, e.g.
``line 17: distance_mm has 15 values, resolution is 16``. Unknown fields and unknown line
types are ignored (forward compatible); the first line must be the header. A ``.gz`` suffix
means gzip, on reading and on writing.
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import orjson

from tracking.frames import OPTIONAL_FIELDS, ZoneFrame
from tracking.geometry import DISTANCE_MODELS, DistanceModel, Rig, SensorPose

FORMAT_NAME = "tof-tracker-recording"
FORMAT_VERSION = 1
_POSE_FIELDS = ("x_mm", "y_mm", "z_mm", "yaw_deg", "pitch_deg", "roll_deg")
_REQUIRED_POSE_FIELDS = ("x_mm", "y_mm", "yaw_deg")


class RecordingError(ValueError):
    """A malformed recording; ``line`` is 1-based, ``field`` the offending key if any."""

    def __init__(self, line: int, message: str, field: str | None = None,
                 path: str | None = None) -> None:
        self.line = line
        self.message = message
        self.field = field
        self.path = path
        where = f"{path}: " if path else ""
        super().__init__(f"{where}line {line}: {message}")


@dataclass(frozen=True)
class Truth:
    """Ground truth from ``t_s`` on: a labelled position, or ``label=None`` for no target."""

    t_s: float
    label: str | None
    x_mm: float | None = None
    y_mm: float | None = None


@dataclass(frozen=True)
class RecordingHeader:
    """The first line: rig geometry and sampling of the whole recording."""

    resolution: int
    ranging_hz: float
    sensors: tuple[SensorPose, ...]
    target_radius_mm: float = 50.0
    meta: dict[str, Any] = field(default_factory=dict)
    version: int = FORMAT_VERSION

    @property
    def sensor_ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.sensors)

    def rig(self, distance_model: DistanceModel | None = None) -> Rig:
        """The rig the recording was made with (``meta.distance_model`` unless overridden)."""
        model = distance_model or self.meta.get("distance_model", "axial")
        if model not in DISTANCE_MODELS:
            model = "axial"
        return Rig(sensors=self.sensors, resolution=self.resolution,
                   target_radius_mm=self.target_radius_mm, distance_model=model)

    @classmethod
    def from_rig(cls, rig: Rig, ranging_hz: float, meta: Mapping[str, Any] | None = None
                 ) -> RecordingHeader:
        return cls(rig.resolution, float(ranging_hz), rig.sensors, rig.target_radius_mm,
                   dict(meta or {}))

    def to_json(self) -> dict[str, Any]:
        return {
            "type": "header", "format": FORMAT_NAME, "version": self.version,
            "resolution": self.resolution, "ranging_hz": _plain(self.ranging_hz),
            "target_radius_mm": _plain(self.target_radius_mm),
            "sensors": [{"id": s.id, **{k: _plain(getattr(s, k)) for k in _POSE_FIELDS},
                         **({"mirrored": True} if s.mirrored else {})}
                        for s in self.sensors],
            "meta": self.meta,
        }


def _plain(value: float) -> float | int:
    """Integers stay integers in the file (``940`` rather than ``940.0``)."""
    return int(value) if float(value).is_integer() else float(value)


def _open_text(path: Path, mode: str) -> IO[bytes]:
    if path.name.endswith(".gz"):
        return gzip.open(path, mode + "b")  # type: ignore[return-value]
    return open(path, mode + "b")


class RecordingWriter:
    """Write a recording: the header at once, then :meth:`frame` and :meth:`truth` lines."""

    def __init__(self, path: str | Path, header: RecordingHeader) -> None:
        self.path = Path(path)
        self.header = header
        self.frames_written = 0
        self.truths_written = 0
        self._ids = set(header.sensor_ids)
        self._file = _open_text(self.path, "w")
        self._write(header.to_json())

    def _write(self, obj: Mapping[str, Any]) -> None:
        self._file.write(orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY) + b"\n")

    def frame(self, frame: ZoneFrame) -> None:
        """One sensor frame; distance, status and target count as integers."""
        if frame.sensor_id not in self._ids:
            raise ValueError(f"frame from sensor {frame.sensor_id!r}, header has "
                             f"{sorted(self._ids)}")
        if frame.resolution != self.header.resolution:
            raise ValueError(f"frame has {frame.resolution} zones, header says "
                             f"{self.header.resolution}")
        line: dict[str, Any] = {
            "type": "frame", "t": round(float(frame.t_s), 6), "sensor": frame.sensor_id,
            "seq": int(frame.seq),
            "distance_mm": np.rint(frame.distance_mm).astype(np.int64),
            "target_status": frame.target_status.astype(np.int64),
            "nb_target_detected": frame.nb_target_detected.astype(np.int64),
        }
        for name in OPTIONAL_FIELDS:
            value = getattr(frame, name)
            if value is not None:
                line[name] = value
        self._write(line)
        self.frames_written += 1

    def truth(self, t_s: float, label: str | None, x_mm: float | None = None,
              y_mm: float | None = None) -> None:
        """A truth line; ``label=None`` means no target from ``t_s`` on."""
        line: dict[str, Any] = {"type": "truth", "t": round(float(t_s), 6), "label": label}
        if label is not None:
            if x_mm is None or y_mm is None:
                raise ValueError("a labelled truth line needs x_mm and y_mm")
            line["x_mm"] = round(float(x_mm), 3)
            line["y_mm"] = round(float(y_mm), 3)
        self._write(line)
        self.truths_written += 1

    def item(self, item: ZoneFrame | Truth) -> None:
        """Write a frame or a truth item."""
        if isinstance(item, Truth):
            self.truth(item.t_s, item.label, item.x_mm, item.y_mm)
        else:
            self.frame(item)

    def flush(self) -> None:
        """Hand what was written to the OS (a reader of the growing file sees whole lines)."""
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


# --- reading --------------------------------------------------------------------------------

def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _number(obj: Mapping[str, Any], key: str, line: int, *, positive: bool = False,
            where: str = "") -> float:
    name = f"{where}{key}"
    if key not in obj:
        raise RecordingError(line, f"missing field {name!r}", name)
    value = obj[key]
    if not _is_number(value):
        raise RecordingError(line, f"{name} must be a finite number, got {value!r}", name)
    if positive and value <= 0:
        raise RecordingError(line, f"{name} must be positive, got {value!r}", name)
    return float(value)


def _parse_header(obj: Any, line: int) -> RecordingHeader:
    if not isinstance(obj, dict) or obj.get("type") != "header":
        raise RecordingError(line, "the first line must be the header "
                             '({"type": "header", "format": "tof-tracker-recording", ...})',
                             "type")
    if obj.get("format") != FORMAT_NAME:
        raise RecordingError(line, f"format must be {FORMAT_NAME!r}, got {obj.get('format')!r}",
                             "format")
    version = obj.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise RecordingError(line, f"version must be a positive integer, got {version!r}",
                             "version")
    if version > FORMAT_VERSION:
        raise RecordingError(line, f"version {version} is newer than this reader "
                             f"(reads version {FORMAT_VERSION}); upgrade tof-tracker", "version")
    resolution = obj.get("resolution")
    if resolution not in (16, 64) or isinstance(resolution, bool):
        raise RecordingError(line, f"resolution must be 16 or 64 (zones), got {resolution!r}",
                             "resolution")
    ranging_hz = _number(obj, "ranging_hz", line, positive=True)
    radius = _number(obj, "target_radius_mm", line, positive=True) \
        if "target_radius_mm" in obj else 50.0
    sensors_raw = obj.get("sensors")
    if not isinstance(sensors_raw, list) or not sensors_raw:
        raise RecordingError(line, "sensors must be a non-empty list", "sensors")
    sensors = []
    for i, raw in enumerate(sensors_raw):
        where = f"sensors[{i}]."
        if not isinstance(raw, dict):
            raise RecordingError(line, f"sensors[{i}] must be an object", f"sensors[{i}]")
        sid = raw.get("id")
        if not isinstance(sid, str) or not sid:
            raise RecordingError(line, f"{where}id must be a non-empty string, got {sid!r}",
                                 f"{where}id")
        values = {k: (_number(raw, k, line, where=where) if k in raw or k in
                      _REQUIRED_POSE_FIELDS else 0.0) for k in _POSE_FIELDS}
        mirrored = raw.get("mirrored", False)
        if not isinstance(mirrored, bool):
            raise RecordingError(line, f"{where}mirrored must be true or false, got "
                                 f"{mirrored!r}", f"{where}mirrored")
        sensors.append(SensorPose(sid, **values, mirrored=mirrored))
    ids = [s.id for s in sensors]
    if len(set(ids)) != len(ids):
        raise RecordingError(line, f"sensors: ids must be unique, got {ids}", "sensors")
    meta = obj.get("meta", {})
    if not isinstance(meta, dict):
        raise RecordingError(line, f"meta must be an object, got {type(meta).__name__}", "meta")
    return RecordingHeader(int(resolution), ranging_hz, tuple(sensors), radius, meta, version)


def _int_array(obj: Mapping[str, Any], key: str, line: int, size: int, *, low: int,
               high: int) -> np.ndarray:
    values = _array(obj, key, line, size)
    if values.dtype.kind not in "iu":
        raise RecordingError(line, f"{key} must hold integers", key)
    if values.size and (values.min() < low or values.max() > high):
        raise RecordingError(line, f"{key} values must be {low}-{high}", key)
    return values


def _array(obj: Mapping[str, Any], key: str, line: int, size: int) -> np.ndarray:
    """A list of ``size`` finite numbers (bools and strings refused), as a numpy array."""
    if key not in obj:
        raise RecordingError(line, f"missing field {key!r}", key)
    raw = obj[key]
    if not isinstance(raw, list):
        raise RecordingError(line, f"{key} must be a list of {size} numbers", key)
    if len(raw) != size:
        raise RecordingError(line, f"{key} has {len(raw)} values, resolution is {size}", key)
    try:
        values = np.asarray(raw)
    except ValueError:  # ragged nested lists
        values = np.asarray([None])
    if values.ndim != 1 or values.dtype.kind not in "iuf" or (
            values.dtype.kind == "f" and not np.isfinite(values).all()):
        bad = next((v for v in raw if not _is_number(v)), raw[0] if raw else None)
        raise RecordingError(line, f"{key} must hold numbers, found {bad!r}", key)
    return values


def _parse_frame(obj: Mapping[str, Any], line: int, header: RecordingHeader) -> ZoneFrame:
    t = _number(obj, "t", line)
    sensor = obj.get("sensor")
    if sensor not in header.sensor_ids:
        raise RecordingError(line, f"sensor {sensor!r} is not in the header "
                             f"(known: {', '.join(header.sensor_ids)})", "sensor")
    seq = obj.get("seq", 0)
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise RecordingError(line, f"seq must be a non-negative integer, got {seq!r}", "seq")
    n = header.resolution
    distance = _array(obj, "distance_mm", line, n).astype(np.float64)
    status = _int_array(obj, "target_status", line, n, low=0, high=255)
    nb = _int_array(obj, "nb_target_detected", line, n, low=0, high=255)
    optional = {name: (_array(obj, name, line, n) if obj.get(name) is not None else None)
                for name in OPTIONAL_FIELDS}
    return ZoneFrame(sensor_id=str(sensor), t_s=t, seq=seq, distance_mm=distance,
                     target_status=status, nb_target_detected=nb,
                     range_sigma_mm=optional["range_sigma_mm"],
                     signal_per_spad=optional["signal_per_spad"],
                     ambient_per_spad=optional["ambient_per_spad"],
                     reflectance=optional["reflectance"])


def _parse_truth(obj: Mapping[str, Any], line: int) -> Truth:
    t = _number(obj, "t", line)
    if "label" not in obj:
        raise RecordingError(line, "missing field 'label' (null for no target)", "label")
    label = obj["label"]
    if label is None:
        return Truth(t, None)
    if not isinstance(label, str):
        raise RecordingError(line, f"label must be a string or null, got {label!r}", "label")
    return Truth(t, label, _number(obj, "x_mm", line), _number(obj, "y_mm", line))


class Recording:
    """An open recording: ``header`` read at once, items streamed by iteration."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = _open_text(self.path, "r")
        self._line = 0
        self._started = False
        try:
            first = self._next_raw()
            if first is None:
                raise RecordingError(1, "empty file: the first line must be the header",
                                     path=str(self.path))
            self.header = _parse_header(self._decode(first), 1)
        except RecordingError as exc:
            self._file.close()
            if exc.path is None:
                raise RecordingError(exc.line, exc.message, exc.field, str(self.path)) from None
            raise
        except BaseException:
            self._file.close()
            raise

    def _next_raw(self) -> bytes | None:
        try:
            raw = self._file.readline()
        except (EOFError, gzip.BadGzipFile, zlib.error, OSError) as exc:
            raise RecordingError(self._line + 1, f"cannot read compressed data ({exc}); the "
                                 "file is truncated or not gzip", path=str(self.path)) from None
        if not raw:
            return None
        self._line += 1
        return raw

    def _decode(self, raw: bytes) -> Any:
        try:
            return orjson.loads(raw)
        except orjson.JSONDecodeError as exc:
            raise RecordingError(self._line, f"not valid JSON ({exc})",
                                 path=str(self.path)) from None

    def __iter__(self) -> Iterator[ZoneFrame | Truth]:
        if self._started:
            raise RuntimeError("a Recording can be iterated once; open it again to re-read")
        self._started = True
        try:
            while (raw := self._next_raw()) is not None:
                if not raw.strip():
                    continue
                item = self._item(self._decode(raw))
                if item is not None:
                    yield item
        finally:
            self._file.close()

    def _item(self, obj: Any) -> ZoneFrame | Truth | None:
        line = self._line
        try:
            if not isinstance(obj, dict):
                raise RecordingError(line, "each line must be a JSON object")
            kind = obj.get("type")
            if not isinstance(kind, str):
                raise RecordingError(line, "missing field 'type'", "type")
            if kind == "frame":
                return _parse_frame(obj, line, self.header)
            if kind == "truth":
                return _parse_truth(obj, line)
            if kind == "header":
                raise RecordingError(line, "a second header; a recording has exactly one, on "
                                     "its first line", "type")
            return None  # unknown types are ignored (forward compatibility)
        except RecordingError as exc:
            raise RecordingError(exc.line, exc.message, exc.field, str(self.path)) from None
        except ValueError as exc:  # ZoneFrame's own checks
            raise RecordingError(line, str(exc), path=str(self.path)) from None

    @property
    def bytes_read(self) -> int:
        """How far reading has got into the file on disk (compressed bytes): for progress."""
        raw = getattr(self._file, "fileobj", None) or self._file
        try:
            return int(raw.tell())
        except (OSError, ValueError):  # closed
            return 0

    @property
    def size_bytes(self) -> int:
        """The file's size on disk, the end that :attr:`bytes_read` reaches."""
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def frames(self) -> Iterator[ZoneFrame]:
        """Only the frames."""
        for item in self:
            if isinstance(item, ZoneFrame):
                yield item

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_recording(path: str | Path) -> Recording:
    """Open a recording (``.gz`` by suffix) and validate its header; iterate for items."""
    return Recording(path)


def read_header(path: str | Path) -> RecordingHeader:
    """Just the header (validated), without reading the rest."""
    with open_recording(path) as rec:
        return rec.header


__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "Recording", "RecordingError", "RecordingHeader",
           "RecordingWriter", "Truth", "open_recording", "read_header"]
