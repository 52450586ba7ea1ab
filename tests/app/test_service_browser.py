"""The dashboard in Debian's Chromium against a real ``tof-tracker serve --sim``."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
# The paper's frame seen by the dashboard: x from -30 to 970, y from -25 to 975 (1 m boards
# centred on the 940 mm baseline, back board 25 mm behind the sensors). Estimates may
# stray a little past the boards: allow one target radius (50 mm).
FRAME_X_MM = (-30.0 - 50.0, 970.0 + 50.0)
FRAME_Y_MM = (-25.0 - 50.0, 975.0 + 50.0)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def served(tmp_path: Path) -> Iterator[str]:
    """A real service on 127.0.0.1 (sim rig, 3D on), stopped with SIGINT afterwards."""
    port, viser_port = _free_port(), _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--sim", "--port", str(port),
         "--viser-port", str(viser_port), "--data-dir", str(tmp_path)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/api/health", timeout=1).status_code == 200:
                    break
            time.sleep(0.2)
        else:
            raise AssertionError("serve did not become healthy in 30 s")
        yield base
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        assert proc.returncode == 0, out


@pytest.mark.browser
def test_dashboard_shows_the_live_simulated_rig(served: str, artifacts_dir: Path) -> None:
    from playwright.sync_api import sync_playwright

    health = httpx.get(f"{served}/api/health").json()
    assert health["mode"] == "sim" and health["viser_port"] is not None
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(served + "/")
            page.wait_for_function("document.body.dataset.link === 'live'",
                                   timeout=15000)
            # the badge comes with the hello message, which follows the socket's open
            page.wait_for_function(
                "document.getElementById('badge').textContent !== ''", timeout=15000)
            assert page.locator("#badge").inner_text() == "SIMULATED"
            # heatmaps fill: each draws its valid zones (the frame's boards are always seen)
            page.wait_for_function(
                "['heat-0', 'heat-1'].every(id => "
                "Number(document.getElementById(id).dataset.filled || 0) > 0)", timeout=15000)
            # the walking person (who also stands outside the open side at times): sample
            # the marker until it has been in three places inside the frame
            inside: set[tuple[int, int]] = set()
            deadline = time.monotonic() + 60
            while len(inside) < 3 and time.monotonic() < deadline:
                marker = page.evaluate("(() => { const d = document.getElementById("
                                       "'floorplan').dataset; return d.markerX === undefined"
                                       " ? null : [Number(d.markerX), Number(d.markerY)]; })()")
                if (marker is not None and FRAME_X_MM[0] <= marker[0] <= FRAME_X_MM[1]
                        and FRAME_Y_MM[0] <= marker[1] <= FRAME_Y_MM[1]):
                    inside.add((marker[0], marker[1]))
                time.sleep(0.2)
            assert len(inside) >= 3, f"marker did not move inside the frame: {inside}"
            # the text matches /api/position: read the API, the page text, the API again in
            # one JS turn, until the target is tracked at both reads
            sample = None
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                got = page.evaluate("""async () => {
                    const a = await (await fetch('/api/position')).json();
                    const x = document.getElementById('x').textContent;
                    const y = document.getElementById('y').textContent;
                    const b = await (await fetch('/api/position')).json();
                    return {a, b, x, y};
                }""")
                if got["a"]["valid"] and got["b"]["valid"] and got["x"] != "–":
                    sample = got
                    break
                time.sleep(0.2)
            assert sample is not None, "never tracked while comparing page and API"
            a, b = sample["a"], sample["b"]
            shown = (float(sample["x"].split()[0]), float(sample["y"].split()[0]))
            moved = ((b["x_mm"] - a["x_mm"]) ** 2 + (b["y_mm"] - a["y_mm"]) ** 2) ** 0.5
            # the page shows a position from between the two reads: within the motion
            # between them, plus 1 mm of rounding and one frame of walking (1 m/s at 15 Hz
            # is 67 mm), since the page draws on the next animation frame
            near = min(((shown[0] - p["x_mm"]) ** 2 + (shown[1] - p["y_mm"]) ** 2) ** 0.5
                       for p in (a, b))
            assert near <= moved + 1.0 + 67.0, sample
            page.screenshot(path=str(artifacts_dir / "dashboard.png"), full_page=True)
            phone = browser.new_page(viewport={"width": 390, "height": 844})
            phone.goto(served + "/")
            phone.wait_for_function("document.body.dataset.link === 'live'",
                                    timeout=15000)
            width = phone.evaluate("document.documentElement.scrollWidth")
            assert width <= 390, f"page scrolls sideways on a phone: {width} px"
            phone.screenshot(path=str(artifacts_dir / "dashboard-phone.png"), full_page=True)
        finally:
            browser.close()
