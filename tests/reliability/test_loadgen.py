"""The load generator behind ``bench --only e2e``: loopback only, bounded, honest counters."""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from rel_support import TARGET_XY_MM, TEST_BACKOFF, make_settings, uvicorn_on_loopback

from app.benchmarks.loadgen import check_loopback, client_frame, frame_times, run_load
from app.benchmarks.stall_probe import parse as parse_stalls
from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.sim.scene import Scene


@pytest.mark.parametrize("url", ["ws://example.com:8000/ws", "ws://10.0.0.5:8000/ws",
                                 "ws://0.0.0.0:8000/ws", "ws://127.0.0.1/ws"])
def test_only_loopback_with_a_port_is_accepted(url: str) -> None:
    with pytest.raises(ValueError, match=r"only talks to 127\.0\.0\.1"):
        check_loopback(url)
    assert check_loopback("ws://127.0.0.1:8123/ws") == ("127.0.0.1", 8123)


def test_readers_get_every_snapshot_next_to_a_client_that_never_reads(tmp_path: Path,
                                                                      firmware: Any) -> None:
    settings = make_settings(tmp_path)
    rig = sim_rig(settings, firmware, scene=Scene.paper_rig(target_xy_mm=TARGET_XY_MM))
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=TEST_BACKOFF)
    with uvicorn_on_loopback(app) as url:
        ws_url = url.replace("http://", "ws://") + "/ws"
        result = asyncio.run(run_load(ws_url, readers=3, seconds=1.5, warmup_s=0.3))
    assert result.stalled and result.measured_s >= 1.5
    expected = settings.ranging_hz * result.measured_s
    counts = [reader.messages for reader in result.readers]
    # every reader sees (nearly) every snapshot published at the chip rate, the stalled
    # client next to them notwithstanding
    assert min(counts) >= 0.8 * expected and max(counts) <= 1.2 * expected + 1
    assert max(counts) - min(counts) <= 2
    for reader in result.readers:
        assert reader.closed_early is None
        # one latency pair per frame message, both positive (receipt after publication)
        assert len(reader.publish_latency_s) == reader.messages
        assert min(reader.publish_latency_s) > 0 and max(reader.publish_latency_s) < 1.0
        assert len(reader.sensor_latency_s) == reader.messages
        assert min(reader.sensor_latency_s) >= min(reader.publish_latency_s)


def test_a_reader_the_server_turns_away_says_why(tmp_path: Path, firmware: Any) -> None:
    settings = make_settings(tmp_path, max_ws_clients=2)
    rig = sim_rig(settings, firmware, scene=Scene.paper_rig(target_xy_mm=TARGET_XY_MM))
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=TEST_BACKOFF)
    with uvicorn_on_loopback(app) as url:
        ws_url = url.replace("http://", "ws://") + "/ws"
        result = asyncio.run(run_load(ws_url, readers=3, seconds=0.5, warmup_s=0.2,
                                      stalled_client=False))
    refused = [r.closed_early for r in result.readers if r.closed_early is not None]
    assert len(refused) == 1 and "1013" in refused[0] and "server full" in refused[0]
    assert sum(r.messages > 0 for r in result.readers) == 2


def test_timestamps_are_read_from_the_text_the_server_sends() -> None:
    # orjson's compact output, as serialize.dumps writes it: the smallest age wins, a sensor
    # without a frame (age null) is skipped, and the publication time is the last field
    text = (b'{"seq":7,"sensors":{"left":{"seq":3,"age_s":0.012},"right":{"seq":2,'
            b'"age_s":null},"back":{"age_s":0.004}},"type":"frame","server_time":1765.25}')
    assert frame_times(text) == (1765.25, 0.004)
    assert frame_times(b'{"sensors":{},"server_time":12.5,"x":1}') == (12.5, None)


def test_client_frames_are_masked_as_rfc_6455_requires() -> None:
    frame = client_frame(0x8, (1000).to_bytes(2, "big"))
    assert frame[0] == 0x88 and frame[1] == 0x80 | 2  # FIN + close, MASK bit + length 2
    mask, body = frame[2:6], frame[6:]
    assert bytes(b ^ mask[i % 4] for i, b in enumerate(body)) == b"\x03\xe8"


def test_the_stall_probe_sees_the_machine_stop_it() -> None:
    # SIGSTOP is what a hypervisor taking the CPU away looks like from inside: the probe
    # reports one wake-up about that late, and nothing while it runs undisturbed
    probe = subprocess.Popen([sys.executable, "-m", "app.benchmarks.stall_probe", "20"],
                             stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)  # interpreter start-up, then quiet ticking
        stopped_at = time.monotonic()
        probe.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        probe.send_signal(signal.SIGCONT)
        time.sleep(0.3)
    finally:
        probe.terminate()
        output = probe.communicate(timeout=10)[0]
    stalls = [(at, ms) for at, ms in parse_stalls(output) if at > stopped_at]
    assert len(stalls) == 1, stalls
    assert 140 <= stalls[0][1] <= 400
