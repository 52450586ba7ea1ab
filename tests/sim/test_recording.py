"""The recording format: round trip, streaming, gzip, and every kind of bad file."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from drivers.recording import (
    RecordingError,
    RecordingHeader,
    RecordingWriter,
    Truth,
    open_recording,
    read_header,
)
from drivers.sim.scene import Scene
from tracking.frames import OPTIONAL_FIELDS, ZoneFrame
from tracking.geometry import Rig

HEADER = {"type": "header", "format": "tof-tracker-recording", "version": 1,
          "resolution": 16, "ranging_hz": 15, "target_radius_mm": 50,
          "sensors": [{"id": "left", "x_mm": 0, "y_mm": 0, "z_mm": 0, "yaw_deg": 45,
                       "pitch_deg": 0, "roll_deg": 0},
                      {"id": "right", "x_mm": 940, "y_mm": 0, "z_mm": 0, "yaw_deg": 135,
                       "pitch_deg": 0, "roll_deg": 0}],
          "meta": {}}


def frame_line(**changes: object) -> dict[str, object]:
    line: dict[str, object] = {"type": "frame", "t": 0.5, "sensor": "left", "seq": 3,
                               "distance_mm": [400] * 16, "target_status": [5] * 16,
                               "nb_target_detected": [1] * 16}
    line.update(changes)
    return {k: v for k, v in line.items() if v is not None}


def write_lines(path: Path, lines: list[object]) -> Path:
    text = "\n".join(x if isinstance(x, str) else json.dumps(x) for x in lines) + "\n"
    if path.name.endswith(".gz"):
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path


def read_all(path: Path) -> list[object]:
    return list(open_recording(path))


@pytest.mark.parametrize("name", ["rec.jsonl", "rec.jsonl.gz"])
def test_round_trip_gives_identical_arrays(tmp_path, name):
    scene = Scene.paper_rig((660.0, 330.0), lighting="room", seed=4)
    frames = [scene.measure(sid, 64, k / 15.0, seq=k) for k in range(5) for sid in
              ("left", "right")]
    header = RecordingHeader.from_rig(Rig.paper(resolution=64), 15, {"lighting": "room"})
    path = tmp_path / name
    with RecordingWriter(path, header) as writer:
        writer.truth(0.0, "P2", 660.0, 330.0)
        for f in frames:
            writer.frame(f)
        writer.truth(0.3, None)
    if name.endswith(".gz"):
        assert path.read_bytes()[:2] == b"\x1f\x8b"  # really gzip
    rec = open_recording(path)
    assert rec.header.resolution == 64 and rec.header.ranging_hz == 15.0
    assert rec.header.rig() == Rig.paper(resolution=64)
    assert rec.header.meta == {"lighting": "room"}
    items = list(rec)
    assert items[0] == Truth(0.0, "P2", 660.0, 330.0)
    assert items[-1] == Truth(0.3, None)
    back = [i for i in items if isinstance(i, ZoneFrame)]
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert (a.sensor_id, a.seq) == (b.sensor_id, b.seq)
        assert abs(a.t_s - b.t_s) < 1e-6
        for name_ in ("distance_mm", "target_status", "nb_target_detected", *OPTIONAL_FIELDS):
            assert np.array_equal(getattr(a, name_), getattr(b, name_)), name_


def test_unknown_fields_and_types_are_ignored(tmp_path):
    path = write_lines(tmp_path / "r.jsonl", [
        {**HEADER, "future_header_field": 1},
        {"type": "annotation", "text": "door opened"},
        frame_line(motion=[0] * 16, colour="red"),
    ])
    items = read_all(path)
    assert len(items) == 1 and isinstance(items[0], ZoneFrame)
    assert items[0].range_sigma_mm is None  # optional arrays may be absent


def test_reader_streams_without_reading_ahead(tmp_path):
    # The bad line 4 is only reached when iteration gets there: items before it arrive.
    path = write_lines(tmp_path / "r.jsonl", [HEADER, frame_line(), frame_line(seq=4),
                                              "{broken"])
    rec = open_recording(path)
    it = iter(rec)
    assert next(it).seq == 3  # type: ignore[union-attr]
    assert next(it).seq == 4  # type: ignore[union-attr]
    with pytest.raises(RecordingError, match=r"line 4: not valid JSON"):
        next(it)


BAD_FRAMES = [
    (frame_line(distance_mm=[400] * 15), "distance_mm", "line 2: distance_mm has 15 values, "
     "resolution is 16"),
    (frame_line(target_status=["5"] * 16), "target_status", "line 2: target_status must "
     "hold numbers"),
    (frame_line(target_status=[5.5] * 16), "target_status", "line 2: target_status must "
     "hold integers"),
    (frame_line(nb_target_detected=[300] * 16), "nb_target_detected", "line 2: "
     "nb_target_detected values must be 0-255"),
    (frame_line(sensor="middle"), "sensor", "line 2: sensor 'middle' is not in the header "
     "(known: left, right)"),
    (frame_line(t="soon"), "t", "line 2: t must be a finite number"),
    (frame_line(t=None), "t", "line 2: missing field 't'"),
    (frame_line(seq=-1), "seq", "line 2: seq must be a non-negative integer"),
    (frame_line(range_sigma_mm=[1.0] * 64), "range_sigma_mm", "line 2: range_sigma_mm has 64"),
    (frame_line(distance_mm="400"), "distance_mm", "line 2: distance_mm must be a list"),
    ({"type": "truth", "t": 1.0, "label": "P1", "x_mm": 330}, "y_mm",
     "line 2: missing field 'y_mm'"),
    ({"type": "truth", "t": 1.0}, "label", "line 2: missing field 'label'"),
    ({"type": "truth", "t": 1.0, "label": 7}, "label", "line 2: label must be a string"),
    ([1, 2, 3], None, "line 2: each line must be a JSON object"),
    ({"t": 1.0}, "type", "line 2: missing field 'type'"),
    (HEADER, "type", "line 2: a second header"),
]


@pytest.mark.parametrize(("line", "field", "message"), BAD_FRAMES,
                         ids=[m.split(": ", 1)[1][:40] for _, _, m in BAD_FRAMES])
def test_bad_line_is_rejected_with_its_line_number_and_field(tmp_path, line, field, message):
    path = write_lines(tmp_path / "r.jsonl", [HEADER, line])
    with pytest.raises(RecordingError) as info:
        read_all(path)
    assert message in str(info.value)
    assert info.value.line == 2 and info.value.field == field
    assert str(path) in str(info.value)


BAD_HEADERS = [
    (frame_line(), "line 1: the first line must be the header"),
    ({**HEADER, "format": "other"}, "line 1: format must be 'tof-tracker-recording'"),
    ({**HEADER, "version": 2}, "line 1: version 2 is newer than this reader"),
    ({**HEADER, "resolution": 32}, "line 1: resolution must be 16 or 64"),
    ({**HEADER, "ranging_hz": 0}, "line 1: ranging_hz must be positive"),
    ({**HEADER, "sensors": []}, "line 1: sensors must be a non-empty list"),
    ({**HEADER, "sensors": [{"id": "left", "x_mm": 0, "y_mm": 0}]},
     "line 1: missing field 'sensors[0].yaw_deg'"),
    ({**HEADER, "sensors": [HEADER["sensors"][0]] * 2},  # type: ignore[index]
     "line 1: sensors: ids must be unique"),
]


@pytest.mark.parametrize(("first", "message"), BAD_HEADERS,
                         ids=[m[8:40] for _, m in BAD_HEADERS])
def test_bad_header_is_rejected_on_line_1(tmp_path, first, message):
    path = write_lines(tmp_path / "r.jsonl", [first, frame_line()])
    with pytest.raises(RecordingError, match="line 1: ") as info:
        open_recording(path)
    assert message in str(info.value)


def test_empty_file_and_not_json_first_line(tmp_path):
    empty = tmp_path / "e.jsonl"
    empty.write_text("")
    with pytest.raises(RecordingError, match="line 1: empty file"):
        read_header(empty)
    junk = write_lines(tmp_path / "j.jsonl", ["not json at all"])
    with pytest.raises(RecordingError, match="line 1: not valid JSON"):
        read_header(junk)


def test_truncated_gzip_is_rejected_with_the_line_it_stopped_at(tmp_path):
    # 200 frame lines compressed, then the last third of the compressed bytes cut off:
    # reading must fail with a line number past the header, never silently stop.
    good = write_lines(tmp_path / "g.jsonl.gz", [HEADER] + [frame_line(seq=i)
                                                             for i in range(200)])
    data = good.read_bytes()
    cut = tmp_path / "cut.jsonl.gz"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(RecordingError) as info:
        read_all(cut)
    assert "truncated" in str(info.value)
    assert info.value.line > 1


def test_not_gzip_despite_the_suffix(tmp_path):
    path = tmp_path / "plain.jsonl.gz"
    path.write_text(json.dumps(HEADER) + "\n")
    with pytest.raises(RecordingError, match="line 1: cannot read compressed data"):
        open_recording(path)


def test_reading_streams_in_constant_memory(tmp_path):
    # 20 000 frames (~8 MB of JSON) must not be held in memory: the reader's peak
    # allocation while iterating stays below 1 MB (a list of the frames alone would take
    # 20 000 x ~1.5 kB = 30 MB).
    import tracemalloc

    path = tmp_path / "long.jsonl.gz"
    header = RecordingHeader.from_rig(Rig.paper(), 15)
    frame = Scene.paper_rig((330.0, 330.0)).measure("left", 16, 0.0)
    with RecordingWriter(path, header) as writer:
        for k in range(20_000):
            writer.frame(ZoneFrame(**{**frame.__dict__, "seq": k, "t_s": k / 15.0}))
    tracemalloc.start()
    count = 0
    for item in open_recording(path):
        count += isinstance(item, ZoneFrame)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert count == 20_000
    assert peak < 1_000_000, peak


def test_writer_refuses_frames_that_do_not_fit_the_header(tmp_path):
    header = RecordingHeader.from_rig(Rig.paper(resolution=16), 15)
    with RecordingWriter(tmp_path / "w.jsonl", header) as writer:
        with pytest.raises(ValueError, match="frame has 64 zones, header says 16"):
            writer.frame(Scene.paper_rig().measure("left", 64, 0.0))
        with pytest.raises(ValueError, match="frame from sensor 'middle'"):
            writer.frame(ZoneFrame("middle", 0.0, 0, [0.0] * 16, [255] * 16, [0] * 16))


def test_mirrored_sensor_is_written_only_when_true_and_read_back(tmp_path: Path) -> None:
    import dataclasses

    rig = Rig.paper()
    plain_path = tmp_path / "plain.jsonl"
    RecordingWriter(plain_path, RecordingHeader.from_rig(rig, 15)).close()
    first = plain_path.read_bytes().splitlines()[0]
    # An upright rig's header is what it always was, byte for byte.
    assert b"mirrored" not in first
    assert json.loads(first)["sensors"] == HEADER["sensors"]
    mirrored = dataclasses.replace(rig, sensors=(
        dataclasses.replace(rig.sensors[0], mirrored=True), rig.sensors[1]))
    path = tmp_path / "mirrored.jsonl"
    RecordingWriter(path, RecordingHeader.from_rig(mirrored, 15)).close()
    sensors = json.loads(path.read_bytes().splitlines()[0])["sensors"]
    assert sensors[0]["mirrored"] is True and "mirrored" not in sensors[1]
    header = read_header(path)
    assert [s.mirrored for s in header.sensors] == [True, False]
    assert header.rig().sensors == mirrored.sensors


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_mirrored_must_be_a_boolean(tmp_path: Path, value: object) -> None:
    header = json.loads(json.dumps(HEADER))
    header["sensors"][1]["mirrored"] = value
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps(header) + "\n")
    with pytest.raises(RecordingError, match=r"line 1: sensors\[1\]\.mirrored must be true "
                                             r"or false, got") as info:
        read_header(path)
    assert info.value.field == "sensors[1].mirrored"
