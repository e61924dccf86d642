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
the state at ``t_k`` produces (MuJoCo's semi-implicit Euler applies it over the step), on
a fine tick the mean over the tick's steps. So ``sum(f) * timestep == m_b * (v_after -
v_before) + m_b * g * n * timestep`` exactly over a contact of ``n`` samples. Samples
start at ``t_1``, one per ``timestep``.

Steps (derived; measured in the tests): a tick is one MuJoCo step of ``timestep /
substeps``, ``substeps`` times (coarse), or, when the state at its start has the ball in
or near contact (gap to the surface along the plate normal <= 2 h max(0, approach speed)
+ 1 mm, :data:`NEAR_GAP`), ``substeps * contact_substeps`` steps of a model copy with the
step divided by ``contact_substeps`` (fine). In the tick where the ball reaches the
surface, the step that reaches it is shortened to end just inside (:data:`TOUCH_DEPTH`)
and the rest of the tick split evenly, so the contact starts on a step boundary and its
damping force misses no fraction of a step. Free flight stays at the 1 ms step; the
contact's COR is the exact ODE's within 0.5 % and independent of where the contact
starts on the 1 ms grid (at 1 ms throughout it scatters by 3.5-7 % over 20 drops of
0.9-1.0 m). The 1 ms flight itself (semi-implicit Euler) lowers the apex COR
sqrt(apex / drop) by g h (1/v_in + 1/v_out) / 2, 0.27 % for a 1 m drop (derived). The
predicate and the shortened step depend only on the tick's start state, so paced and
lookahead runs are identical. With ``substeps`` N > 1 a coarse tick's force is the one
of its start state only (the thesis's Simscape: a fine integration, a force sampled
every 1 ms), and the impulse sum is a sampled integral there.

The middle plate follows the setpoint ``z`` (and its twist as ``zd_m``), interpolated
linearly between setpoints and held after the last; the stroke +-``stroke`` is enforced
here too (clamped, reported as ``limit.stroke``). In lookahead mode :meth:`read` computes
many ticks at once in C (``mujoco.rollout``): coarse to the end of the read, cut at the
first near start state, from there fine until a start state is no longer near, then
coarse again. A command that starts at or before a sample already handed out rewinds to
the saved state one tick before it, so a lookahead run sees exactly what a paced run
(one tick per read, also in C) sees. The 1D plant steps its coarse lookahead ticks with
a copy of the model that has collision, constraint solver and sensors off: those ticks
start clear of the plate and the contact force in them is 0, so the states are the same
bits, 25 % sooner; a coarse stretch is rolled out only to about where the ball is foreseen
near the plate's wanted path (:meth:`LumpedPlant1D._coarse_rows`), not to the end of the
read.
"""

from __future__ import annotations

import copy
import math
import string
import time
from importlib import resources
from typing import Any, Literal, Self

import mujoco
import mujoco.rollout
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.constants import G
from app.plant import (
    POSE_AXES,
    Fault,
    FloatArray,
    PlantSpec,
    PlatformLimits,
    SampleBatch,
    SetpointHorizon,
    Truth,
)
from sim.drive import DriveState, suspension_lead

"""Gravity, m/s^2 (physics.md's notation; MuJoCo's default too)."""

BoolArray = NDArray[np.bool_]

MODEL_1D = "lumped_1d.xml"
JOINT_PLATE = "plate_z"
JOINT_BALL = "ball_z"
SENSOR_CONTACT = "contact_force"

SOLIMP = "0.0001 0.0001 0.001 0.5 2"
"""Constant impedance d = 1e-4: the contact force is then f = k_c pen + d_c pen_dot plus
d * m_eff * a0 (a0: the free relative acceleration), about 6e-5 N, far below any threshold."""

PARK_HEIGHT = 2.0
"""Where :meth:`reset` parks the ball (m above the neutral surface): out of reach of the
platform's stroke, held at rest by the holder force, as in the tube above its top pin hole."""

FSTATE = mujoco.mjtState.mjSTATE_FULLPHYSICS.value

NEAR_GAP = 1e-3
"""The fine-tick predicate's margin, m: a tick is integrated fine when its start state has
the ball within 2 h max(0, v_approach) + NEAR_GAP of the plate surface (along its normal).
The 2 h covers the tick and one more; the margin the relative acceleration over a tick
(a h^2 / 2 = 0.2 mm at 40 g and 1 ms) and leaves the contact's end a little fine tail
(a ball leaving at 3 m/s clears 1 mm in 0.3 ms). Chosen: contacts never start or end
inside a coarse tick, and free flight stays coarse."""

TOUCH_DEPTH = 1e-6
"""How far inside the surface (m) the shortened step at a contact's start ends: deep enough
that the contact is found despite the < 1e-8 m error of the step's prediction, shallow
enough that the contact impulse it misses, d_c TOUCH_DEPTH, is 1e-5 of a bounce's."""

FLIGHT_DISABLE = (
    mujoco.mjtDisableBit.mjDSBL_CONTACT
    | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    | mujoco.mjtDisableBit.mjDSBL_SENSOR
)
"""What the flight model (coarse ticks, with fine ticks in use) switches off: collision,
the constraint solver and the sensors; its ticks' contact force is 0 by construction."""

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

FINE_TICKS = 32
"""The most ticks of one fine rollout piece. A piece is sized to what it likely covers:
from a free state up to the tick of the predicted touch (gap / approach speed), in
contact the contact's half period pi sqrt(m_eff / k_c) plus 2 ticks (9-15 ms of table
3.1); a resting ball continues piece by piece. Results do not depend on the sizes (each
tick depends on its start state only), the cost does: fine steps past the piece's use are
thrown away."""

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
    return mujoco.MjModel.from_xml_string(model_xml_1d(p))


def tick_mean(x: FloatArray, n_sub: int) -> FloatArray:
    """Means of consecutive blocks of ``n_sub`` rows. Every column is summed in the same
    order, so columns that are exact negatives (the wrench's -f beside the force, stacked
    in one array) stay exact negatives."""
    result: FloatArray = x.reshape(-1, n_sub, x.shape[1]).sum(axis=1) / n_sub
    return result


def weighted_sum(x: FloatArray, w: FloatArray) -> FloatArray:
    """sum_i w_i x_i over the rows, as one row (every column in the same order, as
    :func:`tick_mean`)."""
    result: FloatArray = (x * w[:, None]).sum(axis=0)[None, :]
    return result


class LumpedPlantBase:
    """What the lumped plants share: setpoint schedule, limit clamp, paced and lookahead
    stepping, rewind. Subclasses name the prescribed axes and map setpoints to controls
    and MuJoCo states to samples.

    ``_axes``: indices into the pose ``[x, y, z, rx, ry, rz]`` that the middle plate
    follows; ``_limit_codes``: the fault code of each axis's limit.
    """

    _axes: tuple[int, ...] = ()
    _limit_codes: tuple[str, ...] = ()
    _spec: PlantSpec
    _flight_model = False
    """Step coarse ticks with the flight model (see ``__init__``): for plants whose only
    contact is the ball on the plate's top face, guarded by the fine-tick predicate."""

    def __init__(
        self,
        model: mujoco.MjModel,
        tick: float,
        substeps: int,
        contact_substeps: int,
        contact_time: float,
        limit: FloatArray,
        lookahead: bool,
        chunk: float,
        history: float,
    ) -> None:
        if chunk <= 0 or history <= 0:
            raise ValueError(f"chunk {chunk} s and history {history} s must be positive")
        self._m = model
        self._d = mujoco.MjData(model)
        self._h = tick
        self._ns = substeps
        # the fine model: the same model at a step contact_substeps times shorter
        self._nf = substeps * contact_substeps
        self._mf = copy.deepcopy(model)
        self._mf.opt.timestep = model.opt.timestep / contact_substeps
        if self._flight_model:
            # one frictionless contact: projected Gauss-Seidel solves it as exactly as
            # Newton (states within 1e-14) in 12 % less time per step
            self._mf.opt.solver = mujoco.mjtSolver.mjSOL_PGS
        self._df = mujoco.MjData(self._mf)
        self._ma = copy.deepcopy(self._mf)  # for the shortened steps at a contact's start
        # the flight model: coarse ticks start clear of the plate (the fine-tick predicate)
        # and are kept only up to the first near start state, so no contact can arise in
        # them; the same model with collision, constraint solver and sensors switched off
        # steps them 25 % faster to the same bits (test_lookahead_equals_paced_with_rewind:
        # the paced plant steps the full model)
        self._mc = model
        if self._nf > self._ns and self._flight_model:
            self._mc = copy.deepcopy(model)
            self._mc.opt.disableflags |= FLIGHT_DISABLE
        self._contact_ticks = min(FINE_TICKS, math.ceil(contact_time / tick) + 2)
        self._lookahead = lookahead
        self._chunk_ticks = max(1, round(chunk / tick))
        self._history_ticks = max(2, round(history / tick))
        self._nstate = mujoco.mj_stateSize(model, FSTATE)
        self._qpos0 = 1
        self._qvel0 = 1 + model.nq
        # a full state's qpos and qvel columns; the fine step (s)
        self._qs = slice(self._qpos0, self._qpos0 + model.nq)
        self._vs = slice(self._qvel0, self._qvel0 + model.nv)
        self._dt_fine = float(self._mf.opt.timestep)
        # both modes integrate in C (one tick per read when paced)
        self._runner: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(nthread=0)
        self._hi = np.asarray(limit, dtype=np.float64)
        self._lo = -self._hi
        self._k = 0
        self._held = True
        self._faults: list[Fault] = []
        # saved states for rewinds: chunks (first tick, states of consecutive ticks)
        self._hist: list[tuple[int, FloatArray]] = []
        self._clear_schedule()

    # --- subclass hooks ----------------------------------------------------------------
    @property
    def spec(self) -> PlantSpec:
        return self._spec  # set by the subclass's constructor

    def _controls(self, u: FloatArray, ud: FloatArray, held: bool) -> FloatArray:
        raise NotImplementedError

    def _kinematics(
        self, qpos: FloatArray, qvel: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Rows of MuJoCo positions and velocities -> platform pose q, twist qd, ball
        position and velocity (the truth)."""
        raise NotImplementedError

    def _wrench(self, qpos: FloatArray, sens: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rows of positions and the sensors they produce -> the contact wrench on the
        platform (n, 6) and the contact force (n,)."""
        raise NotImplementedError

    def _gap(self, qpos: FloatArray, qvel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rows -> the ball's gap to the plate surface along its normal (m, negative in
        contact) and the approach speed (m/s, positive closing)."""
        raise NotImplementedError

    def _park(self) -> None:
        raise NotImplementedError

    # --- state ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Plant time of the last sample handed out (0 after reset)."""
        return self._k * self._h

    @property
    def model(self) -> mujoco.MjModel:
        return self._m

    def _state(self) -> FloatArray:
        s = np.empty(self._nstate)
        mujoco.mj_getState(self._m, self._d, s, FSTATE)
        return s

    def _restart_history(self) -> None:
        self._hist = [(self._k, self._state()[None, :])]

    @property
    def _hist0(self) -> int:
        """The earliest tick a rewind can reach."""
        return self._hist[0][0] if self._hist else self._k

    def _rewind(self, j: int) -> bool:
        """Restore the saved state of tick ``j``; False if it is not saved."""
        for i in range(len(self._hist) - 1, -1, -1):
            k0, states = self._hist[i]
            if k0 <= j < k0 + len(states):
                mujoco.mj_setState(self._m, self._d, states[j - k0], FSTATE)
                self._hist = [*self._hist[:i], (k0, states[: j - k0 + 1])]
                self._k = j
                return True
        return False

    def _clear_schedule(self) -> None:
        na = len(self._axes)
        self._u0 = 0  # tick of the first stored setpoint row
        self._u = np.zeros((0, na))  # middle plate setpoints per tick, clamped
        self._ud = np.zeros((0, na))  # their rates
        self._clamped = np.zeros((0, na), dtype=bool)
        self._hold = np.zeros(na)  # after the last row

    def reset(self) -> None:
        """Platform at neutral, ball parked at rest away from the plate, time 0, no faults."""
        mujoco.mj_resetData(self._m, self._d)
        self._drives: dict[int, DriveState] = {}
        self._k = 0
        self._held = True
        self._faults = []
        self._clear_schedule()
        self._park()
        na = len(self._axes)
        self._d.ctrl[:] = self._controls(np.zeros((1, na)), np.zeros((1, na)), True)[0]
        mujoco.mj_forward(self._m, self._d)
        self._restart_history()

    def close(self) -> None:
        if self._runner is not None:
            self._runner.close()
            self._runner = None

    # --- setpoints -----------------------------------------------------------------------
    def _setpoints(self, k_from: int, k_to: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Middle plate setpoints (clamped), rates and clamp flags for ticks k_from..k_to."""
        n = k_to - k_from + 1
        na = len(self._axes)
        u = np.empty((n, na))
        ud = np.zeros((n, na))
        cl = np.zeros((n, na), dtype=bool)
        a = max(k_from, self._u0)
        b = min(k_to, self._u0 + len(self._u) - 1)
        if b >= a:  # stored rows a..b, the hold around them
            i, j = a - self._u0, b - self._u0 + 1
            u[: a - k_from] = self._hold
            u[a - k_from : b - k_from + 1] = self._u[i:j]
            u[b - k_from + 1 :] = self._hold
            ud[a - k_from : b - k_from + 1] = self._ud[i:j]
            cl[a - k_from : b - k_from + 1] = self._clamped[i:j]
        else:
            u[:] = self._hold
        return u, ud, cl

    def _setpoint_at(self, k: int) -> FloatArray:
        """The middle plate setpoint (clamped) of tick ``k``: row k of :meth:`_setpoints`."""
        i = k - self._u0
        return self._u[i] if 0 <= i < len(self._u) else self._hold

    # --- the drive: platform setpoints -> middle plate (sim/drive.py) -----------------
    def _suspension(self) -> dict[int, tuple[float, float, float]]:
        """Pose axis -> (stiffness, damping, inertia) of the plate's suspension along it,
        for the feedforward drive; empty: the middle plate follows the setpoints."""
        return {}

    def _plate_dof(self, axis: int) -> tuple[int, int]:
        """qpos and qvel addresses of the plate's joint along a pose axis."""
        raise NotImplementedError

    def _platform_limits(self) -> dict[int, tuple[float, str]]:
        """Pose axis -> (limit, fault code) of the platform itself."""
        lim = self.spec.limits
        out: dict[int, tuple[float, str]] = {}
        for axis in self._axes:
            if axis < 3:
                out[axis] = (float(lim.stroke[axis]), "limit.stroke")
            else:
                out[axis] = (float(lim.tilt), "limit.tilt")
        return out

    def _feedforward(self, horizon: SetpointHorizon) -> tuple[FloatArray, FloatArray | None]:
        """The middle plate's setpoints and rates for the prescribed axes, (n, na) each,
        that make the sprung plate follow ``horizon``: the platform's own limits clipped
        (reported), then per suspended axis the suspension inverted from the plate's
        actual state at the tick before (sim/drive.py). Without suspension the horizon's
        own columns (rates None when it has no twist)."""
        pose = horizon.pose[:, self._axes]
        twist = horizon.twist[:, self._axes] if len(horizon.twist) else None
        susp = self._suspension()
        if not susp:
            return pose, twist
        p = self.params  # type: ignore[attr-defined]
        limits = self._platform_limits()
        for i, axis in enumerate(self._axes):
            limit, code = limits[axis]
            peak = float(np.abs(pose[:, i]).max())
            if peak > limit + 1e-12:
                self._faults.append(
                    Fault(
                        code,
                        f"platform {POSE_AXES[axis]} setpoint {peak:.4g} beyond +-{limit:.4g}; "
                        "clipped",
                    )
                )
                pose[:, i] = np.clip(pose[:, i], -limit, limit)
        rates = np.zeros_like(pose) if twist is None else twist  # (indexed: a copy)
        j = math.ceil(horizon.t[0] / self._h - 1e-9) - 1
        qpos, qvel = self._state_at(j)
        middle = self._setpoint_at(j)
        for axis, (k, d, m) in susp.items():
            qa, va = self._plate_dof(axis)
            i = self._axes.index(axis)
            if twist is not None:
                rd = twist[:, i]
            elif len(horizon) > 1:
                rd = np.gradient(pose[:, i], float(horizon.t[1] - horizon.t[0]))
            else:
                rd = np.zeros(1)
            pose[:, i], rates[:, i], self._drives[axis] = suspension_lead(
                horizon.t,
                pose[:, i],
                rd,
                self._drives.get(axis) or DriveState.at_rest(),
                k,
                d,
                m,
                (float(qpos[qa]), float(qvel[va])),
                float(middle[i]),
                p.drive_omega,
            )
        return pose, rates

    def _state_at(self, j: int) -> tuple[FloatArray, FloatArray]:
        """qpos and qvel at tick ``j`` (saved states; the current state for a tick not yet
        stepped)."""
        if j < self._k:
            for k0, states in self._hist:
                if k0 <= j < k0 + len(states):
                    row = states[j - k0]
                    return row[self._qs], row[self._vs]
        return self._d.qpos, self._d.qvel

    def _tick_grid(self, horizon: SetpointHorizon) -> tuple[int, FloatArray, bool]:
        """The ticks a horizon covers: the first one at or after ``horizon.t[0]``, the
        tick times up to the last at or before ``horizon.t[-1]``, and whether the horizon
        lies on them (then it is its own interpolation)."""
        h = self._h
        k0 = math.ceil(horizon.t[0] / h - 1e-9)
        ticks = np.arange(k0, math.floor(horizon.t[-1] / h + 1e-9) + 1) * h
        on_grid = len(ticks) == len(horizon) and bool((ticks == horizon.t).all())
        return k0, ticks, on_grid

    def command(self, horizon: SetpointHorizon) -> None:
        """Replace the setpoints from ``horizon.t[0]`` on (see the module docstring).

        The values at ticks before ``horizon.t[0]`` stay as they were; from the first tick
        at or after it the middle plate follows the horizon, interpolated linearly, and
        holds its last pose. Rates: the horizon's twist, or without one the slope of the
        interpolated pose. Values outside the limits are clamped (rate 0 there). Bad
        setpoints (not finite) are refused as a ``setpoint.invalid`` fault and change
        nothing."""
        if len(horizon) == 0:
            return
        tw_given = len(horizon.twist) > 0
        if not (
            np.isfinite(horizon.t).all()
            and np.isfinite(horizon.pose).all()
            and (not tw_given or np.isfinite(horizon.twist).all())
        ):
            self._faults.append(
                Fault("setpoint.invalid", "setpoint horizon with non-finite values refused")
            )
            return
        h = self._h
        na = len(self._axes)
        # the other axes' largest |value|: |pose| with the prescribed columns zeroed, one
        # reduction over the whole array (numpy's per-column one, or a gather, is slower)
        off = np.abs(horizon.pose)
        for i in self._axes:
            off[:, i] = 0.0
        if float(off.max()) > 1e-9:
            self._faults.append(
                Fault(
                    "setpoint.dof",
                    f"{self.spec.name} moves only {', '.join(self.spec.dofs)}; other axes ignored",
                    "warning",
                )
            )
        pose, twist = self._feedforward(horizon)
        k0, ticks, on_grid = self._tick_grid(horizon)
        # the rows before k0 stay (the hold materialised up to k0 - 1)
        if self._u0 < k0 <= self._u0 + len(self._u):  # the kept rows are stored rows
            cut = k0 - self._u0
            keep_u, keep_ud, keep_cl = self._u[:cut], self._ud[:cut], self._clamped[:cut]
        elif k0 > self._u0:
            keep_u, keep_ud, keep_cl = self._setpoints(self._u0, k0 - 1)
        else:
            keep_u, keep_ud, keep_cl = self._u[:0], self._ud[:0], self._clamped[:0]
            self._u0 = k0
        if on_grid:  # a horizon on the tick grid (a planner's) is its own interpolation
            u_new = pose
        else:
            u_new = np.empty((len(ticks), na))
            for i in range(na):
                u_new[:, i] = np.interp(ticks, horizon.t, pose[:, i])
        ud_new = np.zeros((len(ticks), na))
        if twist is not None:
            if on_grid:
                ud_new = twist
            else:
                for i in range(na):
                    ud_new[:, i] = np.interp(ticks, horizon.t, twist[:, i])
        elif len(horizon) > 1:
            slope = np.diff(pose, axis=0) / np.diff(horizon.t)[:, None]
            seg = np.clip(np.searchsorted(horizon.t, ticks, side="right") - 1, 0, len(horizon) - 2)
            ud_new = slope[seg]
        # holding still after the last setpoint (ticks ascending: from the first at it on)
        ud_new[ticks.searchsorted(horizon.t[-1]) :] = 0.0
        hold = pose[-1]
        hold_cl = hold.clip(self._lo, self._hi)
        if (hold_cl != hold).any():  # one flagged row of the clamped hold
            u_new = np.concatenate((u_new, hold[None, :]))
            ud_new = np.concatenate((ud_new, np.zeros((1, na))))
        cl_new = (u_new < self._lo) | (u_new > self._hi)
        u_new.clip(self._lo, self._hi, out=u_new)  # u_new is this call's own array
        ud_new[cl_new] = 0.0
        self._u = np.concatenate((keep_u, u_new))
        self._ud = np.concatenate((keep_ud, ud_new))
        self._clamped = np.concatenate((keep_cl, cl_new))
        self._hold = hold_cl
        # lookahead: rewind to the sample one tick before the new setpoints; paced (and
        # beyond the saved history) the ticks already stepped cannot change
        j = k0 - 1
        if j < self._k and not (self._lookahead and self._rewind(j)):
            reach = self._hist0 if self._lookahead else self._k + 1
            self._faults.append(
                Fault(
                    "command.late",
                    f"setpoints from t={horizon.t[0]:.4f} s start before t={reach * h:.4f} s, "
                    "the earliest the plant can still change; applied from the next tick",
                    "warning",
                )
            )
        self._trim()

    def _trim(self) -> None:
        """Forget setpoint rows no rewind can reach."""
        first = (min(self._hist0, self._k) if self._lookahead else self._k) - 1
        if first > self._u0:
            cut = min(first - self._u0, len(self._u))
            self._u, self._ud, self._clamped = self._u[cut:], self._ud[cut:], self._clamped[cut:]
            self._u0 += cut

    def _limit_faults(self, k_from: int, u: FloatArray, cl: FloatArray) -> None:
        """One fault per limited axis whose clamp acted in these samples."""
        if not cl.any():
            return
        for i in np.flatnonzero(np.any(cl, axis=0)):
            row = int(np.argmax(cl[:, i]))
            name = POSE_AXES[self._axes[i]]
            self._faults.append(
                Fault(
                    self._limit_codes[i],
                    f"middle plate {name} setpoint beyond +-{self._hi[i]:.4g} at "
                    f"t={(k_from + row) * self._h:.4f} s; held at {u[row, i]:.4g}",
                )
            )

    # --- stepping ------------------------------------------------------------------------
    def read(self, until: float | None = None) -> SampleBatch:
        """Paced: one tick. Lookahead: every tick up to ``until`` (default: one chunk) at
        once, under the current setpoints; at least one tick, so that a loop whose hint
        has fallen behind (a contact longer than it expected) still advances."""
        if not self._lookahead:
            return self._read_paced()
        k_end = self._k + self._chunk_ticks if until is None else math.floor(until / self._h + 1e-9)
        return self._read_ahead(max(k_end, self._k + 1))

    def _near(self, states: FloatArray) -> BoolArray:
        """The fine-tick predicate on full states (rows), see :data:`NEAR_GAP`: gap along
        the plate normal <= 2 h max(0, approach speed) + NEAR_GAP."""
        gap, approach = self._gap(states[:, self._qs], states[:, self._vs])
        result: BoolArray = gap <= 2 * self._h * np.maximum(approach, 0.0) + NEAR_GAP
        return result

    def _gap_at(self, s: FloatArray) -> tuple[float, float]:
        """:meth:`_gap` of one full state ``s``, as floats."""
        gap, approach = self._gap(s[None, self._qs], s[None, self._vs])
        return float(gap[0]), float(approach[0])

    def _near_at(self, s: FloatArray) -> bool:
        """:meth:`_near` of one full state ``s`` (the same float operations)."""
        gap, approach = self._gap_at(s)
        return gap <= 2 * self._h * max(approach, 0.0) + NEAR_GAP

    def _raw(
        self,
        m: mujoco.MjModel,
        d: mujoco.MjData,
        s0: FloatArray,
        rows: FloatArray,
        states: FloatArray,
        sens: FloatArray | None = None,
    ) -> None:
        """One rollout in C from the state ``s0``, a step per control row, written in place:
        ``states`` (one row per step, C-contiguous) the states after the steps, ``sens``
        each step's sensors (those of the state it starts from; None: not recorded, as for
        the flight model, which has none). Both are blocks of the callers' buffers, so
        that the rows around them (the start state, a redone step) need no copies."""
        assert self._runner is not None
        # (a block that is not C-contiguous would be copied by the binding, its rows lost)
        assert states.flags.c_contiguous and (sens is None or sens.flags.c_contiguous)
        self._runner.rollout(
            [m],
            [d],
            s0[None, :],
            np.ascontiguousarray(rows[None, :, :]),
            nstep=len(rows),
            skip_checks=True,  # shapes are built here; saves ~50 us per read
            state=states[None, :, :],
            sensordata=None if sens is None else sens[None, :, :],
        )

    def _roll(
        self, fine: bool, s0: FloatArray, ctrl: FloatArray
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """Integrate the ticks whose controls are the rows of ``ctrl`` from the state
        ``s0``, in C. Returns the states at the ends of the ticks and each tick's wrench
        and contact force (None, None from the flight model: no contact force). Coarse:
        ``len(ctrl) - 1`` ticks of ``substeps`` steps and one more step for the last
        state's sensors; each tick's force is the one its start state produces (the
        sample convention). Fine: see :meth:`_roll_fine`."""
        if fine:
            return self._roll_fine(s0, ctrl)
        n = len(ctrl)
        N = self._ns
        if self._mc is not self._m:
            # the flight model: ticks clear of the plate, no contact force (module docstring)
            if n < 2:
                return np.empty((0, self._nstate)), None, None
            states = np.empty(((n - 1) * N, self._nstate))
            rows = ctrl[:-1] if N == 1 else ctrl[:-1].repeat(N, axis=0)
            self._raw(self._mc, self._d, s0, rows, states)
            return states[N - 1 :: N], None, None
        rows = ctrl if N == 1 else np.concatenate((ctrl[:-1].repeat(N, axis=0), ctrl[-1:]))
        # row i: the state before step i (s0 first), so every tick's start state is a row
        buf = np.empty((len(rows) + 1, self._nstate))
        buf[0] = s0
        sens = np.empty((len(rows), self._m.nsensordata))
        self._raw(self._m, self._d, s0, rows, buf[1:], sens)
        last = (n - 1) * N  # the row of the last tick's start state
        tau, f = self._wrench(buf[0 : last + 1 : N, self._qs], sens[::N])
        return buf[N : last + 1 : N], tau, f

    def _roll_fine(
        self, s0: FloatArray, ctrl: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Up to ``len(ctrl)`` fine ticks of ``substeps * contact_substeps`` steps dt; each
        tick's wrench and force the mean over its steps (weighted by their lengths).

        The tick in which the ball first reaches the surface (a step from a state with a
        gap > 0 to one with a gap <= 0) is redone with the step from the last free state
        shortened to end just inside the surface (:data:`TOUCH_DEPTH`) and the rest of the
        tick in equal steps <= dt, and the piece ends with it: the contact then starts on
        a step boundary, so that its damping force d_c v (on from the first instant)
        misses no fraction of a step (that fraction, uniform in [0, dt), is the COR's
        dependence on where the contact starts). Everything depends on the tick's start
        state only: any cut of the ticks into pieces gives the same result."""
        N = self._nf
        dt = self._dt_fine
        nstep = len(ctrl) * N
        # row i: the state before step i (s0 first, the end state last), and one spare row
        # for the step a tick with a contact start has more; sensors: those of row i
        buf = np.empty((nstep + 2, self._nstate))
        buf[0] = s0
        sens = np.empty((nstep + 1, self._mf.nsensordata))
        rows = ctrl.repeat(N, axis=0)
        self._raw(self._mf, self._df, s0, rows, buf[1 : nstep + 1], sens[:nstep])
        gap, approach = self._gap(buf[: nstep + 1, self._qs], buf[: nstep + 1, self._vs])
        cross = (gap[:-1] > 0) & (gap[1:] <= 0)
        p = int(cross.argmax())  # the first step from buf[p] that reaches the surface
        tau1 = math.inf
        if cross[p]:
            # the shortened step: gap g0 + r tau + a_n tau^2 = -TOUCH_DEPTH after a
            # semi-implicit Euler step, a_n = -g (the ball's fall; a plate acceleration of
            # 4 g moves the end by < 4e-7 m in the <= 0.1 ms step, inside TOUCH_DEPTH)
            c = float(gap[p]) + TOUCH_DEPTH
            r = -float(approach[p])
            tau1 = 2 * c / (-r + math.sqrt(r * r + 4 * G * c))
        if not tau1 < dt:  # no contact start, or one the full step just reaches: as is
            tau, f = self._wrench(buf[:nstep, self._qs], sens[:nstep])
            m = tick_mean(np.concatenate((tau, f[:, None]), axis=1), N)  # one summation order
            return buf[N : nstep + 1 : N], m[:, :6], m[:, 6]
        T, a = divmod(p, N)  # in tick T, after a steps
        b = N - a
        rest = (b * dt - tau1) / b
        # tick T redone from buf[p] in place: the shortened step to row p + 1, b steps
        # of the rest to rows p + 2 .. e; its N + 1 steps start at rows T N .. e - 1
        e = p + b + 1
        row = ctrl[T][None, :]
        self._ma.opt.timestep = tau1
        self._raw(self._ma, self._df, buf[p], row, buf[p + 1 : p + 2], sens[p : p + 1])
        self._ma.opt.timestep = rest
        rows = row.repeat(b, axis=0)
        self._raw(self._ma, self._df, buf[p + 1], rows, buf[p + 2 : e + 1], sens[p + 1 : e])
        w = np.empty(N + 1)  # the steps' lengths, as fractions of the tick
        w[:a] = dt
        w[a] = tau1
        w[a + 1 :] = rest
        w /= N * dt
        tau, f = self._wrench(buf[:e, self._qs], sens[:e])
        x = np.concatenate((tau, f[:, None]), axis=1)  # one summation order for both
        m = np.empty((T + 1, x.shape[1]))
        m[:T] = tick_mean(x[: T * N], N)
        m[T] = weighted_sum(x[T * N :], w)[0]
        ends = np.concatenate((buf[N : T * N + 1 : N], buf[e : e + 1]))
        return ends, m[:, :6], m[:, 6]

    def _piece_ticks(self, s: FloatArray) -> int:
        """The size of a fine piece from the state ``s`` (see :data:`FINE_TICKS`)."""
        g, v = self._gap_at(s)
        if g <= 0:
            return self._contact_ticks
        if v <= 0:
            return 1
        return int(min(g / (v * self._h), FINE_TICKS - 1)) + 1

    def _coarse_rows(self, s: FloatArray, k: int, rows: int) -> int:
        """How many control rows (ticks + 1) a coarse stretch from the state ``s`` at tick
        ``k`` rolls out at once, at most ``rows``: all of them by default. A plant that
        can tell when the ball will come near rolls out only to about then, so that few
        steps past the cut at the first near state are thrown away (results do not
        depend on it: each tick depends on its start state only)."""
        return rows

    def _advance(self, ctrl: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """From the current state (tick k) to tick k + n, ``ctrl`` the controls of ticks k
        to k + n (n + 1 rows): the states of ticks k + 1 .. k + n and their wrench and
        force (each acting over the tick the state starts). A tick whose start state is
        :meth:`_near` is integrated fine. Coarse stretches are rolled out to the end and
        cut at the first near state; fine ones in pieces of at most FINE_TICKS, cut at the
        first state that is no longer near; then the other kind continues from there."""
        n = len(ctrl) - 1
        out_s = np.empty((n, self._nstate))
        out_tau = np.zeros((n, 6))  # rows of flight model ticks stay 0
        out_f = np.zeros(n)
        s = self._state()
        fine = self._nf > self._ns and self._near_at(s)
        j = 0  # the tick (relative to k) whose start state is s
        while j <= n:
            if fine:
                L = min(n - j + 1, self._piece_ticks(s))
                ends, tau, f = self._roll(True, s, ctrl[j : j + L])
                still = self._near(ends)
                i = int(still.argmin())  # the first state no longer near, if any
                stay = bool(still[i])  # near to the end of the piece: stays fine
                stop = j + len(ends) if stay else j + 1 + i
            else:
                L = n - j + 1
                if self._nf > self._ns:
                    L = self._coarse_rows(s, self._k + j, L)
                ends, tau, f = self._roll(False, s, ctrl[j : j + L])
                near = self._near(ends) if self._nf > self._ns else np.zeros(len(ends), bool)
                if near.any():
                    stay = False  # a near state ends a coarse stretch
                    stop = j + 1 + int(near.argmax())
                elif j + L - 1 >= n:
                    stay, stop = False, n + 1
                else:  # a shortened stretch that met no near state: coarse goes on
                    stay, stop = True, j + L - 1
            # ticks j .. stop - 1 done: forces of ticks j.., states of ticks j + 1 .. stop
            a = max(j, 1)  # tick 0's sample was handed out before
            if tau is not None and f is not None:
                out_tau[a - 1 : stop - 1] = tau[a - j : stop - j]
                out_f[a - 1 : stop - 1] = f[a - j : stop - j]
            last = min(stop, n)
            out_s[j:last] = ends[: last - j]
            if stop <= n:
                s = ends[stop - j - 1]
                fine = stay if fine else not stay
            j = stop
        return out_s, out_tau, out_f

    def _read_paced(self) -> SampleBatch:
        """One tick: as :meth:`_advance` (the same steps, so the same samples), a coarse
        tick stepped in place, the cheaper way for a real-time loop."""
        k = self._k
        u, ud, cl = self._setpoints(k, k + 1)
        ctrl = self._controls(u, ud, self._held)
        m, d = self._m, self._d
        fine = self._nf > self._ns
        if fine and self._near(self._state()[None, :])[0]:
            states, tau, f = self._advance(ctrl)
        else:
            d.ctrl[:] = ctrl[0]
            mujoco.mj_step(m, d, nstep=self._ns)
            states = self._state()[None, :]
            if fine and self._near(states)[0]:  # the next tick is fine: its mean force
                _, tau, f = self._roll_fine(states[0], ctrl[1:])
            else:
                d.ctrl[:] = ctrl[1]
                mujoco.mj_forward(m, d)
                q0 = self._qpos0
                tau, f = self._wrench(states[:, q0 : q0 + m.nq], d.sensordata[None, :].copy())
        mujoco.mj_setState(m, d, states[-1], FSTATE)
        d.ctrl[:] = ctrl[-1]
        self._k = k + 1
        self._limit_faults(k + 1, u[1:], cl[1:])
        return self._batch(states, tau, f, k + 1)

    def _read_ahead(self, k_end: int) -> SampleBatch:
        k = self._k
        u, ud, cl = self._setpoints(k, k_end)
        ctrl = self._controls(u, ud, self._held)
        states, tau, f = self._advance(ctrl)
        mujoco.mj_setState(self._m, self._d, states[-1], FSTATE)
        self._d.ctrl[:] = ctrl[-1]
        self._k = k_end
        self._hist.append((k + 1, states))
        while len(self._hist) > 1 and self._hist[1][0] <= k_end - self._history_ticks:
            self._hist.pop(0)
        self._trim()
        self._limit_faults(k + 1, u[1:], cl[1:])
        return self._batch(states, tau, f, k + 1)

    def _batch(self, states: FloatArray, tau: FloatArray, f: FloatArray, k1: int) -> SampleBatch:
        n = states.shape[0]
        t = np.arange(k1, k1 + n) * self._h
        q, qd, ball, ball_v = self._kinematics(states[:, self._qs], states[:, self._vs])
        faults = tuple(self._faults)
        self._faults = []
        return SampleBatch(t, q, qd, tau, faults, Truth(ball, ball_v, f, q.copy()))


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
        self._sjp, self._sjb = self._qpos0 + int(self._jp), self._qpos0 + int(self._jb)
        self._svp, self._svb = self._qvel0 + int(self._vp), self._qvel0 + int(self._vb)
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
        foresees = self._lookahead and self._mc is not self._m  # paced: one tick a read
        if foresees and len(horizon) and np.isfinite(horizon.pose[:, 2]).all():
            # the wanted plate path, only to foresee contacts (:meth:`_coarse_rows`)
            k0, ticks, on_grid = self._tick_grid(horizon)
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
        # :meth:`_gap` of one full state, in floats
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


def bare_steps_per_second(
    params: LumpedParams, seconds: float = 3.0, threads: int = 1, min_wall: float = 0.3
) -> float:
    """Samples (ticks) per second of a bare C rollout of the same model, all threads
    together; with ``substeps`` 1 (the default) the same as MuJoCo steps per second.
    The coarse model throughout (``contact_substeps`` not applied): the yardstick.

    The ball is dropped from 1 m on the still platform and bounces for ``seconds`` of plant
    time per thread, one trajectory per thread (``mujoco.rollout``, a persistent pool,
    warmed up); repeated until ``min_wall`` seconds of wall time have passed, so that a
    short run is not dominated by starting the threads. The yardstick for a sweep's speed
    figure; it measures, it does not simulate anything the station uses."""
    if seconds <= 0 or threads < 1:
        raise ValueError(f"seconds {seconds} and threads {threads} must be positive")
    model = build_model_1d(params)
    data = [mujoco.MjData(model) for _ in range(threads)]
    jb = model.jnt_qposadr[model.joint(JOINT_BALL).id]
    data[0].qpos[jb] = 1.0
    s0 = np.empty(mujoco.mj_stateSize(model, FSTATE))
    mujoco.mj_getState(model, data[0], s0, FSTATE)
    nstep = max(1, round(seconds / params.timestep)) * params.substeps
    init = np.tile(s0, (threads, 1))
    ctrl = np.zeros((threads, nstep, model.nu))
    state = np.empty((threads, nstep, len(s0)))
    sens = np.empty((threads, nstep, model.nsensordata))
    with mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0) as runner:
        runner.rollout(model, data, init, ctrl[:, : min(nstep, 100)])  # warm-up
        runs, wall = 0, 0.0
        while wall < min_wall or runs == 0:
            t0 = time.perf_counter()
            runner.rollout(model, data, init, ctrl, state=state, sensordata=sens)
            wall += time.perf_counter() - t0
            runs += 1
    return runs * threads * nstep / params.substeps / wall


class _TimedRunner:
    """A rollout runner that adds up the wall time spent in C (for :func:`_benchmark`)."""

    def __init__(self, runner: mujoco.rollout.Rollout) -> None:
        self.runner = runner
        self.wall = 0.0

    def rollout(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.runner.rollout(*args, **kwargs)
        self.wall += time.perf_counter() - t0
        return out

    def close(self) -> None:
        self.runner.close()


def _benchmark(seconds: float = 3.0) -> None:
    """Print the lookahead read rate, its time in C and in Python, and the bare C rollout
    (``python -m sim.lumped``). The ball is dropped from 1 m about once a plant second
    (its first bounce with its flight), with and without contact substeps."""
    p = LumpedParams()
    for threads in (1, 2):
        rate = bare_steps_per_second(p, seconds, threads, min_wall=1.0)
        print(f"bare rollout, {threads} thread(s): {rate:,.0f} steps/s")
    runs = [(ticks, p) for ticks in (1, 10, 100, 250, 1000)]
    runs += [(ticks, p.model_copy(update={"contact_substeps": 1})) for ticks in (1, 250)]
    for ticks, q in runs:
        plant = LumpedPlant1D(q, lookahead=True, chunk=ticks * p.timestep)
        assert plant._runner is not None
        timed = _TimedRunner(plant._runner)
        plant._runner = timed
        plant.drop_ball(1.0)
        calls, n, next_drop, t0 = 0, 0, 1.0, time.perf_counter()
        while time.perf_counter() - t0 < 1.0:
            n += len(plant.read())
            calls += 1
            if plant.t >= next_drop:  # about a drop a second: bouncing, not resting
                plant.drop_ball(1.0)
                next_drop = plant.t + 1.0
        wall = time.perf_counter() - t0
        plant.close()
        print(
            f"contact substeps {q.contact_substeps:2d}, lookahead read of {ticks:4d} ticks: "
            f"{n / wall:9,.0f} ticks/s; per call "
            f"{1e6 * timed.wall / calls:7.1f} us in C, {1e6 * (wall - timed.wall) / calls:5.1f} us "
            f"in Python ({n / timed.wall:,.0f} ticks/s in C)"
        )


if __name__ == "__main__":
    _benchmark()
