"""In Debian's Chromium: the dashboard captures the background as a job and shows its
progress; ``/docs`` renders with every request off this machine blocked."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from svc_helpers import live_server, sim_app
from test_service_browser import CHROMIUM_ARGS

LOCAL_PREFIX = "http://127.0.0.1:"


@pytest.fixture
def served_slow(tmp_path: Path, firmware: Any) -> Iterator[str]:
    """The service on an empty simulated frame at 5 Hz: a capture takes 5 pairs, 1 s."""
    app = sim_app(tmp_path, firmware, target_xy_mm=None, ranging_hz=5, integration_time_ms=10)
    with live_server(app) as url:
        yield url


@pytest.fixture
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


def offline_page(browser: Any) -> tuple[Any, list[str]]:
    """A page whose requests off 127.0.0.1 are blocked (as on a LAN with no internet) and
    listed, so a test can say none was even tried."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    tried: list[str] = []

    def guard(route: Any) -> None:
        url = route.request.url
        if url.startswith(LOCAL_PREFIX) or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            tried.append(url)
            route.abort()

    page.route("**/*", guard)
    return page, tried


@pytest.mark.browser
def test_the_dashboard_captures_the_background_and_shows_its_progress(
        served_slow: str, browser: Any, tmp_path: Path, artifacts_dir: Path) -> None:
    page, tried = offline_page(browser)
    page.goto(served_slow + "/")
    page.wait_for_function("document.body.dataset.link === 'live'",
                           timeout=15000)
    # record every progress value the job line shows, as the page shows it
    page.evaluate("""() => {
        window.shownProgress = [];
        new MutationObserver(() => {
            const row = document.querySelector('.job[data-kind="background"]');
            if (row) window.shownProgress.push([row.dataset.state, Number(row.dataset.progress)]);
        }).observe(document.getElementById('jobs'),
                   {subtree: true, childList: true, attributes: true});
    }""")
    page.click("#background")
    page.wait_for_selector('.job[data-kind="background"][data-state="done"]', timeout=20000)
    shown = page.evaluate("window.shownProgress")
    progress = [p for _, p in shown]
    assert progress == sorted(progress), shown  # the bar never runs back
    # 5 frame pairs: the line moved through several values between 0 and 1 while it ran
    partial = {p for state, p in shown if state == "running" and 0 < p < 1}
    assert len(partial) >= 3, shown
    text = page.inner_text('.job[data-kind="background"] .job-text')
    assert text == "saved for left, right"
    assert page.locator('.job[data-kind="background"] .job-cancel').is_hidden()
    assert (tmp_path / "background-16.json").is_file()
    # a second click while a capture runs shows that one (409 names it), not a new line
    page.click("#background")
    page.click("#background")
    page.wait_for_function("document.getElementById('message').classList.contains('error')"
                           " && document.getElementById('message').textContent.includes("
                           "'already')", timeout=10000)
    page.wait_for_function("document.querySelectorAll('.job').length === 2", timeout=10000)
    page.screenshot(path=str(artifacts_dir / "dashboard-job-progress.png"))
    assert tried == []


@pytest.mark.browser
def test_the_api_docs_work_with_no_internet(served_slow: str, browser: Any,
                                            artifacts_dir: Path) -> None:
    page, tried = offline_page(browser)
    page.goto(served_slow + "/docs")
    # Swagger UI rendered the document: every operation listed, with its models
    page.wait_for_function("document.querySelectorAll('.opblock').length >= 19",
                           timeout=20000)
    body = page.inner_text("body")
    assert "tof-tracker" in body and "/api/jobs/{job_id}" in body and "ErrorBody" in body
    page.screenshot(path=str(artifacts_dir / "api-docs.png"))
    assert tried == [], f"/docs tried to reach the internet: {tried}"
