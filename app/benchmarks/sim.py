"""Cost of the simulated rig: one ``Scene.measure`` call per sensor frame.

The emulator calls it for every frame of every chip (up to 60 Hz x 2 sensors at 4x4), and
``tof-tracker simulate`` once per frame line, so it must stay well under a millisecond.
"""

from __future__ import annotations

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from drivers.recording import RecordingHeader, RecordingWriter, open_recording
from drivers.sim.scenarios import make_scenario
from drivers.sim.scene import Scene
from tracking.geometry import Rig


@benchmark("sim")
def measure_calls(options: BenchOptions) -> Figures:
    """Scene.measure per call at 4x4 and 8x8 (paper rig, target in view, room light; the
    default physics), and for a person on two legs on a randomised rig with a second
    person beyond the open side (three cylinders each: the costliest scene)."""
    repeats = 50 if options.quick else 1000
    scene = Scene.paper_rig((660.0, 330.0), lighting="room")
    people = make_scenario("walk-legs", rig="random", rig_seed=3, extras=("outside",)).scene
    counter = iter(range(10**9))

    def call(sc: Scene, resolution: int) -> None:  # a new frame time each call: no cached noise
        sc.measure("left", resolution, 10.0 + next(counter) / 60.0)

    figures: Figures = {
        "measure_4x4": time_call(lambda: call(scene, 16), repeats=repeats),
        "measure_8x8": time_call(lambda: call(scene, 64), repeats=repeats),
        "measure_8x8_people_random_rig": time_call(lambda: call(people, 64), repeats=repeats),
    }
    figures["recording_write_read_8x8"] = _recording_round_trip(scene, repeats)
    return figures


def _recording_round_trip(scene: Scene, repeats: int) -> Figures:
    """Writing then parsing one 8x8 frame line (all optional arrays), per frame."""
    import tempfile
    from pathlib import Path

    frame = scene.measure("left", 64, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.jsonl"
        header = RecordingHeader.from_rig(Rig.paper(resolution=64), 15)
        n = max(repeats, 100)
        with RecordingWriter(path, header) as writer:
            write = time_call(lambda: writer.frame(frame), repeats=n, warmup=5)
        lines = iter(open_recording(path))
        read = time_call(lambda: next(lines), repeats=n, warmup=0)
    return {"write": write, "read": read}
