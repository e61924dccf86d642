"""What the browser tests share: Debian's chromium and its launch flags (the station
benchmark's), the screenshots' folder, the waits, a scene-is-drawn check, and a chromium
for a whole test module."""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from benchmarks.station_loop import CHROMIUM as CHROMIUM_PATH
from benchmarks.station_loop import CHROMIUM_ARGS  # one launch setup for the test and the benchmark

CHROMIUM = Path(CHROMIUM_PATH)
SHOTS = Path(os.environ.get("TFLEX_SCREENSHOT_DIR", Path(__file__).parents[2] / "out/browser"))

# Waits, not timings: each ends as soon as the page gets there. They are generous because a
# loaded 2-core CI machine software-renders the WebGL scene beside the simulated station.
STEP_MS = 20_000  # an operator action reaching the page
LIVE_MS = 60_000  # the telemetry connecting, the scene frame reloading
SCENE_MS = 120_000  # viser's client loading and drawing its first frame

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "LIVE_MS", "SCENE_MS", "SHOTS", "STEP_MS"]


def canvas_is_drawn(png: bytes) -> bool:
    """A rendered scene has many colours; a blank canvas has one or two."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").resize((160, 90))
    colours = img.getcolors(maxcolors=160 * 90)
    return colours is not None and len(colours) > 50


@contextmanager
def chromium() -> Iterator[Any]:
    """Debian's chromium through Playwright, closed at the end; the screenshots' folder made."""
    from playwright.sync_api import sync_playwright

    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()
