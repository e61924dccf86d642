"""The lumped plants' parameters and the 1D plant's MJCF (thesis section 3.8.1, table 3.1).

:class:`LumpedParams` holds table 3.1's stiffnesses, dampings, masses and sizes, the step
and its substeps, the stroke and the drive; it refuses a parameter set whose explicit
step cannot resolve a spring or damper. :func:`common_template_values` fills what both
lumped MJCF templates share (``models/lumped_1d.xml``, ``models/lumped_2d.xml``),
:func:`model_xml_1d` the 1D template, :func:`build_model_1d` compiles it. The joint and
sensor names below are the ones the templates declare.
"""

from __future__ import annotations

import math
import string
from importlib import resources
from typing import Literal, Self

import mujoco
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.constants import G

MODEL_1D = "lumped_1d.xml"
JOINT_PLATE = "plate_z"
JOINT_BALL = "ball_z"
SENSOR_CONTACT = "contact_force"

SOLIMP = "0.0001 0.0001 0.001 0.5 2"
"""Constant impedance d = 1e-4: the contact force is then f = k_c pen + d_c pen_dot plus
d * m_eff * a0 (a0: the free relative acceleration), about 6e-5 N, far below any threshold."""

PARK_HEIGHT = 2.0
"""Where a lumped plant's reset parks the ball (m above the neutral surface): out of reach
of the platform's stroke, held at rest by the holder force, as in the tube above its top
pin hole."""

MAX_RATE_STEP = 0.5
"""The largest sqrt(k/m) * step and d/m * step a parameter set may have (see
:meth:`LumpedParams._resolvable`)."""


class LumpedParams(BaseModel):
    """The lumped 1D plant's parameters (thesis table 3.1; defaults: scenario ``thesis-1d``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    k_c: float = Field(
        default=3000.0, gt=0, le=1e6, description="contact stiffness ball-platform, N/m"
    )
    d_c: float = Field(default=3.0, ge=0, le=1e3, description="contact damping ball-platform, Ns/m")
    k_s: float = Field(
        default=2000.0, gt=0, le=1e7, description="stiffness between middle plate and plate, N/m"
    )
    d_s: float = Field(
        default=20.0, ge=0, le=1e5, description="damping between middle plate and plate, Ns/m"
    )
    m_p: float = Field(default=10.0, gt=0, le=1000, description="plate (platform) mass, kg")
    m_b: float = Field(default=0.057, gt=0, le=1, description="ball mass, kg (tennis ball)")
    r_b: float = Field(default=0.0335, gt=0, le=0.2, description="ball radius, m (tennis ball)")
    L_p: float = Field(default=0.8, gt=0, le=5, description="plate length (x), m")
    w_p: float = Field(default=0.4, gt=0, le=5, description="plate width (y), m")
    t_p: float = Field(default=0.01, gt=0, le=0.5, description="plate thickness, m")
    timestep: float = Field(
        default=1e-3, ge=1e-5, le=1e-2, description="simulation step = sample time, s"
    )
    substeps: int = Field(
        default=1,
        ge=1,
        le=100,
        description="MuJoCo steps per sample. 1: the thesis's 1 ms step, and the impulse sum "
        "is exactly m_b dv + m_b g T; 10: the contact integrated as the thesis's Simscape did "
        "(a fine step, sampled every timestep), COR within 0.3 % of the exact ODE; every tick "
        "costs N steps",
    )
    contact_substeps: int = Field(
        default=10,
        ge=1,
        le=100,
        description="steps per tick (times substeps) while the ball is in or near contact "
        "(gap <= 2 h v_approach + 1 mm at the tick's start); free flight stays at one "
        "step, and the contact starts on a step boundary (the step reaching the surface "
        "shortened). The sample's force is then the mean over the tick's steps, so the "
        "impulse sum stays exactly m_b dv + m_b g T. Measured on table 3.1's corners: the "
        "contact's COR -0.17 to -0.40 % from the exact ODE's at 10 (-0.08 to -0.20 % at "
        "20, +2 to +4 % at 1), its spread over 20 drops of 0.9-1.0 m (the contact starting "
        "anywhere on the 1 ms grid) <= 0.09 % (3.5-7 % at 1). Chosen 10: ~150 fine steps "
        "per contact. 1: off, the thesis's 1 ms step throughout",
    )
    stroke: float = Field(
        default=0.1, gt=0, le=1, description="platform (plate) travel +-, m (T-Flex z range)"
    )
    drive: Literal["feedforward", "direct"] = Field(
        default="feedforward",
        description="how the middle plate follows the platform setpoints. direct: the "
        "thesis's, the middle plate moves with the setpoint and the sprung plate rings; "
        "feedforward: the suspension inverted (sim/drive.py), as a servo with model "
        "feedforward does, so the plate itself follows the setpoint",
    )
    drive_travel: float = Field(
        default=0.3,
        gt=0,
        le=2,
        description="middle plate travel +-, m, with the feedforward drive: it leads the "
        "plate by m_p a / k_s (0.13 m at 20 m/s^2 on k_s = 1500 N/m)",
    )
    drive_omega: float = Field(
        default=20.0,
        ge=0,
        le=500,
        description="feedforward drive: rate (rad/s; 20 leaves the least ringing 0.3 s "
        "later, tests/test_sim_drive.py) at which each new setpoint horizon "
        "pulls the plate's actual deviation (the ringing a contact leaves) back to the path, "
        "critically damped; 0: feedforward only",
    )
    v_limit: float = Field(
        default=2.0,
        gt=0,
        le=20,
        description="platform velocity limit, m/s. Chosen, the thesis is silent: table 3.1's "
        "hardest case (drop 0.25 m, reference 1 m, COR 0.59) wants v_p = 1.97 m/s",
    )
    a_limit: float = Field(
        default=4 * G,
        gt=0,
        le=200,
        description="platform acceleration limit, m/s^2. Chosen: the thesis plans with "
        "a_max = g, but reaching 2 m/s inside +-0.1 m takes at least v^2/(2*0.1) = 20 m/s^2 "
        "up and as much to stop; 4 g leaves room for the constant-velocity window and "
        "is far below the T-Flex's 18 g",
    )

    @property
    def m_eff(self) -> float:
        """Effective (reduced) mass of the contact: 1 / (1/m_b + 1/m_p) = 1 / (J M^-1 J^T)."""
        return self.m_b * self.m_p / (self.m_b + self.m_p)

    def _rates(self) -> dict[str, float]:
        """Stiffness and damping rates (1/s) the step must resolve: sqrt(k/m), d/m."""
        return {
            "k_c": math.sqrt(self.k_c / self.m_eff),
            "d_c": self.d_c / self.m_eff,
            "k_s": math.sqrt(self.k_s / self.m_p),
            "d_s": self.d_s / self.m_p,
        }

    @model_validator(mode="after")
    def _resolvable(self) -> Self:
        """The explicit step must resolve every spring and damper: rate * step <= 0.5, i.e.
        at least ~6 steps per half period. Chosen: beyond it a 1 m drop gains energy (at
        k_c 1e5 N/m and 1 ms the ball climbs to 1.16 m); table 3.1's stiffest contact has
        0.30."""
        h = self.timestep / self.substeps
        for name, rate in self._rates().items():
            if rate * h > MAX_RATE_STEP:
                need = math.ceil(rate * self.timestep / MAX_RATE_STEP)
                what = "stiff" if name.startswith("k") else "damped"
                raise ValueError(
                    f"{name} = {getattr(self, name):g} is too {what} for a step of {h:g} s "
                    f"(rate x step {rate * h:.2f} > {MAX_RATE_STEP}); use substeps >= {need}"
                )
        return self


def xml_number(x: float) -> str:
    """A float as MJCF text that reads back as the same float (its shortest repr)."""
    return repr(float(x))


def common_template_values(p: LumpedParams) -> dict[str, str]:
    """The template values both lumped models share: step, gravity, the contact, the
    plate (a solid L_p x w_p x t_p) and the ball, the preload and the ball holder."""
    collision_half = max(p.t_p / 2, 2 * p.r_b)
    return {
        "timestep": xml_number(p.timestep / p.substeps),
        "g": xml_number(G),
        "solref_k": xml_number(-p.k_c / p.m_eff),
        "solref_d": xml_number(-p.d_c / p.m_eff),
        "solimp": SOLIMP,
        "collision_depth": xml_number(2 * collision_half),
        "collision_half": xml_number(collision_half),
        "half_length": xml_number(p.L_p / 2),
        "half_width": xml_number(p.w_p / 2),
        "plate_com": xml_number(-p.t_p / 2),
        "plate_ixx": xml_number(p.m_p * (p.w_p**2 + p.t_p**2) / 12),
        "plate_iyy": xml_number(p.m_p * (p.L_p**2 + p.t_p**2) / 12),
        "plate_izz": xml_number(p.m_p * (p.L_p**2 + p.w_p**2) / 12),
        "m_p": xml_number(p.m_p),
        "m_b": xml_number(p.m_b),
        "r_b": xml_number(p.r_b),
        "preload": xml_number(p.m_p * G),
        "holder_gain": xml_number(p.m_b * G),
    }


def model_xml_1d(p: LumpedParams) -> str:
    """The MJCF of the lumped 1D plant, the template ``models/lumped_1d.xml`` filled in."""
    text = resources.files("sim").joinpath("models", MODEL_1D).read_text()
    values = {**common_template_values(p), "k_s": xml_number(p.k_s), "d_s": xml_number(p.d_s)}
    return string.Template(text).substitute(values)


def build_model_1d(p: LumpedParams) -> mujoco.MjModel:
    """The lumped 1D plant's MuJoCo model, compiled from :func:`model_xml_1d`."""
    return mujoco.MjModel.from_xml_string(model_xml_1d(p))
