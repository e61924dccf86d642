"""The booth's operator flows in a real browser (Debian's chromium through Playwright), one
browser for the module, pages at the booth's sizes: the kiosk (16:9), the operator
page on a tablet (1180×820) and a phone (390×844).

- tests/test_browser_demo.py: on the lumped 1D simulator with a short attract wait, the
  demo handed over, the next steps in words, Stop → Reset → Drop and the kiosk's apexes.
- On the scripted loop with a tilting plant: the 2D mode and its landing target (the
  station's value, following another device's change); the station going down (every
  control says so, E-STOP points to the hardware e-stop); the station coming back with
  another PIN (the login shows at once, in plain words).

E-STOP stays on screen at 390×844 in every state. Screenshots of each state go to
``out/browser/`` (or ``$TFLEX_SCREENSHOT_DIR``).
"""

from __future__ import annotations

import json
import time
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

from app.plant import PlantSpec, PlatformLimits
from app.station.attract import AttractPlan
from tests.support.browser import CHROMIUM, LIVE_MS, SCENE_MS, SHOTS, STEP_MS, chromium

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed"),
]

PIN = "318604"
KIOSK = {"width": 640, "height": 360}
"""The kiosk that follows the flows runs without its 3D scene (its frame's requests are
refused): a software-rendered scene beside three pages starves a loaded CI machine. One
kiosk with its scene is opened at the end of each test for the screenshot
(:func:`scene_shot`), at 1280×720: the layout is in viewport units, so it is the
1920×1080 booth screen's."""
SCENE_SHOT = {"width": 1280, "height": 720}
NO_SCENE = "<!doctype html><body style='background:#11151c'></body>"
TABLET = {"width": 1180, "height": 820}
PHONE = {"width": 390, "height": 844}
ATTRACT = AttractPlan(idle_ticks=2000, run_ticks=600_000, quiet_ticks=8000, drop_height=0.75)
"""2 s idle and 8 s after the operator's last request, then a long demo (1 kHz ticks: on a
loaded machine the loop's seconds are longer than the clock's)."""


def settings(**overrides: Any) -> Any:
    from app.station.settings import StationSettings

    values: dict[str, Any] = {
        "plant": "lumped",
        "operator_pin": PIN,
        "viser_host": "127.0.0.1",
        "viser_port": 0,
        "realtime": False,
        "loop_process": False,
    }
    return StationSettings.without_env_file(**(values | overrides))


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


def shot(page: Any, name: str) -> None:
    page.screenshot(path=str(SHOTS / f"{name}.png"), timeout=SCENE_MS)


def kiosk_shot(kiosk: Any, name: str) -> None:
    kiosk.screenshot(path=str(SHOTS / f"{name}.png"), timeout=SCENE_MS)


def open_page(
    browser: Any, url: str, viewport: dict[str, int], scene: bool = False, **kw: Any
) -> Any:
    p = browser.new_page(viewport=viewport, **kw)
    p.set_default_timeout(LIVE_MS)  # a loaded machine answers slowly
    if url.endswith("/kiosk") and not scene:
        p.route("**/viser/**", lambda route: route.fulfill(body=NO_SCENE, content_type="text/html"))
    p.goto(url)
    return p


def scene_shot(browser: Any, url: str, name: str) -> None:
    """The kiosk with its scene drawn, as the booth screen shows it now."""
    from playwright.sync_api import expect

    from tests.support.browser import canvas_is_drawn

    kiosk = open_page(browser, f"{url}/kiosk", SCENE_SHOT, scene=True)
    try:
        expect(kiosk.locator("#conn")).to_have_text("live", timeout=LIVE_MS)
        kiosk.frame_locator("#scene").locator("canvas").first.wait_for(timeout=SCENE_MS)
        deadline = time.monotonic() + SCENE_MS / 1000
        while not canvas_is_drawn(kiosk.screenshot(timeout=SCENE_MS)):
            assert time.monotonic() < deadline, "the scene was never drawn"
            time.sleep(1.0)
        kiosk.wait_for_timeout(2000)  # a few frames of the ball in flight
        kiosk_shot(kiosk, name)
    finally:
        kiosk.close()


def log_in(page: Any, pin: str = PIN) -> None:
    from playwright.sync_api import expect

    page.fill("#pin", pin)
    page.click("#login-button")
    expect(page.locator("#controls")).to_be_visible(timeout=STEP_MS)


def estop_on_screen(page: Any) -> None:
    """The whole E-STOP button lies inside the viewport."""
    box = page.locator("#estop").bounding_box()
    size = page.viewport_size
    assert box is not None and box["height"] >= 44
    assert box["y"] >= 0 and box["y"] + box["height"] <= size["height"], box


def status(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(f"{url}/api/status", timeout=10) as r:
        out: dict[str, Any] = json.load(r)
    return out


def tilting_spec() -> PlantSpec:
    """A plant that tilts (z, rx, ry): the operator's limits offer 1D and 2D."""
    return PlantSpec(
        name="scripted-2d",
        tick=0.001,
        sensing="wrench",
        limits=PlatformLimits((0.1, 0.1, 0.1), 0.2, 1.0, 20.0),
        dofs=("z", "rx", "ry"),
        can_drop_ball=True,
    )


def scripted_server(port: int, pin: str) -> Any:
    from app.serve import BackgroundServer, assemble_station
    from tests.conftest import ScriptedLoop

    loop = ScriptedLoop(tilting_spec())
    station = assemble_station(settings(operator_pin=pin, attract=False), loop, loop.spec)
    return BackgroundServer(station, port=port).start()


def put_settings(url: str, token: str, body: dict[str, Any]) -> None:
    req = urllib.request.Request(
        f"{url}/api/settings",
        data=json.dumps(body).encode(),
        method="PUT",
        headers={"Content-Type": "application/json", "Authorization": f"Bearer {token}"},
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        assert r.status == 200


def test_2d_the_station_going_down_and_coming_back_with_another_pin(browser: Any) -> None:
    from playwright.sync_api import expect

    from app.serve import free_port

    port = free_port()
    server = scripted_server(port, PIN)
    try:
        url = server.url
        kiosk = open_page(browser, f"{url}/kiosk", KIOSK)
        op = open_page(browser, f"{url}/operator", TABLET, has_touch=True)
        phone = open_page(browser, f"{url}/operator", PHONE, has_touch=True, is_mobile=True)
        log_in(op)
        log_in(phone)

        # 2D: the landing target shows, at the station's value, and follows other devices
        op.click("[data-mode='2d']")
        expect(op.locator("[data-mode='2d']")).to_have_class("selected", timeout=STEP_MS)
        expect(op.locator("#xrow")).to_be_visible()
        expect(op.locator("#xt-value")).to_have_text("0.00 m")
        assert float(op.input_value("#xt")) == 0.0
        token = phone.evaluate("sessionStorage.getItem('tflex-token')")
        put_settings(url, token, {"x_target": 0.03})
        expect(op.locator("#xt-value")).to_have_text("0.03 m", timeout=STEP_MS)
        assert float(op.input_value("#xt")) == pytest.approx(0.03)
        expect(phone.locator("#xt-value")).to_have_text("0.03 m", timeout=STEP_MS)
        expect(kiosk.locator("#kiosk-mode")).to_contain_text("2D", timeout=LIVE_MS)
        op.click("#arm")
        expect(op.locator("#state")).to_have_text("armed", timeout=STEP_MS)
        op.click("#drop")
        expect(op.locator("#state")).to_have_text("bouncing", timeout=STEP_MS)
        expect(kiosk.locator("#bounces")).not_to_have_text("0", timeout=LIVE_MS)
        kiosk_shot(kiosk, "kiosk-2d-bouncing")
        shot(op, "operator-tablet-2d-bouncing")
        estop_on_screen(phone)
        shot(phone, "operator-phone-2d-bouncing")

        # the station goes down: state, controls and E-STOP say so
        server.stop()
        for page in (op, phone):
            expect(page.locator("#state")).to_have_text("station unreachable", timeout=LIVE_MS)
            expect(page.locator("#down")).to_be_visible()
            expect(page.locator("#estop")).to_contain_text("cannot reach the station")
            expect(page.locator("#estop")).to_contain_text("hardware e-stop")
            assert page.locator("#stop").is_disabled() and page.locator("#arm").is_disabled()
        estop_on_screen(phone)
        expect(kiosk.locator("#kiosk-state")).to_have_text("station unreachable", timeout=LIVE_MS)
        shot(op, "operator-tablet-station-down")
        shot(phone, "operator-phone-station-down")
        kiosk_shot(kiosk, "kiosk-station-down")

        # it comes back with another PIN: the old session is gone, the login shows at once
        server = scripted_server(port, "905172")
        for page in (op, phone):
            expect(page.locator("#login")).to_be_visible(timeout=LIVE_MS)
            expect(page.locator("#login-message")).to_contain_text("Your login has ended")
            assert page.locator("#controls").is_hidden()
        shot(op, "operator-tablet-login-after-restart")
        shot(phone, "operator-phone-login-after-restart")
        log_in(op, "905172")
        expect(op.locator("#state")).to_have_text("idle", timeout=STEP_MS)
    finally:
        server.stop()
