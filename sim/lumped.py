"""The thesis's lumped 1D plant in MuJoCo (section 3.8.1, table 3.1, figure 3.3).

A prescribed middle plate, a plate of mass ``m_p`` on a spring-damper ``(k_s, d_s)`` above
it, and a ball on the plate through a linear spring-damper contact ``(k_c, d_c)`` in the
thesis's units (N/m, Ns/m); no friction, no drag. The measurement is the contact force, as
from the thesis's Simscape contact block; the platform pose is the plate's, exactly known.

Model (derived, see ``sim/models/lumped_1d.xml``)::

    m_b z_b'' = f - m_b g
    m_p z_p'' = -f + k_s (z_m - z_p) + d_s (zd_m - zd_p)          (preload m_p g cancels gravity)
    f = max(0, k_c pen + d_c pen_dot),  pen = z_p - z_b            (z_b: ball centre - r_b)

Sample convention: sample ``k`` is the state at ``t_k = k * timestep`` and the contact
force acting over the tick from ``t_k`` to ``t_{k+1}``: on a coarse tick the force that
the state at ``t_k`` produces, on a fine tick the mean over the tick's steps. So
``sum(f) * timestep == m_b * (v_after - v_before) + m_b * g * n * timestep`` exactly over
a contact of ``n`` samples. Samples start at ``t_1``, one per ``timestep``.

Where the pieces are: the parameters and the MJCF in :mod:`sim.lumped_model`, the
setpoint schedule in :mod:`sim.schedule`, the ticks (coarse in flight, fine in or near
contact, the contact's start on a step boundary) in :mod:`sim.rollout`, what both lumped
plants share (the drive, commands, rewinds, paced and lookahead reads) in
:mod:`sim.lumped_base`, the speed figures in :mod:`sim.lumped_bench`.

The middle plate follows the setpoint ``z`` (and its twist as ``zd_m``), interpolated
linearly between setpoints and held after the last; the stroke +-``stroke`` is enforced
here too (clamped, reported as ``limit.stroke``). The 1D plant steps its coarse
lookahead ticks with the flight model, and rolls a coarse stretch out only to about
where the ball is foreseen near the plate's wanted path
(:meth:`LumpedPlant1D._coarse_rows`), not to the end of the read.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from app.constants import G
from app.plant import FloatArray, PlantSpec, PlatformLimits, SetpointHorizon
from sim.lumped_base import LumpedPlantBase
from sim.lumped_bench import bare_steps_per_second
from sim.lumped_model import (
    JOINT_BALL,
    JOINT_PLATE,
    MAX_RATE_STEP,
    MODEL_1D,
    PARK_HEIGHT,
    SENSOR_CONTACT,
    SOLIMP,
    LumpedParams,
    build_model_1d,
    common_template_values,
    model_xml_1d,
    xml_number,
)
from sim.rollout import (
    FINE_TICKS,
    FLIGHT_DISABLE,
    FSTATE,
    NEAR_GAP,
    TOUCH_DEPTH,
    tick_mean,
    weighted_sum,
)
from sim.schedule import tick_grid

COARSE_MARGIN = 0.01
"""m added to the fine-tick predicate's margin when a coarse stretch foresees the ball's
approach against the wanted plate path (:meth:`LumpedPlant1D._coarse_rows`): the plate
follows that path to a few mm (its ringing after a contact, the drive's lag)."""

COARSE_MIN_TICKS = 8
"""The fewest ticks a foreseen coarse stretch rolls out: a plate lagging its path by more
than the margin then costs a few more, short stretches, not one per tick."""

COARSE_PAST = 6
"""Ticks a foreseen coarse stretch rolls past the first tick foreseen near: the margin
foresees the ball 2-3 ticks early (1 cm at 3-5 m/s), so the stretch itself mostly
reaches the near state and ends there, without a second, unforeseen stretch."""

COARSE_SHORT = 40
"""Rows up to which a coarse stretch is rolled out whole, unforeseen (40 steps of the
flight model take about as long as foreseeing them)."""


class LumpedPlant1D(LumpedPlantBase):
    """The thesis's lumped 1D plant; implements :class:`app.plant.Plant`, sensing "wrench".

    ``q`` is the plate's pose ``[0, 0, z_p, 0, 0, 0]`` relative to neutral, ``qd`` its twist,
    ``tau`` the contact wrench on the platform ``[0, 0, -F_c, 0, 0, 0]`` (the ball pushes
    the platform down). ``lookahead``: compute many ticks per read in C (headless).
    ``chunk``: ticks per lookahead read without ``until`` (s). ``history``: how far back a
    command may rewind (s).
    """

    _axes = (2,)
    _limit_codes = ("limit.stroke",)
    _flight_model = True

    def __init__(
        self,
        params: LumpedParams | None = None,
        lookahead: bool = False,
        chunk: float = 0.25,
        history: float = 1.0,
    ) -> None:
        self.params = params if params is not None else LumpedParams()
        p = self.params
        model = build_model_1d(p)
        travel = p.drive_travel if p.drive == "feedforward" else p.stroke
        super().__init__(
            model,
            p.timestep,
            p.substeps,
            p.contact_substeps,
            math.pi * math.sqrt(p.m_eff / p.k_c),
            np.array([travel]),
            lookahead,
            chunk,
            history,
        )
        self._jp = model.jnt_qposadr[model.joint(JOINT_PLATE).id]
        self._jb = model.jnt_qposadr[model.joint(JOINT_BALL).id]
        self._vp = model.jnt_dofadr[model.joint(JOINT_PLATE).id]
        self._vb = model.jnt_dofadr[model.joint(JOINT_BALL).id]
        self._sf = model.sensor_adr[model.sensor(SENSOR_CONTACT).id]
        # the same joints' columns in a full state (for :meth:`_gap_at`)
        q0, v0 = self._qs.start, self._vs.start
        self._sjp, self._sjb = q0 + int(self._jp), q0 + int(self._jb)
        self._svp, self._svb = v0 + int(self._vp), v0 + int(self._vb)
        self._spec = PlantSpec(
            name="lumped-1d",
            tick=p.timestep,
            sensing="wrench",
            limits=PlatformLimits(
                stroke=(0.0, 0.0, p.stroke), tilt=0.0, velocity=p.v_limit, acceleration=p.a_limit
            ),
            dofs=("z",),
            can_drop_ball=True,
            lookahead=lookahead,
        )
        self.reset()

    def _suspension(self) -> dict[int, tuple[float, float, float]]:
        p = self.params
        return {} if p.drive == "direct" else {2: (p.k_s, p.d_s, p.m_p)}

    def _plate_dof(self, axis: int) -> tuple[int, int]:
        return int(self._jp), int(self._vp)

    def command(self, horizon: SetpointHorizon) -> None:
        super().command(horizon)
        foresees = self._lookahead and self._engine.flight  # paced: one tick a read
        if foresees and len(horizon) and np.isfinite(horizon.pose[:, 2]).all():
            # the wanted plate path, only to foresee contacts (:meth:`_coarse_rows`)
            k0, ticks, on_grid = tick_grid(self._h, horizon.t)
            z = horizon.pose[:, 2].clip(-self.params.stroke, self.params.stroke)
            # on the tick grid the horizon is its own interpolation (np.interp's values there)
            path = z if on_grid else np.interp(ticks, horizon.t, z) if len(ticks) else z[-1:]
            self._path: tuple[int, FloatArray] = (k0, path)

    def reset(self) -> None:
        self._path = (0, np.zeros(1))
        super().reset()

    def _coarse_rows(self, s: FloatArray, k: int, rows: int) -> int:
        """Rows up to the tick before the ball is foreseen near the plate: its free fall
        (semi-implicit Euler, as stepped: ``z_m = z + m h v - g h^2 m (m + 1) / 2``)
        against the wanted plate path plus :data:`COARSE_MARGIN`, from its apex on; at
        least :data:`COARSE_MIN_TICKS` ticks. A held ball, a stretch of at most
        :data:`COARSE_SHORT` rows, or one never foreseen near rolls everything. (The path
        is kept by :meth:`command` only where coarse stretches are stepped this way.)"""
        if self._held or rows <= COARSE_SHORT:
            return rows  # a short stretch: foreseeing would cost more than it saves
        h = self._h
        z, v = s.item(self._sjb), s.item(self._svb)
        k0, path = self._path
        window = path[max(k - k0, 0) : k - k0 + rows]
        top = float(window.max()) if len(window) else float(path[-1])
        # no tick before the ball, falling, passes the path's highest point plus every
        # margin can be near (continuous fall, less a tick for the discrete one)
        v_top = math.sqrt(v * v + 2 * G * max(z - top, 0.0))
        reach = top + 2 * h * v_top + NEAR_GAP + COARSE_MARGIN
        disc = v * v + 2 * G * (z - reach)
        m_lo = max(int((v + math.sqrt(disc)) / (G * h)) - 2, 1) if disc > 0 else 1
        if m_lo >= rows:
            return rows
        # tick by tick from m_lo: the first one foreseen near is mostly a few ticks on (3-37
        # in the thesis sweep, median 10), fewer operations than on arrays of all the rows
        last = len(path) - 1
        for m in range(m_lo, rows):
            if m * G * h < v:
                continue  # before the apex: a ball leaving the plate is not landing
            ball = z + m * h * v - G * h * h * m * (m + 1) / 2
            wanted = path.item(min(max(k - k0 + m, 0), last))  # held at the path's ends
            if ball - wanted <= 2 * h * abs(v - G * h * m) + NEAR_GAP + COARSE_MARGIN:
                # the state of tick k + m (the end of row m - 1) foreseen near
                return min(rows, max(m + COARSE_PAST, COARSE_MIN_TICKS + 1))
        return rows

    def _controls(self, u: FloatArray, ud: FloatArray, held: bool) -> FloatArray:
        # actuators: spring (ctrl z_m), damper (ctrl zd_m), holder (1: ball held)
        c = np.empty((len(u), 3))
        c[:, 0] = u[:, 0]
        c[:, 1] = ud[:, 0]
        c[:, 2] = 1.0 if held else 0.0
        return c

    def _kinematics(
        self, qpos: FloatArray, qvel: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        n = qpos.shape[0]
        q = np.zeros((n, 6))
        qd = np.zeros((n, 6))
        q[:, 2] = qpos[:, self._jp]
        qd[:, 2] = qvel[:, self._vp]
        ball = np.zeros((n, 3))
        ball_v = np.zeros((n, 3))
        ball[:, 2] = qpos[:, self._jb]
        ball_v[:, 2] = qvel[:, self._vb]
        return q, qd, ball, ball_v

    def _wrench(self, qpos: FloatArray, sens: FloatArray) -> tuple[FloatArray, FloatArray]:
        f = sens[:, self._sf].copy()
        tau = np.zeros((len(f), 6))
        tau[:, 2] = -f
        return tau, f

    def _gap(self, qpos: FloatArray, qvel: FloatArray) -> tuple[FloatArray, FloatArray]:
        # the ball joint is its lowest point, the plate joint its surface (both from neutral)
        gap = qpos[:, self._jb] - qpos[:, self._jp]
        return gap, qvel[:, self._vp] - qvel[:, self._vb]

    def _gap_at(self, s: FloatArray) -> tuple[float, float]:
        """:meth:`_gap` of one full state, in Python floats (the same operations)."""
        return s.item(self._sjb) - s.item(self._sjp), s.item(self._svp) - s.item(self._svb)

    def _park(self) -> None:
        self._d.qpos[self._jb] = PARK_HEIGHT
        self._d.qvel[self._vb] = 0.0

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """Place the ball at rest, its lowest point ``height`` above the neutral surface,
        and release it now. The 1D ball moves in z only: ``x`` and ``y`` must be 0."""
        if not math.isfinite(height) or not 0.0 <= height <= 10.0:
            raise ValueError(f"drop height {height!r} m outside [0, 10] m")
        if x != 0.0 or y != 0.0:
            raise ValueError(f"lumped-1d drops the ball at x = y = 0, not ({x}, {y})")
        self._d.qpos[self._jb] = height
        self._d.qvel[self._vb] = 0.0
        self._held = False
        mujoco.mj_forward(self._m, self._d)
        self._restart_history()
        return True


__all__ = [
    "COARSE_MARGIN",
    "COARSE_MIN_TICKS",
    "COARSE_PAST",
    "COARSE_SHORT",
    "FINE_TICKS",
    "FLIGHT_DISABLE",
    "FSTATE",
    "JOINT_BALL",
    "JOINT_PLATE",
    "MAX_RATE_STEP",
    "MODEL_1D",
    "NEAR_GAP",
    "PARK_HEIGHT",
    "SENSOR_CONTACT",
    "SOLIMP",
    "TOUCH_DEPTH",
    "G",
    "LumpedParams",
    "LumpedPlant1D",
    "LumpedPlantBase",
    "bare_steps_per_second",
    "build_model_1d",
    "common_template_values",
    "model_xml_1d",
    "tick_mean",
    "weighted_sum",
    "xml_number",
]
