"""The README's screenshots of the app, from a real browser: ``make serve``'s page as it opens
(``docs/app.png``) and after the Inference panel's default run (``docs/app_inference.png``: the shipped
checkpoint, K = 10 rollouts on the default scene and goal). Prints the run's result line.

    .venv/bin/python docs/app_screenshot.py            # Debian's chromium, as the browser tests use
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.e2e.conftest import CHROMIUM_FLAGS, _chromium  # noqa: E402  (the browser tests' launch settings)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(port: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, str(ROOT / "server.py"), "--port", str(port)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=1)
            return proc
        except OSError:
            time.sleep(0.5)
    proc.kill()
    raise SystemExit("the server did not come up in 180 s")


def main() -> None:
    port = _free_port()
    proc = _serve(port)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=_chromium(), headless=True, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"http://127.0.0.1:{port}")
            page.wait_for_function("() => !document.body.innerText.includes('Connecting')", timeout=120_000)
            page.wait_for_timeout(3000)
            for close in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notices
                close.click()
            page.mouse.move(480, 450)
            for _ in range(4):  # closer to the board
                page.mouse.wheel(0, -150)
                page.wait_for_timeout(200)
            page.wait_for_timeout(1000)
            page.screenshot(path=str(ROOT / "docs" / "app.png"))
            page.get_by_text("Inference", exact=True).first.click()
            page.get_by_role("button", name="Run inference").click()
            result = page.get_by_text("rollouts: shape IoU per rollout").first
            result.wait_for(timeout=900_000)
            result.scroll_into_view_if_needed()  # the panel shows the scores per rollout
            page.wait_for_timeout(3000)  # the last frame drawn
            page.screenshot(path=str(ROOT / "docs" / "app_inference.png"))
            print(result.inner_text())
            browser.close()
    finally:
        proc.terminate()
        proc.wait(30)


if __name__ == "__main__":
    main()
