"""Point 5 of issue 17: words a user understands, floor-plan axes in mm, the system's light
or dark theme, and the phone layout (390 x 844: no sideways scrolling, everything reachable).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from dash_support import open_page, served, show_tab
from zone_support import movable_scene

from app.service.acquisition import Backoff

RETRYING = Backoff(initial_s=4.0, max_s=8.0, fail_after=1000, open_timeout_s=20.0,
                   read_timeout_s=5.0)
"""Retries 4 s apart, as a user would see them (never given up on during the test)."""
JARGON = re.compile(r"status \d+|targets \d+|sigma \d|\(1\d{3}\)|degraded|\bnan\b|undefined",
                    re.IGNORECASE)
TABS = ["live", "zones", "history", "recordings", "calibrate", "settings"]


@pytest.mark.browser
def test_a_dead_sensor_and_each_zone_are_told_in_words(tmp_path: Path, firmware: Any,
                                                        browser: Any) -> None:
    scene, target = movable_scene()
    with served(tmp_path, firmware, scene, backoff=RETRYING) as (url, rig):
        page = open_page(browser, url)
        target.xy = (470.0, 500.0)
        page.wait_for_function("document.querySelectorAll('#sensors .chip.ok').length === 2",
                               timeout=20000)
        chip = page.locator("#sensors .chip[data-sensor='left']")
        assert chip.inner_text() == "left sensor: delivering"
        assert "frames so far" in (chip.get_attribute("title") or "")
        # hovering a zone of the heatmap says what it saw, in words
        box = page.locator("#heat-0").bounding_box()
        page.mouse.move(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.9)
        tip = page.locator("#tooltip")
        tip.wait_for(state="visible", timeout=5000)
        text = tip.inner_text()
        assert text.startswith("Left sensor, zone ") and "row 4 from the top" in text, text
        assert "mm" in text or "nothing detected" in text, text
        assert not JARGON.search(text), text

        rig.buses["right"].faults.arm("power_loss", "right", count=None)  # unplugged
        right = page.locator("#sensors .chip[data-sensor='right']")
        page.wait_for_function("document.querySelector(\"#sensors .chip[data-sensor='right']\")"
                               ".dataset.state === 'retrying'", timeout=20000)
        page.wait_for_function("/retrying in [1-8] s$/.test(document.querySelector("
                               "\"#sensors .chip[data-sensor='right']\").textContent)",
                               timeout=20000)
        assert re.fullmatch(r"right sensor: not answering, retrying in [1-8] s",
                            right.inner_text()), right.inner_text()
        assert "Last fault:" in (right.get_attribute("title") or "")
        why = page.locator("#status-why")
        why.wait_for(state="visible", timeout=10000)
        assert why.inner_text().startswith("One sensor only (right sensor not answering"), \
            why.inner_text()
        assert why.inner_text().endswith("position less accurate."), why.inner_text()
        page.screenshot(path=str(tmp_path / "one-sensor.png"))
        for selector in ("header", "#page-live", "#banner"):
            shown = page.locator(selector).inner_text()
            assert not JARGON.search(shown), (selector, shown)
        assert page.errors == []


@pytest.mark.browser
def test_axes_in_mm_theme_from_the_system_and_the_phone_layout(
        tmp_path: Path, firmware: Any, browser: Any, artifacts_dir: Path) -> None:
    with served(tmp_path, firmware) as (url, _rig):
        shades = {}
        for scheme in ("light", "dark"):
            page = open_page(browser, url, color_scheme=scheme)
            # the floor plan's axes carry ticks in mm: 0 (the left sensor) to the right
            # sensor at 940 mm and beyond, and up into the frame (1 m boards)
            ticks_x = page.locator("#floorplan").get_attribute("data-ticks-x") or ""
            ticks_y = page.locator("#floorplan").get_attribute("data-ticks-y") or ""
            assert {0, 200, 400, 600, 800, 1000} <= {int(v) for v in ticks_x.split(",")}
            assert {0, 200, 400, 600, 800, 1000} <= {int(v) for v in ticks_y.split(",")}
            # the page and the canvas's floor follow the system's theme
            bg = page.evaluate("getComputedStyle(document.body).backgroundColor")
            floor = page.evaluate("""() => {
                const plan = window.tofTracker.plan;
                const [x, y] = plan.toCss(470, 150);
                const c = document.getElementById('floorplan');
                const px = c.getContext('2d').getImageData(
                    Math.round(x * devicePixelRatio), Math.round(y * devicePixelRatio), 1, 1).data;
                return (px[0] + px[1] + px[2]) / 3;
            }""")
            shades[scheme] = (bg, floor)
            page.close()
        light_bg = [int(v) for v in re.findall(r"\d+", shades["light"][0])[:3]]
        dark_bg = [int(v) for v in re.findall(r"\d+", shades["dark"][0])[:3]]
        assert min(light_bg) > 200 and max(dark_bg) < 60, shades
        assert shades["light"][1] > 180 and shades["dark"][1] < 80, shades

        phone = open_page(browser, url, width=390, height=844)
        for tab in TABS:
            show_tab(phone, tab)
            phone.wait_for_timeout(300)
            width = phone.evaluate("document.documentElement.scrollWidth")
            assert width <= 390, f"{tab}: the page scrolls sideways ({width} px)"
            # every control on the page can be reached: inside the screen's width
            outside = phone.evaluate("""() => [...document.querySelectorAll(
                'button, select, input, a, canvas')].filter((e) => e.offsetParent !== null)
                .map((e) => [e.id || e.textContent.trim().slice(0, 20),
                             e.getBoundingClientRect()])
                .filter(([, r]) => r.left < -1 || r.right > 391)
                .map(([n, r]) => [n, r.left, r.right])""")
            assert outside == [], (tab, outside)
            phone.screenshot(path=str(artifacts_dir / f"phone-{tab}.png"), full_page=True)
        assert phone.errors == []
