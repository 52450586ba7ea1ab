"""Point 4 of issue 17, recordings and replay: record from the page, find the file in the
list, download it, replay it with ``serve --replay`` and pause, seek and change the speed
from the page, delete the recording."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from dash_support import ServeProcess, open_page, served, show_tab


@pytest.mark.browser
def test_record_list_download_replay_and_delete(tmp_path: Path, firmware: Any,
                                                browser: Any, artifacts_dir: Path) -> None:
    state = tmp_path / "live"
    state.mkdir()
    with served(state, firmware) as (url, _rig):
        page = open_page(browser, url, path="/#recordings")
        page.on("dialog", lambda dialog: dialog.accept())  # "Delete ...? This cannot be undone."
        page.wait_for_selector("#rec-list .hint")  # "No recordings yet."
        page.fill("#rec-name", "walk")
        page.click("#rec-start")
        row = page.locator('#rec-jobs .job[data-kind="recording"]')
        row.wait_for(timeout=10000)
        page.wait_for_function("document.querySelector('#rec-list .rec-row[data-name="
                               "\"walk.jsonl\"]')?.dataset.recording === 'true'",
                               timeout=10000)
        assert page.locator("#rec-start").is_disabled()
        page.wait_for_timeout(3000)  # three seconds of frames
        page.click("#rec-stop")
        page.wait_for_function("document.querySelector('#rec-list .rec-row[data-name="
                               "\"walk.jsonl\"]')?.dataset.recording === 'false'",
                               timeout=10000)
        assert row.get_attribute("data-state") == "done"
        assert "frames in walk.jsonl" in row.inner_text()
        page.screenshot(path=str(artifacts_dir / "recordings.png"), full_page=True)
        with page.expect_download() as download:
            page.click('#rec-list .rec-row[data-name="walk.jsonl"] a')
        saved = tmp_path / "walk.jsonl"
        download.value.save_as(saved)
        lines = saved.read_text().splitlines()
        header = json.loads(lines[0])
        assert header["type"] == "header" and header["format"] == "tof-tracker-recording"
        frames = [json.loads(line) for line in lines[1:]]
        assert len([f for f in frames if f["type"] == "frame"]) >= 2 * 15  # 2 sensors, >1 s

        page.click('#rec-list .rec-row[data-name="walk.jsonl"] .rec-delete')
        page.wait_for_function("!document.querySelector('#rec-list .rec-row')", timeout=10000)
        assert httpx.get(f"{url}/api/recordings").json()["recordings"] == []
        assert page.errors == []

    replay = tmp_path / "replay"
    replay.mkdir()
    server = ServeProcess(replay, "--replay", str(saved), "--loop", "--no-3d")
    server.start()
    try:
        page = open_page(browser, server.url)
        panel = page.locator("#replay-panel")
        panel.wait_for(state="visible", timeout=10000)
        assert page.locator("#badge").inner_text() == "REPLAY"
        assert page.locator("#replay-file").inner_text() == "walk.jsonl"
        page.click("#replay-play")  # pause
        page.wait_for_function("document.getElementById('replay-panel').dataset.paused === "
                               "'true'", timeout=10000)
        assert httpx.get(f"{server.url}/api/replay").json()["paused"] is True
        page.locator("#replay-seek").fill("0.5")
        page.wait_for_function("Math.abs(Number(document.getElementById('replay-panel')"
                               ".dataset.position) - 0.5) < 0.2", timeout=10000)
        page.select_option("#replay-speed", "2")
        page.wait_for_function("document.getElementById('replay-panel').dataset.speed === "
                               "'2'", timeout=10000)
        state_now = httpx.get(f"{server.url}/api/replay").json()
        assert state_now["speed"] == 2.0 and abs(state_now["position_s"] - 0.5) < 0.2
        page.click("#replay-play")  # play on, twice as fast
        started = time.monotonic()
        page.wait_for_function("document.getElementById('replay-panel').dataset.paused === "
                               "'false'", timeout=10000)
        time.sleep(0.5)
        played = httpx.get(f"{server.url}/api/replay").json()
        elapsed = time.monotonic() - started
        # about two recording seconds per second from 0.5 s on (the file lasts about 3 s)
        assert played["duration_s"] > 2.5
        assert 0.5 + 0.5 * elapsed < played["position_s"] <= 0.5 + 2.0 * elapsed + 0.2, \
            (played, elapsed)
        page.locator("#replay-panel").screenshot(path=str(artifacts_dir / "replay.png"))
        show_tab(page, "calibrate")  # not during a replay: said so
        page.wait_for_selector("text=not available during a replay", timeout=10000)
        assert page.errors == []
    finally:
        server.stop()
