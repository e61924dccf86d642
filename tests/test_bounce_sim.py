"""A small numpy ground truth for the bouncing blocks: a ball over a prescribed platform.

Not the project's MuJoCo plant: an independent, deliberately simple simulator, so the
controller's tests do not rest on the plant they are meant to control.

- The ball moves vertically; its height is the ball-centre height relative to touching the
  neutral platform (the station frame), so contact means ``z_b < z_p``.
- The platform follows the commanded setpoints exactly (linear interpolation of the pose,
  of the twist for its velocity, the last one held): the thesis's prescribed middle plate.
  Optionally (``plate_mass``) a plate on a spring-damper rides on that prescribed point
  and the ball hits the plate (the thesis's lumped 1D plant, table 3.1).
- Contact: linear spring-damper ``F = max(0, k_c pen + d_c pen_dot)`` (never pulls),
  integrated by semi-implicit Euler at ``substeps`` per tick; free flight (no contact
  possible within the tick) is integrated exactly.
- Sample ``k`` at ``t_k = k h`` reports the mean force over ``[t_k - h/2, t_k + h/2]`` and
  the platform pose and twist at ``t_k``, so the sum of the force samples times ``h`` is the
  momentum given to the ball.

The tests at the bottom check the simulator itself against closed forms and scipy.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from app.bounce.bouncer import Bouncer, BouncerOutput
from app.plant import FloatArray, PlatformStates, SetpointHorizon

G = 9.81


@dataclass
class Samples:
    t: FloatArray
    pose: FloatArray
    twist: FloatArray
    wrench: FloatArray
    ball_z: FloatArray
    ball_v: FloatArray
    force: FloatArray

    def states(self) -> PlatformStates:
        return PlatformStates(self.t, self.pose, self.twist, self.wrench)


@dataclass
class _State:
    k: int  # samples produced
    zb: float
    vb: float
    ball: bool
    zq: float  # sprung plate position and velocity (when plate_mass is set)
    vq: float
    sp_t: FloatArray
    sp_z: FloatArray
    sp_v: FloatArray


@dataclass
class BallPlant:
    tick: float = 1e-3
    k_c: float = 3000.0
    d_c: float = 3.0
    m_b: float = 0.057
    g: float = G
    substeps: int = 40
    plate_mass: float | None = None
    k_s: float = 2000.0
    d_s: float = 20.0
    x_contact: float = 0.0  # where on the plate the ball lands (for the moments)
    s: _State = field(init=False)
    contacts: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    """Exact contacts (substep resolution): t_start, v_start, z_start, t_end, v_end, z_end."""
    _open: tuple[float, float, float] | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        z = np.zeros(1)
        self.s = _State(0, 0.0, 0.0, False, 0.0, 0.0, np.array([-1e9]), z.copy(), z.copy())

    # ------------------------------------------------------------------ control
    @property
    def t(self) -> float:
        return self.s.k * self.tick

    def drop(self, height: float, v: float = 0.0) -> float:
        """Release the ball; returns the release time (half a tick after ``t``: the
        state is kept at the boundary between two sample intervals)."""
        self.s.zb, self.s.vb, self.s.ball = height, v, True
        return self.t + 0.5 * self.tick

    def command(self, h: SetpointHorizon) -> None:
        s = self.s
        keep = s.sp_t < h.t[0]
        tw = h.twist[:, 2] if len(h.twist) else np.zeros(len(h))
        s.sp_t = np.concatenate((s.sp_t[keep], h.t))
        s.sp_z = np.concatenate((s.sp_z[keep], h.pose[:, 2]))
        s.sp_v = np.concatenate((s.sp_v[keep], tw))

    def snapshot(self) -> tuple[_State, int, tuple[float, float, float] | None]:
        s = self.s
        st = _State(s.k, s.zb, s.vb, s.ball, s.zq, s.vq, s.sp_t, s.sp_z, s.sp_v)
        return st, len(self.contacts), self._open

    def restore(self, snap: tuple[_State, int, tuple[float, float, float] | None]) -> None:
        st, n, op = snap
        self.s = _State(**{f: getattr(st, f) for f in st.__dataclass_fields__})
        del self.contacts[n:]
        self._open = op

    def middle(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        s = self.s
        return np.interp(t, s.sp_t, s.sp_z), np.interp(t, s.sp_t, s.sp_v)

    # ------------------------------------------------------------------ stepping
    def run(self, n: int) -> Samples:
        h = self.tick
        out = np.zeros((n, 5))  # t, force, ball z, ball v, (unused)
        pose = np.zeros((n, 6))
        twist = np.zeros((n, 6))
        sprung = self.plate_mass is not None
        for i in range(n):
            s = self.s
            k = s.k + 1
            tk = k * h
            t_a = tk - 0.5 * h
            ts = t_a + h * (np.arange(self.substeps) + 0.5) / self.substeps
            zm, vm = self.middle(ts)
            far = True
            if s.ball:
                zp_hi = max(float(zm.max()), s.zq + abs(s.vq) * h + 0.01) if sprung else zm.max()
                far = s.zb - zp_hi > abs(s.vb) * h + self.g * h * h + 1e-3
            if sprung or not far:
                f_sum, zb_mid, vb_mid = self._fine(ts, zm, vm)
            else:
                d = 0.5 * h
                zb_mid = s.zb + s.vb * d - 0.5 * self.g * d * d
                vb_mid = s.vb - self.g * d
                s.zb += s.vb * h - 0.5 * self.g * h * h
                s.vb -= self.g * h
                f_sum = 0.0
            s.k = k
            if sprung:
                zp_k, vp_k = s.zq_mid, s.vq_mid  # type: ignore[attr-defined]
            else:
                zpk, vpk = self.middle(np.array([tk]))
                zp_k, vp_k = float(zpk[0]), float(vpk[0])
            f = f_sum / self.substeps
            out[i, :4] = (tk, f, zb_mid, vb_mid)
            pose[i, 2] = zp_k
            twist[i, 2] = vp_k
        wrench = np.zeros((n, 6))
        wrench[:, 2] = -out[:, 1]
        wrench[:, 4] = self.x_contact * out[:, 1]  # My = -x Fz
        return Samples(out[:, 0], pose, twist, wrench, out[:, 2], out[:, 3], out[:, 1])

    def _fine(self, ts: FloatArray, zm: FloatArray, vm: FloatArray) -> tuple[float, float, float]:
        s = self.s
        ds = self.tick / self.substeps
        m, g, kc, dc = self.m_b, self.g, self.k_c, self.d_c
        sprung = self.plate_mass is not None
        M = self.plate_mass or 1.0
        f_sum = 0.0
        zb, vb, zq, vq = s.zb, s.vb, s.zq, s.vq
        mid = self.substeps // 2
        zb_mid = vb_mid = 0.0
        for j in range(len(ts)):
            if sprung:
                zp, vp = zq, vq
            else:
                zp, vp = float(zm[j]), float(vm[j])
            f = 0.0
            if s.ball:
                pen = zp - zb
                if pen > 0.0:
                    f = max(0.0, kc * pen + dc * (vp - vb))
                t_j = float(ts[j]) - 0.5 * ds
                if f > 0.0 and self._open is None:
                    self._open = (t_j, vb, zb)
                elif f == 0.0 and self._open is not None:
                    self.contacts.append((*self._open, t_j, vb, zb))
                    self._open = None
                vb += (f / m - g) * ds
                zb += vb * ds
            if sprung:
                fs = -self.k_s * (zq - float(zm[j])) - self.d_s * (vq - float(vm[j]))
                vq += (fs - f) / M * ds
                zq += vq * ds
            f_sum += f
            if j == mid - 1:
                zb_mid, vb_mid = zb, vb
                s.zq_mid, s.vq_mid = zq, vq  # type: ignore[attr-defined]
        s.zb, s.vb, s.zq, s.vq = zb, vb, zq, vq
        return f_sum, zb_mid, vb_mid


@dataclass
class Loop:
    """Bouncer and BallPlant in the station loop's pattern: read a batch, step, keep the
    consumed samples (the plant recomputes the rest under the new plan), command."""

    bouncer: Bouncer
    plant: BallPlant
    batch: int | None = None  # fixed batch size; None: up to the bouncer's hint
    max_batch: int = 2000
    records: list[Samples] = field(default_factory=list)
    events: list[object] = field(default_factory=list)
    plans: list[SetpointHorizon] = field(default_factory=list)
    hint: float | None = None

    def step(self) -> BouncerOutput:
        p = self.plant
        if self.batch is not None:
            n = self.batch
        elif self.hint is not None and self.hint > p.t + p.tick:
            n = min(self.max_batch, max(1, math.ceil((self.hint - p.t) / p.tick)))
        else:
            n = 1
        snap = p.snapshot()
        smp = p.run(n)
        out = self.bouncer.step(smp.states())
        if out.consumed < n:
            p.restore(snap)
            smp = p.run(out.consumed)
        self.records.append(smp)
        self.events.extend(out.events)
        if out.plan is not None:
            p.command(out.plan)
            self.plans.append(out.plan)
        self.hint = out.hint_until
        return out

    def run_until(self, t_end: float) -> None:
        while self.plant.t < t_end - 1e-9:
            self.step()

    def joined(self) -> Samples:
        r = self.records
        return Samples(
            *(np.concatenate([getattr(x, f) for x in r]) for f in Samples.__annotations__)
        )


def true_contacts(force: FloatArray) -> list[tuple[int, int]]:
    on = force > 0.0
    edges = np.diff(on.astype(np.int8), prepend=0, append=0)
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def true_apexes(smp: Samples) -> FloatArray:
    cs = true_contacts(smp.force)
    return np.array([smp.ball_z[a[1] + 1 : b[0]].max() for a, b in itertools.pairwise(cs)])


# ---------------------------------------------------------------------- self-tests
def test_free_fall_matches_closed_form() -> None:
    p = BallPlant()
    t0 = p.drop(1.0)
    smp = p.run(300)
    t = smp.t - t0
    assert np.allclose(smp.ball_z, 1.0 - 0.5 * G * t * t, atol=1e-12)
    assert np.all(smp.force == 0.0)


def _ode_bounce(k_c: float, d_c: float, h0: float) -> tuple[float, float, float]:
    """Drop on a fixed plate: (impulse, contact time, COR) from scipy."""
    m = 0.057
    v0 = -math.sqrt(2 * G * h0)

    def rhs(_t: float, y: FloatArray) -> list[float]:
        pen = -y[0]
        f = max(0.0, k_c * pen - d_c * y[1]) if pen > 0 else 0.0
        return [y[1], f / m - G]

    def leave(_t: float, y: FloatArray) -> float:
        return k_c * -y[0] - d_c * y[1] if -y[0] > 0 else -1.0

    leave.terminal = True  # type: ignore[attr-defined]
    leave.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0, 0.2), [0.0, v0], events=leave, rtol=1e-10, atol=1e-12, max_step=1e-5)
    T = float(sol.t_events[0][0])
    v1 = float(sol.y_events[0][0][1])
    return m * (v1 - v0) + m * G * T, T, v1 / -v0


def test_contact_matches_ode() -> None:
    p = BallPlant(k_c=3000.0, d_c=3.0, substeps=200)
    p.drop(1.0)
    smp = p.run(600)
    J, T, e = _ode_bounce(3000.0, 3.0, 1.0)
    (a, b), *_ = true_contacts(smp.force)
    assert abs(smp.force.sum() * p.tick - J) < 2e-3 * J
    assert abs((b - a + 1) * p.tick - T) <= 1.5e-3
    v_after = smp.ball_v[b + 1] + G * 0.5e-3  # half a tick after the contact end
    assert abs(v_after / math.sqrt(2 * G) - e) < 0.01
