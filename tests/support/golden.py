"""The golden figures: the station's behaviour frozen in one JSON file, bit for bit.

A subset of the thesis sweeps (48 cases of ``thesis-1d``, 12 of ``thesis-2d``: the sweep's
JSON and each case's own summary) and the runs ``hexapod-1d``, ``hexapod-2d`` and
``weights``, each as its full JSON summary without the figures that time the machine
(wall time, steps per second, real-time factor).
``tests/test_golden.py`` compares them with ``tests/golden/figures.json``: a refactor
changes none of them; a deliberate change of behaviour rewrites the file in the same
commit, which then says which figures changed and why.

    python -m tests.support.golden --write     # after a deliberate change of behaviour
    python -m tests.support.golden --check     # the same comparison as the test

Bit for bit holds on one BLAS kernel: OpenBLAS picks its matrix kernels by the CPU (an
AVX-512 Intel machine and an AMD one differ in the last bits of a matmul, and a bouncing
ball amplifies that over a run). The figures are therefore computed with
``OPENBLAS_CORETYPE=Haswell`` (AVX2 and FMA, which every x86-64 CI machine has) and one BLAS
thread, set before numpy loads: ``main`` re-runs itself in a fresh interpreter when they are
not set, and the test runs it that way.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from app.headless.run import run_scenario
from app.headless.scenarios import Sweep, load_scenario, load_sweep
from app.headless.sweep import _run_group, group_by_plant, run_sweep
from app.headless.weights import run_weights

PINNED_BLAS = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"}
"""The BLAS kernel and thread count the golden figures are computed with."""

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "figures.json"

SWEEP_SUBSETS: dict[str, dict[str, list[Any]]] = {
    "thesis-1d": {  # 2 x 2 x 2 x 2 x 3 = 48 of table 3.1's 1728 cases
        "k_c": [2000.0, 5000.0],
        "d_c": [2.0, 4.0],
        "k_s": [1500.0, 3000.0],
        "d_s": [10.0, 30.0],
        "drop_height": [0.25, 0.5, 1.0],
        "reference_height": [0.75],
    },
    "thesis-2d": {  # 3 x 2 x 2 = 12 of the 72 sideways cases
        "k_c": [1500.0, 3000.0, 5000.0],
        "d_c": [1.0],
        "drop_height": [0.75, 1.5],
        "reference_height": [0.75],
        "x_amplitude": [0.03, 0.05],
    },
}
RUNS = ("hexapod-1d", "hexapod-2d")

TIMING_KEYS = frozenset(
    {
        "wall_seconds",
        "cpu_seconds",
        "steps_per_second",
        "bare_steps_per_second",
        "bare_steps_per_second_samples",
        "bare_steps_per_second_one_thread",
        "speed_ratio",
        "realtime_factor",
        "workers",
    }
)
"""Figures of the machine's speed, not of the station's behaviour."""


def _without_timing(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    if isinstance(value, tuple):
        return [_without_timing(v) for v in value]
    return value


def _public(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if not k.startswith("_")}


def figures(progress: bool = False) -> dict[str, Any]:
    """Every golden figure, computed now."""
    out: dict[str, Any] = {}
    for name, grid in SWEEP_SUBSETS.items():
        base = load_sweep(name)
        sweep = Sweep(name=f"{name}-golden", base=base.base, grid=grid)
        res = run_sweep(sweep, workers=1, show_progress=progress)
        out[f"sweep {name}"] = _without_timing(_public(res))
        # and each case's own summary, through the sweep's own path (plants reused)
        cases = [
            {"case": case, "summary": _public(r["summary"]) if isinstance(r, dict) else r}
            for group in group_by_plant(sweep.base, sweep.cases())
            for case, r in _run_group(sweep.base, group)
        ]
        out[f"cases {name}"] = _without_timing(cases)
    for name in RUNS:
        out[f"run {name}"] = _without_timing(_public(run_scenario(load_scenario(name)).summary))
    out["run weights"] = _without_timing(
        _public(run_weights(load_scenario("weights").plant_params))
    )
    # JSON as written: what the file holds (floats round-trip exactly through repr)
    parsed: dict[str, Any] = json.loads(json.dumps(out, allow_nan=True))
    return parsed


def differences(want: Any, got: Any, path: str = "") -> list[str]:
    """Where two JSON values differ, bit for bit (NaN equals NaN), as readable paths."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}.{k}: only in the golden file" for k in want if k not in got]
        out += [f"{path}.{k}: new, not in the golden file" for k in got if k not in want]
        for k in want:
            if k in got:
                out += differences(want[k], got[k], f"{path}.{k}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{path}: {len(want)} items in the golden file, {len(got)} now"]
        return [
            d
            for i, (a, b) in enumerate(zip(want, got, strict=True))
            for d in differences(a, b, f"{path}[{i}]")
        ]
    same_nan = (
        isinstance(want, float) and isinstance(got, float) and math.isnan(want) and math.isnan(got)
    )
    if type(want) is not type(got) or (want != got and not same_nan):
        return [f"{path}: golden {want!r}, now {got!r}"]
    return []


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the golden figures of the station's behaviour")
    ap.add_argument("--write", action="store_true", help="rewrite the golden file")
    ap.add_argument("--check", action="store_true", help="compare with the golden file")
    args = ap.parse_args(argv)
    if any(os.environ.get(k) != v for k, v in PINNED_BLAS.items()):
        # numpy may already have loaded OpenBLAS: start again with the pinned kernel
        args_now = sys.argv[1:] if argv is None else argv
        cmd = [sys.executable, "-m", "tests.support.golden", *args_now]
        os.execve(sys.executable, cmd, {**os.environ, **PINNED_BLAS})
    now = figures(progress=True)
    if args.write:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(now, indent=1, sort_keys=True, allow_nan=True) + "\n")
        print(f"wrote {GOLDEN.name}: {len(now)} groups")
        return 0
    diff = differences(json.loads(GOLDEN.read_text()), now)
    for line in diff[:50]:
        print(line)
    print(f"{len(diff)} differences" if diff else "identical to the golden file")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
