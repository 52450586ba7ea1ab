"""Point 2 of issue 17: connection and staleness, against ``tof-tracker serve --sim``.

A frozen server (SIGSTOP: the socket stays open, nothing arrives) and a dead one (the socket
closes) each turn the page grey with a banner within a second, and nothing on it says "ok"
or "delivering" meanwhile; a restarted server is found again within a few seconds. The
latency shown is the server's own figure, so a phone whose clock is an hour off still shows
a few milliseconds.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import pytest
from dash_support import ServeProcess, open_page

HOUR_AHEAD = """(() => {  // this browser's clock runs an hour ahead of the server's
  const real = Date.now.bind(Date);
  Date.now = () => real() + 3600 * 1000;
})();"""
CLOSE_CODE = re.compile(r"\(1\d\d\d\)|\b10\d\d\b")


def _banner_after(page: Any, since: float, state: str) -> float:
    """Seconds from ``since`` until the page shows ``state`` (measured by polling the page;
    fails after 5 s)."""
    page.wait_for_function(f"document.body.dataset.link === '{state}' && "
                           "!document.getElementById('banner').hidden", timeout=5000,
                           polling=50)
    return time.monotonic() - since


def _nothing_says_ok(page: Any) -> None:
    chips = page.locator("#sensors .chip")
    assert chips.count() == 2
    for i in range(chips.count()):
        text = chips.nth(i).inner_text()
        assert "delivering" not in text and "ok" not in text.split(), text
        assert "no connection" in text
    assert page.evaluate("getComputedStyle(document.querySelector('.plan')).filter") \
        .startswith("grayscale")
    banner = page.locator("#banner").inner_text()
    assert not CLOSE_CODE.search(banner), banner


def _goes_grey(page: Any, action: Any, state: str, words: str, shot: Path) -> None:
    """After ``action()`` the page shows ``state`` with its banner within a second."""
    action()
    took = _banner_after(page, time.monotonic(), state)
    assert took < 1.0, f"{state} banner after {took:.2f} s"
    assert words in page.locator("#banner").inner_text()
    _nothing_says_ok(page)
    page.screenshot(path=str(shot))


@pytest.mark.browser
def test_a_frozen_or_dead_server_greys_the_page_at_once_and_a_restart_is_found(
        tmp_path: Path, browser: Any, artifacts_dir: Path) -> None:
    server = ServeProcess(tmp_path, "--sim", "--no-3d")
    server.start()
    try:
        page = open_page(browser, server.url, init_script=HOUR_AHEAD)
        page.wait_for_function("document.querySelectorAll('#sensors .chip.ok').length === 2",
                               timeout=20000)
        # the server's latency, not this (hour-fast) clock minus the server's time
        page.wait_for_timeout(1500)
        shown = page.locator("#latency").inner_text()
        match = re.fullmatch(r"server latency (\d+) ms", shown)
        assert match, shown
        assert int(match.group(1)) < 1000, shown  # Date.now() - server_time is 3 600 000

        _goes_grey(page, server.freeze, "stale", "No data from the tracker",
                   artifacts_dir / "dashboard-stale.png")  # frames stop, the socket stays
        server.thaw()
        page.wait_for_function("document.body.dataset.link === 'live'", timeout=10000)
        _goes_grey(page, server.stop, "down", "Connection to the tracker lost",
                   artifacts_dir / "dashboard-disconnected.png")  # the socket closes
        # no frames, no latency: the last figure is not shown as if it were current
        page.wait_for_function(
            "document.getElementById('latency').textContent === 'server latency – ms'",
            timeout=1500)
        # down for a while: the retries back off, but never beyond a few seconds
        page.wait_for_timeout(8000)
        server.start()
        back_at = time.monotonic()
        page.wait_for_function("document.body.dataset.link === 'live'", timeout=10000,
                               polling=50)
        took = time.monotonic() - back_at
        assert took < 4.0, f"reconnected {took:.1f} s after the server was back"
        page.wait_for_function("document.querySelectorAll('#sensors .chip.ok').length === 2",
                               timeout=20000)
        assert page.locator("#banner").is_hidden()
        assert page.errors == []
    finally:
        server.stop()
