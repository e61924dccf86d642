"""The day log and the flight recorder on the booth's pages, in a real browser (Debian's
chromium through Playwright), against one station on the scripted loop with a data folder
(its day log) and a recording folder holding a black-box file of a short headless run.

- The operator page shows today's summary, refreshed when a run ends (here a lost ball),
  and links the runs' CSV.
- It lists the black-box file in plain words; one touch on "Watch" opens it in a replay
  station in a new tab, whose operator page says REPLAY, hides the station's controls,
  and pauses, steps and resumes the replay.
- The kiosk shows "today: N bounces, longest streak M" while the station is idle; the
  replay station's kiosk (no day log) shows no such line.

Screenshots go to ``out/browser/`` (or ``$TFLEX_SCREENSHOT_DIR``).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.browser import CHROMIUM, LIVE_MS, SHOTS, STEP_MS, chromium

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed"),
]

PIN = "529361"
BOX = "blackbox-20261225-101500-lost.mcap"
TABLET = {"width": 1180, "height": 820}
KIOSK = {"width": 640, "height": 360}
REPLAY_START_MS = 240_000
"""The replay station (its own process) starting, on a loaded 2-core machine."""
LOST_AFTER = 3
"""The scripted ball is lost on its third bounce: the run ends "lost" with 3 bounces."""


def _black_box(folder: Path) -> None:
    """A black-box file of a 2 s headless run on the lumped 1D plant."""
    from app.headless.run import run_scenario
    from app.headless.scenarios import load_scenario
    from app.recording.recorder import Recorder

    folder.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario("thesis-1d", {"duration": 2.0})
    meta = {"kind": "blackbox", "reason": "lost", "plant": scenario.plant}
    with Recorder(folder / BOX, metadata=meta) as rec:
        run_scenario(scenario, on_tick=rec.tick)


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from app.api import routes_recordings
    from app.serve import BackgroundServer, assemble_station
    from app.station.settings import StationSettings
    from tests.conftest import ScriptedLoop, lumped_like_spec

    tmp = tmp_path_factory.mktemp("booth")
    _black_box(tmp / "rec")
    loop = ScriptedLoop(lumped_like_spec())
    loop.lose_after = LOST_AFTER
    settings = StationSettings.without_env_file(
        plant="lumped",
        operator_pin=PIN,
        attract=False,
        realtime=False,
        viser_host="127.0.0.1",
        viser_port=0,
        data_dir=tmp / "data",
        record_dir=tmp / "rec",
    )
    server = BackgroundServer(assemble_station(settings, loop, loop.spec)).start()
    start_s = routes_recordings.START_S
    routes_recordings.START_S = REPLAY_START_MS / 1000  # a loaded CI machine starts it slowly
    try:
        yield server
    finally:
        routes_recordings.START_S = start_s
        server.stop()
        # the app's shutdown closes the replay station; on a loaded machine it may not get
        # there before the server's thread is given up, and the replay would outlive the test
        replays = getattr(server.station.app.state, "replay_process", None)
        if replays is not None:
            replays.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


def _no_scene(page: Any) -> None:
    """The kiosk without its 3D scene frame: not under test here, and costly to render."""
    page.route("**/viser/**", lambda route: route.abort())


def test_today_black_boxes_and_a_replay_paused_and_stepped(station: Any, browser: Any) -> None:
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import expect

    ctx = browser.new_context(viewport=TABLET, has_touch=True)
    op = ctx.new_page()
    op.goto(f"{station.url}/operator")
    today = op.locator("#today")
    expect(today).to_be_visible(timeout=LIVE_MS)
    expect(op.locator("#today-runs")).to_have_text("0", timeout=STEP_MS)
    assert op.locator("#today-csv").get_attribute("href") == "/api/runs.csv"

    op.fill("#pin", PIN)
    op.click("#login-button")
    expect(op.locator("#state")).to_have_text(re.compile("idle"), timeout=STEP_MS)

    # a run that loses the ball: Today counts it as soon as it ended
    op.click("#arm")
    expect(op.locator("#drop")).to_be_enabled(timeout=STEP_MS)
    op.click("#drop")
    expect(op.locator("#state")).to_have_text(re.compile("lost"), timeout=LIVE_MS)
    expect(op.locator("#today-runs")).to_have_text("1", timeout=STEP_MS)
    expect(op.locator("#today-bounces")).to_have_text(str(LOST_AFTER))
    expect(op.locator("#today-streak")).to_have_text(str(LOST_AFTER))
    expect(op.locator("#today-ended")).to_have_text("1 ball lost")
    csv = op.request.get(f"{station.url}/api/runs.csv")
    assert csv.ok and csv.text().count("\n") == 2  # the header and the one run

    # the black-box file, in plain words, newest first
    row = op.locator(f"#recordings-list li[data-name='{BOX}']")
    expect(row).to_be_visible(timeout=STEP_MS)
    expect(row).to_contain_text("ball lost")
    expect(row).to_contain_text("10:15:00")
    op.screenshot(path=str(SHOTS / "operator-today-recordings.png"), full_page=True)

    # the kiosk while idle: today's numbers
    op.click("#reset")
    expect(op.locator("#state")).to_have_text(re.compile("idle"), timeout=STEP_MS)
    kiosk = browser.new_page(viewport=KIOSK)
    _no_scene(kiosk)
    kiosk.goto(f"{station.url}/kiosk")
    expect(kiosk.locator("#kiosk-today")).to_have_text(
        f"today: {LOST_AFTER} bounces, longest streak {LOST_AFTER}", timeout=LIVE_MS
    )
    kiosk.screenshot(path=str(SHOTS / "kiosk-today.png"))

    # one touch opens the replay in its own tab, held at its start; the live page stays
    with ctx.expect_page(timeout=LIVE_MS) as opened:
        row.locator("button.watch").tap()
    replay = opened.value
    try:
        replay.wait_for_url(re.compile(r"/operator#live="), timeout=REPLAY_START_MS)
    except PlaywrightError:  # the page closes the tab when the replay does not start
        pytest.fail(f"no replay: {op.locator('#recordings-message').inner_text()}")
    banner = replay.locator("#replay")
    expect(banner).to_be_visible(timeout=LIVE_MS)
    expect(banner.locator(".replay-title")).to_have_text(f"REPLAY of {BOX}, controls off")
    for hidden in ("#controls", "#login", "#estop-bar", "#recordings", "#today"):
        expect(replay.locator(hidden)).to_be_hidden()
    expect(replay.locator("#replay-back a")).to_have_attribute("href", f"{station.url}/operator")
    expect(op.locator("#recordings-message")).to_contain_text("open in its own tab")

    # paused at 0: one step of 1 ms, resume (no stepping), pause again
    pause, step, shown = (
        replay.locator(s) for s in ("#replay-pause", "#replay-step", "#replay-time")
    )
    expect(pause).to_have_text("Resume")
    expect(shown).to_have_text("0.000 s · paused")
    step.tap()
    expect(shown).to_have_text("0.001 s · paused", timeout=STEP_MS)
    replay.screenshot(path=str(SHOTS / "operator-replay.png"), full_page=True)
    pause.tap()
    expect(pause).to_have_text("Pause", timeout=STEP_MS)
    expect(step).to_be_disabled()
    expect(shown).not_to_have_text(re.compile(r"^0\.00[01] s"), timeout=STEP_MS)
    pause.tap()
    expect(pause).to_have_text("Resume", timeout=STEP_MS)
    if "ended" in shown.inner_text():  # the file played to its end (a loaded machine)
        expect(step).to_be_disabled()
    else:
        expect(step).to_be_enabled()
        before = _seconds(shown.inner_text())
        step.tap()
        expect(shown).not_to_have_text(f"{before:.3f} s · paused", timeout=STEP_MS)
        assert _seconds(shown.inner_text()) == pytest.approx(before + 0.001, abs=1e-6)

    # the replay station keeps no day log: its kiosk shows no "today" line
    rkiosk = browser.new_page(viewport=KIOSK)
    _no_scene(rkiosk)
    rkiosk.goto(replay.url.split("/operator")[0] + "/kiosk")
    expect(rkiosk.locator("#kiosk-state")).not_to_have_text("–", timeout=LIVE_MS)
    expect(rkiosk.locator("#kiosk-today")).to_be_hidden()
    ctx.close()


def _seconds(text: str) -> float:
    """The replay time shown, "12.345 s · paused", in seconds."""
    m = re.match(r"([0-9.]+) s", text)
    assert m, text
    return float(m.group(1))
