"""A sweep on a Dask cluster against the local pool (benchmark, not a test): wall time.

``python -m benchmarks.sweep_cluster [--cases 200] [--rounds 2] [--json FILE]`` starts a
Dask cluster on loopback as a lab would (``dask scheduler``, then ``dask worker --nworkers
2 --nthreads 1``: two one-thread worker processes behind their nannies), warms its workers
with a few cases (a lab's cluster outlives one sweep: its workers have imported the
simulator already), then runs the first ``--cases`` cases of ``thesis-1d`` in turn on the
local pool of two processes (the floor, in the same run) and on the cluster, ``--rounds``
times each, alternating so the shared machine's drift falls on both. It prints each wall
time, their ratio (cluster over local, each round and their median; the target is at most
1.2) and whether the two gave the same figures, case for case. No bare-rollout yardstick:
both sides run the same cases on the same two cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.headless.scenarios import Sweep, load_sweep
from app.headless.sweep import run_sweep
from benchmarks._common import write_json

TIMING = frozenset(
    {"wall_seconds", "cpu_seconds", "steps_per_second", "realtime_factor", "workers"}
)


class FirstCases(Sweep):
    """The first ``first`` cases of a grid, in grid order."""

    first: int

    def cases(self) -> list[dict[str, Any]]:
        return super().cases()[: self.first]


def _start_cluster(workdir: Path) -> tuple[str, list[subprocess.Popen[bytes]]]:
    """A scheduler and two one-thread workers on 127.0.0.1; its address and processes."""
    from distributed import Client

    dask = str(Path(sys.executable).with_name("dask"))
    sched_file = workdir / "scheduler.json"
    log = (workdir / "cluster.log").open("wb")
    procs = [
        subprocess.Popen(
            [
                dask,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=log,
            stderr=log,
        )
    ]
    deadline = time.monotonic() + 60
    while not sched_file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    procs.append(
        subprocess.Popen(
            [
                dask,
                "worker",
                "--scheduler-file",
                str(sched_file),
                "--nworkers",
                "2",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            ],
            stdout=log,
            stderr=log,
        )
    )
    with Client(scheduler_file=str(sched_file), timeout=60) as client:
        client.wait_for_workers(2, timeout=120)
        address = str(client.scheduler.address)
    return address, procs


def _lists(errors: dict[str, Any]) -> dict[str, list[float]]:
    return {k: np.asarray(v).tolist() for k, v in errors.items()}


def _figures(result: dict[str, Any]) -> Any:
    """The result's figures, case by case, without the machine's speed."""
    cases = [
        (c, {k: v for k, v in r["summary"].items() if k not in TIMING}, _lists(r["errors"]))
        for c, r in result["_cases"]
    ]
    return repr(cases) + repr(result["failed"])


def bench(n_cases: int, rounds: int) -> dict[str, Any]:
    import app.plants  # noqa: F401  the local pool's processes fork with the simulator loaded

    base = load_sweep("thesis-1d")
    sweep = FirstCases(name="thesis-1d", base=base.base, grid=base.grid, first=n_cases)
    warm = FirstCases(name="warm-up", base=base.base, grid=base.grid, first=12)
    with tempfile.TemporaryDirectory() as tmp:
        address, procs = _start_cluster(Path(tmp))
        try:
            run_sweep(warm, show_progress=False, scheduler=address, yardstick=False)
            local, cluster = [], []
            same = True
            crashed: list[int] = []  # cases that crashed or were lost, local and dask
            errors: list[str] = []
            for _ in range(rounds):
                a = run_sweep(sweep, workers=2, show_progress=False, yardstick=False)
                b = run_sweep(sweep, show_progress=False, scheduler=address, yardstick=False)
                local.append(a["wall_seconds"])
                cluster.append(b["wall_seconds"])
                same = same and _figures(a) == _figures(b)
                crashed += [sum(1 for c in r["failed"] if "error" in c) for r in (a, b)]
                errors += [c["error"] for r in (a, b) for c in r["failed"] if "error" in c][:3]
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in procs:
                p.wait(30)
    ratios = [c / lo for c, lo in zip(cluster, local, strict=True)]
    return {
        "cases": n_cases,
        "rounds": rounds,
        "cores": os.cpu_count(),
        "local_wall_seconds": local,
        "dask_wall_seconds": cluster,
        "dask_over_local": ratios,
        "dask_over_local_median": float(np.median(ratios)),
        "target_max_ratio": 1.2,
        "identical_figures": same,
        "crashed_or_lost_cases": crashed,
        "first_errors": errors[:3],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    out = bench(args.cases, args.rounds)
    walls = zip(out["local_wall_seconds"], out["dask_wall_seconds"], strict=True)
    for k, (lo, da) in enumerate(walls):
        print(f"round {k}: local pool {lo:.2f} s (floor)  dask {da:.2f} s  ratio {da / lo:.3f}")
    print(
        f"{out['cases']} thesis-1d cases, 2 workers: dask / local median "
        f"{out['dask_over_local_median']:.3f} (target <= 1.2); "
        f"identical figures: {out['identical_figures']}; cases crashed or lost (local, dask "
        f"each round): {out['crashed_or_lost_cases']} {out['first_errors']}"
    )
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
