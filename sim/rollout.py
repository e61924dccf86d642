"""The lumped plants' rollout engine: ticks integrated in C, coarse in flight, fine in contact.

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

Sample convention: the states handed back are those at the ends of the ticks; each
tick's wrench and contact force act over the tick: on a coarse tick the force that its
start state produces (MuJoCo's semi-implicit Euler applies it over the step), on a fine
tick the mean over the tick's steps, weighted by their lengths.

Many ticks at once (:meth:`TickEngine.advance`, ``mujoco.rollout``): coarse to the end,
cut at the first near start state, from there fine until a start state is no longer
near, then coarse again. Plants whose only contact is the ball on the plate's top face
step their coarse ticks with a flight model, a copy with collision, constraint solver
and sensors off: those ticks start clear of the plate and the contact force in them is
0, so the states are the same bits, 25 % sooner. Such a plant can also say how far a
coarse stretch needs rolling out (``coarse_rows``), so that few steps past the cut are
thrown away.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import mujoco
import mujoco.rollout
import numpy as np
from numpy.typing import NDArray

from app.constants import G
from app.plant import FloatArray

BoolArray = NDArray[np.bool_]

FSTATE = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
"""The state a plant saves and restores: time, qpos, qvel and the rest of the physics."""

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

FINE_TICKS = 32
"""The most ticks of one fine rollout piece. A piece is sized to what it likely covers:
from a free state up to the tick of the predicted touch (gap / approach speed), in
contact the contact's half period pi sqrt(m_eff / k_c) plus 2 ticks (9-15 ms of table
3.1); a resting ball continues piece by piece. Results do not depend on the sizes (each
tick depends on its start state only), the cost does: fine steps past the piece's use are
thrown away."""

Rolled = tuple[FloatArray, FloatArray | None, FloatArray | None]
"""States at the ends of ticks, and each tick's wrench (n, 6) and contact force (n,)
(None, None from the flight model: no contact force)."""

GapFn = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
"""Rows of qpos and qvel -> the ball's gap to the plate surface along its normal (m,
negative in contact) and the approach speed (m/s, positive closing)."""

GapAtFn = Callable[[FloatArray], tuple[float, float]]
"""One full state -> the :data:`GapFn` of it, as floats."""

WrenchFn = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
"""Rows of qpos and the sensors they produce -> the contact wrench on the platform (n, 6)
and the contact force (n,)."""

CoarseRowsFn = Callable[[FloatArray, int, int], int]
"""(start state, its tick, rows) -> how many control rows a coarse stretch rolls out."""


def state_columns(model: mujoco.MjModel) -> tuple[slice, slice]:
    """The qpos and qvel columns of a :data:`FSTATE` state (the time first, then qpos, qvel)."""
    return slice(1, 1 + model.nq), slice(1 + model.nq, 1 + model.nq + model.nv)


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


def all_rows(s: FloatArray, k: int, rows: int) -> int:
    """The default :data:`CoarseRowsFn`: a coarse stretch rolls out all its rows."""
    return rows


class ShortSteps:
    """Steps of the fine model at lengths chosen per rollout (a contact's shortened step
    and the rest of its tick): MuJoCo takes a step's length from the model, so this keeps
    a copy of its own, set just before each of its rollouts; no other model changes."""

    def __init__(self, fine: mujoco.MjModel) -> None:
        self._model = copy.deepcopy(fine)

    def at(self, dt: float) -> mujoco.MjModel:
        """The model with the step ``dt``, s, for the next rollout."""
        self._model.opt.timestep = dt
        return self._model


class TickEngine:
    """Ticks of a lumped plant's MuJoCo model, coarse and fine (the module docstring).

    ``model``, ``data``: the plant's model and data (the paced tick steps ``data`` in
    place; rollouts start from the states they are given). ``tick``: the sample time, s,
    of ``substeps`` model steps, ``substeps * contact_substeps`` fine ones;
    ``contact_time``: the contact's half period, s (sizes fine pieces); ``flight_model``:
    step coarse ticks with the flight model (a plant whose only contact is the ball on
    the plate's top face, guarded by the fine-tick predicate). ``gap``, ``gap_at``,
    ``wrench``, ``coarse_rows``: the plant's geometry, as their types say.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tick: float,
        substeps: int,
        contact_substeps: int,
        contact_time: float,
        flight_model: bool,
        gap: GapFn,
        gap_at: GapAtFn,
        wrench: WrenchFn,
        coarse_rows: CoarseRowsFn = all_rows,
    ) -> None:
        self._m, self._d = model, data
        self._h = tick
        self._ns = substeps
        self._nf = substeps * contact_substeps
        self.fine = self._nf > self._ns  # contact substeps in use
        self._gap, self._gap_at, self._wrench = gap, gap_at, wrench
        self._coarse_rows = coarse_rows
        # the fine model: the same model at a step contact_substeps times shorter
        self._mf = copy.deepcopy(model)
        self._mf.opt.timestep = model.opt.timestep / contact_substeps
        if flight_model:
            # one frictionless contact: projected Gauss-Seidel solves it as exactly as
            # Newton (states within 1e-14) in 12 % less time per step
            self._mf.opt.solver = mujoco.mjtSolver.mjSOL_PGS
        self._df = mujoco.MjData(self._mf)
        self._short = ShortSteps(self._mf)
        self._dt_fine = float(self._mf.opt.timestep)
        # the flight model: coarse ticks start clear of the plate (the fine-tick predicate)
        # and are kept only up to the first near start state, so no contact can arise in
        # them; the same model with collision, constraint solver and sensors switched off
        # steps them 25 % faster to the same bits (test_lookahead_equals_paced_with_rewind:
        # the paced plant steps the full model)
        self._mc = model
        if self.fine and flight_model:
            self._mc = copy.deepcopy(model)
            self._mc.opt.disableflags |= FLIGHT_DISABLE
        self._contact_ticks = min(FINE_TICKS, math.ceil(contact_time / tick) + 2)
        self._nstate = mujoco.mj_stateSize(model, FSTATE)
        self._qs, self._vs = state_columns(model)
        # both modes integrate in C (one tick per read when paced)
        self.runner: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(nthread=0)

    @property
    def flight(self) -> bool:
        """Whether coarse ticks are stepped with the flight model."""
        return self._mc is not self._m

    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None

    def state(self) -> FloatArray:
        """The current full state of the plant's data."""
        s = np.empty(self._nstate)
        mujoco.mj_getState(self._m, self._d, s, FSTATE)
        return s

    # --- the fine-tick predicate -------------------------------------------------------
    def near(self, states: FloatArray) -> BoolArray:
        """The fine-tick predicate on full states (rows), see :data:`NEAR_GAP`: gap along
        the plate normal <= 2 h max(0, approach speed) + NEAR_GAP."""
        gap, approach = self._gap(states[:, self._qs], states[:, self._vs])
        result: BoolArray = gap <= 2 * self._h * np.maximum(approach, 0.0) + NEAR_GAP
        return result

    def near_at(self, s: FloatArray) -> bool:
        """:meth:`near` of one full state ``s`` (the same float operations)."""
        gap, approach = self._gap_at(s)
        return gap <= 2 * self._h * max(approach, 0.0) + NEAR_GAP

    def _piece_ticks(self, s: FloatArray) -> int:
        """The size of a fine piece from the state ``s`` (see :data:`FINE_TICKS`)."""
        g, v = self._gap_at(s)
        if g <= 0:
            return self._contact_ticks
        if v <= 0:
            return 1
        return int(min(g / (v * self._h), FINE_TICKS - 1)) + 1

    # --- ticks ----------------------------------------------------------------------------
    def paced_tick(self, ctrl: FloatArray, k: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """One tick ``k`` (``ctrl``: the controls of it and the next) as :meth:`advance`
        steps it (the same steps, so the same sample), a coarse tick stepped in place in
        the plant's data, the cheaper way for a real-time loop. Returns the state at its
        end (one row), its wrench and force; the data is left at that state."""
        m, d = self._m, self._d
        if self.fine and self.near(self.state()[None, :])[0]:
            states, tau, f = self.advance(ctrl, k)
        else:
            d.ctrl[:] = ctrl[0]
            mujoco.mj_step(m, d, nstep=self._ns)
            states = self.state()[None, :]
            if self.fine and self.near(states)[0]:  # the next tick is fine: its mean force
                _, tau, f = self._roll_fine(states[0], ctrl[1:])
            else:
                d.ctrl[:] = ctrl[1]
                mujoco.mj_forward(m, d)
                tau, f = self._wrench(states[:, self._qs], d.sensordata[None, :].copy())
        mujoco.mj_setState(m, d, states[-1], FSTATE)
        d.ctrl[:] = ctrl[-1]
        return states, tau, f

    def advance(self, ctrl: FloatArray, k: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """From the data's current state (tick ``k``) to tick k + n, ``ctrl`` the controls
        of ticks k to k + n (n + 1 rows): the states of ticks k + 1 .. k + n and their
        wrench and force (each acting over the tick the state starts). A tick whose start
        state is :meth:`near` is integrated fine. Coarse stretches are rolled out (as far
        as ``coarse_rows`` says) and cut at the first near state; fine ones in pieces of at
        most FINE_TICKS, cut at the first state that is no longer near; then the other
        kind continues from there. The data is not changed."""
        n = len(ctrl) - 1
        out_s = np.empty((n, self._nstate))
        out_tau = np.zeros((n, 6))  # rows of flight model ticks stay 0
        out_f = np.zeros(n)
        s = self.state()
        fine = self.fine and self.near_at(s)
        j = 0  # the tick (relative to k) whose start state is s
        while j <= n:
            ends, tau, f, stay, stop = self._stretch(fine, s, ctrl, j, k)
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

    def _stretch(
        self, fine: bool, s: FloatArray, ctrl: FloatArray, j: int, k: int
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None, bool, int]:
        """One stretch of :meth:`advance` from the state ``s`` of its tick ``j`` (tick
        ``k + j``): the rolled ticks (:data:`Rolled`), whether the kind of tick stays after
        the stretch, and the tick it stops at."""
        n = len(ctrl) - 1
        if fine:
            L = min(n - j + 1, self._piece_ticks(s))
            ends, tau, f = self._roll_fine(s, ctrl[j : j + L])
            still = self.near(ends)
            i = int(still.argmin())  # the first state no longer near, if any
            stay = bool(still[i])  # near to the end of the piece: stays fine
            return ends, tau, f, stay, j + len(ends) if stay else j + 1 + i
        L = n - j + 1
        if self.fine:
            L = self._coarse_rows(s, k + j, L)
        ends, tau_c, f_c = self._roll_coarse(s, ctrl[j : j + L])
        near = self.near(ends) if self.fine else np.zeros(len(ends), bool)
        if near.any():  # a near state ends a coarse stretch
            return ends, tau_c, f_c, False, j + 1 + int(near.argmax())
        if j + L - 1 >= n:
            return ends, tau_c, f_c, False, n + 1
        return ends, tau_c, f_c, True, j + L - 1  # a shortened stretch that met no near state

    def _rollout(
        self,
        m: mujoco.MjModel,
        d: mujoco.MjData,
        s0: FloatArray,
        rows: FloatArray,
        sensors: bool = True,
    ) -> tuple[FloatArray, FloatArray]:
        """One rollout in C from the state ``s0``, a step per control row: the states after
        the steps, and each step's sensors (those of the state it starts from; none, as
        zero columns, without ``sensors``: the flight model has none)."""
        assert self.runner is not None
        states = np.empty((len(rows), self._nstate))
        sens = np.empty((len(rows), m.nsensordata if sensors else 0))
        self.runner.rollout(
            [m],
            [d],
            s0[None, :],
            np.ascontiguousarray(rows[None, :, :]),
            nstep=len(rows),
            skip_checks=True,  # shapes are built here; saves ~50 us per read
            state=states[None, :, :],
            sensordata=sens[None, :, :] if sensors else None,
        )
        return states, sens

    def _roll_coarse(self, s0: FloatArray, ctrl: FloatArray) -> Rolled:
        """Integrate the ticks whose controls are the rows of ``ctrl`` from the state
        ``s0``: ``len(ctrl) - 1`` ticks of ``substeps`` steps and one more step for the
        last state's sensors; each tick's force is the one its start state produces (the
        sample convention)."""
        n = len(ctrl)
        N = self._ns
        if self.flight:
            # the flight model: ticks clear of the plate, no contact force (module docstring)
            if n < 2:
                return np.empty((0, self._nstate)), None, None
            rows = ctrl[:-1] if N == 1 else ctrl[:-1].repeat(N, axis=0)
            states, _ = self._rollout(self._mc, self._d, s0, rows, sensors=False)
            return states[N - 1 :: N], None, None
        rows = ctrl if N == 1 else np.concatenate((ctrl[:-1].repeat(N, axis=0), ctrl[-1:]))
        states, sens = self._rollout(self._m, self._d, s0, rows)
        starts = np.concatenate((s0[None, :], states))  # row i: the state before step i
        last = (n - 1) * N  # the row of the last tick's start state
        tau, f = self._wrench(starts[0 : last + 1 : N, self._qs], sens[::N])
        return starts[N : last + 1 : N], tau, f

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
        states, sens = self._rollout(self._mf, self._df, s0, ctrl.repeat(N, axis=0))
        starts = np.concatenate((s0[None, :], states))  # row i: the state before step i
        p, tau1 = self._touch(starts)
        if not tau1 < self._dt_fine:  # no contact start, or one the full step just reaches
            tau, f = self._wrench(starts[:-1, self._qs], sens)
            m = tick_mean(np.concatenate((tau, f[:, None]), axis=1), N)  # one summation order
            return states[N - 1 :: N], m[:, :6], m[:, 6]
        return self._redo_touch_tick(ctrl, starts, sens, p, tau1)

    def _touch(self, states: FloatArray) -> tuple[int, float]:
        """The first step (from row ``p`` of ``states``) that reaches the surface, and the
        length of the step from that row that ends :data:`TOUCH_DEPTH` inside it (inf: no
        step reaches it). The shortened step solves the gap g0 + r tau + a_n tau^2 =
        -TOUCH_DEPTH after a semi-implicit Euler step, a_n = -g (the ball's fall; a plate
        acceleration of 4 g moves the end by < 4e-7 m in the <= 0.1 ms step, inside
        TOUCH_DEPTH)."""
        gap, approach = self._gap(states[:, self._qs], states[:, self._vs])
        cross = (gap[:-1] > 0) & (gap[1:] <= 0)
        p = int(cross.argmax())
        if not cross[p]:
            return p, math.inf
        c = float(gap[p]) + TOUCH_DEPTH
        r = -float(approach[p])
        return p, 2 * c / (-r + math.sqrt(r * r + 4 * G * c))

    def _redo_touch_tick(
        self, ctrl: FloatArray, starts: FloatArray, sens: FloatArray, p: int, tau1: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`_roll_fine` up to the tick whose step from ``starts[p]`` (the states
        before the steps, and their sensors ``sens``) reaches the surface, that tick redone
        from there: the shortened step ``tau1``, then the rest of the tick in equal
        steps. The pieces end with that tick."""
        N, dt = self._nf, self._dt_fine
        T, a = divmod(p, N)  # in tick T, after a steps
        b = N - a
        rest = (b * dt - tau1) / b
        row = ctrl[T][None, :]
        short, df = self._short, self._df
        s1, sens1 = self._rollout(short.at(tau1), df, starts[p], row)
        s2, sens2 = self._rollout(short.at(rest), df, s1[0], row.repeat(b, axis=0))
        # every step's start state and sensors to the end of tick T, whose N + 1 steps are
        # a as they were, the shortened one and b of the rest
        step_starts = np.concatenate((starts[: p + 1], s1, s2[:-1]))
        step_sens = np.concatenate((sens[:p], sens1, sens2))
        w = np.concatenate((np.full(a, dt), [tau1], np.full(b, rest))) / (N * dt)
        tau, f = self._wrench(step_starts[:, self._qs], step_sens)
        x = np.concatenate((tau, f[:, None]), axis=1)  # one summation order for both
        m = np.concatenate((tick_mean(x[: T * N], N), weighted_sum(x[T * N :], w)))
        ends = np.concatenate((starts[N : T * N + 1 : N], s2[-1:]))
        return ends, m[:, :6], m[:, 6]
