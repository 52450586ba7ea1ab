"""The zone editor and the history view in Debian's Chromium against ``tof-tracker serve
--sim`` (the simulated person walks in and out through the open side)."""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_service_browser import CHROMIUM_ARGS, served  # noqa: F401 - `served` is a fixture

# Most of the frame's inside (x -30..970, y -25..975): the walking person stops at random
# spots inside it, 150 mm or more from the boards
BIG_ZONE_MM = [(40, 120), (900, 120), (900, 880), (40, 880)]


def click_world(page: Any, x_mm: float, y_mm: float) -> None:
    box = page.locator("#zone-plan").bounding_box()
    cx, cy = page.evaluate(f"window.tofTracker.zonePlan.toCss({x_mm}, {y_mm})")
    page.mouse.click(box["x"] + cx, box["y"] + cy)


def open_dashboard(browser: Any, url: str) -> Any:
    page = browser.new_page(viewport={"width": 1280, "height": 1000}, accept_downloads=True)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url + "/#zones")
    page.wait_for_function("document.body.dataset.link === 'live'",
                           timeout=15000)
    page.errors = errors
    return page


@pytest.mark.browser
def test_draw_a_zone_watch_it_turn_occupied_reload_and_see_history(
        served: str, artifacts_dir: Path, tmp_path: Path) -> None:  # noqa: F811
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        try:
            page = open_dashboard(browser, served)
            # draw: four corners, then click the first one again to close the outline
            page.click("#zone-draw")
            for x, y in BIG_ZONE_MM:
                click_world(page, x, y)
            click_world(page, *BIG_ZONE_MM[0])
            row = page.locator(".zone-row").first
            row.locator("input[aria-label='zone name']").fill("Walkway")
            row.locator("input[aria-label='zone name']").dispatch_event("change")
            page.click("#zone-save")
            page.wait_for_function("document.querySelector('.zone-status').textContent"
                                   ".startsWith('saved 1 zone')", timeout=10000)
            zones = httpx.get(f"{served}/api/zones").json()["zones"]
            assert [z["name"] for z in zones] == ["Walkway"]
            assert zones[0]["points_mm"] == [[float(x), float(y)] for x, y in BIG_ZONE_MM]
            # the simulated person walks in: the zone turns occupied on the page
            page.wait_for_function(
                "document.querySelector('.zone-row').dataset.state === 'occupied'",
                timeout=60000)
            assert httpx.get(f"{served}/api/zones").json()["zones"][0]["occupied"]
            # hovering the zone says why it is in its state
            click_box = page.locator("#zone-plan").bounding_box()
            cx, cy = page.evaluate("window.tofTracker.zonePlan.toCss(470, 500)")
            page.mouse.move(click_box["x"] + cx, click_box["y"] + cy)
            tip = page.locator(".zone-tip")
            tip.wait_for(state="visible", timeout=5000)
            assert "Walkway" in tip.inner_text() and "track" in tip.inner_text()
            page.locator("#zone-plan").screenshot(path=str(artifacts_dir / "zones-plan.png"))
            page.screenshot(path=str(artifacts_dir / "zones-editor.png"),
                            clip=_union(page, ".zones-page .plan", ".zones"))
            # reload: the zone is still there (saved on the server)
            page.reload()
            page.wait_for_function("document.querySelectorAll('.zone-row').length === 1",
                                   timeout=15000)
            name = page.locator(".zone-row input[aria-label='zone name']").input_value()
            assert name == "Walkway"
            # history: events and the heatmap of where the person has been
            page.click("#tabs [data-tab='history']")
            page.click("#history-panel button[data-range='hour']")
            page.wait_for_function(
                "document.querySelectorAll('#history-events li[data-event=\"occupied\"]')"
                ".length > 0 && Number(document.getElementById('history-heatmap').dataset"
                ".cells || 0) > 0", timeout=30000)
            first = page.locator("#history-events li[data-event='occupied']").first
            assert "Walkway" in first.inner_text() and "entered" in first.inner_text()
            share = float(page.locator(".occ-row").first.get_attribute("data-share") or 0)
            assert 0 < share <= 1
            page.locator(".history").screenshot(path=str(artifacts_dir / "history.png"))
            # CSV export of the events
            with page.expect_download() as download:
                page.click("#csv-events")
            text = Path(download.value.path()).read_text()
            rows = list(csv.DictReader(io.StringIO(text)))
            assert {"entered", "occupied"} <= {r["event"] for r in rows}
            assert all(r["zone"] == zones[0]["id"] for r in rows)
            assert page.errors == []
        finally:
            browser.close()


def _union(page: Any, *selectors: str) -> dict[str, float]:
    boxes = [page.locator(s).bounding_box() for s in selectors]
    x0 = min(b["x"] for b in boxes)
    y0 = min(b["y"] for b in boxes)
    x1 = max(b["x"] + b["width"] for b in boxes)
    y1 = max(b["y"] + b["height"] for b in boxes)
    return {"x": x0, "y": y0, "width": x1 - x0, "height": y1 - y0}


@pytest.mark.browser
def test_edit_delete_export_and_import_zones(served: str, tmp_path: Path) -> None:  # noqa: F811
    from playwright.sync_api import sync_playwright

    start = {"zones": [{"id": "desk", "name": "Desk", "kind": "presence",
                        "points_mm": [[100, 200], [400, 200], [400, 500], [100, 500]]},
                       {"id": "fan", "name": "Fan", "kind": "exclusion",
                        "points_mm": [[600, 600], [800, 600], [800, 800]]}]}
    assert httpx.put(f"{served}/api/zones", json=start).status_code == 200
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        try:
            page = open_dashboard(browser, served)
            page.wait_for_function("document.querySelectorAll('.zone-row').length === 2",
                                   timeout=15000)
            # drag the desk's corner (400, 500) to (450, 550): select it, then drag
            click_world(page, 250, 350)
            box = page.locator("#zone-plan").bounding_box()
            ax, ay = page.evaluate("window.tofTracker.zonePlan.toCss(400, 500)")
            bx, by = page.evaluate("window.tofTracker.zonePlan.toCss(450, 550)")
            page.mouse.move(box["x"] + ax, box["y"] + ay)
            page.mouse.down()
            page.mouse.move(box["x"] + bx, box["y"] + by, steps=5)
            page.mouse.up()
            # make the fan a presence zone, then export everything
            page.locator(".zone-row[data-zone-id='fan'] select").select_option("presence")
            with page.expect_download() as download:
                page.click("#zone-export")
            exported = json.loads(Path(download.value.path()).read_text())
            assert exported["format"] == "tof-tracker-zones"
            desk = next(z for z in exported["zones"] if z["id"] == "desk")
            moved = desk["points_mm"][2]
            assert abs(moved[0] - 450) <= 10 and abs(moved[1] - 550) <= 10
            # delete the desk and save: the server has only the fan, now a presence zone
            page.click(".zone-row[data-zone-id='desk'] .zone-delete")
            page.click("#zone-save")
            page.wait_for_function("document.querySelector('.zone-status').textContent"
                                   ".startsWith('saved 1 zone')", timeout=10000)
            running = httpx.get(f"{served}/api/zones").json()["zones"]
            assert [(z["id"], z["kind"]) for z in running] == [("fan", "presence")]
            # import the backup and save: both zones are back, the edits included
            backup = tmp_path / "zones.json"
            backup.write_text(json.dumps(exported))
            page.set_input_files("#zones-panel input[type=file]", str(backup))
            page.wait_for_function("document.querySelectorAll('.zone-row').length === 2",
                                   timeout=5000)
            page.click("#zone-save")
            page.wait_for_function("document.querySelector('.zone-status').textContent"
                                   ".startsWith('saved 2 zones')", timeout=10000)
            running = {z["id"]: z for z in httpx.get(f"{served}/api/zones").json()["zones"]}
            assert running["desk"]["points_mm"][2] == moved and running["fan"]["kind"] == \
                "presence"
            # a zone the server refuses is not saved, and the page says why
            page.click("#zone-draw")
            for x, y in [(100, -170), (300, -170), (300, -60)]:  # behind the sensors
                click_world(page, x, y)
            page.keyboard.press("Enter")
            page.click("#zone-save")
            page.wait_for_function("document.querySelector('.zone-status').textContent"
                                   ".startsWith('not saved (422)')", timeout=10000)
            assert "outside what the sensors can see" in page.locator(".zone-status").inner_text()
            assert len(httpx.get(f"{served}/api/zones").json()["zones"]) == 2
            assert page.errors == []
            time.sleep(0)  # keep the page until here
        finally:
            browser.close()
