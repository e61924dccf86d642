"""The simulated T-Flex's parameters: world, ball, steps, contact, drag, plant faults,
sensors, servo.

Every name is settable per scenario (``--set name=value``); the defaults are the booth's
T-Flex with the tennis ball in the 1D tube and no fault. ``profile`` picks the world
(:mod:`sim.hexapod_world`): ``realistic`` draws the ball, the robot and the drive's signals
from ``seed``; ``nominal`` is the ideal plant the controller's model describes. A ball
parameter left unset (``None``) is the profile's: the nominal ball, or the drawn one.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PROFILE_DEFAULT: Literal["realistic", "nominal"] = "realistic"
"""The profile of a plant whose parameters do not name one: a world the controller does
not know exactly (the built-in scenarios name theirs; the golden figures' are nominal)."""


class HexapodParams(BaseModel):
    """Parameters of the simulated T-Flex (names settable as ``--set name=value``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    profile: Literal["realistic", "nominal"] = Field(
        default=PROFILE_DEFAULT,
        description="the world: realistic (ball, robot and the drive's signals drawn from "
        "seed, unknown to the controller) or nominal (the controller's own model)",
    )
    ball_draw: int = Field(
        default=0,
        ge=0,
        le=1_000_000,
        description="which ball of the seed's world (realistic): a ball swap takes another",
    )
    ball_mass: float | None = Field(
        default=None, ge=0.03, le=0.1, description="ball mass, kg (unset: the profile's)"
    )
    ball_cor: float | None = Field(
        default=None,
        gt=0.3,
        lt=0.98,
        description="ball's COR when new, sets the contact damping (unset: the profile's)",
    )
    ball: Literal["tube", "plate"] = Field(
        default="tube",
        description="tennis ball in the 1D tube (vertical guide) or on the open plate",
    )
    tick: float = Field(default=0.001, ge=0.0005, le=0.01, description="control/sample period, s")
    timestep: float = Field(
        default=0.001, ge=0.0001, le=0.01, description="physics step, s (a divisor of tick)"
    )
    contact_stiffness: float = Field(
        default=5000.0,
        gt=100,
        le=1e6,
        description="ball-plate contact stiffness, N/m: a ~10 ms contact (the thesis's "
        "Simscape contacts 2000-5000 N/m; 18 ms measured on the robot); stiffer contacts "
        "need a finer timestep (the contact's onset within a 1 ms step makes the COR "
        "jitter: std 1.2 % here, 1.7 % at 10 kN/m)",
    )
    contact_damping: float | None = Field(
        default=None,
        ge=0,
        le=100,
        description="ball-plate contact damping, Ns/m (unset: 3.15, COR 0.75, in the nominal "
        "profile; from the ball's COR otherwise)",
    )
    ball_cd: float | None = Field(
        default=None,
        ge=0,
        le=5,
        description="ball drag coefficient in free air (unset: 0.55 nominal, or drawn)",
    )
    tube_drag_cd: float = Field(
        default=0.0,
        ge=0,
        le=20,
        description="extra effective drag coefficient of the ball in the tube (loose "
        "piston; ~2.5 makes a 1 m apex ~10 % lower)",
    )
    tube_mass: float = Field(
        default=0.0,
        ge=0,
        le=3,
        description="fault: tube mass on the platform unknown to the model, kg",
    )
    tube_sway_hz: float = Field(
        default=6.0, gt=0.5, le=100, description="tube's sway frequency, Hz"
    )
    impulse_gain: float = Field(
        default=1.0,
        gt=0,
        le=2,
        description="fault: scale of the contact's effect on measured torques",
    )
    model_drift: float = Field(
        default=0.0, ge=-1, le=1, description="fault: drift of the sensed Fz (Mz 10 %), N/s"
    )
    latency: float = Field(
        default=0.0, ge=0, le=0.05, description="fault: sensor latency, s (ticks)"
    )
    encoder_resolution: float = Field(default=13e-9, ge=0, le=1e-3, description="rad")
    torque_resolution: float = Field(default=6e-3, ge=0, le=1, description="Nm")
    torque_noise: float = Field(default=18.5e-3, ge=0, le=1, description="Nm RMS")
    servo_bandwidth_hz: float = Field(default=60.0, gt=1, le=300, description="servo PD bandwidth")
    seed: int = Field(
        default=0, ge=0, description="sensor-noise seed; in the realistic profile the world's"
    )
    sample_jitter: float | None = Field(
        default=None,
        ge=0,
        le=2e-4,
        description="RMS jitter of the drive's sample instant, s (unset: 0 nominal, 5 us "
        "realistic)",
    )
    qd_filter_hz: float | None = Field(
        default=None,
        gt=10,
        le=5000,
        description="joint rates from the quantised encoders, low-passed at this cut-off, Hz "
        "(unset: the exact rate nominal, 1 kHz realistic)",
    )
    ff_every: int = Field(
        default=20,
        ge=1,
        le=100,
        description="servo feedforward: joint inertia and bias from the model every this "
        "many ticks (the reference acceleration enters every tick)",
    )
    lookahead_max: float = Field(
        default=0.5, gt=0, le=10, description="lookahead: most time computed per read, s"
    )

    @model_validator(mode="after")
    def _one_damping(self) -> HexapodParams:
        if self.contact_damping is not None and self.ball_cor is not None:
            raise ValueError("set contact_damping or ball_cor, not both (one gives the other)")
        return self
