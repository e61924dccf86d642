"""The flight recorder: a headless run recorded as MCAP and read back matches what the run
itself kept, sample for sample and event for event."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.bounce.events import Apex, BounceEstimate, ImpactStart
from app.cli import main
from app.recording.channels import SCHEMAS, plain
from app.recording.reader import messages, metadata, topic_counts
from app.station.loop import LoopTick
from tests.support.recorded import record_run


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, list[LoopTick]]:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    result, ticks = record_run(path)
    return path, result, ticks


def test_every_sample_and_event_of_the_run_is_in_the_recording(recorded) -> None:  # type: ignore[no-untyped-def]
    path, result, ticks = recorded
    n_samples = sum(len(t.batch) for t in ticks)
    counts = topic_counts(path)
    assert counts["/plant/sample"] == counts["/truth/ball"] == n_samples > 2000
    events = [ev for t in ticks for ev in t.events]
    assert counts["/controller/impact_start"] == sum(isinstance(e, ImpactStart) for e in events)
    assert counts["/controller/apex"] == sum(isinstance(e, Apex) for e in events)
    assert counts["/controller/bounce_estimate"] == sum(
        isinstance(e, BounceEstimate) for e in events
    )
    assert counts["/controller/bounce_estimate"] >= len(result.record.estimates) >= 3
    assert counts["/platform/setpoint"] == sum(t.plan is not None for t in ticks) >= 3
    assert metadata(path) == {"run": {"scenario": "thesis-1d", "plant": "lumped-1d"}}


def test_the_recorded_truth_is_the_run_s_truth_and_in_time_order(recorded) -> None:  # type: ignore[no-untyped-def]
    path, result, _ticks = recorded
    balls = list(messages(path, topics=["/truth/ball"]))
    t = np.array([m.t for m in balls])
    assert np.all(np.diff(t) > 0)
    z = np.array([m.data["pos"][2] for m in balls])
    n = len(result.record.t)
    np.testing.assert_array_equal(t[:n], np.round(result.record.t * 1e9) / 1e9)
    np.testing.assert_array_equal(z[:n], result.record.ball_z)  # JSON floats round-trip exactly


def test_messages_carry_every_field_their_schema_requires(recorded) -> None:  # type: ignore[no-untyped-def]
    path, _result, _ticks = recorded
    seen: set[str] = set()
    for m in messages(path, start=1.0):
        assert m.t >= 1.0 - 1e-9
        if m.topic in seen:
            continue
        seen.add(m.topic)
        assert set(SCHEMAS[m.topic].get("required", [])) <= set(m.data), m.topic
    assert {"/plant/sample", "/controller/bounce_estimate", "/truth/contact"} <= seen


def test_non_finite_numbers_are_recorded_as_null() -> None:
    value = plain((1.0, math.nan, np.float64(math.inf), np.arange(2)))
    assert value == [1.0, None, None, [0, 1]]
    json.dumps(value, allow_nan=False)


def test_a_recording_into_a_missing_folder_fails_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "nowhere" / "run.mcap"
    assert main(["run", "thesis-1d", "--record", str(out)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "nowhere" in err
    assert not out.exists()
