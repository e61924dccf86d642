"""Shared fixtures for the station tests: a small scripted control loop."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Impact, Lost
from app.constants import G
from app.plant import (
    Fault,
    PlantSpec,
    PlatformLimits,
    PlatformStates,
    SampleBatch,
    SetpointHorizon,
    Truth,
)

with warnings.catch_warnings():
    # starlette's TestClient asks for httpx2 over httpx at import; httpx (a declared test
    # dependency) works. Import it once here so the warning does not fail the suite.
    warnings.filterwarnings("ignore", message=".*httpx2.*")
    import starlette.testclient  # noqa: F401


@dataclass(frozen=True)
class ScriptTick:
    batch: SampleBatch
    states: PlatformStates
    events: tuple[BouncerEvent, ...]
    faults: tuple[Fault, ...]
    plan: SetpointHorizon | None = None


def impact_event(t_start: float, t_end: float, impulse: float, peak: float) -> Impact:
    """A completed contact at the platform's neutral pose, centred, with no sideways force."""
    still = np.zeros(6)
    return Impact(
        t_start, t_end, impulse, 0.0, peak, (0.0, 0.0), still, still, still, still, False, 0.0
    )


def estimate_event(t_o: float, z_o: float, v_o: float) -> BounceEstimate:
    """A bounce's estimate that leaves at ``t_o`` from ``z_o`` at ``v_o`` (the rest zeros)."""
    return BounceEstimate(
        0, t_o, t_o, -v_o, -v_o, v_o, -v_o, 0.0, 0.0, 0.0, 1.0, 1.0, v_o, 0.0, 0.0, 0.0,
        False, True, "", 0.0, 0.0, z_o, False,
    )  # fmt: skip


class ScriptedLoop:
    """A control loop with the station loop's interface and a point ball in free flight
    that bounces back to the reference height (a restitution-free script): each impact
    emits an impact event, each flight's top an apex event. ``lose_after`` bounces make
    it emit ``lost``; ``fault`` is reported every tick while set."""

    def __init__(self, spec: PlantSpec) -> None:
        self.spec = spec
        self.t = 0.0
        self.ref = 0.5
        self.drop_height: float | None = None
        self.z: float | None = None
        self.v = 0.0
        self.bounces = 0
        self.lose_after: int | None = None
        self.fault: Fault | None = None
        self.calls: list[str] = []

    def arm(self, drop_height: float) -> None:
        self.calls.append("arm")
        self.drop_height = drop_height

    def drop(self) -> bool:
        self.calls.append("drop")
        if not self.spec.can_drop_ball:
            return False
        assert self.drop_height is not None
        self.z, self.v = self.drop_height, 0.0
        return True

    def set_reference(self, h: float) -> None:
        self.calls.append(f"ref {h}")
        self.ref = h

    def stop(self) -> None:
        self.calls.append("stop")
        self.z = None

    def reset(self) -> None:
        self.calls.append("reset")
        self.z = None
        self.bounces = 0

    def step(self) -> ScriptTick:
        h = self.spec.tick
        self.t += h
        events: list[BouncerEvent] = []
        force = 0.0
        if self.z is not None:
            v_old = self.v
            self.v -= G * h
            self.z += self.v * h
            if v_old > 0 >= self.v:
                events.append(Apex(self.t, self.z, self.ref))
            if self.z <= 0:
                self.bounces += 1
                v_o = math.sqrt(2 * G * self.ref)
                impulse = 0.057 * (v_o - self.v)
                force = impulse / 0.015
                events.append(impact_event(self.t - 0.015, self.t, impulse, force))
                events.append(estimate_event(self.t, 0.0, v_o))
                self.z, self.v = 0.0, v_o
                if self.lose_after is not None and self.bounces >= self.lose_after:
                    events.append(Lost(self.t, "scripted"))
                    self.z = None
        t = np.array([self.t])
        q = np.zeros((1, 6))
        tau = np.zeros((1, 6))
        tau[0, 2] = -force  # the wrench the ball exerts on the platform: downwards
        zb = -1.0 if self.z is None else self.z
        truth = Truth(np.array([[0.0, 0.0, zb]]), np.zeros((1, 3)), np.zeros(1), q.copy())
        faults = (self.fault,) if self.fault is not None else ()
        batch = SampleBatch(t, q, q.copy(), tau, faults, truth)
        return ScriptTick(batch, PlatformStates(t, q, q.copy(), tau), tuple(events), faults)


def lumped_like_spec(can_drop_ball: bool = True) -> PlantSpec:
    return PlantSpec(
        name="scripted",
        tick=0.001,
        sensing="wrench",
        limits=PlatformLimits((0.1, 0.1, 0.1), 0.2, 1.0, 20.0),
        dofs=("z",),
        can_drop_ball=can_drop_ball,
    )


@pytest.fixture
def scripted_loop() -> ScriptedLoop:
    return ScriptedLoop(lumped_like_spec())


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow real-time closed loops (bridge to a target process, 30 s of bouncing)
    run last: what they leave behind on the machine (a target process winding down,
    a loaded scheduler) must not bear on the timing of the fast link tests."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is not None)
