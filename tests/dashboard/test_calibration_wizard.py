"""Point 4 of issue 17, the calibration wizard, with the test as the person at the rig: it
puts the simulated target where the page says, the page captures each spot (a job with
progress), fits, shows the residuals and the error at each spot left out, and applies the
result only when asked. A fit from spots the target was not on is refused and cannot be
applied."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import httpx
import pytest
from dash_support import open_page, served
from zone_support import movable_scene


def _step(page: Any) -> str:
    step: str = page.locator("#calib-body").get_attribute("data-step") or ""
    return step


def _capture_current(page: Any, target: Any, where: tuple[float, float] | None) -> None:
    """Put the target at ``where`` (None: take it away), press the current step's Capture,
    wait for the job to end and the wizard to move on."""
    step = _step(page)
    target.xy = where
    page.wait_for_timeout(600)  # the person steps out of the frame
    page.click(f"#calib-body li.current .calib-capture[data-spot='{step}']")
    page.wait_for_function(f"document.getElementById('calib-body').dataset.step !== '{step}'",
                           timeout=30000)


def _spot_xy(page: Any, label: str) -> tuple[float, float]:
    text = page.locator(f"#calib-body li[data-spot='{label}'] .what").inner_text()
    x, y = (float(v) for v in re.findall(r"[xy] (-?[\d.]+) mm", text))
    return x, y


@pytest.mark.browser
def test_the_wizard_captures_each_spot_fits_and_applies_only_when_accepted(
        tmp_path: Path, firmware: Any, browser: Any, artifacts_dir: Path) -> None:
    scene, target = movable_scene()
    with served(tmp_path, firmware, scene) as (url, _rig):
        page = open_page(browser, url, path="/#calibrate")
        page.click("#calib-start")
        page.wait_for_selector("#calib-instruction")
        assert _step(page) == "empty"
        assert "take the target and anything else out" in page.inner_text("#calib-instruction")
        # the progress of each capture is shown as it runs, never going back
        page.evaluate("""() => {
            window.shown = [];
            new MutationObserver(() => {
                for (const row of document.querySelectorAll('#calib-jobs .job'))
                    window.shown.push([row.dataset.id, Number(row.dataset.progress)]);
            }).observe(document.getElementById('calib-jobs'),
                       {subtree: true, childList: true, attributes: true});
        }""")
        _capture_current(page, target, None)
        labels = page.evaluate("[...document.querySelectorAll('#calib-body li[data-spot]')]"
                               ".map(li => li.dataset.spot).filter(s => s !== 'empty')")
        assert len(labels) == 5
        for label in labels:
            assert _step(page) == label
            x, y = _spot_xy(page, label)
            assert f"stand the target on {label}" in page.inner_text("#calib-instruction")
            if label == labels[0]:
                target.xy = (x, y)
                page.wait_for_function("document.getElementById('calib-live').textContent"
                                       ".includes('mm from')", timeout=20000)
                page.screenshot(path=str(artifacts_dir / "wizard-spot.png"), full_page=True)
            _capture_current(page, target, (x, y))
        assert _step(page) == "fit"
        by_job: dict[str, list[float]] = {}
        for job, progress in page.evaluate("window.shown"):
            by_job.setdefault(job, []).append(progress)
        assert len(by_job) == 6
        for values in by_job.values():  # each capture moved through values, never back
            assert values == sorted(values) and len({v for v in values if 0 < v < 1}) >= 3

        page.click("#calib-fit")
        verdict = page.locator("#calib-results .verdict")
        verdict.wait_for(timeout=120000)
        assert verdict.get_attribute("data-accepted") == "true", verdict.inner_text()
        rows = page.locator("#calib-results tbody tr")
        assert rows.count() == 5
        for i in range(rows.count()):
            left_out = rows.nth(i).locator(".left-out").inner_text()
            assert re.fullmatch(r"\d+ mm", left_out), left_out
            assert int(left_out.split()[0]) < 100  # the simulator's ideal rig: small errors
        assert "Zone residuals" in verdict.inner_text()
        page.screenshot(path=str(artifacts_dir / "wizard-result.png"), full_page=True)
        # nothing is applied until the user says so
        state = httpx.get(f"{url}/api/calibration").json()
        assert state["applied"]["source"] == "none"
        assert not (tmp_path / "calibration.toml").exists()
        page.click("#calib-apply")
        page.wait_for_selector("#calib-applied [data-source='dashboard']", timeout=10000)
        state = httpx.get(f"{url}/api/calibration").json()
        assert state["applied"]["source"] == "dashboard"
        assert state["applied"]["calibration"] == state["session"]["fit"]["calibration"]
        assert (tmp_path / "calibration.toml").is_file()
        # and it can be taken back
        page.click("#calib-undo")
        page.wait_for_selector("#calib-applied [data-source='none']", timeout=10000)
        assert not (tmp_path / "calibration.toml").exists()
        assert page.errors == []


@pytest.mark.browser
def test_a_fit_from_spots_the_target_was_not_on_is_refused(tmp_path: Path, firmware: Any,
                                                           browser: Any,
                                                           artifacts_dir: Path) -> None:
    scene, target = movable_scene()
    with served(tmp_path, firmware, scene) as (url, _rig):
        page = open_page(browser, url, path="/#calibrate")
        page.click("#calib-start")
        page.wait_for_selector("#calib-instruction")
        _capture_current(page, target, None)
        # the person puts the target on the spots in the wrong order (the labels on the
        # floor were swapped): P1's frames show the target on P4, and so on
        labels = page.evaluate("[...document.querySelectorAll('#calib-body li[data-spot]')]"
                               ".map(li => li.dataset.spot).filter(s => s !== 'empty')")
        spots = [_spot_xy(page, label) for label in labels]
        for where in [spots[3], spots[2], spots[4], spots[0], spots[1]]:
            _capture_current(page, target, where)
        page.click("#calib-fit")
        verdict = page.locator("#calib-results .verdict")
        verdict.wait_for(timeout=120000)
        assert verdict.get_attribute("data-accepted") == "false", verdict.inner_text()
        assert "Refused" in verdict.inner_text()
        assert page.locator("#calib-apply").count() == 0  # no way to apply it
        page.screenshot(path=str(artifacts_dir / "wizard-refused.png"), full_page=True)
        fit_id = httpx.get(f"{url}/api/calibration").json()["session"]["fit"]["fit_id"]
        refused = httpx.post(f"{url}/api/calibration/apply", json={"fit_id": fit_id})
        assert refused.status_code == 409 and "refused" in refused.json()["detail"]
        assert not (tmp_path / "calibration.toml").exists()
        assert page.errors == []

