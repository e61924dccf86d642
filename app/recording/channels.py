"""The recording's channels: one topic a stream, each with a JSON schema that Foxglove and
rerun read, and the messages of one loop tick on them.

A message is a JSON object; its log time is the time it speaks of on the plant's clock
(a sample's time, an event's own instant), in nanoseconds. Streams:

- ``/plant/sample``: one sample of the plant at its full rate: ``q``, ``qd``, ``tau``;
- ``/platform/sensed``: the platform's pose, twist and contact wrench sensed from it;
- ``/platform/setpoint``: a plan as it left the guard, its time-tagged poses;
- ``/controller/<event>``: the controller's events (``app.bounce.events``), their own
  fields: impact start and end, apex, the bounce's estimates (backward, forward, COR and
  the plan decided), the ball lost;
- ``/station/fault``: a fault or warning, by code;
- ``/station/state`` and ``/operator/action``: the station's state and what the operator
  did (the live station records them);
- ``/truth/ball``, ``/truth/contact``, ``/truth/platform``: in simulation, the ball's
  position and velocity, the true contact force and the true platform pose.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator
from typing import Any

import numpy as np

from app.bounce.events import Apex, BounceEstimate, BouncerEvent, Impact, ImpactStart, Lost
from app.plant import Fault, PlatformStates, SampleBatch, SetpointHorizon

EVENT_TOPICS: dict[type, str] = {
    ImpactStart: "/controller/impact_start",
    Impact: "/controller/impact",
    Apex: "/controller/apex",
    BounceEstimate: "/controller/bounce_estimate",
    Lost: "/controller/lost",
}
"""The controller's events, a topic each."""

EVENT_TIME: dict[type, str] = {
    ImpactStart: "t_start",
    Impact: "t_end",
    Apex: "t",
    BounceEstimate: "t_o",
    Lost: "t",
}
"""The field that says when an event happened (its message's log time)."""

_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}
_VECTOR6 = {**_NUMBERS, "minItems": 6, "maxItems": 6}
_VECTOR3 = {**_NUMBERS, "minItems": 3, "maxItems": 3}


def _object(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


STREAM_SCHEMAS: dict[str, dict[str, Any]] = {
    "/plant/sample": _object(
        "tflex.PlantSample",
        {"t": {"type": "number"}, "q": _VECTOR6, "qd": _VECTOR6, "tau": _VECTOR6},
    ),
    "/platform/sensed": _object(
        "tflex.PlatformSensed",
        {"t": {"type": "number"}, "pose": _VECTOR6, "twist": _VECTOR6, "wrench": _VECTOR6},
    ),
    "/platform/setpoint": _object(
        "tflex.SetpointHorizon",
        {"t": _NUMBERS, "pose": {"type": "array", "items": _VECTOR6}},
    ),
    "/station/fault": _object(
        "tflex.Fault",
        {
            "t": {"type": "number"},
            "code": {"type": "string"},
            "message": {"type": "string"},
            "severity": {"type": "string"},
        },
    ),
    "/station/state": {"title": "tflex.StationState", "type": "object"},
    "/operator/action": {"title": "tflex.OperatorAction", "type": "object"},
    "/truth/ball": _object(
        "tflex.TruthBall", {"t": {"type": "number"}, "pos": _VECTOR3, "vel": _VECTOR3}
    ),
    "/truth/contact": _object(
        "tflex.TruthContact", {"t": {"type": "number"}, "force": {"type": "number"}}
    ),
    "/truth/platform": _object("tflex.TruthPlatform", {"t": {"type": "number"}, "pose": _VECTOR6}),
}


def _field_schema(tp: Any) -> dict[str, Any]:
    origin = typing.get_origin(tp)
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": ["number", "null"]}
    if tp is str:
        return {"type": "string"}
    if origin in (tuple, list) or tp is np.ndarray or origin is np.ndarray:
        return _NUMBERS
    if origin in (typing.Union, types.UnionType):
        return {}
    return _NUMBERS  # FloatArray and the like


def event_schema(cls: type) -> dict[str, Any]:
    """An event's schema from its dataclass fields (a float may be null: NaN or infinity)."""
    hints = typing.get_type_hints(cls)
    props = {f.name: _field_schema(hints[f.name]) for f in dataclasses.fields(cls)}
    return _object(f"tflex.{cls.__name__}", props)


SCHEMAS: dict[str, dict[str, Any]] = {
    **STREAM_SCHEMAS,
    **{topic: event_schema(cls) for cls, topic in EVENT_TOPICS.items()},
}
"""Every topic's JSON schema."""


def number(x: float) -> float | None:
    """A float as JSON carries it: NaN and infinity become null."""
    return x if math.isfinite(x) else None


def plain(value: Any) -> Any:
    """A field's value as JSON: arrays and tuples as lists, non-finite floats as null."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    if isinstance(value, float):
        return number(value)
    if isinstance(value, np.floating):
        return number(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


Message = tuple[str, float, dict[str, Any]]
"""(topic, time on the plant's clock in s, JSON object)."""


def event_message(ev: BouncerEvent) -> Message:
    cls = type(ev)
    data = {f.name: plain(getattr(ev, f.name)) for f in dataclasses.fields(ev)}
    return EVENT_TOPICS[cls], float(getattr(ev, EVENT_TIME[cls])), data


def fault_message(t: float, f: Fault) -> Message:
    return (
        "/station/fault",
        t,
        {"t": t, "code": f.code, "message": f.message, "severity": f.severity},
    )


def sample_messages(batch: SampleBatch, states: PlatformStates) -> Iterator[Message]:
    """Each sample of a batch, its sensed state and, in simulation, its truth."""
    ts = batch.t.tolist()
    q, qd, tau = batch.q.tolist(), batch.qd.tolist(), batch.tau.tolist()
    sensed = len(states) == len(batch)
    pose, twist, wrench = (states.pose.tolist(), states.twist.tolist(), states.wrench.tolist())
    tr = batch.truth
    for k, t in enumerate(ts):
        yield "/plant/sample", t, {"t": t, "q": q[k], "qd": qd[k], "tau": tau[k]}
        if sensed:
            yield (
                "/platform/sensed",
                t,
                {"t": t, "pose": pose[k], "twist": twist[k], "wrench": plain(wrench[k])},
            )
    if tr is not None:
        pos, vel = tr.ball_pos.tolist(), tr.ball_vel.tolist()
        force, ppose = tr.contact_force.tolist(), tr.platform_pose.tolist()
        for k, t in enumerate(ts):
            yield "/truth/ball", t, {"t": t, "pos": pos[k], "vel": vel[k]}
            yield "/truth/contact", t, {"t": t, "force": force[k]}
            yield "/truth/platform", t, {"t": t, "pose": ppose[k]}


def setpoint_message(plan: SetpointHorizon) -> Message:
    t0 = float(plan.t[0]) if len(plan.t) else 0.0
    return "/platform/setpoint", t0, {"t": plain(plan.t), "pose": plain(plan.pose)}
