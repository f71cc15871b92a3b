"""Headless Chromium for the browser tests: Debian's chromium with the software-WebGL flags, waits on observed
state with a deadline (never a fixed sleep), and a page opened on an app's server."""

from __future__ import annotations

import os
import time

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"]
PAGE = {"width": 1280, "height": 720}
NEEDS_CHROMIUM = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
]


def wait_until(cond, timeout=60.0, what="condition"):
    """Polls ``cond`` until it holds (deadline ``timeout`` s)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def open_page(p, url: str, server, *, ready=None):
    """Launches headless Chromium (playwright ``p``) on ``url`` and waits until the page is connected to the
    viser ``server`` (and ``ready()`` holds, when given) and shows its canvas; returns ``(browser, page)``."""
    browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    page = browser.new_page(viewport=PAGE)
    page.goto(url)
    wait_until(lambda: len(server.get_clients()) > 0 and (ready is None or ready()), what="the page to connect")
    page.wait_for_selector("canvas")
    return browser, page


def screen_of(app, x: float, y: float) -> tuple[float, float]:
    """Screen point of sensor pixel (x, y) under the camera the tab reported (the app's own projection)."""
    cams = list(app.cameras.values())
    return app.screen_of_pixel(x, y, cams[0] if cams else None)


def click_until(page, app, x, y, cond, what):
    """Clicks the canvas at sensor (x, y) until ``cond`` holds (the first clicks may land before the scene is
    ready in the page)."""
    end = time.monotonic() + 60
    while time.monotonic() < end:
        page.mouse.click(*screen_of(app, x, y))
        t = time.monotonic() + 3
        while time.monotonic() < t:
            if cond():
                return
            time.sleep(0.05)
    raise AssertionError(f"clicking never gave {what}")
