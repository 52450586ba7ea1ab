"""Point 1 of issue 17: the 3D view never slows the dashboard.

In Chromium with software WebGL (SwiftShader, as on a machine without a usable GPU): the 3D
view is not loaded until asked for; with it open the page keeps drawing the newest frame
(frames drawn per second and the age of the drawn frame, both measured in the page); and
once it is out of sight it is unloaded, its viewer leaves and the server stops drawing.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from dash_support import free_port, open_page, served, show_tab

SAMPLE_S = 8.0


def _viewers(url: str) -> int | None:
    value: int | None = httpx.get(f"{url}/api/health", timeout=5).json()["viser_viewers"]
    return value


def _wait(predicate: Any, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    return bool(predicate())


def _sample(page: Any, seconds: float) -> list[dict[str, Any]]:
    """The page's own figures every half second: drawn frames per second (over the last 2 s)
    and the age of the frame drawn last (sensor read on the server to drawn here)."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        page.wait_for_timeout(500)
        out.append(page.evaluate("window.tofTracker.live.stats()"))
    return out


@pytest.mark.browser
def test_the_page_keeps_up_with_the_3d_view_open_and_stops_it_out_of_sight(
        tmp_path: Path, firmware: Any, browser: Any, artifacts_dir: Path) -> None:
    with served(tmp_path, firmware, enable_3d=True, viser_port=free_port()) as (url, _rig):
        page = open_page(browser, url)
        requests: list[str] = []
        page.on("request", lambda r: requests.append(r.url))
        port = page.evaluate("window.tofTracker.view3d.url").split(":")[2].split("/")[0]
        # not embedded by default: no frame loaded, nobody connected to viser
        frame = page.locator("#iframe3d")
        assert frame.get_attribute("data-state") == "closed" and frame.is_hidden()
        page.wait_for_timeout(1000)
        assert _viewers(url) == 0
        assert not [u for u in requests if f":{port}" in u]
        before = _sample(page, 3.0)

        page.click("#toggle3d")
        page.wait_for_function("document.getElementById('iframe3d').dataset.state === "
                               "'loaded'", timeout=5000)
        assert _wait(lambda: _viewers(url) == 1), "the 3D view never connected"
        page.frame_locator("#iframe3d").locator("canvas").first.wait_for(timeout=60000)
        # Loading the 3D client (a few MB of script unpacked, shaders compiled) holds the
        # machine for a few seconds, once; measure when it draws the live scene.
        settled = 0
        deadline = time.monotonic() + 90.0
        while settled < 3 and time.monotonic() < deadline:
            page.wait_for_timeout(500)
            rate = page.evaluate("window.tofTracker.live.stats().drawnPerS")
            settled = settled + 1 if rate >= 2 else 0
        during = _sample(page, SAMPLE_S)
        page.screenshot(path=str(artifacts_dir / "dashboard-3d-open.png"))
        rates = [s["drawnPerS"] for s in during]
        ages = [s["ageMs"] for s in during if s["ageMs"] is not None]
        print("without 3D", before, "\nwith 3D", during)
        # Keeping up: the frame on screen is the newest one, however slowly the page draws.
        # Messages that queued behind the 3D view (the issue: 2-23 s behind) would age
        # the drawn frame by seconds and keep growing; here each frame is drawn within a
        # few display frames of its arrival, and the page never stops drawing.
        assert min(rates) >= 2.0, rates
        assert statistics.median(ages) < 500.0, ages
        assert max(ages) < 1500.0, ages
        half = len(ages) // 2
        assert statistics.median(ages[half:]) < statistics.median(ages[:half]) + 300.0, ages

        # another page of the dashboard: the 3D view is unloaded, its viewer leaves
        show_tab(page, "zones")
        assert page.locator("#iframe3d").get_attribute("data-state") == "unloaded"
        assert frame.get_attribute("src") == "about:blank"
        assert _wait(lambda: _viewers(url) == 0), "the hidden 3D view stayed connected"
        show_tab(page, "live")
        page.locator("#iframe3d").scroll_into_view_if_needed()
        assert _wait(lambda: _viewers(url) == 1), "the 3D view did not come back"
        # scrolled out of sight for more than a moment: unloaded too
        page.set_viewport_size({"width": 1280, "height": 500})
        page.evaluate("window.scrollTo(0, 0)")
        assert _wait(lambda: frame.get_attribute("data-state") == "unloaded", 10.0)
        assert _wait(lambda: _viewers(url) == 0)
        assert page.errors == []
