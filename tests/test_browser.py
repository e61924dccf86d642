"""The booth in a real browser: Debian's chromium driven by Playwright against the station
on the lumped 1D simulator (the real loop, controller and MuJoCo plant).

The operator logs in on the tablet page, sets the drop and reference heights, arms and
drops; the kiosk shows the viser scene (a non-blank canvas) and its bounce count grows.
Screenshots of both pages as the test leaves them go to ``out/browser/`` (or
``$TFLEX_SCREENSHOT_DIR``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from tests.support.browser import (
    CHROMIUM,
    CHROMIUM_ARGS,
    LIVE_MS,
    SCENE_MS,
    SHOTS,
    STEP_MS,
    canvas_is_drawn,
)

PIN = "640218"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed"),
]


def _station_settings() -> Any:
    """The station under test: the lumped simulator, a known PIN, no attract mode."""
    from app.station.settings import StationSettings

    return StationSettings.without_env_file(
        plant="lumped",
        operator_pin=PIN,
        viser_host="127.0.0.1",
        viser_port=0,
        attract=False,
        realtime=False,  # the test shares the CPU; the benchmark measures SCHED_FIFO
    )


@pytest.fixture(scope="module")
def station_url() -> Iterator[str]:
    from app.serve import BackgroundServer, build_station

    server = BackgroundServer(build_station(_station_settings())).start()
    try:
        yield server.url
    finally:
        server.stop()


def test_operator_drops_and_kiosk_counts_bounces(station_url: str) -> None:
    from playwright.sync_api import expect, sync_playwright

    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            kiosk = browser.new_page(viewport={"width": 1280, "height": 720})
            kiosk.goto(f"{station_url}/kiosk")
            op = browser.new_page(viewport={"width": 768, "height": 1024}, has_touch=True)
            op.goto(f"{station_url}/operator")

            # log in: a wrong PIN is refused on the page, the right one opens the controls
            op.fill("#pin", "000000")
            op.click("#login-button")
            expect(op.locator("#login-message")).to_have_text("Wrong PIN. Try again.")
            op.fill("#pin", PIN)
            op.click("#login-button")
            expect(op.locator("#controls")).to_be_visible()
            expect(op.locator("#state")).to_have_text("idle", timeout=STEP_MS)

            # touch targets of at least 44 px
            for sel in ("#arm", "#drop", "#stop", "#reset", "#estop", "[data-drop]"):
                box = op.locator(sel).first.bounding_box()
                assert box is not None and box["height"] >= 44 and box["width"] >= 44, sel

            # heights: drop 0.5 m (a pin hole), reference 0.6 m
            op.click("[data-drop='0.5']")
            expect(op.locator("[data-drop='0.5']")).to_have_class("selected", timeout=STEP_MS)
            op.locator("#ref").fill("0.6")
            expect(op.locator("#ref-now")).to_have_text("0.60", timeout=STEP_MS)
            assert op.locator("#drop").is_disabled()  # not armed yet

            op.click("#arm")
            expect(op.locator("#state")).to_have_text("armed", timeout=STEP_MS)
            assert op.locator("#arm").is_disabled()
            op.click("#drop")
            expect(op.locator("#state")).to_have_text("bouncing", timeout=STEP_MS)

            # the kiosk: a drawn scene, and a bounce count that grows
            frame = kiosk.frame_locator("#scene")
            canvas = frame.locator("canvas").first
            canvas.wait_for(timeout=SCENE_MS)
            deadline = time.monotonic() + SCENE_MS / 1000
            while not canvas_is_drawn(kiosk.screenshot()) and time.monotonic() < deadline:
                time.sleep(0.5)
            assert canvas_is_drawn(canvas.screenshot())

            bounces = kiosk.locator("#bounces")
            expect(bounces).not_to_have_text("0", timeout=LIVE_MS)
            first = int(bounces.inner_text())
            deadline = time.monotonic() + SCENE_MS / 1000
            while int(bounces.inner_text()) <= first and time.monotonic() < deadline:
                time.sleep(0.2)
            assert int(bounces.inner_text()) > first >= 1
            status_bounces = int(op.locator("#bounces").inner_text())
            assert status_bounces >= first

            kiosk.screenshot(path=str(SHOTS / "kiosk.png"))
            op.screenshot(path=str(SHOTS / "operator.png"), full_page=True)
            print(f"screenshots: {SHOTS / 'kiosk.png'}, {SHOTS / 'operator.png'}")

            # the scene takes no input: the frame ignores pointer events
            assert kiosk.eval_on_selector("#scene", "e => getComputedStyle(e).pointerEvents") == (
                "none"
            )
            # end the run: stop while bouncing, or reset once the controller lost the ball
            if op.locator("#stop").is_enabled():
                op.click("#stop")
                expect(op.locator("#state")).to_have_text("stopped", timeout=STEP_MS)
            op.click("#reset")
            expect(op.locator("#state")).to_have_text("idle", timeout=STEP_MS)
        finally:
            browser.close()


def test_kiosk_comes_back_by_itself_after_a_station_restart() -> None:
    """Stop the station and start a new one on the same port while the kiosk window is
    in the background: the kiosk reloads the scene for the new station by itself."""
    from playwright.sync_api import expect, sync_playwright

    from app.serve import BackgroundServer, build_station, free_port

    port = free_port()

    def start() -> BackgroundServer:
        return BackgroundServer(build_station(_station_settings()), port=port).start()

    server = start()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            kiosk = browser.new_page(viewport={"width": 640, "height": 360})  # fast to render
            kiosk.goto(f"{server.url}/kiosk")
            expect(kiosk.locator("#conn")).to_have_text("live", timeout=LIVE_MS)
            first_src = kiosk.eval_on_selector("#scene", "e => e.src")
            other = browser.new_page()
            other.goto("about:blank")
            other.bring_to_front()  # the kiosk window loses focus

            server.stop()
            expect(kiosk.locator("#conn")).to_have_text("reconnecting…", timeout=LIVE_MS)
            server = start()
            expect(kiosk.locator("#conn")).to_have_text("live", timeout=LIVE_MS)
            kiosk.wait_for_function(
                f"document.getElementById('scene').src !== {first_src!r}", timeout=LIVE_MS
            )
            kiosk.frame_locator("#scene").locator("canvas").first.wait_for(timeout=SCENE_MS)
            kiosk.bring_to_front()  # only to take the picture
            deadline = time.monotonic() + SCENE_MS / 1000
            while not canvas_is_drawn(kiosk.screenshot()) and time.monotonic() < deadline:
                time.sleep(0.5)
            assert canvas_is_drawn(kiosk.screenshot())
        finally:
            browser.close()
            server.stop()
