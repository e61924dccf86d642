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
    w, wo = figures["with"], figures["without"]
    assert isinstance(w, dict) and isinstance(wo, dict)
    print(f"recording: p99 {w['p99_ms'] - wo['p99_ms']:+.3f} ms against the floor without it;")
    print(f"  {w['messages_per_s']:.0f} messages/s, {w['bytes_per_s'] / 1e6:.2f} MB/s on disk")
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
