"""The live flight recorder: a real runtime's ticks in a size-capped ring of MCAP files and
a black-box file around a lost ball, on a simulated clock."""

from __future__ import annotations

import itertools
from pathlib import Path

from app.recording.live import LiveRecorder, RecordingPlan
from app.recording.reader import messages, metadata, topic_counts
from app.station.runtime import StationRuntime
from app.station.state import Action, OperatorSettings, Request, StationState
from tests.conftest import ScriptedLoop, lumped_like_spec


class Clock:
    """The station's clock, advanced by the test: one tick a millisecond."""

    def __init__(self) -> None:
        self.t = 1_790_000_000.0

    def __call__(self) -> float:
        return self.t


def ticking(rt: StationRuntime, clock: Clock, n: int) -> None:
    for _ in range(n):
        clock.t += 0.001
        rt.tick_once()


def runtime_with_recorder(tmp_path: Path, **plan: float) -> tuple[StationRuntime, Clock]:
    loop = ScriptedLoop(lumped_like_spec())
    rt = StationRuntime(loop, loop.spec, realtime=False)
    clock = Clock()
    rt.recorder = LiveRecorder(RecordingPlan(tmp_path, **plan), clock=clock)  # type: ignore[arg-type]
    return rt, clock


def ask(rt: StationRuntime, action: Action, settings: OperatorSettings | None = None) -> None:
    rt.submit(Request(action, settings))


def test_the_ring_holds_the_samples_states_and_actions_in_station_time(tmp_path: Path) -> None:
    rt, clock = runtime_with_recorder(tmp_path, segment_s=1.0)
    rec = rt.recorder
    assert rec is not None
    ask(rt, Action.ARM)
    ticking(rt, clock, 1)
    ask(rt, Action.DROP)
    ticking(rt, clock, 2499)
    ask(rt, Action.STOP)
    ticking(rt, clock, 1)
    rec.close()
    segments = sorted(tmp_path.glob("ring-*.mcap"))
    assert len(segments) == 3  # 2.5 s of ticks in 1 s segments
    counts: dict[str, int] = {}
    for seg in segments:
        assert metadata(seg) == {"run": {"kind": "ring", "plant": ""}}
        for k, v in topic_counts(seg).items():
            counts[k] = counts.get(k, 0) + v
    loop = rt.loop
    assert isinstance(loop, ScriptedLoop)
    assert counts["/plant/sample"] == round(loop.t / loop.spec.tick) == 2501  # one a tick
    actions = [m.data for seg in segments for m in messages(seg, topics=["/operator/action"])]
    assert [(a["action"], a["accepted"]) for a in actions] == [
        ("arm", True),
        ("drop", True),
        ("stop", True),
    ]
    states = [m.data["to"] for seg in segments for m in messages(seg, topics=["/station/state"])]
    assert states[:2] == ["armed", "bouncing"] and states[-1] == "stopped"
    times = [m.t for seg in segments for m in messages(seg, topics=["/plant/sample"])]
    assert all(b > a for a, b in itertools.pairwise(times))
    assert times[0] > 1_790_000_000.0  # the station's clock, not the plant's


def test_the_ring_deletes_its_oldest_segments_past_its_cap(tmp_path: Path) -> None:
    rt, clock = runtime_with_recorder(tmp_path, segment_s=0.5, cap_bytes=60_000)
    assert rt.recorder is not None
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    for _ in range(8):
        ticking(rt, clock, 500)
        rt.recorder.drain()
    rt.recorder.close()
    segments = sorted(tmp_path.glob("ring-*.mcap"))
    sizes = [p.stat().st_size for p in segments]
    assert 1 <= len(segments) < 8
    assert sum(sizes[:-1]) <= 60_000  # all but the newest segment fit in the cap


def test_a_lost_ball_leaves_a_black_box_of_the_seconds_around_it(tmp_path: Path) -> None:
    rt, clock = runtime_with_recorder(tmp_path, pre_s=1.0, post_s=0.5, segment_s=60.0)
    loop = rt.loop
    assert isinstance(loop, ScriptedLoop) and rt.recorder is not None
    ask(rt, Action.ARM)
    ask(rt, Action.DROP)
    ticking(rt, clock, 2000)
    loop.lose_after = loop.bounces + 1  # the controller loses the ball at the next bounce
    for _ in range(2000):
        ticking(rt, clock, 1)
        if rt.snapshot().state is StationState.LOST:
            break
    assert rt.snapshot().state is StationState.LOST
    t_lost = clock.t
    rt.recorder.drain()  # the writer's next pass: the file is there, its post_s to come
    assert len(list(tmp_path.glob("blackbox-*-lost.mcap"))) == 1
    assert rt.recorder.black_boxes == []
    ticking(rt, clock, 1000)
    rt.recorder.drain()
    (box,) = rt.recorder.black_boxes
    assert box.name.startswith("blackbox-") and box.name.endswith("-lost.mcap")
    assert metadata(box)["run"] == {"kind": "blackbox", "reason": "lost", "plant": ""}
    samples = [m.t for m in messages(box, topics=["/plant/sample"])]
    assert samples[0] >= t_lost - 1.0 - 0.002 and samples[-1] <= t_lost + 0.5 + 0.002
    assert 1300 <= len(samples) <= 1700  # pre_s + post_s at 1 kHz
    assert topic_counts(box)["/controller/lost"] == 1
    rt.recorder.close()
    assert len(list(tmp_path.glob("blackbox-*.mcap"))) == 1  # kept apart from the ring
