"""How many dough updates reach the browser while the scripted rolling runs (issue #9, the live view).

A dough update is one websocket frame over 5 kB received by Chromium: only a frame with the
dough's point cloud is that large (2,000 particles on ``quick``: 12 kB of float16 positions and
6 kB of colours; the pin, the graph overlay, progress and text updates are far smaller). The app
draws a frame only for a simulator state it has not drawn (``app.live``) and sends each as one
websocket message, so the count is a count of simulator states the user saw; the job's result line
says how many it drew and how long the episode took, the rate's denominator.

    pytest -s tests/e2e/test_live_rate.py     # prints the rate and the load average
"""

from __future__ import annotations

import os
import re

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

DOUGH_FRAME_BYTES = 5_000
STEPS = 50
TARGET_PER_S = 20.0
LOADED_FLOOR_PER_S = 10.0
"""With the 1-min load average at 1.5 or more on these 2 cores (other work, Chromium's software
WebGL) the app's process gets well under a core and draws less often, so only this lower floor is
asserted there; the rate measured is printed either way."""
RESULT = re.compile(r"rolled (\d+) steps in ([\d.]+) s, shown live in (\d+) frames")


def _result(page) -> re.Match:
    return RESULT.search(page.inner_text("body"))


def _run_episode(page, thumb, steps: int) -> tuple[float, int]:
    """Set the Steps slider, click Run, wait for this run's result line: (wall s, frames drawn)."""
    from playwright.sync_api import expect

    thumb.press("Home")  # the slider's minimum, 10
    for _ in range((steps - 10) // 10):
        thumb.press("ArrowRight")
    expect(thumb).to_have_attribute("aria-valuenow", str(steps))
    before = _result(page)
    before = before.group(0) if before else None
    page.get_by_role("button", name="Run scripted rolling").click()
    page.wait_for_function(
        "([steps, before]) => { const m = document.body.innerText.match(/rolled (\\d+) steps in [\\d.]+ s, shown "
        "live in \\d+ frames/); return m !== null && m[1] == String(steps) && m[0] !== before; }",
        arg=[steps, before], timeout=240_000, polling=50)
    m = _result(page)
    return float(m.group(2)), int(m.group(3))


def test_live_view_streams_at_least_20_dough_updates_per_second(browser, app_url, tmp_path):
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    frames: list[int] = []  # bytes of every websocket frame the page received, in order
    page.on("websocket", lambda ws: ws.on("framereceived", lambda payload: frames.append(len(payload))))
    try:
        page.goto(app_url)
        page.wait_for_function("() => !document.body.innerText.includes('Connecting')", timeout=60_000)
        sid = page.locator("label", has_text=re.compile("^Steps$")).first.get_attribute("for")
        thumb = page.locator(f'[id="{sid}"] [role=slider]')
        # a short episode first, so that the result line waited for next is surely the measured run's
        # (and the metric kernels have compiled; the step kernel compiles when the server starts)
        _run_episode(page, thumb, 10)
        page.wait_for_timeout(1000)  # its last frames are in
        n0 = len(frames)
        wall_s, drawn = _run_episode(page, thumb, STEPS)
        page.wait_for_timeout(1000)  # frames drawn before the result line may still be on their way
        dough = [n for n in frames[n0:] if n > DOUGH_FRAME_BYTES]
    finally:
        page.screenshot(path=str(tmp_path / "live_rate.png"))
        context.close()
    load1 = os.getloadavg()[0]
    rate = len(dough) / wall_s
    print(f"\nlive view: {len(dough)} dough frames (> {DOUGH_FRAME_BYTES} B, mean {sum(dough) / max(len(dough), 1):.0f} B) "
          f"received during a {STEPS}-step episode of {wall_s:.2f} s = {rate:.1f} per second "
          f"({drawn} drawn; load average {load1:.2f})")
    assert len(dough) <= drawn, "more dough frames than states drawn: a state was sent twice"
    floor = TARGET_PER_S if load1 < 1.5 else LOADED_FLOOR_PER_S
    assert rate >= floor, f"{rate:.1f} dough updates/s < {floor} (load average {load1:.2f})"
