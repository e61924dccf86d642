"""A small numpy ground truth for the bouncing blocks: a ball over a prescribed platform.

Not the project's MuJoCo plant: an independent, deliberately simple simulator, so the
controller's tests do not rest on the plant they are meant to control.

- The ball moves vertically; its height is the ball-centre height relative to touching the
  neutral platform (the station frame), so contact means ``z_b < z_p``.
- The platform follows the commanded setpoints exactly (linear interpolation of the pose,
  of the twist for its velocity, the last one held): the thesis's prescribed middle plate.
  Optionally (``plate_mass``) a plate on a spring-damper rides on that prescribed point
  and the ball hits the plate (the thesis's lumped 1D plant, table 3.1).
- Contact: linear spring-damper ``F = max(0, k_c pen + d_c pen_dot)`` (never pulls).
- Integration and samples as in a MuJoCo plant (semi-implicit Euler, one step a tick):
  sample ``k`` is the state at ``t_k = k h`` and the force that state produces, which acts
  over the step from ``t_k`` to ``t_{k+1}``; so the sum of the force samples times ``h`` is
  the momentum the contact gives the ball. Between samples the ball's free flight is the
  discrete one (its samples lie on a parabola; ``free_parabola`` fits it).

tests/test_bounce_sim.py checks the simulator itself against closed forms and scipy.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.bounce.bouncer import Bouncer, BouncerOutput
from app.constants import G
from app.plant import FloatArray, PlatformStates, SetpointHorizon


def contact_pulse(J: float, T_c: float, d: float) -> tuple[float, float, float, float]:
    """A raised-cosine contact force of impulse ``J`` lasting ``T_c``, ``d`` after its start
    (``d`` held at ``T_c`` once it is over): ``(d, f, ∫f, ∫∫f)`` with ``A = J / T_c``,
    ``w = 2π / T_c``: ``f = A (1 - cos w d)``, ``∫f = A (d - sin(w d) / w)``,
    ``∫∫f = A (d²/2 + (cos(w d) - 1) / w²)``."""
    A, T, w = J / T_c, T_c, 2 * math.pi / T_c
    d = min(d, T)
    f = A * (1 - math.cos(w * d)) if d < T else 0.0
    imp = A * (d - math.sin(w * d) / w)
    mom = A * (0.5 * d * d + (math.cos(w * d) - 1) / (w * w))
    return d, f, imp, mom


@dataclass
class Samples:
    t: FloatArray
    pose: FloatArray
    twist: FloatArray
    wrench: FloatArray
    ball_z: FloatArray
    ball_v: FloatArray
    force: FloatArray
    ball_xy: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))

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
    plate_mass: float | None = None
    k_s: float = 2000.0
    d_s: float = 20.0
    x_contact: float = 0.0  # where on the plate the ball lands (for the moments)
    s: _State = field(init=False)

    def __post_init__(self) -> None:
        z = np.zeros(1)
        self.s = _State(0, 0.0, 0.0, False, 0.0, 0.0, np.array([-1e9]), z.copy(), z.copy())

    # ------------------------------------------------------------------ control
    @property
    def t(self) -> float:
        return self.s.k * self.tick

    def drop(self, height: float, v: float = 0.0) -> float:
        """Release the ball now; returns the release time."""
        self.s.zb, self.s.vb, self.s.ball = height, v, True
        return self.t

    def command(self, h: SetpointHorizon) -> None:
        s = self.s
        keep = s.sp_t < h.t[0]
        tw = h.twist[:, 2] if len(h.twist) else np.zeros(len(h))
        s.sp_t = np.concatenate((s.sp_t[keep], h.t))
        s.sp_z = np.concatenate((s.sp_z[keep], h.pose[:, 2]))
        s.sp_v = np.concatenate((s.sp_v[keep], tw))

    def snapshot(self) -> _State:
        s = self.s
        return _State(s.k, s.zb, s.vb, s.ball, s.zq, s.vq, s.sp_t, s.sp_z, s.sp_v)

    def restore(self, snap: _State) -> None:
        self.s = _State(**{f: getattr(snap, f) for f in snap.__dataclass_fields__})

    def middle(self, t: float) -> tuple[float, float]:
        s = self.s
        return float(np.interp(t, s.sp_t, s.sp_z)), float(np.interp(t, s.sp_t, s.sp_v))

    # ------------------------------------------------------------------ stepping
    def _platform(self, t: float) -> tuple[float, float]:
        if self.plate_mass is not None:
            return self.s.zq, self.s.vq
        return self.middle(t)

    def _force(self, zp: float, vp: float) -> float:
        s = self.s
        pen = zp - s.zb
        if not s.ball or pen <= 0.0:
            return 0.0
        return max(0.0, self.k_c * pen + self.d_c * (vp - s.vb))

    def run(self, n: int) -> Samples:
        """``n`` steps: each uses the force of the current state over the step
        (semi-implicit Euler), then samples the new state and its force."""
        h, g, m = self.tick, self.g, self.m_b
        out = np.zeros((n, 4))  # t, force, ball z, ball v
        pose = np.zeros((n, 6))
        twist = np.zeros((n, 6))
        s = self.s
        t = s.k * h
        zp, vp = self._platform(t)
        f = self._force(zp, vp)
        for i in range(n):
            if s.ball:
                s.vb += h * (f / m - g)
                s.zb += h * s.vb
            if self.plate_mass is not None:
                zm, vm = self.middle(t)
                fs = -self.k_s * (s.zq - zm) - self.d_s * (s.vq - vm)
                s.vq += h * (fs - f) / self.plate_mass
                s.zq += h * s.vq
            s.k += 1
            t = s.k * h
            zp, vp = self._platform(t)
            f = self._force(zp, vp)
            out[i] = (t, f, s.zb, s.vb)
            pose[i, 2] = zp
            twist[i, 2] = vp
        wrench = np.zeros((n, 6))
        wrench[:, 2] = -out[:, 1]
        wrench[:, 4] = self.x_contact * out[:, 1]  # My = -x Fz
        return Samples(out[:, 0], pose, twist, wrench, out[:, 2], out[:, 3], out[:, 1])


@dataclass
class _IdealState:
    k: int
    mode: str  # "none", "free", "contact"
    t0: float  # launch (free) or contact start (contact)
    z0: float
    v0: float
    J: float  # contact impulse
    sp_t: FloatArray
    sp_z: FloatArray
    sp_v: FloatArray


@dataclass
class IdealCorPlant:
    """Ball over a prescribed platform with an ideal contact: wherever and whenever the
    ball's parabola meets the platform (found to 1e-12 s, between samples), it stays in
    contact for ``T_c`` under a smooth force pulse ``(J/T_c)(1 - cos(2π s/T_c))`` whose
    impulse makes it leave with exactly ``v_o - V = -e (v_i - V)`` (V: the platform's
    velocity at the contact start). Samples are exact: the state and the force at ``t_k``
    (a continuous force sampled, as on the robot), the platform pose and twist at
    ``t_k``. Its COR does not depend on where the contact falls between two samples."""

    tick: float = 1e-3
    e: float = 0.72
    T_c: float = 0.012
    m_b: float = 0.057
    g: float = G
    s: _IdealState = field(init=False)

    def __post_init__(self) -> None:
        z = np.zeros(1)
        self.s = _IdealState(0, "none", 0.0, 0.0, 0.0, 0.0, np.array([-1e9]), z.copy(), z.copy())

    @property
    def t(self) -> float:
        return self.s.k * self.tick

    def drop(self, height: float, v: float = 0.0) -> float:
        self.s.mode, self.s.t0, self.s.z0, self.s.v0 = "free", self.t, height, v
        return self.t

    def command(self, h: SetpointHorizon) -> None:
        BallPlant.command(self, h)  # type: ignore[arg-type]

    def snapshot(self) -> _IdealState:
        return _IdealState(**{f: getattr(self.s, f) for f in self.s.__dataclass_fields__})

    def restore(self, snap: _IdealState) -> None:
        self.s = _IdealState(**{f: getattr(snap, f) for f in snap.__dataclass_fields__})

    def middle(self, t: float) -> tuple[float, float]:
        s = self.s
        return float(np.interp(t, s.sp_t, s.sp_z)), float(np.interp(t, s.sp_t, s.sp_v))

    def _ball(self, t: float) -> tuple[float, float, float]:
        """Ball z, v and contact force at time t in the current mode."""
        s, g = self.s, self.g
        d = t - s.t0
        if s.mode == "free":
            return s.z0 + s.v0 * d - 0.5 * g * d * d, s.v0 - g * d, 0.0
        d, f, imp, mom = contact_pulse(s.J, self.T_c, d)
        z = s.z0 + s.v0 * d - 0.5 * g * d * d + mom / self.m_b
        v = s.v0 - g * d + imp / self.m_b
        return z, v, f

    def _advance(self, t: float) -> None:
        """Switch modes up to time t (contact starts and ends between samples)."""
        s = self.s
        for _ in range(4):
            if s.mode == "contact" and t >= s.t0 + self.T_c:
                te = s.t0 + self.T_c
                z, v, _ = self._ball(te)
                s.mode, s.t0, s.z0, s.v0 = "free", te, z, v
                continue
            if s.mode == "free":
                t_prev = max(s.t0, t - self.tick)
                gap_now = self._ball(t)[0] - self.middle(t)[0]
                gap_prev = self._ball(t_prev)[0] - self.middle(t_prev)[0]
                if (
                    gap_now < 0.0
                    and (gap_prev >= 0.0 or t_prev == s.t0)
                    and self._ball(t)[1] < self.middle(t)[1]
                ):
                    lo, hi = t_prev, t
                    if gap_prev < 0.0:
                        break  # launched below the platform: wait until it is above
                    for _ in range(60):
                        mid = 0.5 * (lo + hi)
                        if self._ball(mid)[0] - self.middle(mid)[0] >= 0.0:
                            lo = mid
                        else:
                            hi = mid
                    ta = 0.5 * (lo + hi)
                    z, v, _ = self._ball(ta)
                    V = self.middle(ta)[1]
                    v_end = V - self.e * (v - V)
                    J = self.m_b * (v_end - v + self.g * self.T_c)
                    s.mode, s.t0, s.z0, s.v0, s.J = "contact", ta, z, v, J
                    continue
            break

    def run(self, n: int) -> Samples:
        out = np.zeros((n, 4))
        pose = np.zeros((n, 6))
        twist = np.zeros((n, 6))
        for i in range(n):
            self.s.k += 1
            t = self.t
            self._advance(t)
            z, v, f = self._ball(t) if self.s.mode != "none" else (2.0, 0.0, 0.0)
            zp, vp = self.middle(t)
            out[i] = (t, f, z, v)
            pose[i, 2] = zp
            twist[i, 2] = vp
        wrench = np.zeros((n, 6))
        wrench[:, 2] = -out[:, 1]
        return Samples(out[:, 0], pose, twist, wrench, out[:, 2], out[:, 3], out[:, 1])


def _rot(rv: FloatArray) -> FloatArray:
    ang = float(np.linalg.norm(rv))
    if ang < 1e-15:
        return np.eye(3)
    k = rv / ang
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(ang) * K + (1.0 - math.cos(ang)) * (K @ K)


@dataclass
class _State3:
    k: int
    mode: str
    t0: float
    b0: FloatArray  # ball centre (station frame) at t0
    v0: FloatArray
    J: float
    n: FloatArray  # contact normal
    r: FloatArray  # contact point relative to the surface centre
    sp_t: FloatArray
    sp_pose: FloatArray
    sp_twist: FloatArray


@dataclass
class IdealCorPlant3D:
    """:class:`IdealCorPlant` in three dimensions: the platform follows the commanded
    pose (x, y, z and the tilt rx, ry) exactly; the ball meets the tilted plane where its
    centre comes within ``r_b`` of it, then a smooth pulse along the normal restitutes
    the normal velocity relative to the platform with COR ``e`` (frictionless: the
    tangential velocity is kept). The wrench is the force ``-F n`` on the platform at the
    contact point, moments about the surface centre."""

    tick: float = 1e-3
    e: float = 0.72
    T_c: float = 0.012
    m_b: float = 0.057
    r_b: float = 0.0335
    g: float = G
    s: _State3 = field(init=False)

    def __post_init__(self) -> None:
        z3 = np.zeros(3)
        self.s = _State3(
            0,
            "none",
            0.0,
            z3,
            z3,
            0.0,
            z3,
            z3,
            np.array([-1e9]),
            np.zeros((1, 6)),
            np.zeros((1, 6)),
        )

    @property
    def t(self) -> float:
        return self.s.k * self.tick

    def drop(self, height: float, x: float = 0.0, y: float = 0.0) -> float:
        self.s.mode, self.s.t0 = "free", self.t
        self.s.b0, self.s.v0 = np.array([x, y, height]), np.zeros(3)
        return self.t

    def command(self, h: SetpointHorizon) -> None:
        s = self.s
        keep = s.sp_t < h.t[0]
        tw = h.twist if len(h.twist) else np.zeros((len(h), 6))
        s.sp_t = np.concatenate((s.sp_t[keep], h.t))
        s.sp_pose = np.vstack((s.sp_pose[keep], h.pose))
        s.sp_twist = np.vstack((s.sp_twist[keep], tw))

    def snapshot(self) -> _State3:
        return _State3(**{f: getattr(self.s, f) for f in self.s.__dataclass_fields__})

    def restore(self, snap: _State3) -> None:
        self.s = _State3(**{f: getattr(snap, f) for f in snap.__dataclass_fields__})

    def platform(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Setpoints interpolated linearly, held after the last (as np.interp)."""
        s = self.s
        k = int(np.searchsorted(s.sp_t, t, side="right"))
        if k >= len(s.sp_t):
            return s.sp_pose[-1].copy(), s.sp_twist[-1].copy()
        if k == 0:
            return s.sp_pose[0].copy(), s.sp_twist[0].copy()
        w = (t - s.sp_t[k - 1]) / (s.sp_t[k] - s.sp_t[k - 1])
        return (
            s.sp_pose[k - 1] + w * (s.sp_pose[k] - s.sp_pose[k - 1]),
            s.sp_twist[k - 1] + w * (s.sp_twist[k] - s.sp_twist[k - 1]),
        )

    def _gap(self, t: float) -> float:
        """Distance from the ball to the plane minus r_b (the ball's real centre is r_b
        above the station frame's zero)."""
        b = self._ball(t)[0]
        pose, _ = self.platform(t)
        n = _rot(pose[3:6])[:, 2]
        return float((b + np.array([0.0, 0.0, self.r_b]) - pose[:3]) @ n) - self.r_b

    def _ball(self, t: float) -> tuple[FloatArray, FloatArray, float]:
        s, g = self.s, self.g
        d = t - s.t0
        gz = np.array([0.0, 0.0, g])
        if s.mode == "free":
            return s.b0 + s.v0 * d - 0.5 * gz * d * d, s.v0 - gz * d, 0.0
        d, f, imp, mom = contact_pulse(s.J, self.T_c, d)
        b = s.b0 + s.v0 * d - 0.5 * gz * d * d + s.n * mom / self.m_b
        v = s.v0 - gz * d + s.n * imp / self.m_b
        return b, v, f

    def _advance(self, t: float) -> None:
        s = self.s
        for _ in range(4):
            if s.mode == "contact" and t >= s.t0 + self.T_c:
                te = s.t0 + self.T_c
                b, v, _ = self._ball(te)
                s.mode, s.t0, s.b0, s.v0 = "free", te, b, v
                continue
            if s.mode == "free":
                t_prev = max(s.t0, t - self.tick)
                if self._ball(t)[0][2] > 0.2:  # far above anything the platform reaches
                    break
                if self._gap(t) < 0.0 <= self._gap(t_prev):
                    lo, hi = t_prev, t
                    for _ in range(60):
                        mid = 0.5 * (lo + hi)
                        if self._gap(mid) >= 0.0:
                            lo = mid
                        else:
                            hi = mid
                    ta = 0.5 * (lo + hi)
                    b, v, _ = self._ball(ta)
                    pose, tw = self.platform(ta)
                    n = _rot(pose[3:6])[:, 2]
                    rel = float((v - tw[:3]) @ n)
                    if rel < 0.0:
                        J = self.m_b * (-(1 + self.e) * rel + self.g * self.T_c * n[2])
                        r = b + np.array([0.0, 0.0, self.r_b]) - self.r_b * n - pose[:3]
                        s.mode, s.t0, s.b0, s.v0, s.J, s.n, s.r = "contact", ta, b, v, J, n, r
                        continue
            break

    def run(self, n: int) -> Samples:
        out = np.zeros((n, 4))
        pose = np.zeros((n, 6))
        twist = np.zeros((n, 6))
        wrench = np.zeros((n, 6))
        ball = np.zeros((n, 3))
        for i in range(n):
            self.s.k += 1
            t = self.t
            self._advance(t)
            if self.s.mode == "none":
                b, v, f = np.array([0.0, 0.0, 2.0]), np.zeros(3), 0.0
            else:
                b, v, f = self._ball(t)
            pz, tw = self.platform(t)
            fp = -f * self.s.n  # on the platform
            wrench[i, :3] = fp
            wrench[i, 3:] = np.cross(self.s.r, fp) if f > 0 else 0.0
            out[i] = (t, f, b[2], v[2])
            ball[i] = b
            pose[i] = pz
            twist[i] = tw
        return Samples(out[:, 0], pose, twist, wrench, out[:, 2], out[:, 3], out[:, 1], ball[:, :2])


@dataclass
class Loop:
    """Bouncer and BallPlant in the station loop's pattern: read a batch, step, keep the
    consumed samples (the plant recomputes the rest under the new plan), command."""

    bouncer: Bouncer
    plant: BallPlant | IdealCorPlant | IdealCorPlant3D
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
        snap: Any = p.snapshot()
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


def free_parabola(t: FloatArray, z: FloatArray, t_eval: float, g: float = G) -> tuple[float, float]:
    """Position and velocity at ``t_eval`` of the free-flight parabola through the samples
    ``(t, z)`` (least squares with the curvature -g fixed): the continuous flight that the
    discrete one samples."""
    d = t - t_eval
    A = np.column_stack((np.ones_like(d), d))
    (z0, v0), *_ = np.linalg.lstsq(A, z + 0.5 * g * d * d, rcond=None)
    return float(z0), float(v0)


# ---------------------------------------------------------------------- self-tests
