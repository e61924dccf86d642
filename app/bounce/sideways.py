"""Sideways bouncing (2D: x, z and the tilt about y; 3D: x, y, z and both tilts): the
stages of thesis figure 4.3 on vectors, wired by :class:`app.bounce.bouncer.Bouncer`.

At the end of each contact, in this order:

1. :meth:`Sideways.locate`: where the ball touched, from the moments, and the platform
   normal the impulse saw (:func:`contact_point`), with the tilt bias the encoders cannot
   see (``tilt_bias.py``, estimated by the bouncer from the landings);
2. :meth:`Sideways.backward` (BE): the incoming velocity, vertical from the flight time
   (the 1D block), horizontal from the distance flown, each fused with the prediction;
3. :meth:`Sideways.forward` (FE): the outgoing velocity and the launch point, from the
   impulse in three axes;
4. :meth:`Sideways.normal_speeds`: the ball's and the platform's speeds along the normal,
   for the COR filter (the restitution acts along the normal only);
5. :meth:`Sideways.learn`: the platform's tilt compliance, from how far this push turned it;
6. :meth:`Sideways.aim`: the predicted landing and the landing reference's next target;
7. :meth:`Sideways.command` (CRV and C): the wanted outgoing velocity, and the impact law
   inverted for the platform normal and its speed along it (``law3d``);
8. :meth:`Sideways.tilt`: the tilt to command, less the deflection the push will cause
   and less the tilt bias;
9. :meth:`Sideways.window_height` and :meth:`Sideways.plans`: z passes, at the predicted
   impact, the height that puts the contact point under the predicted landing at zero;
   the tilts are held over the window (and x moves, for the thesis's law).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from app.bounce.ballistics import HorizontalFlight, horizontal_flight
from app.bounce.compliance import ComplianceState, TiltCompliance, moment_impulse
from app.bounce.estimator import (
    BackwardEstimate,
    BackwardEstimator,
    BackwardInput,
    Flight,
    ForwardEstimate,
    ForwardEstimator,
    ForwardInput,
)
from app.bounce.events import BounceEstimate, Impact
from app.bounce.law3d import (
    ImpactCommand,
    LandingReference,
    LandingState,
    Law3D,
    Law3DInput,
    Reference3D,
    Reference3DInput,
)
from app.bounce.params import BounceParams
from app.bounce.trajectory import (
    AxisState,
    PlatformPlan,
    TrajectoryGenerator,
    TrajectoryLimits,
    WindowRequest,
)
from app.geometry import axis_rotation
from app.plant import FloatArray, PlatformLimits

_Z = np.array([0.0, 0.0, 1.0])


def rotation_matrix(rv: FloatArray) -> FloatArray:
    """Rotation matrix of one rotation vector (3,): Rodrigues about its axis,
    :func:`app.geometry.axis_rotation` (the identity below 1e-15 rad)."""
    ang = float(np.linalg.norm(rv))
    if ang < 1e-15:
        return np.eye(3)
    return axis_rotation(rv / ang, ang)


def contact_point(
    pose: FloatArray,
    force_sum: tuple[float, float, float],
    moment_sum: tuple[float, float, float],
    r_b: float,
) -> tuple[FloatArray, FloatArray]:
    """Ball-centre position (station frame) and platform normal at a contact, from the
    moments (derived): the force on the platform is ``-f n`` at ``r = R (ξ, η, 0)``, so
    ``R^T M = f (-η, ξ, 0)``; the ball centre is ``p + r + r_b (n - z)`` (its height is
    zero when touching the neutral platform)."""
    rot = rotation_matrix(np.asarray(pose[3:6], float))
    f = float(np.linalg.norm(force_sum))
    mp = rot.T @ np.asarray(moment_sum, float)
    xi, eta = (mp[1] / f, -mp[0] / f) if f > 0 else (0.0, 0.0)
    n = rot[:, 2]
    centre = np.asarray(pose[:3], float) + rot @ np.array([xi, eta, 0.0]) + r_b * (n - [0, 0, 1])
    return centre, n


def _t3(v: FloatArray) -> tuple[float, float, float]:
    """A 3-vector as floats (the records' form)."""
    return (float(v[0]), float(v[1]), float(v[2]))


def _t2(v: FloatArray) -> tuple[float, float]:
    """The first two components as floats (x, y; rx, ry)."""
    return (float(v[0]), float(v[1]))


@dataclass(frozen=True, slots=True)
class Flight3:
    """A 2D/3D flight: launch time, ball-centre position and velocity, variances."""

    t_o: float
    pos: FloatArray  # (3,)
    vel: FloatArray  # (3,)
    var_z: float
    var_h: float


@dataclass(frozen=True, slots=True)
class Contact3:
    """Where a contact was (stage 1)."""

    centre: FloatArray  # (3,) ball centre at the contact start (y = 0 in 2D)
    normal_start: FloatArray  # (3,) platform normal at the contact start
    normal_seen: FloatArray  # (3,) the normal of the force-weighted tilt (Impact.tilt_mean)


@dataclass(frozen=True, slots=True)
class Backward3:
    """The incoming velocity (stage 2)."""

    z: BackwardEstimate  # vertical, the 1D block's
    v_i: FloatArray  # (3,) horizontal (fused) and vertical
    var_h: float  # variance of each horizontal component


@dataclass(frozen=True, slots=True)
class Forward3:
    """The outgoing flight (stage 3)."""

    z: ForwardEstimate  # vertical, the 1D block's: flight, next arrival
    flight: Flight3  # launch point and velocity in three axes
    j_h: FloatArray  # (2,) horizontal impulse, gain corrected, N s


@dataclass(frozen=True, slots=True)
class Aim:
    """The next landing (stage 6)."""

    landing: FloatArray  # (2,) where the next contact is predicted
    state: LandingState  # the landing reference after it
    target: FloatArray  # (2,) aimed at now: the landing after the next
    v_i_pred: FloatArray  # (3,) predicted incoming velocity at the next contact


@dataclass(frozen=True, slots=True)
class Tilt:
    """The tilt for the next window (stage 8)."""

    command: FloatArray  # (3,) rotation vector to command
    deflection: FloatArray  # (2,) expected turn under the push (rx, ry)
    clipped: bool  # the tilt limit cut the command


class Sideways:
    """The sideways stages (module docstring); pure functions of their inputs, the state
    (flights, landing references, the learnt compliance) is the bouncer's.

    Parameters: a :class:`BounceParams` with ``mode`` ``2d`` or ``3d``, the plant's
    limits (it must tilt), the z plan's limits (x moves within the same velocity and
    acceleration), and the bouncer's 1D blocks ``backward``, ``forward`` and
    ``compliance``, which act on the vertical component."""

    def __init__(
        self,
        params: BounceParams,
        limits: PlatformLimits,
        z_limits: TrajectoryLimits,
        backward: BackwardEstimator,
        forward: ForwardEstimator,
        compliance: TiltCompliance,
        v_t: float,
    ) -> None:
        p = params
        if limits.tilt <= 0.0:
            raise ValueError(f"mode {p.mode} needs a platform that tilts (tilt limit 0)")
        self.params = p
        self.planar = p.mode == "2d"
        self.v_t = v_t
        self.backward_z = backward
        self.forward_z = forward
        self.compliance = compliance
        xlim = limits.stroke[0] * p.stroke_margin
        self.traj_x = TrajectoryGenerator(
            TrajectoryLimits(-xlim, xlim, z_limits.v_max, z_limits.a_max, p.j_max)
        )
        tlim = min(p.tilt_max, limits.tilt)
        self.traj_tilt = TrajectoryGenerator(
            TrajectoryLimits(-tlim, tlim, p.tilt_rate_max, p.tilt_acc_max, p.tilt_jerk_max)
        )
        self.law = Law3D(tlim * 0.999, p.law)
        self.reference = Reference3D(p.g, v_t)
        self.landing = LandingReference(
            p.landing,
            p.x_amplitude,
            (p.target_x, 0.0 if self.planar else p.target_y),
            p.circle_radius,
            p.circle_points,
        )
        self.tilt_axes = (4,) if self.planar and p.tilt_bias_gain == 0.0 else (3, 4)
        """Pose columns of the tilts commanded: ry in 2D, rx and ry in 3D; rx in 2D too
        with the tilt bias estimated (it levels the platform about x)."""

    # ------------------------------------------------------------------ estimation
    def locate(self, ev: Impact, bias: FloatArray | None = None) -> Contact3:
        """Stage 1: the ball centre and the normal from the moments; the normal the
        impulse saw from the force-weighted tilt (the platform turns under the push),
        plus the estimated tilt ``bias`` the encoders cannot see (``tilt_bias.py``)."""
        centre, n_0 = contact_point(ev.pose_start, ev.force_sum, ev.moment_sum, self.params.r_b)
        if self.planar:
            centre[1] = 0.0
        tilt = np.asarray(ev.tilt_mean, float)
        if bias is not None:
            tilt = tilt + bias
        n_c = rotation_matrix(tilt)[:, 2]
        return Contact3(centre, n_0, n_c)

    def backward(
        self, ev: Impact, at: Contact3, flight: Flight3 | None, drop: float | None
    ) -> Backward3:
        """Stage 2 (BE, thesis eqs. 4.5-4.8 corrected as in physics.md): vertical from the
        flight time to the ball-centre height on the tilted plate; horizontal from the
        distance flown over the drag-decayed flight time, ``v_h = Δx / time · decay``,
        fused with the prediction by inverse variance. ``flight`` None: the drop from
        ``drop`` (straight down). A merged or too short flight keeps the prediction."""
        p = self.params
        z_c = float(at.centre[2])
        if flight is None:
            bz = self.backward_z.step(BackwardInput(ev.t_start, z_c, None, drop))
            return Backward3(bz, np.array([0.0, 0.0, bz.v_i]), 1e-6)
        dt = ev.t_start - flight.t_o
        if ev.merged or dt < p.min_flight:
            v = float(flight.vel[2]) - p.g * dt
            bz = BackwardEstimate(v, flight.var_z, v, flight.var_z, v, flight.var_z, dt, 0.0, False)
            v_h, var_h = flight.vel[:2].copy(), flight.var_h
            return Backward3(bz, np.array([v_h[0], v_h[1], bz.v_i]), var_h)
        fl_z = Flight(flight.t_o, float(flight.pos[2]), float(flight.vel[2]), flight.var_z)
        bz = self.backward_z.step(BackwardInput(ev.t_start, z_c, fl_z))
        # drag slows the horizontal motion along the path (ballistics): the distance
        # flown gives the launch velocity, both arrive decayed
        v_h0 = float(np.linalg.norm(flight.vel[:2]))
        hf = horizontal_flight(float(flight.vel[2]), dt, p.g, self.v_t, v_h0)
        meas = (at.centre[:2] - flight.pos[:2]) / hf.time * hf.decay
        var_m = 2.0 * (p.location_sigma * hf.decay / hf.time) ** 2
        w = (1.0 / var_m) / (1.0 / var_m + 1.0 / flight.var_h)
        v_h = w * meas + (1.0 - w) * flight.vel[:2] * hf.decay
        var_h = 1.0 / (1.0 / var_m + 1.0 / flight.var_h)
        return Backward3(bz, np.array([v_h[0], v_h[1], bz.v_i]), var_h)

    def forward(self, ev: Impact, at: Contact3, bwd: Backward3) -> Forward3:
        """Stage 3 (FE): ``v_o = v_i + J / m`` per axis (the vertical by the 1D block,
        gravity over the contact included) and the launch point ``x_o = x_i + v_h T +
        (∫ (t_end - t) J_h dt) / m``. Horizontal impulse: along the normal the impulse
        saw from the vertical one (frictionless contact, ``sideways_impulse="normal"``),
        or the measured one. Its variance adds the normal's uncertainty (``normal_sigma``),
        so the distance flown keeps the horizontal velocity from drifting."""
        p = self.params
        m, gain, n_c = p.m_b, self.forward_z.gain, at.normal_seen
        v_h, centre = bwd.v_i[:2], at.centre
        fz = self.forward_z.step(
            ForwardInput(
                bwd.z.v_i,
                bwd.z.var,
                ev.t_start,
                ev.t_end,
                float(centre[2]),
                ev.impulse,
                ev.impulse_moment,
                0.0,
            )
        )
        if p.sideways_impulse == "normal":
            ratio = n_c[:2] / max(float(n_c[2]), 1e-6)
            j_h = ratio * ev.impulse / gain
            mom_h = ratio * ev.impulse_moment / gain
        else:
            j_h = np.array(ev.impulse_xy) / gain
            mom_h = np.array(ev.impulse_moment_xy) / gain
        v_oh = v_h + j_h / m
        x_o = centre[:2] + v_h * ev.duration + mom_h / m
        if self.planar:
            v_oh[1] = x_o[1] = 0.0
        j_n = ev.impulse / gain / max(float(n_c[2]), 1e-6)
        var_oh = (
            bwd.var_h
            + (p.impulse_rel_sigma * float(np.linalg.norm(j_h)) / m) ** 2
            + (p.normal_sigma * j_n / m) ** 2
            + 1e-10
        )
        v_o = np.array([v_oh[0], v_oh[1], fz.flight.v_o])
        pos_o = np.array([x_o[0], x_o[1], fz.flight.z_o])
        return Forward3(fz, Flight3(ev.t_end, pos_o, v_o, fz.flight.var_v_o, var_oh), j_h)

    @staticmethod
    def normal_speeds(
        ev: Impact, at: Contact3, bwd: Backward3, fwd: Forward3
    ) -> tuple[float, float, float]:
        """Stage 4: incoming, outgoing and platform speed along the normal the impulse
        saw, ``(v_i·n, v_o·n, v_p·n)``, for ``e = (v_o·n - v_p·n) / (v_p·n - v_i·n)``."""
        n_c = at.normal_seen
        v_pc = np.asarray(ev.twist_start[:3], float)
        return float(bwd.v_i @ n_c), float(fwd.flight.vel @ n_c), float(v_pc @ n_c)

    def learn(
        self, state: ComplianceState, ev: Impact, at: Contact3, fwd: Forward3
    ) -> ComplianceState:
        """Stage 5 (``compliance.py``): the moment impulse ``H = (r × (-J))_xy`` of this
        push about the surface centre against the turn it caused, ``θ̄ - θ_0``."""
        p, gain = self.params, self.forward_z.gain
        n_0, j_h = at.normal_start, fwd.j_h
        r = at.centre - np.asarray(ev.pose_start[:3], float) - p.r_b * (n_0 - [0.0, 0.0, 1.0])
        H = moment_impulse(r, np.array([j_h[0], j_h[1], ev.impulse / gain]))
        seen = np.asarray(ev.tilt_mean[:2], float) - np.asarray(ev.pose_start[3:5], float)
        return self.compliance.update(state, H, seen)

    # ------------------------------------------------------------------ control
    def aim(self, fwd: Forward3, state: LandingState | None) -> Aim:
        """Stage 6: the next landing ``x_o + v_h · time`` (drag-decayed flight to the
        neutral height) and the landing reference's target after it (thesis eq. 4.19
        with the predicted impact location: the flight after the next contact is the one
        being planned; with the contact just made every target would be aimed at twice)."""
        fl, fz = fwd.flight, fwd.z
        v_oh, x_o = fl.vel[:2], fl.pos[:2]
        hf: HorizontalFlight = horizontal_flight(
            fz.flight.v_o, fz.tau, self.params.g, self.v_t, float(np.linalg.norm(v_oh))
        )
        landing = x_o + v_oh * hf.time
        st = self.landing.step(self.landing.initial() if state is None else state, landing)
        v_i_pred = np.array([v_oh[0] * hf.decay, v_oh[1] * hf.decay, fz.v_i_pred])
        return Aim(landing, st, st.target.copy(), v_i_pred)

    def command(
        self, fwd: Forward3, at: Contact3, aim: Aim, e: float, z_ref: float, t_contact: float
    ) -> tuple[ImpactCommand, FloatArray]:
        """Stage 7: CRV, the outgoing velocity for the apex ``z_ref`` and the target
        (``Reference3D``, thesis eqs. 4.13-4.15), then C, the impact law inverted for
        the normal and the platform speed (``Law3D``), gravity over the contact
        included. The launch height depends weakly on the platform speed: three fixed
        point passes. Returns the command and the wanted outgoing velocity."""
        g, planar = self.params.g, self.planar
        offset = fwd.z.flight.z_o - float(at.centre[2])
        z_launch = offset
        cmd = None
        v_ref = np.zeros(3)
        for _ in range(3):
            launch = np.array([aim.landing[0], aim.landing[1], z_launch])
            v_ref = self.reference.step(Reference3DInput(z_ref, aim.target, launch, 0.0))
            if planar:
                v_ref[1] = 0.0
            cmd = self.law.step(Law3DInput(v_ref, aim.v_i_pred, e, g * t_contact))
            z_launch = offset + float(cmd.v_p[2]) * t_contact
        assert cmd is not None
        return cmd, v_ref

    def tilt(
        self,
        state: ComplianceState,
        cmd: ImpactCommand,
        aim: Aim,
        t_contact: float,
        bias: FloatArray | None = None,
    ) -> Tilt:
        """Stage 8: with ``tilt_compliance="learn"``, the push the command gives at the
        predicted landing, ``J = m (v_o - v̂_i) + m g T z``, its moment impulse ``Ĥ``,
        and ``θ_cmd = θ* - C Ĥ`` within the tilt limit (``compliance.py``); less the
        estimated tilt ``bias`` (the platform stands at the command plus it)."""
        p, planar = self.params, self.planar
        tilt_cmd = np.asarray(cmd.tilt, float)
        if p.tilt_compliance != "learn":
            return Tilt(self._unbias(tilt_cmd, bias), np.zeros(2), cmd.clipped)
        m, n_w = p.m_b, cmd.normal
        J = m * (cmd.v_o - aim.v_i_pred) + np.array([0.0, 0.0, m * p.g * t_contact])
        r_xy = aim.landing - p.r_b * n_w[:2]
        r = np.array([r_xy[0], r_xy[1], -float(r_xy @ n_w[:2]) / float(n_w[2])])
        H = moment_impulse(r, J)
        deflection = self.compliance.deflection(state, H)
        if planar:
            deflection[0] = 0.0
        tilt_cmd, c2 = self.compliance.command(state, tilt_cmd, H, self.law.tilt_max)
        if planar:
            tilt_cmd[0] = 0.0
        return Tilt(self._unbias(tilt_cmd, bias), deflection, cmd.clipped or c2)

    def _unbias(self, tilt_cmd: FloatArray, bias: FloatArray | None) -> FloatArray:
        """The command less the tilt bias, within the tilt limit (2D included: its rx,
        level otherwise, takes out the bias about x)."""
        if bias is None or not bias.any():
            return tilt_cmd
        out = tilt_cmd - bias
        lim = self.law.tilt_max
        ang = float(np.linalg.norm(out))
        return out * (lim / ang) if ang > lim else out

    def window_height(self, aim: Aim, tilt: Tilt) -> float:
        """Stage 9: where z passes at the predicted impact, so that the contact point
        under the predicted landing is at height 0 (where the arrival was predicted):
        ``q = x_land - r_b n_xy``, ``z = q·n_xy / n_z - r_b (n_z - 1)``."""
        r_b = self.params.r_b
        nrm = rotation_matrix(tilt.command)[:, 2]
        q_h = aim.landing - r_b * nrm[:2]
        return float(q_h @ nrm[:2]) / float(nrm[2]) - r_b * (float(nrm[2]) - 1.0)

    def plans(
        self,
        t0: float,
        starts: dict[int, AxisState],
        t_hit: float,
        window: tuple[float, float],
        cmd: ImpactCommand,
        tilt: Tilt,
    ) -> dict[int, PlatformPlan]:
        """Stage 9, the axes beside z (pose columns): x at the law's sideways platform
        speed when it has one (the thesis's law), each tilt held over the window
        ``window = (before, after)`` around ``t_hit``; each from its ``starts`` state."""
        before, after = window
        plans: dict[int, PlatformPlan] = {}
        if abs(float(cmd.v_p[0])) > 0.0:  # the thesis's law moves the plate sideways
            req = WindowRequest(t0, starts[0], t_hit, float(cmd.v_p[0]), before, after)
            plans[0] = self.traj_x.step(req).plan
        for axis in self.tilt_axes:
            angle = float(tilt.command[axis - 3])
            req = WindowRequest(t0, starts[axis], t_hit, 0.0, before, after, angle)
            plans[axis] = self.traj_tilt.step(req).plan
        return plans

    def generator(self, axis: int) -> TrajectoryGenerator:
        """The plan generator of a pose column beside z (0: x; 3, 4: the tilts)."""
        return self.traj_tilt if axis in (3, 4) else self.traj_x

    @staticmethod
    def report(
        est: BounceEstimate,
        at: Contact3,
        ev: Impact,
        bwd: Backward3,
        fwd: Forward3,
        aim: Aim,
        aimed: FloatArray,
        cmd: ImpactCommand,
        tilt: Tilt,
    ) -> BounceEstimate:
        """The bounce's estimate with the sideways figures (``aimed``: where the next
        landing was aimed at the previous contact, or its prediction before any aim)."""
        return dataclasses.replace(
            est,
            v_p_wanted=float(cmd.v_p[2]),
            v_i_vec=_t3(bwd.v_i),
            v_o_vec=_t3(fwd.flight.vel),
            v_i_pred_vec=_t3(aim.v_i_pred),
            landed=_t2(at.centre),
            landing_pred=_t2(aim.landing),
            target=_t2(aimed),
            target_after=_t2(aim.target),
            tilt=_t2(tilt.command),
            tilt_clipped=tilt.clipped,
            tilt_seen=(float(ev.tilt_mean[0]), float(ev.tilt_mean[1])),
            tilt_deflection=_t2(tilt.deflection),
        )
