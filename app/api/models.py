"""The API's request and response models."""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from app.station.state import Mode
from app.station.telemetry import Snapshot
from app.station.timing import PeriodStats


def _encodable(text: str) -> str:
    """Text that is valid Unicode (JSON lets a string carry a lone surrogate)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError("must be valid Unicode text") from None
    return text


Text = Annotated[str, AfterValidator(_encodable)]


class LoginIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pin: Text = Field(min_length=1, max_length=32)


class LoginOut(BaseModel):
    token: str
    expires_in: float = Field(description="seconds the session stays valid")
    wrong_pins_last_hour: int = Field(0, description="at this station, from any address")


class PinReportOut(BaseModel):
    wrong_pins_last_hour: int = Field(description="at this station, from any address")
    refused_last_hour: int = Field(description="logins refused (429) while a limit held")
    logins_locked_for_s: float = Field(description="new logins refused for this long")


class SettingsIn(BaseModel):
    """Operator settings; a field left out keeps its value. Ranges depend on the plant and
    come from one table, :class:`~app.station.limits.OperatorLimits` (GET /api/info shows
    it): no bound is restated here; a value outside them is 422 naming the allowed range."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    mode: Mode | None = None
    drop_height: float | None = Field(None, description="m above the neutral platform")
    reference_height: float | None = Field(None, description="wanted apex, m")
    x_target: float | None = Field(None, description="2D landing target, m")


class SettingsOut(BaseModel):
    mode: Mode
    drop_height: float
    reference_height: float
    x_target: float


class FaultOut(BaseModel):
    code: str
    message: str
    severity: str


class LoopStatsOut(BaseModel):
    count: int
    mean_ms: float
    p50_ms: float
    p99_ms: float
    max_ms: float
    overruns: int
    compute_p99_ms: float
    scheduling: str

    @staticmethod
    def of(s: PeriodStats) -> LoopStatsOut:
        return LoopStatsOut(
            count=s.count,
            mean_ms=s.mean_ms,
            p50_ms=s.p50_ms,
            p99_ms=s.p99_ms,
            max_ms=s.max_ms,
            overruns=s.overruns,
            compute_p99_ms=s.compute_p99_ms,
            scheduling=s.scheduling,
        )


class StatusOut(BaseModel):
    state: str
    mode: str
    drop_height: float
    reference_height: float
    x_target: float
    bounces: int
    last_apexes: list[float]
    plant: str
    faults: list[FaultOut]
    allowed: list[str] = Field(description="the actions the current state accepts")
    attract: bool
    next_demo_s: float | None = Field(
        None, description="s until attract mode's next demo run if nobody acts (null: none)"
    )
    awaiting_pin: bool = Field(description="robot: armed, waiting for the first impact")
    plant_time: float
    seq: int
    link: dict[str, float] = Field(
        default_factory=dict,
        description="bridge to the robot: loss, latency, jitter, garbage and foreign "
        "datagrams, queue drops (empty on a simulator)",
    )

    @staticmethod
    def of(snap: Snapshot, plant: str) -> StatusOut:
        s = snap.settings
        return StatusOut(
            state=str(snap.state),
            mode=s.mode,
            drop_height=s.drop_height,
            reference_height=s.reference_height,
            x_target=s.x_target,
            bounces=snap.bounces,
            last_apexes=list(snap.last_apexes),
            plant=plant,
            faults=[
                FaultOut(code=f.code, message=f.message, severity=f.severity) for f in snap.faults
            ],
            allowed=list(snap.allowed),
            attract=snap.attract,
            next_demo_s=snap.next_demo_s,
            awaiting_pin=snap.awaiting_pin,
            plant_time=snap.plant_time,
            seq=snap.seq,
            link=dict(snap.link),
        )


class InfoOut(BaseModel):
    """What the pages need to know about the station and its plant. ``modes`` to
    ``x_target_max`` are the plant's :class:`~app.station.limits.OperatorLimits`, field
    for field: the pages take the operator's ranges from here."""

    plant: str
    can_drop_ball: bool
    modes: list[str]
    drop_heights: list[float]
    drop_min: float
    drop_max: float
    reference_min: float
    reference_max: float
    x_target_max: float
    viser_port: int | None
    boot_id: str
    telemetry_hz: float
    loop: LoopStatsOut
    http: dict[str, int] = Field(
        default_factory=dict,
        description="HTTP connections: open, waiting for a request, the limit, closed to "
        "make room (evicted), closed as too slow (timed_out)",
    )
    scene_input: dict[str, int] = Field(
        default_factory=dict,
        description="messages the 3D scene's clients sent that were dropped: malformed, "
        "refused (a share tunnel), and how many clients were logged",
    )


class ActionOut(BaseModel):
    accepted: bool
    state: str
