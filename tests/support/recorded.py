"""A headless run recorded as MCAP, with the ticks the recorder was given (the recording
and replay tests compare the file with them)."""

from __future__ import annotations

from pathlib import Path

from app.headless.run import RunResult, run_scenario
from app.headless.scenarios import load_scenario
from app.recording.recorder import Recorder
from app.station.loop import LoopTick


def record_run(path: Path, duration: float = 3.0) -> tuple[RunResult, list[LoopTick]]:
    """``thesis-1d`` for ``duration`` s recorded to ``path``; its result and its ticks."""
    ticks: list[LoopTick] = []
    scenario = load_scenario("thesis-1d", {"duration": duration})
    with Recorder(path, metadata={"scenario": scenario.name, "plant": scenario.plant}) as rec:

        def both(tick: LoopTick) -> None:
            ticks.append(tick)
            rec.tick(tick)

        result = run_scenario(scenario, on_tick=both)
    return result, ticks
