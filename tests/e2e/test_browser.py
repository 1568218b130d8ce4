"""Drive the real page in headless Chromium: it loads, and the scripted episode runs from a click."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def test_page_shows_studio_panels(page):
    for text in ("Simulator", "Goal shape", "Run scripted rolling", "Job"):
        page.get_by_text(text).first.wait_for(timeout=30_000)


def test_scripted_rolling_runs_from_the_button(page, tmp_path):
    page.get_by_role("button", name="Run scripted rolling").click()
    try:
        page.get_by_text("rolled").first.wait_for(timeout=240_000)
    finally:
        page.screenshot(path=str(tmp_path / "after_rolling.png"))
        print(tmp_path)
    assert "binary IoU" in page.inner_text("body")


def test_clicking_the_board_places_the_goal(page):
    info = page.get_by_text("disc at").first
    info.wait_for(timeout=30_000)
    before = info.inner_text()
    canvas = page.locator("canvas").first
    box = canvas.bounding_box()
    # The initial camera looks at the board centre from its far side: a click a little off the
    # middle of the view lands on the board a few centimetres from the centre, inside the goal range.
    page.mouse.click(box["x"] + box["width"] * 0.47, box["y"] + box["height"] * 0.55)  # on the dough, left of the pin
    page.wait_for_function(f"() => !document.body.innerText.includes({before!r})", timeout=30_000)
    assert "disc at" in page.get_by_text("disc at").first.inner_text()
