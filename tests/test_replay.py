"""Replay: a recorded run played back through the station's own runtime gives back what
was recorded (samples, events), counts its bounces, honours its speed, and refuses the
operator's controls."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from app.bounce.events import Apex, BounceEstimate, Impact, ImpactStart
from app.plants import make_plant
from app.replay import recorded_plant
from app.station.loop import LoopTick
from app.station.replay import CONTROLS_OFF, ReplayControls, ReplayLoop, start_playback
from app.station.runtime import StationRuntime
from app.station.state import Action, Request, StationState
from tests.support.recorded import record_run


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[LoopTick]]:
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    _, ticks = record_run(path)
    return path, ticks


@pytest.fixture(scope="module")
def spec():  # type: ignore[no-untyped-def]
    plant = make_plant("lumped-1d")
    yield plant.spec
    plant.close()


def play(loop: ReplayLoop) -> list[LoopTick]:
    out = []
    while not loop.ended:
        out.append(loop.step())
    return out


def same_event(a: object, b: object) -> bool:
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray | tuple):  # JSON round-trips floats exactly
            if not np.array_equal(np.asarray(x, float), np.asarray(y, float), equal_nan=True):
                return False
        elif isinstance(x, float):
            if not (x == y or (np.isnan(x) and np.isnan(y))):
                return False
        elif x != y:
            return False
    return True


def test_the_replay_gives_back_every_sample_and_event(recording, spec) -> None:  # type: ignore[no-untyped-def]
    path, recorded = recording
    assert recorded_plant(path) == "lumped-1d"
    replayed = play(ReplayLoop(path, spec))
    t_rec = np.concatenate([t.batch.t for t in recorded])
    t_rep = np.concatenate([t.batch.t for t in replayed])
    np.testing.assert_array_equal(t_rep, t_rec)
    for field in ("ball_pos", "ball_vel", "platform_pose", "contact_force"):  # exactly
        rec = np.concatenate([getattr(t.batch.truth, field) for t in recorded])
        rep = np.concatenate([getattr(t.batch.truth, field) for t in replayed if t.batch.truth])
        np.testing.assert_array_equal(rep, rec, err_msg=field)
    for field in ("pose", "twist"):  # the sensed platform
        rec = np.concatenate([getattr(t.states, field) for t in recorded])
        rep = np.concatenate([getattr(t.states, field) for t in replayed])
        np.testing.assert_array_equal(rep, rec, err_msg=field)
    f_rec = np.concatenate([t.states.wrench[:, 2] for t in recorded])
    f_rep = np.concatenate([t.states.wrench[:, 2] for t in replayed])
    np.testing.assert_array_equal(f_rep, f_rec)
    ev_rec = [e for t in recorded for e in t.events]
    ev_rep = [e for t in replayed for e in t.events]
    assert len(ev_rep) == len(ev_rec) >= 12
    kinds = (ImpactStart, Impact, Apex, BounceEstimate)
    assert {type(e) for e in ev_rep} <= set(kinds)
    for cls in kinds:
        a = [e for e in ev_rec if isinstance(e, cls)]
        b = [e for e in ev_rep if isinstance(e, cls)]
        assert len(a) == len(b) and all(same_event(x, y) for x, y in zip(a, b, strict=True))


def test_half_speed_takes_twice_the_ticks_and_from_skips_the_start(recording, spec) -> None:  # type: ignore[no-untyped-def]
    path, _ = recording
    full = len(play(ReplayLoop(path, spec)))
    half = len(play(ReplayLoop(path, spec, speed=0.5)))
    assert half == pytest.approx(2 * full, abs=3)
    late = play(ReplayLoop(path, spec, start=2.0))
    assert min(float(t.batch.t[0]) for t in late if len(t.batch)) >= 2.0 - 1e-9
    with pytest.raises(ValueError, match="positive"):
        ReplayLoop(path, spec, speed=0.0)


def test_the_station_replays_the_run_with_its_controls_off(recording, spec) -> None:  # type: ignore[no-untyped-def]
    path, recorded = recording
    loop = ReplayLoop(path, spec)
    rt = StationRuntime(loop, spec, period_s=spec.tick, realtime=False)
    view = ReplayControls(rt)
    futures = start_playback(view.inner)
    rt.tick_once()
    assert all(f.result(timeout=0).accepted for f in futures)
    refused = view.submit(Request(Action.STOP)).result(timeout=0)
    assert not refused.accepted and refused.reason == CONTROLS_OFF
    while not loop.ended:
        rt.tick_once()
    impacts = sum(isinstance(e, Impact) for t in recorded for e in t.events)
    snap = view.snapshot()
    assert snap.state is StationState.BOUNCING
    assert snap.bounces == impacts >= 3
