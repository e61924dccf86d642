"""The impact detector's hold-off after a contact's end: a force excursion of the size the
return stroke leaves on the realistic T-Flex's estimate (up to ~2 N) is no impact within
it, a real second bounce is, and the events do not depend on where batches are cut; on
the drawn world that lost the ball to false impacts (hexapod-1d-realistic, seed 2)
against the simulator's true contacts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.bounce.impacts import DetectorState, Impact, ImpactDetector
from app.headless.run import run_scenario, true_contacts
from app.headless.scenarios import load_scenario
from tests.test_bounce_impacts import H, key, pulse, run, states_from_force


def _after_contact(bump_at: int, bump: float, width: int = 6) -> np.ndarray:
    """A 20 N bounce at sample 100 (15 samples), then a smooth bump of ``bump`` N
    ``bump_at`` samples after its end (the return stroke's model error), nothing else."""
    f = pulse(400, 100, 15, 20.0)
    return f + pulse(400, 115 + bump_at, width, bump)


def _impacts(det: ImpactDetector, f: np.ndarray, cuts: list[int] | None = None) -> list[Impact]:
    return [e for e in run(det, states_from_force(f), cuts or []) if isinstance(e, Impact)]


def test_a_bump_after_a_contact_is_no_impact_within_the_holdoff() -> None:
    bump = _after_contact(12, 2.0)
    plain = ImpactDetector(1.0, 5, 40, H)
    held = ImpactDetector(1.0, 5, 40, H, holdoff=30, holdoff_threshold=3.0)
    assert len(_impacts(plain, bump)) == 2  # without the hold-off: a false second impact
    assert len(_impacts(held, bump)) == 1
    # after the hold-off the threshold is the plain one again
    late = _after_contact(45, 2.0)
    assert len(_impacts(held, late)) == 2


def test_a_real_bounce_within_the_holdoff_is_detected() -> None:
    """A ball back on the platform 15 ms after leaving it (a low, late bounce) pushes far
    over the hold-off threshold: detected, with the same impulse as without the hold-off."""
    f = _after_contact(15, 15.0, width=10)
    plain = _impacts(ImpactDetector(1.0, 5, 40, H), f)
    held = _impacts(ImpactDetector(1.0, 5, 40, H, holdoff=30, holdoff_threshold=3.0), f)
    assert len(held) == 2
    assert held[1].impulse == pytest.approx(plain[1].impulse, rel=0.02)


def test_holdoff_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="holdoff"):
        ImpactDetector(1.0, 5, 40, H, holdoff=-1)
    with pytest.raises(ValueError, match="holdoff"):
        ImpactDetector(1.0, 5, 40, H, holdoff=30, holdoff_threshold=float("nan"))


@settings(max_examples=30, deadline=None)
@given(cuts=st.lists(st.integers(1, 399), max_size=20))
def test_holdoff_does_not_depend_on_the_batches(cuts: list[int]) -> None:
    f = _after_contact(12, 2.0) + _after_contact(28, 2.8) - pulse(400, 100, 15, 20.0)
    s = states_from_force(f)
    det = ImpactDetector(1.0, 5, 40, H, holdoff=30, holdoff_threshold=3.0)
    ref = [key(e) for e in run(det, s, list(range(1, 400)))]
    assert [key(e) for e in run(det, s, cuts)] == ref
    assert DetectorState.initial().hold == 0


def test_realistic_world_seed_2_against_the_true_contacts() -> None:
    """hexapod-1d-realistic, seed 2 (sample jitter, link masses off the model): without the
    hold-off the ball was lost at ~3 s to a burst of false impacts (50 in 8 s, the first
    12 ms after a true contact's end); with it every true contact is detected and at most
    a couple of detections match none."""
    sc = load_scenario("hexapod-1d-realistic", {"plant.seed": 2, "run.duration": 8.0})
    res = run_scenario(sc)
    s = res.summary
    contacts = true_contacts(res.record.force_true)
    assert len(contacts) >= 12
    assert s["sustained"]
    assert s["missed_impacts"] == 0
    assert s["false_impacts"] <= 2
