"""The kiosk's attract mode on a simulator: while nobody operates the station, it drops
the ball and bounces it for a while, then waits, cycling the reference height.

Rules (issue "the booth experience"): a demo run starts only after the station has been
idle ``idle_ticks`` and no operator request (an action or a settings change) came in the
last ``quiet_ticks``; every operator request restarts that wait. A run uses its own
reference and drop height; when it ends (by itself, or because the operator acted) the
operator's settings are back, and an operator's settings change made during the run
applies to the operator's settings (:meth:`AttractMode.handover`).

:class:`AttractMode` decides when a demo run starts and ends; the runtime
(:class:`app.station.runtime.StationRuntime`) applies it through its state machine, as it
would the operator's requests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from app.station.limits import OperatorLimits
from app.station.state import OperatorSettings, StationState


@dataclass
class AttractPlan:
    """The kiosk's attract mode on a simulator: after ``idle_ticks`` idle, drop and bounce
    for ``run_ticks``, cycling the reference through ``references``."""

    idle_ticks: int
    run_ticks: int
    references: tuple[float, ...] = (0.5, 0.75, 0.35, 1.0)
    drop_height: float = 0.75
    quiet_ticks: int = 0
    """Ticks after an operator request during which attract mode stays off."""
    index: int = field(default=0)


class AttractMode:
    """Whether a demo run is on, since when, and until when the operator keeps it off."""

    def __init__(self, plan: AttractPlan | None) -> None:
        self.plan = plan
        self.active = False
        self.run_since = 0
        self.quiet_until = 0
        self.saved: OperatorSettings | None = None
        """The operator's settings while a demo run uses its own."""

    def operator_acted(self, ticks: int) -> None:
        """An operator request (any action or settings change) at tick ``ticks``: no demo
        run for the plan's quiet ticks from now."""
        self.quiet_until = ticks + (self.plan.quiet_ticks if self.plan else 0)

    def restore(self) -> OperatorSettings | None:
        """The run is over: the operator's settings saved at its start (None if none)."""
        self.active = False
        saved, self.saved = self.saved, None
        return saved

    @staticmethod
    def handover(
        demo: OperatorSettings, asked: OperatorSettings, operator: OperatorSettings
    ) -> OperatorSettings:
        """An operator's settings change made during a demo run: ``asked`` was built on the
        demo's settings, so the fields it changes from ``demo`` go onto ``operator``'s."""
        changed = {
            f.name: getattr(asked, f.name)
            for f in dataclasses.fields(asked)
            if getattr(asked, f.name) != getattr(demo, f.name)
        }
        return dataclasses.replace(operator, **changed)

    def starts_in(self, state: StationState, ticks: int, idle_since: int) -> int | None:
        """Ticks until the next demo run starts if nobody acts (None: none is coming)."""
        plan = self.plan
        if plan is None or self.active or state is not StationState.IDLE:
            return None
        return max(0, idle_since + plan.idle_ticks - ticks, self.quiet_until - ticks)

    def verdict(self, state: StationState, ticks: int) -> Literal["end", "abandon", "go on"]:
        """During a run: ``end`` it (the ball is lost, stopped, or it bounced long enough),
        ``abandon`` it (a fault or an e-stop: the state stays as it is), or ``go on``."""
        assert self.plan is not None
        over = ticks - self.run_since >= self.plan.run_ticks
        if state in (StationState.LOST, StationState.STOPPED) or (
            state is StationState.BOUNCING and over
        ):
            return "end"
        if state in (StationState.FAULT, StationState.ESTOP):
            return "abandon"
        return "go on"

    def next_run(
        self,
        state: StationState,
        ticks: int,
        idle_since: int,
        settings: OperatorSettings,
        limits: OperatorLimits,
    ) -> OperatorSettings | None:
        """The settings of a run that starts now (idle long enough, no operator lately),
        with the plan's next reference (the highest allowed where it is not), else None."""
        plan = self.plan
        if plan is None or not (
            state is StationState.IDLE
            and ticks - idle_since >= plan.idle_ticks
            and ticks >= self.quiet_until
        ):
            return None
        ref = plan.references[plan.index % len(plan.references)]
        plan.index += 1
        s = dataclasses.replace(settings, reference_height=ref, drop_height=plan.drop_height)
        if limits.check_reference(ref) is not None:
            s = dataclasses.replace(s, reference_height=limits.reference_max)
        self.active = True
        self.run_since = ticks
        self.saved = settings
        return s
