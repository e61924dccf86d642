"""What the flight recorder costs the loop: the station's paced loop on a simulator, in
blocks with and without the live recorder (ring and black box) taking its ticks,
alternating in the same run so that the machine's speed of the moment cancels out.

    python -m benchmarks.recording_cost [--plant lumped] [--blocks 6] [--block-s 5] [--json F]

Prints the loop period's p50, p99 and max and the tick's compute p99 for each kind of
block, pooled, and the recorder's output (messages, bytes a second).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from app.recording.live import LiveRecorder, RecordingPlan
from app.station.loop import build_loop
from app.station.runtime import StationRuntime
from app.station.state import Action, OperatorSettings, Request
from benchmarks._common import write_json


def _block(plant: str, seconds: float, folder: Path | None) -> dict[str, float]:
    loop = build_loop(plant)
    rt = StationRuntime(loop, loop.plant.spec, realtime=False, on_close=loop.plant.close)
    if folder is not None:
        rt.recorder = LiveRecorder(RecordingPlan(folder, plant=plant, segment_s=3600.0))
    rt.start()
    settings = OperatorSettings(drop_height=0.5, reference_height=0.5)
    for action, s in ((Action.SETTINGS, settings), (Action.ARM, None), (Action.DROP, None)):
        rt.submit(Request(action, s)).result(timeout=10.0)
    time.sleep(0.5)  # past the drop
    rt.reset_stats()
    time.sleep(seconds)
    stats = rt.period_stats()
    rec = rt.recorder
    rt.close()
    out = {
        "p50_ms": stats.p50_ms,
        "p99_ms": stats.p99_ms,
        "max_ms": stats.max_ms,
        "compute_p99_ms": stats.compute_p99_ms,
        "ticks": float(stats.count),
        "bounces": float(rt.snapshot().bounces),
    }
    if rec is not None and folder is not None:
        size = sum(p.stat().st_size for p in folder.glob("*.mcap"))
        out |= {"messages_per_s": rec.messages / (seconds + 0.5), "bytes_per_s": size / seconds}
    return out


def size_and_replay(plant: str, folder: Path, seconds: float = 20.0) -> dict[str, float]:
    """A headless run recorded with and without compression: MB per hour of 1 kHz samples;
    then the replay of it stepped as fast as it goes: how many times real time."""
    from app.headless.run import run_scenario
    from app.headless.scenarios import load_scenario
    from app.plants import canonical, make_plant
    from app.recording.recorder import Recorder
    from app.station.loop import LoopTick
    from app.station.replay import ReplayLoop

    name = "thesis-1d" if plant == "lumped" else "hexapod-1d"
    scenario = load_scenario(name, {"duration": seconds})
    packed, plain = folder / "lz4.mcap", folder / "none.mcap"
    with Recorder(packed) as a, Recorder(plain, compressed=False) as b:

        def both(tick: LoopTick) -> None:
            a.tick(tick)
            b.tick(tick)

        run_scenario(scenario, on_tick=both)
    per_h = 3600.0 / seconds / 1e6
    spec_plant = make_plant(canonical(scenario.plant))
    spec = spec_plant.spec
    spec_plant.close()
    loop = ReplayLoop(packed, spec)
    t0 = time.perf_counter()
    ticks = 0
    while not loop.ended:
        loop.step()
        ticks += 1
    wall = time.perf_counter() - t0
    return {
        "mb_per_hour_lz4": packed.stat().st_size * per_h,
        "mb_per_hour_uncompressed": plain.stat().st_size * per_h,
        "replay_times_real_time": ticks * spec.tick / wall,
        "replay_us_per_tick": wall / ticks * 1e6,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="lumped")
    ap.add_argument("--blocks", type=int, default=6, help="blocks in all, half with recording")
    ap.add_argument("--block-s", type=float, default=5.0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    runs: dict[str, list[dict[str, float]]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.blocks):
            kind = "with" if i % 2 else "without"
            folder = Path(tmp) / f"block{i}" if kind == "with" else None
            runs[kind].append(_block(args.plant, args.block_s, folder))
            print(f"block {i + 1}/{args.blocks} {kind:7s} {runs[kind][-1]}", flush=True)
    figures: dict[str, object] = {"plant": args.plant, "block_s": args.block_s}
    print(f"{'':8s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'compute p99':>12s}")
    for kind, blocks in runs.items():
        pooled = {k: float(np.median([b[k] for b in blocks])) for k in blocks[0]}
        pooled["max_ms"] = max(b["max_ms"] for b in blocks)
        figures[kind] = pooled
        print(
            f"{kind:8s} {pooled['p50_ms']:8.3f} {pooled['p99_ms']:8.3f} {pooled['max_ms']:8.2f}"
            f" {pooled['compute_p99_ms']:12.3f}"
        )
    with tempfile.TemporaryDirectory() as tmp:
        figures["size_and_replay"] = size_and_replay(args.plant, Path(tmp))
    print(figures["size_and_replay"])
    w, wo = figures["with"], figures["without"]
    assert isinstance(w, dict) and isinstance(wo, dict)
    print(f"recording: p99 {w['p99_ms'] - wo['p99_ms']:+.3f} ms against the floor without it;")
    print(f"  {w['messages_per_s']:.0f} messages/s, {w['bytes_per_s'] / 1e6:.2f} MB/s on disk")
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
