"""The bouncing controller's parameters (:class:`BounceParams`), named as in the thesis.

One frozen pydantic model: each field's description gives its unit and why its default
is what it is; the blocks of ``app.bounce`` get their values from the bouncer
(``app.bounce.bouncer``), never from here directly.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.constants import G


class BounceParams(BaseModel):
    """Controller parameters, named as in the thesis. Each default says why."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["1d", "2d", "3d"] = Field(
        default="1d", description="1d: vertical bouncing (thesis ch. 3); 2d/3d: sideways (ch. 4)"
    )
    law: Literal["derived", "thesis"] = Field(
        default="derived",
        description="2D/3D impact law: derived (physics.md, reduces to the 1D law) or the "
        "thesis's eqs. 4.16-4.17, kept for comparison; 1D always uses eq. 3.15",
    )
    m_b: float = Field(default=0.057, gt=0.001, le=1.0, description="ball mass, kg (tennis ball)")
    r_b: float = Field(default=0.0335, gt=0.0, le=0.2, description="ball radius, m (tennis ball)")
    g: float = Field(default=G, gt=9.0, lt=10.5, description="gravity, m/s²")
    a_max: float = Field(
        default=20.0,
        gt=0.5,
        le=200.0,
        description="platform acceleration limit of the plan, m/s²; about 2 g reaches the "
        "thesis sweep's hardest case (0.25 m drop, 1 m reference) within +-0.1 m; the "
        "plant's own limit caps it",
    )
    v_max: float = Field(
        default=2.0, gt=0.05, le=10.0, description="platform velocity limit of the plan, m/s"
    )
    j_max: float = Field(
        default=1000.0,
        gt=1.0,
        le=1e6,
        description="platform jerk limit, m/s³: a_max is reached in 20 ms, slow against "
        "the contact yet gentle on the flexures and the sprung plate",
    )
    sigma: float = Field(
        default=0.01,
        gt=0.0,
        le=0.2,
        description="std of the impact-time prediction, s. 0.01 s in simulation (the "
        "prediction error there is a few ms); the thesis measured 0.0501 s on the robot",
    )
    k_sigma: float = Field(
        default=2.0, ge=0.0, le=5.0, description="constant-velocity window ±k·σ around the impact"
    )
    threshold: float = Field(
        default=1.0,
        gt=0.0,
        le=50.0,
        description="impact threshold on the baseline-corrected force, N. The thesis's "
        "5 N is for the robot's drifting torque estimate; the actuator noise (18.5 Nmm, "
        "~0.01 N at the platform) and the noise-free lumped plant allow 1 N, which keeps "
        "low late bounces (peaks of a few N) detectable and the start timing within a tick",
    )
    onset_level: float = Field(
        default=0.2,
        gt=0.0,
        le=50.0,
        description="force level that marks where a detected contact begins and ends, N "
        "(at most the threshold): 20x the robot's force noise, and a smooth rise crosses "
        "it within a fraction of a tick of its start",
    )
    force_sample: Literal["instant", "next", "previous"] = Field(
        default="next",
        description="what one force sample is: the force at its instant (a sampled "
        "signal; MuJoCo at one step a tick), or the mean over the tick after it (the "
        "station's simulators: lumped plants with contact substeps, the hexapod) or "
        "before it; sets where a contact begins and ends between samples",
    )
    pad: int = Field(
        default=5, ge=0, le=100, description="padding samples at both ends (thesis: 5)"
    )
    holdoff: float = Field(
        default=0.03,
        ge=0.0,
        le=0.5,
        description="hold-off after a contact's end, s: within it a new contact must exceed "
        "holdoff_threshold. The platform's return stroke after a hit is its hardest "
        "acceleration, and the model's inertia error and the sample jitter's rate error "
        "(both in proportion to it) leave up to ~2 N on the force estimate then "
        "(hexapod-1d-realistic); a ball back on the platform within 30 ms flew under 4 mm",
    )
    holdoff_threshold: float = Field(
        default=3.0,
        ge=0.0,
        le=50.0,
        description="impact threshold within the hold-off, N (at least the threshold)",
    )
    baseline_samples: int = Field(
        default=40, ge=1, le=2000, description="samples averaged for the baseline (thesis: 40)"
    )
    split_ratio: float = Field(
        default=0.6,
        gt=0.0,
        lt=1.0,
        description="double peak: a valley below this fraction of the first peak followed "
        "by a rise to valley/ratio splits the contact in two (merged bounces); one contact "
        "has a single peak, so any clear valley is a second contact",
    )
    e_init: float = Field(
        default=0.75,
        gt=0.05,
        le=1.0,
        description="COR before the first bounce (ITF type 2 tennis ball 0.728-0.762; "
        "thesis 3.2.1)",
    )
    cor_q: float = Field(
        default=0.01,
        ge=0.0,
        le=0.5,
        description="COR random-walk std per bounce (filter forgetting)",
    )
    cor_gate: float = Field(
        default=4.0, gt=0.0, description="COR outlier gate, standard deviations"
    )
    reference_height: float = Field(
        default=0.75, gt=0.05, le=3.0, description="wanted apex above the neutral contact height, m"
    )
    impulse_gain: float = Field(
        default=1.0,
        gt=0.05,
        le=20.0,
        description="measured impulse = gain x true impulse; 1 until a calibration sets it "
        "(the thesis's robot measured 31 % low)",
    )
    impulse_rel_sigma: float = Field(
        default=0.01,
        gt=0.0,
        le=1.0,
        description="relative std of the measured impulse (weights the forward prediction "
        "against the flight-time measurement)",
    )
    sigma_t: float = Field(
        default=0.0002,
        ge=0.0,
        le=0.05,
        description="contact-time jitter beyond the tick quantisation, s",
    )
    drop_rel_sigma: float = Field(
        default=0.02,
        gt=0.0,
        le=1.0,
        description="relative uncertainty of the operator's drop height",
    )
    v_terminal: float | None = Field(
        default=None,
        gt=1.0,
        description="terminal speed of the ball for the drag terms, m/s; None: no drag "
        "(free air ~22 m/s; much less in the 1D tube)",
    )
    mass_ratio: float = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        description="m_b / platform mass in the law; 0 because the online (apparent) COR "
        "already contains the platform's reaction (law.py)",
    )
    stroke_margin: float = Field(
        default=0.95, gt=0.1, le=1.0, description="fraction of the plant's stroke a plan may use"
    )
    lost_margin: float = Field(
        default=0.15,
        gt=0.0,
        le=5.0,
        description="no contact this long after the window's end: the ball is lost, s",
    )
    max_flight: float = Field(
        default=3.0,
        gt=0.1,
        le=10.0,
        description="a ball landing later than this after leaving "
        "is a new ball, not a late bounce, s",
    )
    contact_time_init: float = Field(
        default=0.015, gt=0.0, le=0.2, description="contact duration before one is measured, s"
    )
    min_flight: float = Field(
        default=0.004,
        ge=0.0,
        le=0.1,
        description="flights shorter than this (merged bounces) are not timed: the ball "
        "keeps its outgoing velocity",
    )
    tilt_max: float = Field(
        default=math.radians(11.5),
        gt=0.0,
        lt=1.0,
        description="platform tilt limit for sideways bouncing, rad (thesis table 4.1: "
        "11.5 deg); the plant's own limit caps it",
    )
    tilt_rate_max: float = Field(
        default=2.0, gt=0.0, le=50.0, description="tilt rate limit, rad/s (11.5 deg in 0.1 s)"
    )
    tilt_acc_max: float = Field(
        default=40.0, gt=0.0, le=5000.0, description="tilt acceleration limit, rad/s²"
    )
    tilt_jerk_max: float = Field(
        default=2000.0, gt=0.0, le=1e6, description="tilt jerk limit, rad/s³ (a_max in 20 ms)"
    )
    landing: Literal["alternate", "fixed", "circle"] = Field(
        default="alternate",
        description="landing references: alternate (thesis eq. 4.19, ±x_amplitude), a fixed "
        "point (target_x, target_y), or circle_points points on a circle in turn",
    )
    x_amplitude: float = Field(
        default=0.05, gt=0.0, le=0.2, description="alternating landing points ±x, m (thesis)"
    )
    target_x: float = Field(default=0.0, ge=-0.3, le=0.3, description="fixed landing x, m")
    target_y: float = Field(default=0.0, ge=-0.3, le=0.3, description="fixed landing y, m")
    circle_radius: float = Field(
        default=0.04, gt=0.0, le=0.2, description="landing circle radius, m (hexapod-3d)"
    )
    circle_points: int = Field(default=5, ge=2, le=36, description="points on the circle")
    sideways_impulse: Literal["normal", "measured"] = Field(
        default="normal",
        description="horizontal impulse of a sideways bounce: along the platform normal "
        "from the vertical impulse (frictionless contact; the normal is known from the "
        "encoders, the vertical impulse is the large, well-measured part), or the "
        "measured horizontal forces",
    )
    location_sigma: float = Field(
        default=0.0005,
        gt=0.0,
        le=0.1,
        description="std of the impact location from the moments, m (weights the "
        "horizontal flight-time measurement against the prediction): the simulated "
        "T-Flex's moments give 0.3 mm; 2 mm let the prediction dominate, and the "
        "horizontal velocity drifted on bounces in place",
    )
    tilt_compliance: Literal["learn", "off"] = Field(
        default="learn",
        description="sideways: learn how far the platform turns under the ball's "
        "off-centre push and command the tilt less that deflection (compliance.py), or "
        "take the commanded tilt as the one the impulse sees",
    )
    tilt_bias_gain: float = Field(
        default=0.2,
        ge=0.0,
        le=1.0,
        description="sideways: the integrator gain of the platform's tilt bias estimate "
        "(the fixed tilt the encoders cannot see, from the landing against its "
        "prediction; tilt_bias.py); 0: off",
    )
    tilt_bias_limit: float = Field(
        default=0.01,
        ge=0.0,
        le=0.1,
        description="plausibility limit of the tilt bias estimate, rad: the T-Flex's "
        "+-3 mrad joint offsets tilt its platform by up to ~6 mrad",
    )
    tilt_bias_gate: float = Field(
        default=0.02,
        gt=0.0,
        le=0.5,
        description="largest tilt bias step one landing may give, rad (larger: a merged "
        "or false contact, a knocked ball; left out)",
    )
    tilt_bias_reset: int = Field(
        default=20,
        ge=1,
        le=100000,
        description="bounces in a row at the plausibility limit after which the tilt bias "
        "estimate starts again from zero",
    )
    compliance_prior: float = Field(
        default=0.2,
        gt=0.0,
        le=100.0,
        description="prior std of the tilt compliance, rad/(N m s): a few times the "
        "simulated T-Flex's 0.05, so the first off-centre bounce sets it",
    )
    compliance_q: float = Field(
        default=0.005,
        ge=0.0,
        le=10.0,
        description="random walk of the tilt compliance per bounce, rad/(N m s) (10 % "
        "of the T-Flex's: it changes with the pose and the contact duration)",
    )
    compliance_noise: float = Field(
        default=1e-4,
        gt=0.0,
        le=0.1,
        description="std of one bounce's measured tilt deflection, rad (the linear "
        "model's misfit; the encoders resolve far less)",
    )
    normal_sigma: float = Field(
        default=3e-4,
        ge=0.0,
        le=0.1,
        description="std of the platform normal the impulse saw, rad (the tilt the "
        "encoders give, less how well its deflection during the contact is known): the "
        "horizontal impulse's uncertainty, ~2 mm/s for a 0.5 m apex",
    )
    hint_margin: float = Field(
        default=0.01, ge=0.0, le=1.0, description="added to the expected decision time, s"
    )
