"""Operator settings while the ball bounces, and resets that cannot take, through the API.

The station runs the lumped simulator (the thesis's plants, fast); the test ticks the
runtime itself, so that every request is applied at a known plant time and a run is the
same every time. What the ball did is read from the simulator's truth (true contacts,
true apexes), not from the controller's own estimates.
"""

from __future__ import annotations

import dataclasses
import itertools
import queue
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api import create_app
from app.plant import Fault, PlatformStates, SampleBatch
from app.station.loop import ControlLoop, build_loop
from app.station.runtime import RESET_ANSWER_S, StationRuntime
from app.station.settings import StationSettings
from app.station.state import Action, Outcome, Request, StationState
from tests.conftest import ScriptedLoop, ScriptTick, lumped_like_spec

PIN = "318274"
S = StationState


class SteppedRuntime(StationRuntime):
    """The station runtime ticked by the test instead of its loop thread."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.asked: queue.SimpleQueue[Future[Outcome]] = queue.SimpleQueue()

    def start(self) -> None:
        self._running.set()  # the API asks a running loop; the test ticks it

    def submit(self, request: Request) -> Future[Outcome]:
        fut = super().submit(request)
        self.asked.put(fut)
        return fut

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds / self.period_s)):
            self.tick_once()


def through_loop(rt: SteppedRuntime, call: Callable[[], httpx.Response]) -> httpx.Response:
    """Make an HTTP call in a worker thread; tick the runtime from the moment its request
    is queued until the loop has answered it (at once, or after a reset's check)."""
    with ThreadPoolExecutor(1) as pool:
        http = pool.submit(call)
        while True:
            try:
                fut = rt.asked.get(timeout=0.01)
                break
            except queue.Empty:
                if http.done():
                    return http.result()  # answered before the loop (401, 422)
        for _ in range(round(2 * RESET_ANSWER_S / rt.period_s)):
            rt.tick_once()
            if fut.done():
                break
        return http.result(timeout=30)


class Station:
    """A station on a loop, its API, an operator session, and what the plant truly did."""

    def __init__(self, loop: Any, spec: Any) -> None:
        self.loop = loop
        self.rt = SteppedRuntime(loop, spec, realtime=False)
        settings = StationSettings.without_env_file(operator_pin=PIN, attract=False)
        self.client = TestClient(create_app(settings, self.rt, pin=PIN))
        self.truth: list[np.ndarray] = []  # rows t, ball x, ball z, true contact force
        step = loop.step

        def recorded() -> Any:
            tick = step()
            tr = getattr(tick.batch, "truth", None)
            if tr is not None and len(tr.ball_pos):
                b = tick.batch
                self.truth.append(
                    np.column_stack([b.t, tr.ball_pos[:, 0], tr.ball_pos[:, 2], tr.contact_force])
                )
            return tick

        loop.step = recorded

    def __enter__(self) -> Station:
        self.client.__enter__()
        r = self.client.post("/api/login", json={"pin": PIN})
        assert r.status_code == 200, r.text
        self.client.headers["Authorization"] = f"Bearer {r.json()['token']}"
        return self

    def __exit__(self, *exc: object) -> None:
        self.client.__exit__(*exc)

    def post(self, action: str) -> httpx.Response:
        return through_loop(self.rt, lambda: self.client.post(f"/api/{action}"))

    def put(self, **settings: Any) -> httpx.Response:
        return through_loop(self.rt, lambda: self.client.put("/api/settings", json=settings))

    def status(self) -> dict[str, Any]:
        return dict(self.client.get("/api/status").json())

    def events(self, after: float, kind: str) -> list[dict[str, Any]]:
        recs = self.rt.events_since(0)[0]
        return [e for e in recs if e["kind"] == kind and e["plant_time"] > after]

    def flights(self, after: float) -> list[tuple[float, float, float]]:
        """(time, x) of each true landing after ``after`` and the true apex of the
        flight that followed it (complete flights only)."""
        t, x, z, f = np.concatenate(self.truth).T
        on = f > 0.0
        starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
        out = []
        for k, k_next in itertools.pairwise(starts):
            if t[k] > after:
                out.append((float(t[k]), float(x[k]), float(z[k:k_next].max())))
        return out


def lumped_station(mode: str) -> Station:
    loop = build_loop("lumped")
    st = Station(loop, loop.plant.spec)
    # The lumped plants are the thesis's planar 2D model (x, z and the tilt about y); the
    # operator limits offer 2D only where the plant tilts about both axes, and take the
    # landing range from the 1D plant the station starts with. Open them for the test.
    st.rt.limits = dataclasses.replace(st.rt.limits, modes=("1d", "2d"), x_target_max=0.1)
    return st


@pytest.fixture
def bouncing() -> Iterator[Callable[[str], Station]]:
    made: list[Station] = []

    def start(mode: str) -> Station:
        st = lumped_station(mode).__enter__()
        made.append(st)
        assert st.put(mode=mode, drop_height=0.5, reference_height=0.5).status_code == 200
        assert st.post("arm").status_code == 200
        assert st.post("drop").json()["state"] == "bouncing"
        st.rt.run_for(2.0)  # three bounces: the alternation (2D) under way
        return st

    yield start
    for st in made:
        st.__exit__(None, None, None)


CHANGES = [
    ("1d", "x_target", 0.08),
    ("1d", "reference_height", 0.35),
    ("2d", "x_target", 0.03),
    ("2d", "x_target", 0.08),
    ("2d", "reference_height", 0.7),
]


@pytest.mark.parametrize(("mode", "name", "value"), CHANGES)
def test_a_setting_changed_while_bouncing_reaches_the_running_controller(
    bouncing: Callable[[str], Station], mode: str, name: str, value: float
) -> None:
    st = bouncing(mode)
    loop: ControlLoop = st.loop
    t_change = st.rt.snapshot().plant_time
    bounces = st.status()["bounces"]
    r = st.put(**{name: value})
    assert r.status_code == 200 and r.json()[name] == value
    st.rt.run_for(6.0)

    status = st.status()
    assert status["state"] == "bouncing" and loop.controller_phase == "bouncing"
    assert st.events(t_change, "lost") == [] and st.events(t_change, "fault") == []
    estimates = st.events(t_change, "bounceestimate")
    assert len(estimates) >= 8
    assert status["bounces"] == bounces + len(estimates)  # the controller's own bounces

    ref = value if name == "reference_height" else 0.5
    amplitude = value if name == "x_target" else 0.05
    flights = st.flights(t_change)
    assert len(flights) >= 7  # 4 settled at least
    # the two landings after the change were set before it (the aim is chosen one
    # contact ahead) and the alternation may need one more to reach the new amplitude
    settled = flights[3:]
    apexes = np.array([a for _, _, a in settled])
    landings = np.array([x for _, x, _ in settled])
    assert np.all(np.abs(apexes - ref) <= 0.05 * ref), (apexes, ref)
    if mode == "1d":
        assert np.all(np.abs(landings) < 1e-6)  # in the tube
        assert loop.bouncer.params.x_amplitude == amplitude  # kept for a 2D run
    else:
        assert np.all(np.abs(np.abs(landings) - amplitude) <= 0.0075), (landings, amplitude)
        assert landings.min() < 0.0 < landings.max()  # it alternates


def test_a_controller_gone_idle_under_a_bouncing_station_is_a_fault() -> None:
    with lumped_station("1d") as st:
        st.post("arm")
        st.post("drop")
        st.rt.run_for(1.5)
        bounces = st.status()["bounces"]
        assert bounces >= 2
        st.loop.bouncer.disarm()  # the controller stops planning behind the station's back
        st.rt.tick_once()
        status = st.status()
        assert status["state"] == "fault"
        assert [f["code"] for f in status["faults"]] == ["controller.idle"]
        st.rt.run_for(2.0)  # the ball goes on bouncing passively on the plate
        assert len(st.flights(0.0)) > bounces + 1
        assert st.status()["bounces"] == bounces  # an idle controller counts none


class FaultyLoop(ScriptedLoop):
    """A scripted loop whose plant can fail its reset, or stop delivering samples."""

    def __init__(self) -> None:
        super().__init__(lumped_like_spec())
        self.reset_error: Exception | None = None
        self.dead = False

    def reset(self) -> None:
        if self.reset_error is not None:
            raise self.reset_error
        super().reset()

    def step(self) -> ScriptTick:
        if self.dead:
            batch = SampleBatch.empty()
            empty = PlatformStates(batch.t, batch.q, batch.qd, batch.tau)
            return ScriptTick(batch, empty, (), ())
        return super().step()


def faulted(loop: FaultyLoop) -> Station:
    st = Station(loop, loop.spec).__enter__()
    st.post("arm")
    st.post("drop")
    loop.fault = Fault("bridge.target_fault", "the target reports a fault", "error")
    st.rt.tick_once()
    assert st.status()["state"] == "fault"
    return st


def test_a_reset_while_the_plant_still_reports_its_fault_is_503_with_the_reason() -> None:
    loop = FaultyLoop()
    st = faulted(loop)
    try:
        r = st.post("reset")
        assert r.status_code == 503
        assert "bridge.target_fault: the target reports a fault" in r.json()["detail"]
        assert st.status()["state"] == "fault"
        loop.fault = None  # the fault clears: now the reset takes
        r = st.post("reset")
        assert r.status_code == 200 and r.json()["state"] == "idle"
        st.rt.run_for(0.1)
        assert st.status()["state"] == "idle" and st.status()["faults"] == []
    finally:
        st.__exit__(None, None, None)


def test_a_reset_the_plant_fails_is_503_with_the_reason() -> None:
    loop = FaultyLoop()
    st = faulted(loop)
    try:
        loop.fault = None
        loop.reset_error = RuntimeError("the target did not acknowledge RESET")
        r = st.post("reset")
        assert r.status_code == 503
        assert "the target did not acknowledge RESET" in r.json()["detail"]
        status = st.status()
        assert status["state"] == "fault"
        assert [f["code"] for f in status["faults"]] == ["station.reset"]
    finally:
        st.__exit__(None, None, None)


def test_a_reset_after_which_no_sample_comes_is_503_and_a_fault() -> None:
    loop = FaultyLoop()
    st = faulted(loop)
    try:
        loop.fault = None
        loop.dead = True
        r = st.post("reset")
        assert r.status_code == 503
        assert f"no sample from the plant within {RESET_ANSWER_S:g} s" in r.json()["detail"]
        assert st.status()["state"] == "fault"
    finally:
        st.__exit__(None, None, None)


def test_a_state_machine_refusal_stays_409() -> None:
    loop = FaultyLoop()
    with Station(loop, loop.spec) as st:
        r = st.post("reset")  # idle: nothing to reset
        assert r.status_code == 409 and "not allowed in state idle" in r.json()["detail"]
        out = st.rt.submit(Request(Action.DROP))
        st.rt.tick_once()
        assert not out.result(timeout=0).unavailable


def test_a_reset_against_a_dead_robot_target_is_503_with_the_reason() -> None:
    from app.bridge.kinematic import KinematicPlant
    from app.bridge.target import VirtualTarget

    target = VirtualTarget(KinematicPlant(), port=0).start()
    try:
        host, port = target.address
        loop = build_loop("bridge", plant_params={"target": f"{host}:{port}"})
        with Station(loop, loop.plant.spec) as st:
            st.rt.run_for(0.3)  # the target's samples are the clock: the start settles
            assert st.status()["state"] == "idle"
            target.stop()  # the robot's target dies
            for _ in range(2000):  # a read waits at most a few ms for samples
                st.rt.tick_once()
                if st.status()["state"] == "fault":
                    break
            assert [f["code"] for f in st.status()["faults"]][:1] == ["bridge.watchdog"]
            r = st.post("reset")
            assert r.status_code == 503
            assert "bridge.watchdog: no sample from the target" in r.json()["detail"]
            assert st.status()["state"] == "fault"
    finally:
        target.stop()
