"""The station records where it runs: the loop in its own process writes its ring of MCAP
segments and, at an e-stop, a black-box file, both of which replay."""

from __future__ import annotations

import time
from pathlib import Path

from app.recording.live import RecordingPlan
from app.recording.reader import metadata, topic_counts
from app.replay import recorded_plant
from app.station.process import LoopProcess
from app.station.state import Action, OperatorSettings, Request, StationState


def test_the_loop_process_records_its_ring_and_a_black_box_at_an_e_stop(tmp_path: Path) -> None:
    plan = RecordingPlan(tmp_path, plant="lumped-1d", pre_s=2.0, post_s=0.5)
    lp = LoopProcess("lumped", realtime=False, recording=plan)
    try:
        lp.start()
        s = OperatorSettings("1d", 0.5, 0.5, 0.0)
        for action, settings in ((Action.SETTINGS, s), (Action.ARM, None), (Action.DROP, None)):
            assert lp.submit(Request(action, settings)).result(timeout=10).accepted
        deadline = time.monotonic() + 30
        while lp.snapshot().bounces < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert lp.snapshot().bounces >= 2
        stopped = lp.submit(Request(Action.ESTOP)).result(timeout=10)
        assert stopped.state is StationState.ESTOP
        time.sleep(1.0)  # past the black box's post_s
    finally:
        lp.close()
    (ring,) = tmp_path.glob("ring-*.mcap")
    counts = topic_counts(ring)
    assert counts["/plant/sample"] > 1000 and counts["/controller/impact"] >= 2
    assert counts["/operator/action"] == 4 and counts["/station/state"] >= 3
    (box,) = tmp_path.glob("blackbox-*-estop.mcap")
    assert metadata(box)["run"]["reason"] == "estop"
    assert recorded_plant(box) == "lumped-1d"
    assert 0 < topic_counts(box)["/plant/sample"] <= 2600  # pre_s + post_s at 1 kHz at most
