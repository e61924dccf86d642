"""Replay: a recording played back through the station as if it were its loop, so that the
same runtime, viser scene and kiosk and operator pages show it.

:class:`ReplayLoop` has the station loop's interface (``step``, ``arm``, ``drop``, ...);
each ``step`` advances a replay clock by one tick times ``speed`` and returns the recorded
samples, sensed states, truth, setpoints, events and faults logged up to it. The
controller is not run again: what is shown is what happened. :class:`ReplayControls`
wraps the runtime for the API and refuses every operator request (the controls are off
in a replay); the replay drives the runtime itself (:func:`start_playback`).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterator
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np

from app.bounce.events import BouncerEvent
from app.plant import Fault, PlantSpec, PlatformStates, SampleBatch, SetpointHorizon, Truth
from app.recording.channels import EVENT_TOPICS
from app.recording.reader import RecordedMessage, messages
from app.station.contracts import RuntimeView
from app.station.loop import LoopTick
from app.station.state import Action, Outcome, Request
from app.station.telemetry import Snapshot
from app.station.timing import PeriodStats

EVENT_CLASSES: dict[str, type] = {topic: cls for cls, topic in EVENT_TOPICS.items()}

CONTROLS_OFF = "this is a replay: the controls are off (stop the replay to operate)"


def _field_value(tp: Any, v: Any) -> Any:
    """A recorded JSON value as the event's field type (null: NaN)."""
    if v is None:
        return math.nan
    origin = typing.get_origin(tp)
    if origin is tuple:
        return tuple(math.nan if x is None else x for x in v)
    if isinstance(v, list):
        return np.array([math.nan if x is None else x for x in v], dtype=float)
    return v


def event_from(topic: str, data: dict[str, Any]) -> BouncerEvent:
    """The controller event a recorded message holds."""
    cls = EVENT_CLASSES[topic]
    hints = typing.get_type_hints(cls)
    kwargs = {
        f.name: _field_value(hints[f.name], data[f.name])
        for f in dataclasses.fields(cls)
        if f.name in data
    }
    ev: BouncerEvent = cls(**kwargs)
    return ev


def _rows(msgs: list[RecordedMessage], key: str, width: int) -> np.ndarray:
    if not msgs:
        return np.zeros((0, width))
    return np.array([[math.nan if x is None else x for x in m.data[key]] for m in msgs])


class ReplayLoop:
    """A recording as a station loop (see the module's docstring)."""

    def __init__(
        self, path: str | Path, spec: PlantSpec, speed: float = 1.0, start: float | None = None
    ) -> None:
        if not math.isfinite(speed) or speed <= 0:
            raise ValueError(f"--speed must be a positive number, not {speed}")
        self.spec = spec
        self.speed = speed
        self.paused = False
        self._stream: Iterator[RecordedMessage] = messages(path, start=start)
        self._next: RecordedMessage | None = next(self._stream, None)
        if self._next is None:
            raise ValueError(f"{Path(path).name}: the recording holds nothing to replay")
        self.t = self._next.t  # the replay clock, on the recording's log times
        self.t_first = self.t
        self.ended = False

    # ---- the station loop's interface (the operator's calls do nothing) ---------------
    def arm(self, drop_height: float) -> None:
        return None

    def drop(self) -> bool:
        return True

    def set_reference(self, h: float) -> None:
        return None

    def stop(self) -> None:
        return None

    def step_once(self) -> None:
        """While paused: the next tick's worth of the recording."""
        self.t += self.spec.tick

    def step(self) -> LoopTick:
        if not self.paused:
            self.t += self.spec.tick * self.speed
        by_topic: dict[str, list[RecordedMessage]] = {}
        while self._next is not None and self._next.t <= self.t:
            by_topic.setdefault(self._next.topic, []).append(self._next)
            self._next = next(self._stream, None)
        self.ended = self._next is None
        return self._tick(by_topic)

    def _tick(self, by: dict[str, list[RecordedMessage]]) -> LoopTick:
        samples = by.get("/plant/sample", [])
        t = np.array([m.data["t"] for m in samples], dtype=float)
        balls, contacts, poses = (
            by.get(f"/truth/{k}", []) for k in ("ball", "contact", "platform")
        )
        truth = None
        if len(balls) == len(contacts) == len(poses) == len(samples) > 0:
            truth = Truth(
                _rows(balls, "pos", 3),
                _rows(balls, "vel", 3),
                np.array([m.data["force"] for m in contacts], dtype=float),
                _rows(poses, "pose", 6),
            )
        batch = SampleBatch(
            t, _rows(samples, "q", 6), _rows(samples, "qd", 6), _rows(samples, "tau", 6),
            truth=truth,
        )  # fmt: skip
        sensed = by.get("/platform/sensed", [])
        if len(sensed) == len(samples):
            states = PlatformStates(
                t, _rows(sensed, "pose", 6), _rows(sensed, "twist", 6), _rows(sensed, "wrench", 6)
            )
        else:
            states = PlatformStates(t[:0], *(np.zeros((0, 6)) for _ in range(3)))
        events = sorted(
            (m for topic in EVENT_CLASSES for m in by.get(topic, [])), key=lambda m: m.t
        )
        faults = tuple(
            Fault(m.data["code"], m.data["message"], m.data["severity"])
            for m in by.get("/station/fault", [])
        )
        plans = by.get("/platform/setpoint", [])
        plan = None
        if plans:
            d = plans[-1].data
            plan = SetpointHorizon(np.array(d["t"], dtype=float), np.array(d["pose"], dtype=float))
        return LoopTick(
            batch, states, tuple(event_from(m.topic, m.data) for m in events), faults, plan
        )


class ReplayControls:
    """The runtime as the API sees it in a replay: everything read, every request refused."""

    def __init__(self, runtime: RuntimeView) -> None:
        self._rt = runtime
        self.inner = runtime
        """The runtime itself: the replay's own requests go here."""
        self.spec = runtime.spec
        self.limits = runtime.limits
        self.force_trace = runtime.force_trace

    def submit(self, request: Request) -> Future[Outcome]:
        fut: Future[Outcome] = Future()
        fut.set_result(Outcome(False, self._rt.snapshot().state, CONTROLS_OFF))
        return fut

    @property
    def running(self) -> bool:
        return self._rt.running

    @property
    def scheduling(self) -> str:
        return self._rt.scheduling

    @property
    def event_seq(self) -> int:
        return self._rt.event_seq

    def snapshot(self) -> Snapshot:
        return self._rt.snapshot()

    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]:
        return self._rt.events_since(seq)

    def apex_history(self) -> list[tuple[float, float, float]]:
        return self._rt.apex_history()

    def period_stats(self) -> PeriodStats:
        return self._rt.period_stats()

    def reset_stats(self) -> None:
        self._rt.reset_stats()

    def start(self) -> None:
        self._rt.start()

    def close(self) -> None:
        self._rt.close()


def start_playback(runtime: RuntimeView) -> list[Future[Outcome]]:
    """Put the runtime (the one inside :class:`ReplayControls`) into bouncing, as the
    recorded run was: arm, then drop, the station's own requests, not an operator's;
    queued, so this may come before the runtime starts."""
    return [runtime.submit(Request(a, operator=False)) for a in (Action.ARM, Action.DROP)]
