"""The thesis's lumped 2D plant in MuJoCo (section 4.8.1, table 4.1, figure 4.2).

A middle plate with prescribed x, z and tilt; the plate above it on a spring-damper
``(k_s, d_s)`` at each edge; the ball free in x and z on the plate through the linear
spring-damper contact ``(k_c, d_c)``; no friction, no drag (``sim/models/lumped_2d.xml``).

Model (derived, see the MJCF; a = L_p / 2, small angles for the edge springs)::

    m_b x_b'' = f n_x                        m_b z_b'' = f n_z - m_b g
    m_p z_p'' = -f n_z + 2 k_s (z_m - z_p) + 2 d_s (zd_m - zd_p)        (+ m_p g preload)
    I_p th_p'' = M_contact + 2 a^2 k_s (th_m - th_p) + 2 a^2 d_s (thd_m - thd_p)
    x_p = x_m (a stiff link)          f = max(0, k_c pen + d_c pen_dot)

Measurement (sensing "wrench"): ``q`` the plate's pose ``[x_p, 0, z_p, 0, th_p, 0]``,
``qd`` its twist, ``tau`` the contact wrench on the platform ``[Fx, 0, Fz, 0, My, 0]`` in
world axes about the surface centre (as the T-Flex estimate in ``app.tflex``): the force
``-f n`` at the contact point ``r`` (relative to the surface centre), ``My = r_z Fx - r_x
Fz``. On the flat plate the impact location is ``x = My / -Fz``; tilted by ``th``,
``My = f x'`` with ``x'`` the distance along the plate and ``-Fz = f cos th``.

Sample convention (the wrench of a fine tick is the mean over its steps), contact
substeps, setpoints, limits, lookahead and rewind: as the 1D plant's (:mod:`sim.lumped`,
from :mod:`sim.lumped_base` and :mod:`sim.rollout`); the fine-tick predicate takes the
gap along the tilted plate's normal (:meth:`LumpedPlant2D._gap`). The prescribed axes
are x, z (stroke +-``stroke``, ``limit.stroke``) and the tilt ``ry`` (+-``tilt``,
``limit.tilt``).
"""

from __future__ import annotations

import math
import string
from importlib import resources

import mujoco
import numpy as np
from pydantic import Field

from app.plant import FloatArray, PlantSpec, PlatformLimits
from sim.lumped_base import LumpedPlantBase
from sim.lumped_model import (
    MAX_RATE_STEP,
    PARK_HEIGHT,
    LumpedParams,
    common_template_values,
    xml_number,
)

MODEL_2D = "lumped_2d.xml"
JOINTS_PLATE = ("plate_x", "plate_z", "plate_ry")
JOINTS_BALL = ("ball_x", "ball_z")
SENSOR_CONTACT = "contact"

X_LINK_HZ = 100.0
"""Natural frequency of the stiff x link standing in for the thesis's rigid x joint between
the plates (critically damped), at most: the explicit step resolves at most a rate of
MAX_RATE_STEP / step (80 Hz at 1 ms). Chosen: at 80 Hz it follows a 4 g middle plate
acceleration within m_p a / k_x = 0.16 mm (0.32 mm right after a 4 g acceleration step)
and a 10 N sideways contact force within 4 um."""


class Lumped2DParams(LumpedParams):
    """The lumped 2D plant's parameters (thesis table 4.1; defaults: scenario ``thesis-2d``)."""

    k_c: float = Field(
        default=1500.0, gt=0, le=1e6, description="contact stiffness ball-platform, N/m"
    )
    d_c: float = Field(default=1.0, ge=0, le=1e3, description="contact damping ball-platform, Ns/m")
    k_s: float = Field(
        default=1000.0, gt=0, le=1e7, description="stiffness of each edge spring, N/m"
    )
    d_s: float = Field(default=10.0, ge=0, le=1e5, description="damping of each edge damper, Ns/m")

    def _rates(self) -> dict[str, float]:
        """As the 1D plant's, with both edge springs in parallel in z (2 k_s / m_p) and in
        tilt (2 a^2 k_s / I_p = 6 k_s / m_p for the thin plate)."""
        rates = super()._rates()
        rates["k_s"] = math.sqrt(6 * self.k_s / self.m_p)
        rates["d_s"] = 6 * self.d_s / self.m_p
        return rates

    tilt: float = Field(
        default=math.radians(11.5),
        gt=0,
        le=math.radians(30),
        description="middle plate tilt limit +-, rad (thesis table 4.1: 11.5 deg)",
    )


def model_xml_2d(p: Lumped2DParams) -> str:
    """The MJCF of the lumped 2D plant, the template ``models/lumped_2d.xml`` filled in."""
    text = resources.files("sim").joinpath("models", MODEL_2D).read_text()
    a2 = (p.L_p / 2) ** 2
    w = min(2 * math.pi * X_LINK_HZ, MAX_RATE_STEP * p.substeps / p.timestep)
    values = {
        **common_template_values(p),
        "k_x": xml_number(p.m_p * w**2),
        "d_x": xml_number(2 * p.m_p * w),
        "k_z": xml_number(2 * p.k_s),
        "d_z": xml_number(2 * p.d_s),
        "k_ry": xml_number(2 * a2 * p.k_s),
        "d_ry": xml_number(2 * a2 * p.d_s),
    }
    return string.Template(text).substitute(values)


def build_model_2d(p: Lumped2DParams) -> mujoco.MjModel:
    """The lumped 2D plant's MuJoCo model, compiled from :func:`model_xml_2d`."""
    return mujoco.MjModel.from_xml_string(model_xml_2d(p))


class LumpedPlant2D(LumpedPlantBase):
    """The thesis's lumped 2D plant; implements :class:`app.plant.Plant`, sensing "wrench".

    The middle plate follows the setpoints' x, z and ry (tilt about y). See the module
    docstring for the measurement; ``lookahead``, ``chunk``, ``history`` as
    :class:`sim.lumped.LumpedPlant1D`.
    """

    _axes = (0, 2, 4)
    _limit_codes = ("limit.stroke", "limit.stroke", "limit.tilt")

    def __init__(
        self,
        params: Lumped2DParams | None = None,
        lookahead: bool = False,
        chunk: float = 0.25,
        history: float = 1.0,
    ) -> None:
        self.params = params if params is not None else Lumped2DParams()
        p = self.params
        model = build_model_2d(p)
        # the middle plate leads the sprung plate in z and tilt under the feedforward drive
        ff = p.drive == "feedforward"
        limit = np.array(
            [p.stroke, p.drive_travel if ff else p.stroke, 3 * p.tilt if ff else p.tilt]
        )
        super().__init__(
            model,
            p.timestep,
            p.substeps,
            p.contact_substeps,
            math.pi * math.sqrt(p.m_eff / p.k_c),  # the contact's half period
            limit,
            lookahead,
            chunk,
            history,
        )
        self._jp = np.array([model.jnt_qposadr[model.joint(n).id] for n in JOINTS_PLATE])
        self._vp = np.array([model.jnt_dofadr[model.joint(n).id] for n in JOINTS_PLATE])
        self._jb = np.array([model.jnt_qposadr[model.joint(n).id] for n in JOINTS_BALL])
        self._vb = np.array([model.jnt_dofadr[model.joint(n).id] for n in JOINTS_BALL])
        self._sc = int(model.sensor_adr[model.sensor(SENSOR_CONTACT).id])
        self._spec = PlantSpec(
            name="lumped-2d",
            tick=p.timestep,
            sensing="wrench",
            limits=PlatformLimits(
                stroke=(p.stroke, 0.0, p.stroke),
                tilt=p.tilt,
                velocity=p.v_limit,
                acceleration=p.a_limit,
            ),
            dofs=("x", "z", "ry"),
            can_drop_ball=True,
            lookahead=lookahead,
        )
        self.reset()

    def _suspension(self) -> dict[int, tuple[float, float, float]]:
        """z: both edge springs in parallel on the plate's mass; tilt: 2 a^2 k_s, 2 a^2 d_s
        on its inertia about y (module docstring). x is held by the stiff link."""
        p = self.params
        if p.drive == "direct":
            return {}
        a2 = (p.L_p / 2) ** 2
        i_y = float(self._m.body_inertia[self._m.body("plate").id][1])
        return {2: (2 * p.k_s, 2 * p.d_s, p.m_p), 4: (2 * a2 * p.k_s, 2 * a2 * p.d_s, i_y)}

    def _plate_dof(self, axis: int) -> tuple[int, int]:
        i = (0, 2, 4).index(axis)
        return int(self._jp[i]), int(self._vp[i])

    def _controls(self, u: FloatArray, ud: FloatArray, held: bool) -> FloatArray:
        # actuators: link_x, link_xd, spring_z, damper_z, spring_ry, damper_ry, holder
        c = np.empty((len(u), 7))
        c[:, 0:6:2] = u
        c[:, 1:6:2] = ud
        c[:, 6] = 1.0 if held else 0.0
        return c

    def _kinematics(
        self, qpos: FloatArray, qvel: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        n = qpos.shape[0]
        q = np.zeros((n, 6))
        qd = np.zeros((n, 6))
        for col, jp, vp in zip((0, 2, 4), self._jp, self._vp, strict=True):
            q[:, col] = qpos[:, jp]
            qd[:, col] = qvel[:, vp]
        ball = np.zeros((n, 3))
        ball_v = np.zeros((n, 3))
        ball[:, 0] = qpos[:, self._jb[0]]
        ball[:, 2] = qpos[:, self._jb[1]]
        ball_v[:, 0] = qvel[:, self._vb[0]]
        ball_v[:, 2] = qvel[:, self._vb[1]]
        return q, qd, ball, ball_v

    def _wrench(self, qpos: FloatArray, sens: FloatArray) -> tuple[FloatArray, FloatArray]:
        c = self._sc
        # contact sensor: found, force (normal, tangential x2), point (3), normal (3), world
        f = np.where(sens[:, c] > 0, sens[:, c + 1], 0.0)
        # the force -f n on the platform at the contact point r (relative to the surface
        # centre); the plane is x-z, so only My = r_z Fx - r_x Fz remains
        fx = -f * sens[:, c + 7]
        fz = -f * sens[:, c + 9]
        rx = sens[:, c + 4] - qpos[:, self._jp[0]]
        rz = sens[:, c + 6] - qpos[:, self._jp[1]]
        tau = np.zeros((len(f), 6))
        tau[:, 0] = fx
        tau[:, 2] = fz
        tau[:, 4] = np.where(f > 0, rz * fx - rx * fz, 0.0)
        return tau, f

    def _gap(self, qpos: FloatArray, qvel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """gap = (c - p) . n - r_b with c the ball centre, p the surface centre, n = (sin th,
        cos th) the plate normal (x-z plane); its rate (v_c - v_p) . n + (c - p) . n' with
        n' = th' (cos th, -sin th) (derived); an infinite gap beyond the plate's ends."""
        r_b = self.params.r_b
        th = qpos[:, self._jp[2]]
        s, co = np.sin(th), np.cos(th)
        rx = qpos[:, self._jb[0]] - qpos[:, self._jp[0]]
        rz = qpos[:, self._jb[1]] + r_b - qpos[:, self._jp[1]]
        vx = qvel[:, self._vb[0]] - qvel[:, self._vp[0]]
        vz = qvel[:, self._vb[1]] - qvel[:, self._vp[1]]
        thd = qvel[:, self._vp[2]]
        gap = rx * s + rz * co - r_b
        rate = vx * s + vz * co + thd * (rx * co - rz * s)
        # beyond the plate's ends (along it) no contact: a ball that left the plate stays
        # coarse
        off = np.abs(rx * co - rz * s) > self.params.L_p / 2 + r_b
        return np.where(off, np.inf, gap), -rate

    def _park(self) -> None:
        self._d.qpos[self._jb] = [0.0, PARK_HEIGHT]
        self._d.qvel[self._vb] = 0.0

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """Place the ball at rest, its lowest point ``height`` above the neutral surface
        at ``x``, and release it now. The 2D ball moves in x and z: ``y`` must be 0."""
        reach = self.params.L_p / 2 - self.params.r_b
        if not math.isfinite(height) or not 0.0 <= height <= 10.0:
            raise ValueError(f"drop height {height!r} m outside [0, 10] m")
        if not math.isfinite(x) or abs(x) > reach:
            raise ValueError(f"drop x {x!r} m outside the plate, +-{reach:.4g} m")
        if y != 0.0:
            raise ValueError(f"lumped-2d drops the ball at y = 0, not {y}")
        self._d.qpos[self._jb] = [x, height]
        self._d.qvel[self._vb] = 0.0
        self._held = False
        mujoco.mj_forward(self._m, self._d)
        self._restart_history()
        return True
