"""Behaviour frozen: the golden figures (tests/support/golden.py) bit for bit."""

from __future__ import annotations

import json
import math

from tests.support.golden import GOLDEN, differences, figures


def test_the_figures_are_the_golden_ones() -> None:
    diff = differences(json.loads(GOLDEN.read_text()), figures())
    assert not diff, (
        f"{len(diff)} figures differ from {GOLDEN.name} (a deliberate change of behaviour "
        "rewrites it: python -m tests.support.golden --write):\n" + "\n".join(diff[:30])
    )


def test_the_comparison_sees_a_change_in_the_last_bit() -> None:
    want = {"a": [1.0, {"b": 0.1 + 0.2}], "c": math.nan}
    got = json.loads(json.dumps(want))
    assert differences(want, got) == []
    got["a"][1]["b"] = math.nextafter(got["a"][1]["b"], 1.0)
    assert differences(want, got) == [f".a[1].b: golden {0.1 + 0.2!r}, now {got['a'][1]['b']!r}"]
    assert differences({"x": 1}, {"x": 1.0}) != []  # an int is not a float
    assert differences({"x": [1, 2]}, {"x": [1]}) != []
