"""The pages under their security headers in a real browser (Debian's chromium through
Playwright): the kiosk still draws viser's scene from the other port with no policy
violation, the operator page warns of wrong PINs, and another site cannot frame the
operator page."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from benchmarks.station_loop import CHROMIUM, CHROMIUM_ARGS
from tests.support.browser import LIVE_MS, SCENE_MS, STEP_MS, canvas_is_drawn
from tests.support.served import PIN, served

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed"),
]


def violations(messages: list[str]) -> list[str]:
    return [m for m in messages if "Content Security Policy" in m or "Refused to" in m]


def test_pages_work_under_their_policies_and_cannot_be_framed_elsewhere() -> None:
    from playwright.sync_api import expect, sync_playwright

    with served() as st, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            kiosk = browser.new_page(viewport={"width": 640, "height": 360})
            seen: list[str] = []
            kiosk.on("console", lambda m: seen.append(m.text))
            kiosk.goto(f"{st.url}/kiosk")
            kiosk.frame_locator("#scene").locator("canvas").first.wait_for(timeout=SCENE_MS)
            deadline = time.monotonic() + SCENE_MS / 1000
            while not canvas_is_drawn(kiosk.screenshot()) and time.monotonic() < deadline:
                time.sleep(0.5)
            assert canvas_is_drawn(kiosk.screenshot())
            expect(kiosk.locator("#conn")).to_have_text("live", timeout=STEP_MS)
            kiosk.close()

            op = browser.new_page(viewport={"width": 768, "height": 1024})
            op.on("console", lambda m: seen.append(m.text))
            op.goto(f"{st.url}/operator")
            for _ in range(2):
                op.fill("#pin", "000000")
                op.click("#login-button")
                expect(op.locator("#login-message")).to_have_text("Wrong PIN. Try again.")
            op.fill("#pin", PIN)
            op.click("#login-button")
            expect(op.locator("#controls")).to_be_visible()
            expect(op.locator("#pin-warning")).to_have_text("2 wrong PINs in the last hour")
            op.click("#arm")  # the page's own requests pass the cross-site check
            expect(op.locator("#state")).to_have_text("armed", timeout=STEP_MS)
            assert violations(seen) == [], violations(seen)

            other = browser.new_page()
            framed: list[str] = []
            other.on("console", lambda m: framed.append(m.text))
            other.set_content(f'<iframe id="f" src="{st.url}/operator"></iframe>')
            time.sleep(2.0)
            frame = other.frame_locator("#f")
            assert frame.locator("#login-form").count() == 0  # not rendered in the frame
        finally:
            browser.close()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl")
def test_the_kiosk_over_https_still_draws_the_scene(tmp_path: Path) -> None:
    """Served over TLS, the kiosk on the booth PC (loopback) still reaches viser's own
    plain websocket on the other port: a loopback address is not mixed content."""
    from playwright.sync_api import expect, sync_playwright

    from app.api.tls import make_booth_cert

    made = make_booth_cert(tmp_path, ["booth-pc"])
    with (
        served(tls_cert=str(made.cert), tls_key=str(made.key)) as st,
        sync_playwright() as pw,
    ):
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:  # the booth CA is not in this browser's store: its errors are ignored here
            context = browser.new_context(
                ignore_https_errors=True, viewport={"width": 640, "height": 360}
            )
            kiosk = context.new_page()
            seen: list[str] = []
            kiosk.on("console", lambda m: seen.append(m.text))
            kiosk.goto(f"https://127.0.0.1:{st.port}/kiosk")
            expect(kiosk.locator("#conn")).to_have_text("live", timeout=LIVE_MS)
            kiosk.frame_locator("#scene").locator("canvas").first.wait_for(timeout=SCENE_MS)
            deadline = time.monotonic() + SCENE_MS / 1000
            while not canvas_is_drawn(kiosk.screenshot()) and time.monotonic() < deadline:
                time.sleep(0.5)
            assert canvas_is_drawn(kiosk.screenshot())
            assert violations(seen) == [], violations(seen)
        finally:
            browser.close()
