"""Drive the real page in headless Chromium: it loads, and the scripted episode runs from a click."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def test_page_shows_studio_panels(page):
    for text in ("Simulator", "Goal shape", "Run scripted rolling", "Job"):
        page.get_by_text(text).first.wait_for(timeout=30_000)


def test_scripted_rolling_runs_from_the_button(page, tmp_path):
    page.get_by_role("button", name="Run scripted rolling").click()
    page.get_by_text("rolled").first.wait_for(timeout=240_000)
    assert "binary IoU" in page.inner_text("body")
    page.screenshot(path=str(tmp_path / "after_rolling.png"))
