"""The MuJoCo T-Flex: a 6-RUS hexapod plant with servo and sensor emulation, implementing
``app.plant.Plant`` with ``sensing == "joint"`` (encoders and torque feedback only).

Per control tick (1 ms) the servo takes the setpoint pose (linear interpolation of the
commanded setpoints, held within the tick as a 1 kHz controller does), its closed-form IK
``theta_ref``, backward differences for the reference rate and acceleration, and the
nominal model's inverse dynamics as feedforward (``A theta_ref_dd + b``, see
``_feedforward``); per physics step MuJoCo applies
``kp (theta_ref - q) + kd (theta_ref_dot - qd) + tau_ff`` (PD gains from the servo
bandwidth on the joint inertia at neutral, ``TFlexDescription.servo_gains_at``).

Ball: ``ball="tube"`` puts it on a world-fixed vertical slide (the 1D tube; in 1D the
platform moves only vertically, so the guide's lateral reaction on the platform is left
out), ``ball="plate"`` frees it on the open plate (frictionless contact). Drag: MuJoCo's
ellipsoid fluid model on the ball with ``C_d = ball_cd`` (+ ``tube_drag_cd`` in the tube);
the robot's bodies carry no fluid force.

A sample ``j`` is ``(t_j, q(t_j), qd(t_j), tau)`` with ``tau`` the drives' torque averaged
over the tick that starts at ``t_j`` (under the servo command of tick ``j``): sample ``j``
depends only on setpoints used up to ``t_j``, so a lookahead run that rewinds to sample
``j`` and recomputes from there sees exactly what a paced run sees. Sensor noise is a hash of
(seed, tick, axis), so recomputed ticks get the same noise.

Sensors (thesis 5.1) and the plant faults that act on them (``impulse_gain``,
``model_drift``, ``latency``): :mod:`sim.hexapod_sensors`; ``tube_mass``, an unmodelled
swaying mass on the platform, is part of the model (:mod:`sim.hexapod_model`). The
parameters: :mod:`sim.hexapod_params`. The servo's reference and feedforward:
:mod:`sim.hexapod_servo`; the ball in play and its wear: :mod:`sim.hexapod_ball`; weights
on the plate: :mod:`sim.hexapod_loads`.
"""

from __future__ import annotations

import math

import mujoco
import mujoco.rollout
import numpy as np

from app.plant import (
    Fault,
    FloatArray,
    PlantSpec,
    SampleBatch,
    SetpointHorizon,
)
from app.tflex.description import TFLEX, TFlexDescription
from app.tflex.dynamics import TFlexDynamics
from sim.hexapod_ball import BallInPlay
from sim.hexapod_loads import PlateLoads, quat_to_rotvec
from sim.hexapod_model import (
    BALL_RADIUS,
    PARK_HEIGHT,
    ModelOptions,
    build_mjcf,
)
from sim.hexapod_params import HexapodParams
from sim.hexapod_sensors import HexapodSensors, TrueSamples
from sim.hexapod_servo import ServoReference
from sim.hexapod_world import Ball, draw_world

SETTLE = 0.3
"""s: a drawn robot settles this long under the servo before its clock starts (the
servo's 60 Hz bandwidth settles in ~20 ms)."""


class HexapodPlant:
    """The simulated T-Flex; see the module docstring.

    Bookkeeping: ``_samples`` holds complete samples (each with the state it started
    from), ``_pending`` the state at the next tick ``_pj`` (its torque needs that tick's
    servo command, computed with the next interval). A rewind to keep samples ``<= j``
    makes sample ``j + 1``'s stored state the pending one."""

    def __init__(
        self,
        params: HexapodParams | None = None,
        lookahead: bool = False,
        desc: TFlexDescription = TFLEX,
    ) -> None:
        p = params if params is not None else HexapodParams()
        sub = p.tick / p.timestep
        if abs(sub - round(sub)) > 1e-6:
            raise ValueError(f"tick {p.tick} s is not a multiple of timestep {p.timestep} s")
        if p.ff_every < 1:
            raise ValueError("ff_every must be >= 1")
        self.params = p
        self.desc = desc
        """The robot as the station knows it (nominal); the model is the drawn world's."""
        self._sub = round(sub)
        kp, kd = desc.servo_gains_at(p.servo_bandwidth_hz)
        self._kp, self._kd = kp, kd
        self.world = draw_world(p.profile, p.seed, p.ball_draw)
        self._life = BallInPlay(p, self.world)
        self._offset = np.asarray(self.world.robot.joint_offset, dtype=np.float64)
        """Joint offsets: a crank stands at its encoder's reading plus its offset."""
        self._pj = 0
        self._build(self._life.ball)
        m = self._m
        self._dyn = TFlexDynamics(desc)
        back = 4 + (round(p.lookahead_max / p.tick) if lookahead else 0)
        self._servo = ServoReference(desc, self._dyn, p.tick, p.ff_every, back)
        self._loads = PlateLoads(desc, p.tick)
        self._spec_state = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(m, self._spec_state)
        self._spec_ctrl = (
            mujoco.mjtState.mjSTATE_CTRL
            | mujoco.mjtState.mjSTATE_XFRC_APPLIED
            | mujoco.mjtState.mjSTATE_EQ_ACTIVE
        )
        self._nctrl = mujoco.mj_stateSize(m, self._spec_ctrl)
        self._act_q = np.array([m.joint(f"act{i}").qposadr[0] for i in range(6)])
        self._act_v = np.array([m.joint(f"act{i}").dofadr[0] for i in range(6)])
        self._plat_q = int(m.joint("platform").qposadr[0])
        self._plat_body = int(m.body("platform").id)
        jb = m.joint("ball_z" if p.ball == "tube" else "ball_free")
        self._ball_q, self._ball_v = int(jb.qposadr[0]), int(jb.dofadr[0])
        self._hold_eq = int(m.equality("ball_hold").id)
        self._touch = int(m.sensor("contact").adr[0])
        self._z_contact = desc.neutral_height + BALL_RADIUS
        self._sensors = HexapodSensors(p, desc, self.world)
        self._spec = PlantSpec(
            name=f"hexapod-{p.ball}",
            tick=p.tick,
            sensing="joint",
            limits=desc.limits(),
            can_drop_ball=True,
            lookahead=lookahead,
        )
        self.reset()

    def _build(self, ball: Ball) -> None:
        """The MuJoCo model of the world with ``ball`` (``mjcf``, ``_m``, ``_d``)."""
        p = self.params
        opt = ModelOptions(
            timestep=p.timestep,
            ball=p.ball,
            contact_stiffness=p.contact_stiffness,
            contact_damping=self._life.damping_at(0.0),
            ball_cd=ball.cd + (p.tube_drag_cd if p.ball == "tube" else 0.0),
            tube_mass=p.tube_mass,
            tube_sway_hz=p.tube_sway_hz,
            kp=self._kp,
            kd=self._kd,
            ball_mass=ball.mass,
            robot=self.world.robot,
        )
        self.mjcf = build_mjcf(self.desc, opt)
        self._m = mujoco.MjModel.from_xml_string(self.mjcf)
        self._d = mujoco.MjData(self._m)

    @property
    def ball_now(self) -> Ball:
        """The ball in play (its COR when new; ``cor_now`` is its worn COR)."""
        return self._life.ball

    @property
    def cor_now(self) -> float:
        """The ball's COR at the next tick, with its felt wear (``Ball.cor_at``, stepped
        every ``WEAR_STEP`` of the ball's age)."""
        return self._life.cor_at(self._pj)

    def swap_ball(self, ball_draw: int | None = None) -> Ball:
        """Take another ball out of the box: ball ``ball_draw`` of this world's seed (the
        next one when not given; ``sim.hexapod_world.draw_ball``), new mass, COR, felt wear
        and drag, in play from the next tick, new (its wear starts again). Only while the
        ball is parked (between runs: before ``drop_ball``, or after a ``reset``);
        the parameters' ``ball_mass``, ``ball_cor`` and ``ball_cd`` held the first ball
        only, a set ``contact_damping`` holds for every ball. Returns the new ball."""
        if not self._ball_parked(self._pending):
            raise ValueError("swap_ball: the ball is in play; reset (or stop) before a swap")
        ball = self._life.swap(ball_draw, self._pj)
        self._build(ball)
        self._set_state(self._pending)
        return ball

    # ------------------------------------------------------------------ contract
    @property
    def spec(self) -> PlantSpec:
        return self._spec

    def reset(self) -> None:
        """Back to t = 0 at neutral with the ball parked; the ball in play stays (and keeps
        its age), a drawn robot starts settled at its own rest under the servo."""
        m, d = self._m, self._d
        self._life.restart(self._pj)  # the ball's age carries over
        mujoco.mj_resetData(m, d)
        self._park_ball()
        if not self.world.robot.ideal:
            self._settle()
        self._servo.reset()
        self._loads.clear()
        self._eq_active = d.eq_active.copy()
        self._pending = self._get_state()
        self._pj = 0
        self._samples = TrueSamples(
            np.zeros(0, dtype=np.int64),
            np.zeros((0, self._nstate)),
            *(np.zeros((0, 6)),) * 3,
            np.zeros(0),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros((0, 6)),
        )
        self._next_read = 0
        self._faults: tuple[Fault, ...] = ()

    def close(self) -> None:
        self._samples = self._samples.take(slice(0, 0))

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        """Release the ball with its lowest point ``height`` above the neutral surface
        (its centre ``height`` above its centre touching the neutral plate), at the next
        tick."""
        if not math.isfinite(height) or not (0.0 < height <= 2.0):
            raise ValueError(f"drop height {height!r} m outside (0, 2]")
        if self.params.ball == "tube" and (x != 0.0 or y != 0.0):
            raise ValueError("the ball in the tube drops on the tube's axis: x = y = 0")
        lim = self.desc.platform_disc_radius - BALL_RADIUS
        if not (math.hypot(x, y) <= lim):
            raise ValueError(f"drop point ({x}, {y}) m outside the plate (radius {lim:.3f} m)")
        d = self._d
        self._set_state(self._pending)
        k, v = self._ball_q, self._ball_v
        if self.params.ball == "tube":
            d.qpos[k] = height
            d.qvel[v] = 0.0
        else:
            d.qpos[k : k + 3] = [x, y, self._z_contact + height]
            d.qpos[k + 3 : k + 7] = [1, 0, 0, 0]
            d.qvel[v : v + 6] = 0.0
        d.eq_active[self._hold_eq] = 0
        self._eq_active = d.eq_active.copy()
        self._pending = self._get_state()
        return True

    def command(self, horizon: SetpointHorizon) -> None:
        if len(horizon) == 0:
            return
        if not np.all(np.isfinite(horizon.pose)):
            self._faults = (Fault("setpoint.nan", "setpoints with NaN ignored"),)
            return
        t0 = float(horizon.t[0])
        # the oldest tick a rewind can return to
        oldest = (self._samples.j[0] if len(self._samples) else self._pj) * self.params.tick
        self._servo.accept(horizon, oldest)
        # keep samples at t <= t0 - tick; the interval after the last one is recomputed
        j_keep = math.floor(t0 / self.params.tick - 1.0 + 1e-6)
        s = self._samples
        earliest = self._pj if not self._spec.lookahead or not len(s) else int(s.j[0])
        if j_keep + 1 < earliest:
            self._faults = (
                *self._faults,
                Fault(
                    "command.late",
                    f"setpoints from t={t0:.4f} s start before t={earliest * self.params.tick:.4f}"
                    " s, the earliest the plant can still change; applied from there",
                    "warning",
                ),
            )
            j_keep = earliest - 1
        if self._spec.lookahead and len(s) and j_keep + 1 <= int(s.j[-1]):
            i = int(np.searchsorted(s.j, j_keep + 1))
            if i < len(s) and int(s.j[i]) == j_keep + 1:
                self._pending = s.state[i].copy()
                self._pj = j_keep + 1
                self._samples = s.take(slice(0, i))
                self._next_read = min(self._next_read, self._pj)
                # the ball's hold is part of the state history only through drop_ball
                self._eq_active[self._hold_eq] = (
                    1 if self._ball_parked(self._pending) else self._eq_active[self._hold_eq]
                )

    def read(self, until: float | None = None) -> SampleBatch:
        p = self.params
        tick = p.tick
        if self._spec.lookahead:
            most = round(p.lookahead_max / tick)
            want = most if until is None else math.floor(until / tick + 1e-6) - self._pj + 1
            n = max(1, min(want, most))
        else:
            n = 1
        if self._pj <= self._next_read or (
            self._spec.lookahead and n > 0 and until is not None and self._pj * tick <= until + 1e-9
        ):
            self._advance(n)
        s = self._samples
        i0 = int(np.searchsorted(s.j, self._next_read))
        out = s.take(slice(i0, None))
        if len(out):
            self._next_read = int(out.j[-1]) + 1
        self._trim()
        faults, self._faults = self._faults, ()
        return self._sensors.measure(out, self._samples, faults)

    # ------------------------------------------------------------------ test fixtures
    def place_load(self, mass: float, x: float, y: float) -> int:
        """Put a weight of ``mass`` kg on the surface at (x, y) (platform frame) from the
        next tick on (placed over LOAD_RAMP); returns its handle (thesis 5.2)."""
        return self._loads.place(mass, x, y, self._pj)

    def remove_load(self, handle: int) -> None:
        self._loads.remove(handle, self._pj)

    # ------------------------------------------------------------------ internals
    def _set_cor(self, j: int) -> int:
        """Set the contact damping for the ball's COR at tick ``j``; the ticks from ``j``
        until its COR steps next (``WEAR_STEP``), or 0 when it never changes."""
        step = self._life.solref_at(j)
        if step is None:
            return 0
        self._m.pair_solref[0], left = step
        return left

    def _settle(self) -> None:
        """A drawn robot at its own rest: the servo holds the encoders at zero (the cranks
        at their joint offsets, the platform where they put it) with the nominal
        feedforward at neutral, for ``SETTLE`` s; then the clock starts at 0."""
        m, d = self._m, self._d
        _, b0 = self._dyn.joint_space(np.zeros((1, 6)), np.zeros((1, 6)))
        d.ctrl[:6] = self._offset
        d.ctrl[6:12] = b0[0]
        for _ in range(round(SETTLE / self.params.timestep)):
            mujoco.mj_step(m, d)
        d.time = 0.0
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        self._park_ball()  # exactly where a parked ball waits
        mujoco.mj_forward(m, d)

    def _park_ball(self) -> None:
        d = self._d
        d.eq_active[self._hold_eq] = 1
        k, v = self._ball_q, self._ball_v
        if self.params.ball == "tube":
            d.qpos[k] = PARK_HEIGHT
            d.qvel[v] = 0.0
        else:
            d.qpos[k : k + 3] = [0.0, 0.0, self._z_contact + PARK_HEIGHT]
            d.qpos[k + 3 : k + 7] = [1, 0, 0, 0]
            d.qvel[v : v + 6] = 0.0

    def _ball_parked(self, state: FloatArray) -> bool:
        z = state[1 + self._ball_q + (0 if self.params.ball == "tube" else 2)]
        off = 0.0 if self.params.ball == "tube" else self._z_contact
        return bool(abs(z - off - PARK_HEIGHT) < 1e-9)

    def _get_state(self) -> FloatArray:
        st = np.empty(self._nstate)
        mujoco.mj_getState(self._m, self._d, st, self._spec_state)
        return st

    def _set_state(self, state: FloatArray) -> None:
        mujoco.mj_setState(self._m, self._d, state, self._spec_state)

    def _ball_and_pose(self, qpos: FloatArray, qvel: FloatArray) -> tuple[FloatArray, ...]:
        n = qpos.shape[0]
        k, v = self._ball_q, self._ball_v
        if self.params.ball == "tube":
            bp = np.zeros((n, 3))
            bp[:, 2] = qpos[:, k]
            bv = np.zeros((n, 3))
            bv[:, 2] = qvel[:, v]
        else:
            bp = qpos[:, k : k + 3] - np.array([0.0, 0.0, self._z_contact])
            bv = qvel[:, v : v + 3].copy()
        pq = self._plat_q
        pos = qpos[:, pq : pq + 3] - self.desc.neutral_position
        pose = np.concatenate([pos, quat_to_rotvec(qpos[:, pq + 3 : pq + 7])], 1)
        return bp, bv, pose

    def _advance(self, n: int) -> None:
        """Complete samples pj .. pj+n-1: one rollout, or one between two steps of the
        ball's worn COR (each stretch with its tick's COR, so a recomputed stretch sees
        the same ball)."""
        while n > 0:
            left = self._set_cor(self._pj)
            k = n if left == 0 else min(n, left)
            self._advance_rollout(k)
            n -= k

    def _advance_rollout(self, n: int) -> None:
        """Complete samples pj .. pj+n-1 in one C rollout from the pending state."""
        m, d = self._m, self._d
        js = np.arange(self._pj, self._pj + n)
        sc = self._servo.command_at(js)
        if sc.unreachable:
            self._faults = (Fault("ik.unreachable", "setpoint outside the workspace: held"),)
        th_ref = sc.theta_ref
        ctrl = np.zeros((n, self._nctrl))
        nu = m.nu
        # the servo holds its encoders, which are off by the joint offsets
        ctrl[:, :6] = th_ref + self._offset if self._offset.any() else th_ref
        ctrl[:, 6:12] = sc.tau_ff + self._kd * sc.theta_ref_dot
        xf = self._loads.forces(js, self._pending, self._plat_q, self._plat_body, m.nbody)
        if xf is not None:
            ctrl[:, nu : nu + 6 * m.nbody] = xf
        ctrl[:, nu + 6 * m.nbody :] = self._eq_active
        if self._sub > 1:
            ctrl = np.repeat(ctrl, self._sub, axis=0)
        if len(ctrl) <= 4:
            # a paced tick: stepping from Python is cheaper than a rollout call, and the
            # same computation (mj_setState of the controls, mj_step, state and sensors)
            self._set_state(self._pending)
            states = np.empty((1, len(ctrl), self._nstate))
            sens = np.empty((1, len(ctrl), m.nsensordata))
            for k in range(len(ctrl)):
                mujoco.mj_setState(m, d, ctrl[k], self._spec_ctrl)
                mujoco.mj_step(m, d)
                sens[0, k] = d.sensordata
                mujoco.mj_getState(m, d, states[0, k], self._spec_state)
        else:
            states, sens = mujoco.rollout.rollout(
                m, d, self._pending, ctrl, control_spec=self._spec_ctrl
            )
        st_after = states[0, self._sub - 1 :: self._sub]  # states at t_{j+1}
        S = np.concatenate([self._pending[None], st_after[:-1]])
        # torque and contact force averaged over each tick's physics steps (the drive's
        # current over the sample period); with the forward-difference accelerations of
        # the sensing both describe the same interval [t_j, t_j+1)
        Y = sens[0].reshape(n, self._sub, -1).mean(axis=1)
        qpos = S[:, 1 : 1 + m.nq]  # full physics state: time, qpos, qvel, act, ...
        qvel = S[:, 1 + m.nq : 1 + m.nq + m.nv]
        bp, bv, pose = self._ball_and_pose(qpos, qvel)
        new = TrueSamples(
            js,
            S,
            qpos[:, self._act_q] - self._offset if self._offset.any() else qpos[:, self._act_q],
            qvel[:, self._act_v],
            Y[:, :6],
            Y[:, self._touch],
            bp,
            bv,
            pose,
        )
        self._samples = TrueSamples.cat(self._samples, new)
        self._pending = st_after[-1].copy()
        self._pj = int(js[-1]) + 1

    def _trim(self) -> None:
        """Keep what a rewind or the latency line can still need."""
        s = self._samples
        need = self._sensors.latency_ticks + 2
        if self._sensors.history_ticks:  # the drive's rate filter reads back its taps
            need += self._sensors.history_ticks + 1
        back = need
        if self._spec.lookahead:
            back += round(self.params.lookahead_max / self.params.tick)
        i0 = int(np.searchsorted(s.j, self._next_read - back))
        if i0 > 0:
            self._samples = s.take(slice(i0, None))


__all__ = ["HexapodPlant"]
