"""What the lumped plants share: the Plant contract over a prescribed middle plate.

A lumped plant's middle plate follows the platform setpoints along a few pose axes
(``_axes``): through the feedforward drive (:mod:`sim.drive`) where the plate hangs on a
suspension, into the setpoint schedule (:mod:`sim.schedule`), clamped to its travel
(reported as the axis's ``_limit_codes``); the rollout engine (:mod:`sim.rollout`)
integrates the ticks. A subclass names the axes, maps setpoints to controls and MuJoCo
states to samples, and gives the ball's gap to the plate.

Paced, :meth:`LumpedPlantBase.read` steps one tick; in lookahead mode it computes many
ticks at once in C, to the end of the read. A command that starts at or before a sample
already handed out rewinds to the saved state one tick before it, so a lookahead run sees
exactly what a paced run (one tick per read, also in C) sees.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from app.plant import (
    POSE_AXES,
    Fault,
    FloatArray,
    PlantSpec,
    SampleBatch,
    SetpointHorizon,
    Truth,
)
from sim.drive import DriveState, suspension_lead
from sim.rollout import FSTATE, BoolArray, TickEngine, state_columns
from sim.schedule import SetpointSchedule


class StateHistory:
    """Saved full states for rewinds: chunks (first tick, states of consecutive ticks)."""

    def __init__(self) -> None:
        self._chunks: list[tuple[int, FloatArray]] = []

    def restart(self, k: int, state: FloatArray) -> None:
        """Only the state of tick ``k`` saved."""
        self._chunks = [(k, state[None, :])]

    @property
    def first(self) -> int | None:
        """The earliest tick saved (None: none is)."""
        return self._chunks[0][0] if self._chunks else None

    def append(self, k1: int, states: FloatArray, keep_from: int) -> None:
        """Save ``states`` of ticks ``k1`` on; forget whole chunks that only hold ticks
        before ``keep_from`` (the newest chunk stays)."""
        self._chunks.append((k1, states))
        while len(self._chunks) > 1 and self._chunks[1][0] <= keep_from:
            self._chunks.pop(0)

    def find(self, j: int) -> FloatArray | None:
        """The saved state of tick ``j``, or None."""
        for k0, states in self._chunks:
            if k0 <= j < k0 + len(states):
                return states[j - k0]
        return None

    def cut_after(self, j: int) -> FloatArray | None:
        """The saved state of tick ``j``, forgetting every later one; None (and nothing
        forgotten) if it is not saved."""
        for i in range(len(self._chunks) - 1, -1, -1):
            k0, states = self._chunks[i]
            if k0 <= j < k0 + len(states):
                self._chunks = [*self._chunks[:i], (k0, states[: j - k0 + 1])]
                return states[j - k0]
        return None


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
    """Step coarse ticks with the flight model (:mod:`sim.rollout`): for plants whose only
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
        self._engine = TickEngine(
            model,
            self._d,
            tick,
            substeps,
            contact_substeps,
            contact_time,
            self._flight_model,
            gap=self._gap,
            gap_at=self._gap_at,
            wrench=self._wrench,
            coarse_rows=self._coarse_rows,
        )
        self._lookahead = lookahead
        self._chunk_ticks = max(1, round(chunk / tick))
        self._history_ticks = max(2, round(history / tick))
        # a full state's qpos and qvel columns
        self._qs, self._vs = state_columns(model)
        self._others = [i for i in range(6) if i not in self._axes]
        self._schedule = SetpointSchedule(tick, limit)
        self._k = 0
        self._held = True
        self._faults: list[Fault] = []
        self._history = StateHistory()

    # --- subclass hooks ----------------------------------------------------------------
    @property
    def spec(self) -> PlantSpec:
        return self._spec  # set by the subclass's constructor

    def _controls(self, u: FloatArray, ud: FloatArray, held: bool) -> FloatArray:
        """Rows of middle plate setpoints and rates -> rows of MuJoCo controls."""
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

    def _gap_at(self, s: FloatArray) -> tuple[float, float]:
        """:meth:`_gap` of one full state ``s``, as floats."""
        gap, approach = self._gap(s[None, self._qs], s[None, self._vs])
        return float(gap[0]), float(approach[0])

    def _coarse_rows(self, s: FloatArray, k: int, rows: int) -> int:
        """How many control rows (ticks + 1) a coarse stretch from the state ``s`` at tick
        ``k`` rolls out at once, at most ``rows``: all of them by default. A plant that
        can tell when the ball will come near rolls out only to about then, so that few
        steps past the cut at the first near state are thrown away (results do not
        depend on it: each tick depends on its start state only)."""
        return rows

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
        return self._engine.state()

    def _restart_history(self) -> None:
        self._history.restart(self._k, self._state())

    @property
    def _hist0(self) -> int:
        """The earliest tick a rewind can reach."""
        first = self._history.first
        return self._k if first is None else first

    def _rewind(self, j: int) -> bool:
        """Restore the saved state of tick ``j``; False if it is not saved."""
        state = self._history.cut_after(j)
        if state is None:
            return False
        mujoco.mj_setState(self._m, self._d, state, FSTATE)
        self._k = j
        return True

    def _state_at(self, j: int) -> tuple[FloatArray, FloatArray]:
        """qpos and qvel at tick ``j`` (saved states; the current state for a tick not yet
        stepped)."""
        row = self._history.find(j) if j < self._k else None
        if row is not None:
            return row[self._qs], row[self._vs]
        return self._d.qpos, self._d.qvel

    def reset(self) -> None:
        """Platform at neutral, ball parked at rest away from the plate, time 0, no faults."""
        mujoco.mj_resetData(self._m, self._d)
        self._drives: dict[int, DriveState] = {}
        self._k = 0
        self._held = True
        self._faults = []
        self._schedule.clear()
        self._park()
        na = len(self._axes)
        self._d.ctrl[:] = self._controls(np.zeros((1, na)), np.zeros((1, na)), True)[0]
        mujoco.mj_forward(self._m, self._d)
        self._restart_history()

    def close(self) -> None:
        self._engine.close()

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
        self._clip_to_platform(pose)
        rates = np.zeros_like(pose) if twist is None else twist  # (indexed: a copy)
        j = math.ceil(horizon.t[0] / self._h - 1e-9) - 1
        qpos, qvel = self._state_at(j)
        middle = self._schedule.at(j)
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
                self.params.drive_omega,  # type: ignore[attr-defined]
            )
        return pose, rates

    def _clip_to_platform(self, pose: FloatArray) -> None:
        """Clip the columns of ``pose`` (its own array) to the platform's limits, with a
        fault for each axis clipped."""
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

    # --- setpoints -----------------------------------------------------------------------
    def command(self, horizon: SetpointHorizon) -> None:
        """Replace the setpoints from ``horizon.t[0]`` on (:mod:`sim.schedule`).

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
        if float(np.abs(horizon.pose[:, self._others]).max()) > 1e-9:
            self._faults.append(
                Fault(
                    "setpoint.dof",
                    f"{self.spec.name} moves only {', '.join(self.spec.dofs)}; other axes ignored",
                    "warning",
                )
            )
        pose, twist = self._feedforward(horizon)
        k0 = self._schedule.write(horizon.t, pose, twist)
        # lookahead: rewind to the sample one tick before the new setpoints; paced (and
        # beyond the saved history) the ticks already stepped cannot change
        j = k0 - 1
        if j < self._k and not (self._lookahead and self._rewind(j)):
            reach = self._hist0 if self._lookahead else self._k + 1
            self._faults.append(
                Fault(
                    "command.late",
                    f"setpoints from t={horizon.t[0]:.4f} s start before t={reach * self._h:.4f}"
                    " s, the earliest the plant can still change; applied from the next tick",
                    "warning",
                )
            )
        self._trim()

    def _trim(self) -> None:
        """Forget setpoint rows no rewind can reach."""
        first = (min(self._hist0, self._k) if self._lookahead else self._k) - 1
        self._schedule.forget_before(first)

    def _limit_faults(self, k_from: int, u: FloatArray, cl: BoolArray) -> None:
        """One fault per limited axis whose clamp acted in these samples."""
        if not cl.any():
            return
        for i in np.flatnonzero(np.any(cl, axis=0)):
            row = int(np.argmax(cl[:, i]))
            name = POSE_AXES[self._axes[i]]
            self._faults.append(
                Fault(
                    self._limit_codes[i],
                    f"middle plate {name} setpoint beyond +-{self._schedule.hi[i]:.4g} at "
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

    def _read_paced(self) -> SampleBatch:
        """One tick (:meth:`TickEngine.paced_tick`)."""
        k = self._k
        u, ud, cl = self._schedule.window(k, k + 1)
        ctrl = self._controls(u, ud, self._held)
        states, tau, f = self._engine.paced_tick(ctrl, k)
        self._k = k + 1
        self._limit_faults(k + 1, u[1:], cl[1:])
        return self._batch(states, tau, f, k + 1)

    def _read_ahead(self, k_end: int) -> SampleBatch:
        """Ticks up to ``k_end`` at once (:meth:`TickEngine.advance`), saved for rewinds."""
        k = self._k
        u, ud, cl = self._schedule.window(k, k_end)
        ctrl = self._controls(u, ud, self._held)
        states, tau, f = self._engine.advance(ctrl, k)
        mujoco.mj_setState(self._m, self._d, states[-1], FSTATE)
        self._d.ctrl[:] = ctrl[-1]
        self._k = k_end
        self._history.append(k + 1, states, k_end - self._history_ticks)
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
