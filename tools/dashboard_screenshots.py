"""Refresh the README's dashboard screenshots in docs/img/ with Playwright and Chromium.

Run from the repository root (about three minutes; needs Debian's /usr/bin/chromium):

    python tools/dashboard_screenshots.py

It serves the simulated rig in this process, as ``tof-tracker serve --sim`` does (the demo
walk, a few zones, a couple of minutes of history), and photographs the live page (desktop
dark, desktop light with the right sensor unplugged, phone), the zone editor, the history,
the settings page with a refusal from the server, and the calibration wizard's result
(on a second rig whose target this script puts on each spot, as a person would).
"""

from __future__ import annotations

import argparse
import contextlib
import re
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import uvicorn

from app.config import load_settings
from app.service.sources import sim_rig, sim_scene
from app.web.main import create_app
from drivers.firmware import load_firmware
from drivers.sim.motion import Trajectory
from drivers.sim.scene import Scene, SimTarget

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
ZONES = [
    {"id": "sofa", "name": "Sofa", "kind": "presence",
     "points_mm": [[80, 520], [420, 520], [420, 880], [80, 880]]},
    {"id": "desk", "name": "Desk", "kind": "presence",
     "points_mm": [[560, 140], [880, 140], [880, 420], [560, 420]]},
    {"id": "door", "name": "Door", "kind": "entry",
     "points_mm": [[380, 900], [600, 900], [600, 1100], [380, 1100]]},
]


class Placed(Trajectory):
    """The wizard's target: where this script put it (None: taken away)."""

    def __init__(self) -> None:
        self.xy: tuple[float, float] | None = None

    def at(self, t_s: float) -> tuple[str | None, float, float] | None:
        xy = self.xy
        return None if xy is None else (None, xy[0], xy[1])


@contextlib.contextmanager
def serving(data_dir: Path, scene: Any = None, duration_s: float | None = None
            ) -> Iterator[tuple[str, Any]]:
    settings = load_settings({"data_dir": data_dir, "enable_3d": False}, use_env=False,
                             search_default_files=False).settings
    if scene is None:
        scene, duration_s = sim_scene(settings)
    rig = sim_rig(settings, load_firmware(None, None), scene, duration_s)
    app = create_app(settings, "sim", sources=lambda: rig.sources)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_config=None))
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{listener.getsockname()[1]}", rig
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        listener.close()


def page_at(browser: Any, url: str, width: int = 1280, height: int = 900,
            scheme: str = "dark") -> Any:
    page = browser.new_context(viewport={"width": width, "height": height},
                               color_scheme=scheme).new_page()
    page.goto(url)
    page.wait_for_function("document.body.dataset.link === 'live'", timeout=30000)
    return page


def tab(page: Any, name: str) -> None:
    page.click(f"#tabs [data-tab='{name}']")
    page.mouse.move(1, 1)  # no hover highlight in the photo
    page.wait_for_timeout(1500)


def demo_shots(browser: Any, out: Path, walk_s: float) -> None:
    with tempfile.TemporaryDirectory() as tmp, serving(Path(tmp)) as (url, rig):
        httpx.put(f"{url}/api/zones", json={"zones": ZONES}, timeout=10).raise_for_status()
        print(f"walking the simulated person for {walk_s:.0f} s (history and zone events)")
        time.sleep(walk_s)
        page = page_at(browser, url + "/", height=1000)
        page.wait_for_function("document.getElementById('floorplan').dataset.markerX",
                               timeout=60000)
        page.wait_for_timeout(1500)  # the header's figures (fps, latency) are filled in
        page.screenshot(path=str(out / "dashboard.png"))
        tab(page, "zones")
        page.locator(".zone-row").first.click(position={"x": 4, "y": 4})
        page.locator(".zones-page").screenshot(path=str(out / "zones-editor.png"))
        tab(page, "history")
        page.wait_for_function("Number(document.getElementById('history-heatmap').dataset"
                               ".cells || 0) > 0", timeout=30000)
        page.locator(".history").screenshot(path=str(out / "history.png"))
        tab(page, "settings")
        page.fill("#setting-integration_time_ms", "100")
        page.click("#settings-save")
        page.wait_for_function("document.getElementById('setting-integration_time_ms-error')"
                               ".textContent.length > 0", timeout=10000)
        page.locator(".settings").screenshot(path=str(out / "settings.png"))
        phone = page_at(browser, url + "/", width=390, height=844)
        phone.wait_for_timeout(2000)
        phone.screenshot(path=str(out / "dashboard-phone.png"), full_page=True)
        rig.buses["right"].faults.arm("power_loss", "right", count=None)
        light = page_at(browser, url + "/", scheme="light", height=1000)
        light.wait_for_function("/retrying in [0-9]+ s/.test(document.querySelector(\"#sensors "
                                ".chip[data-sensor='right']\")?.textContent || '')",
                                timeout=60000)
        light.wait_for_timeout(1500)
        light.screenshot(path=str(out / "dashboard-light.png"))
        rig.buses["right"].faults.clear()


def wizard_shot(browser: Any, out: Path) -> None:
    target = Placed()
    scene = Scene.paper_rig(targets=[SimTarget(target)], physics="ideal")
    with tempfile.TemporaryDirectory() as tmp, serving(Path(tmp), scene) as (url, _rig):
        page = page_at(browser, url + "/#calibrate", height=1000)
        page.click("#calib-start")
        page.wait_for_selector("#calib-instruction")
        while True:
            step = page.locator("#calib-body").get_attribute("data-step")
            if step == "fit":
                break
            if step == "empty":
                target.xy = None
            else:
                text = page.locator(f"#calib-body li[data-spot='{step}'] .what").inner_text()
                x, y = (float(v) for v in re.findall(r"[xy] (-?[\d.]+) mm", text))
                target.xy = (x, y)
            page.wait_for_timeout(800)
            page.click(f"#calib-body li.current .calib-capture[data-spot='{step}']")
            page.wait_for_function("document.getElementById('calib-body').dataset.step !== "
                                   f"'{step}'", timeout=60000)
            print(f"captured {step}")
        page.click("#calib-fit")
        page.locator("#calib-results .verdict").wait_for(timeout=300000)
        page.wait_for_timeout(500)
        page.screenshot(path=str(out / "calibration-wizard.png"), full_page=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--walk", type=float, default=120.0, metavar="S",
                        help="seconds of the simulated walk before the photos (history)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            demo_shots(browser, args.out, args.walk)
            wizard_shot(browser, args.out)
        finally:
            browser.close()
    print(f"wrote the screenshots to {args.out}")


if __name__ == "__main__":
    main()
