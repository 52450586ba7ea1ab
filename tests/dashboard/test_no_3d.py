"""Point 3 of issue 17: ``serve --no-3d`` leaves no black box where the 3D view would be."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from dash_support import ServeProcess, open_page


@pytest.mark.browser
def test_no_3d_leaves_a_sentence_not_a_black_box(tmp_path: Path, browser: Any,
                                                 artifacts_dir: Path) -> None:
    server = ServeProcess(tmp_path, "--sim", "--no-3d")
    server.start()
    try:
        page = open_page(browser, server.url)
        page.wait_for_function("document.getElementById('view3d-panel').dataset.available "
                               "=== 'no'", timeout=10000)
        frame = page.locator("#iframe3d")
        # the stylesheet's iframe rule does not beat [hidden]: no box at all
        assert page.evaluate("getComputedStyle(document.getElementById('iframe3d')).display") \
            == "none"
        assert frame.bounding_box() is None
        assert page.locator("#toggle3d").is_hidden() and page.locator("#full3d").is_hidden()
        note = page.locator("#no3d")
        assert note.is_visible() and "3D view is off" in note.inner_text()
        panel = page.locator("#view3d-panel").bounding_box()
        assert panel is not None and panel["height"] < 150  # a heading and two lines
        page.locator("#view3d-panel").screenshot(path=str(artifacts_dir / "no-3d.png"))
        assert page.errors == []
    finally:
        server.stop()
