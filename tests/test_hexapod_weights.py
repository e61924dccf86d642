"""The weights scenario (thesis 5.2): the step fit against a synthetic record, and the
whole scenario on the simulated T-Flex against the issue's targets."""

from __future__ import annotations

import numpy as np
import pytest

from app.headless.weights import run_weights, schedule, step_changes


def test_step_fit_recovers_jumps_under_a_drift() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 30.0, 0.001)
    steps = [5.0, 11.0, 17.0, 23.0]
    jumps = np.array([-1.962, -0.981, 0.981, 1.962])
    w = np.zeros((len(t), 6))
    w[:, 2] = 0.05 * t - 0.001 * t**2 + rng.normal(0, 0.2, len(t))  # drift and noise
    for tk, dj in zip(steps, jumps, strict=True):
        w[t >= tk, 2] += dj
    est = step_changes(t, w, steps)
    assert np.allclose(est[:, 2], jumps, atol=0.01)


def test_schedule_is_the_thesis_sequence() -> None:
    s = schedule()
    assert len(s) == 20
    assert [round(x.mass, 1) for x in s[:4]] == [0.2, 0.1, -0.1, -0.2]
    assert {(x.x, x.y) for x in s if x.mass == 0.2} >= {(0.0, 0.0)}


def test_weights_scenario_meets_the_targets() -> None:
    r = run_weights({"model_drift": 0.05})
    assert r["mass_abs_error_pct"]["100g"] <= 1.0
    assert r["mass_abs_error_pct"]["200g"] <= 1.0
    assert r["location_error_mm"] <= 3.0
    assert len(r["steps"]) == 20


def test_weights_scenario_refuses_unknown_parameters() -> None:
    with pytest.raises(ValueError, match="no_such"):
        run_weights({"no_such": 1})
