"""Behaviour frozen: the golden figures (tests/support/golden.py) bit for bit."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

from tests.support.golden import PINNED_BLAS, differences

ROOT = Path(__file__).resolve().parents[1]


def test_the_figures_are_the_golden_ones() -> None:
    """In a fresh interpreter, so that OpenBLAS loads with the pinned kernel."""
    env = {**os.environ, **PINNED_BLAS}
    proc = subprocess.run(
        [sys.executable, "-m", "tests.support.golden", "--check"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, (
        "figures differ from the golden file (a deliberate change of behaviour rewrites it: "
        "python -m tests.support.golden --write):\n" + proc.stdout[-6000:] + proc.stderr[-2000:]
    )
    assert proc.stdout.strip().endswith("identical to the golden file"), proc.stdout[-2000:]


def test_the_comparison_sees_a_change_in_the_last_bit() -> None:
    want = {"a": [1.0, {"b": 0.1 + 0.2}], "c": math.nan}
    got = json.loads(json.dumps(want))
    assert differences(want, got) == []
    got["a"][1]["b"] = math.nextafter(got["a"][1]["b"], 1.0)
    assert differences(want, got) == [f".a[1].b: golden {0.1 + 0.2!r}, now {got['a'][1]['b']!r}"]
    assert differences({"x": 1}, {"x": 1.0}) != []  # an int is not a float
    assert differences({"x": [1, 2]}, {"x": [1]}) != []
