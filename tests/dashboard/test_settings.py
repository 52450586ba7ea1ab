"""Point 4 of issue 17, settings: every setting ``PUT /api/config`` accepts, checked in the
page as it is typed, saved with the server's answer next to the field; the write token as a
login that lasts as long as the browser tab."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest
from dash_support import open_page, served, show_tab

TOKEN = "correct horse battery staple"


def _error(page: Any, name: str) -> str:
    text: str = page.locator(f"#setting-{name}-error").inner_text()
    return text


@pytest.mark.browser
def test_settings_are_checked_in_the_page_and_by_the_server_behind_a_login(
        tmp_path: Path, firmware: Any, browser: Any, artifacts_dir: Path) -> None:
    with served(tmp_path, firmware, auth_token=TOKEN) as (url, _rig):
        live_keys = httpx.get(f"{url}/openapi.json").json()["paths"]["/api/config"]["put"][
            "requestBody"]["content"]["application/json"]["schema"]["properties"]
        page = open_page(browser, url, path="/#settings")
        page.wait_for_selector("#setting-ranging_hz")
        # one field per setting the API takes, showing the running value
        shown = page.evaluate("[...document.querySelectorAll('.field')].map(f => f.dataset.field)")
        assert sorted(shown) == sorted(live_keys)
        assert page.locator("#setting-ranging_hz").input_value() == "15"
        assert page.locator("#login").is_visible()

        # checked as typed, before anything is sent: the schema's range, the chip's limit
        page.fill("#setting-ranging_hz", "70")
        assert _error(page, "ranging_hz") == "at most 60"
        assert page.locator("#settings-save").is_disabled()
        page.select_option("#setting-resolution", "64")
        page.fill("#setting-ranging_hz", "20")
        assert _error(page, "ranging_hz") == "at 8 × 8 zones the chip ranges at most 15 Hz"
        page.fill("#setting-target_radius_mm", "0")
        assert _error(page, "target_radius_mm") == "more than 0"
        page.click("text=Undo changes")
        assert _error(page, "ranging_hz") == "" and _error(page, "target_radius_mm") == ""

        # not logged in: the server refuses the write and the page says to log in
        page.fill("#setting-target_radius_mm", "60")
        page.click("#settings-save")
        page.wait_for_function("document.getElementById('settings-status').textContent"
                               ".includes('log in')", timeout=10000)
        assert httpx.get(f"{url}/api/config").json()["target_radius_mm"] == 50.0

        # a wrong token is refused and not kept; the right one is, for this tab only
        page.fill("#token-input", "wrong")
        page.click("#login-submit")
        page.wait_for_function("document.getElementById('login-error').textContent"
                               ".includes('refused')", timeout=10000)
        assert page.evaluate("sessionStorage.getItem('tof-tracker-token')") is None
        page.fill("#token-input", TOKEN)
        page.click("#login-submit")
        page.wait_for_selector("#logout", timeout=10000)
        assert page.evaluate("sessionStorage.getItem('tof-tracker-token')") == TOKEN
        assert page.evaluate("localStorage.getItem('tof-tracker-token')") is None
        assert page.locator("#login").inner_text() == "Logged in"

        # a rule only the server knows: its words appear next to the field they are about
        page.fill("#setting-integration_time_ms", "100")
        assert _error(page, "integration_time_ms") == ""
        page.click("#settings-save")
        page.wait_for_function("document.getElementById('setting-integration_time_ms-error')"
                               ".textContent.includes('longer than one frame')", timeout=10000)
        assert page.locator("#setting-integration_time_ms-error").get_attribute(
            "data-source") == "server"
        assert "not saved" in page.locator("#settings-status").inner_text()
        page.screenshot(path=str(artifacts_dir / "settings-server-error.png"), full_page=True)
        assert httpx.get(f"{url}/api/config").json()["integration_time_ms"] == 10

        # a good change is saved and applied
        page.fill("#setting-integration_time_ms", "10")
        page.fill("#setting-target_radius_mm", "60")
        page.click("#settings-save")
        page.wait_for_function("document.getElementById('settings-status').textContent"
                               ".startsWith('saved')", timeout=10000)
        assert httpx.get(f"{url}/api/config").json()["target_radius_mm"] == 60.0

        # the login lasts as long as the tab: a reload keeps it, a new tab asks again
        page.reload()
        page.wait_for_selector("#logout", timeout=10000)
        other = open_page(browser, url, path="/#settings")
        other.wait_for_selector("#token-input", timeout=10000)
        assert other.locator("#login").inner_text() == "Log in"
        page.click("#logout")
        page.wait_for_selector("#token-input", timeout=10000)
        assert page.evaluate("sessionStorage.getItem('tof-tracker-token')") is None
        show_tab(page, "live")
        assert page.errors == [] and other.errors == []
