"""What the station runtime needs of a control loop (:class:`StationLoop`, and what else a
loop may offer, each a protocol the runtime checks once), and what the API and the scene
see of a runtime (:class:`RuntimeView`)."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any, Protocol, runtime_checkable

from app.plant import Fault, Plant, PlantSpec, PlatformStates, SampleBatch, SetpointHorizon
from app.station.limits import OperatorLimits
from app.station.state import Outcome, Request
from app.station.telemetry import ForceTrace, Snapshot
from app.station.timing import PeriodStats, PhaseClock


class Tick(Protocol):
    """What the runtime reads of one loop iteration (:class:`app.station.loop.LoopTick`):
    the samples, the platform's states sensed from them, the controller's events, the
    faults, and the guarded plan issued (if any: the recorder keeps it)."""

    @property
    def batch(self) -> SampleBatch: ...
    @property
    def states(self) -> PlatformStates: ...
    @property
    def events(self) -> tuple[Any, ...]: ...
    @property
    def faults(self) -> tuple[Fault, ...]: ...
    @property
    def plan(self) -> SetpointHorizon | None: ...


class StationLoop(Protocol):
    """What the runtime needs of :class:`app.station.loop.ControlLoop`."""

    def step(self) -> Tick: ...
    def arm(self, drop_height: float) -> None: ...
    def drop(self) -> bool: ...
    def set_reference(self, h: float) -> None: ...
    def stop(self) -> None: ...


@runtime_checkable
class PlantLoop(Protocol):
    """A loop around a plant (:class:`~app.station.loop.ControlLoop`): the runtime asks the
    plant whether it paces the loop and counts a link's traffic."""

    plant: Plant


@runtime_checkable
class ResettableLoop(Protocol):
    """A loop that resets plant and controller (else a reset only stops it)."""

    def reset(self) -> None: ...


@runtime_checkable
class SidewaysLoop(Protocol):
    """A loop that takes the operator's mode and sideways target."""

    def set_mode(self, mode: str) -> None: ...
    def set_target(self, x: float) -> None: ...


@runtime_checkable
class PhaseTimedLoop(Protocol):
    """A loop that times its own blocks (sensing, detection, planning, guard, command)
    in a :class:`~app.station.timing.PhaseClock` the runtime reports with its own."""

    phases: PhaseClock


@runtime_checkable
class PhaseReportingLoop(Protocol):
    """A loop whose controller reports its own phase (``idle``, ``armed``, ...)."""

    @property
    def controller_phase(self) -> str: ...


class RuntimeView(Protocol):
    """What the API and the scene use of a runtime: :class:`~app.station.runtime.StationRuntime`
    in this process, or :class:`app.station.process.LoopProcess` for a loop in its own process."""

    spec: PlantSpec
    limits: OperatorLimits
    force_trace: ForceTrace

    @property
    def running(self) -> bool: ...
    @property
    def scheduling(self) -> str: ...
    @property
    def event_seq(self) -> int: ...
    def snapshot(self) -> Snapshot: ...
    def submit(self, request: Request) -> Future[Outcome]: ...
    def events_since(self, seq: int) -> tuple[list[dict[str, Any]], int]: ...
    def apex_history(self) -> list[tuple[float, float, float]]: ...
    def period_stats(self) -> PeriodStats: ...
    def reset_stats(self) -> None: ...
    def start(self) -> None: ...
    def close(self) -> None: ...
