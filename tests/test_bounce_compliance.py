"""The tilt the impulse saw, and the platform's tilt compliance (sideways bouncing).

A platform held by servos turns under the ball's off-centre push (the simulated T-Flex:
about 1 mrad over a contact 50 mm off centre, 4 mm of landing). Tested here: the
detector's force-weighted tilt against an exact quadrature, the compliance filter
against known matrices, the impact law with gravity over the contact, and the closed
loop on a platform that gives way, with the compensation on and off."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pytest

from app.bounce.ballistics import HorizontalFlight, horizontal_flight
from app.bounce.bouncer import BounceEstimate, BounceParams, Bouncer, Lost
from app.bounce.compliance import TiltCompliance, moment_impulse
from app.bounce.impacts import DetectorState, Impact, ImpactDetector
from app.bounce.law3d import Law3D, Law3DInput, impact_outgoing
from app.plant import FloatArray, PlatformStates
from tests.support.bounce_sim import IdealCorPlant3D, Loop, _rot
from tests.support.sideways import LIMITS, TILT, landing_errors, landings

H = 1e-3


# ------------------------------------------------------------------ detector
def _contact_states(t0: float, T: float, tilt0: float, rate: float) -> PlatformStates:
    """A half-sine force of duration T from t0 (sampled at its instants) while the tilt
    about y changes at ``rate`` from ``tilt0`` at t0."""
    t = np.arange(0.0, 0.3, H)
    tau = t - t0
    f = np.where((tau > 0) & (tau < T), 40.0 * np.sin(np.pi * tau / T), 0.0)
    pose = np.zeros((len(t), 6))
    twist = np.zeros((len(t), 6))
    pose[:, 4] = tilt0 + rate * np.clip(tau, 0.0, None)
    twist[:, 4] = np.where(tau > 0, rate, 0.0)
    wrench = np.zeros((len(t), 6))
    wrench[:, 2] = -f
    wrench[:, 4] = 0.05 * f  # the push 50 mm off centre, +x
    return PlatformStates(t, pose, twist, wrench)


def test_detector_reports_the_force_weighted_tilt() -> None:
    """Tilt the impulse saw = ∫ f θ dt / ∫ f dt; for a half sine and a linear turn
    ``θ0 + ω τ`` that is ``θ0 + ω T/2`` (by symmetry), not the start's ``θ0``."""
    T, th0, w = 0.0105, 0.02, -0.2  # a turn of 2.1 mrad over the contact
    st = _contact_states(0.1003, T, th0, w)
    det = ImpactDetector(1.0, 5, 40, H, onset=0.2, sample_interval="instant")
    out = det.step(DetectorState.initial(), st)
    imp = [e for e in out.events if isinstance(e, Impact)]
    assert len(imp) == 1
    ev = imp[0]
    exact = th0 + w * T / 2
    assert ev.tilt_mean[1] == pytest.approx(exact, abs=2e-5)  # the threshold's clipping
    assert abs(float(ev.pose_start[4]) - exact) > 50 * abs(ev.tilt_mean[1] - exact)
    assert ev.tilt_mean[0] == 0.0


# ------------------------------------------------------------------ compliance filter
def test_compliance_filter_learns_a_matrix_and_leaves_unseen_axes_alone() -> None:
    rng = np.random.default_rng(3)
    C = np.array([[0.01, -0.05], [0.06, 0.004]])
    tc = TiltCompliance(prior=0.2, q=0.0, noise=1e-5)
    s = tc.initial()
    for _ in range(30):
        Hm = rng.normal(0.0, 0.02, 2)
        s = tc.update(s, Hm, C @ Hm + rng.normal(0.0, 1e-5, 2))
    assert np.allclose(s.C, C, atol=2e-3)
    # only the y moment excited (2D): the x column stays at its prior, zero
    s2 = tc.initial()
    for _ in range(10):
        Hm = np.array([0.0, rng.normal(0.0, 0.02)])
        s2 = tc.update(s2, Hm, C @ Hm)
    assert np.allclose(s2.C[:, 1], C[:, 1], atol=1e-3) and np.all(s2.C[:, 0] == 0.0)
    assert tc.update(s2, np.array([math.nan, 0.0]), np.zeros(2)) is s2


def test_compliance_command_inverts_the_deflection_within_the_limit() -> None:
    tc = TiltCompliance()
    s = tc.initial()
    C = np.array([[0.0, -0.05], [0.05, 0.0]])
    for Hm in ([0.02, 0.0], [0.0, 0.02], [0.01, -0.01]):
        s = tc.update(s, np.array(Hm), C @ np.array(Hm))
    want = np.array([0.0, 0.03, 0.0])
    Hp = moment_impulse(np.array([-0.05, 0.0, 0.0]), np.array([0.0, 0.0, 0.4]))
    assert Hp == pytest.approx([0.0, -0.02])  # pushing down at -x turns about -y
    cmd, clipped = tc.command(s, want, Hp, TILT)
    assert not clipped
    assert cmd[:2] + tc.deflection(s, Hp) == pytest.approx(want[:2], abs=1e-6)
    big, clipped = tc.command(s, np.array([0.0, TILT, 0.0]), Hp, TILT)
    assert clipped and np.linalg.norm(big) == pytest.approx(TILT)


# ------------------------------------------------------------------ law with gravity
@pytest.mark.parametrize("T", [0.0, 0.011, 0.025])
def test_law_with_gravity_over_the_contact_gives_the_wanted_velocity(T: float) -> None:
    """The test plant's contact (IdealCorPlant3D): impulse along n restituting the normal
    velocity with COR e, gravity acting over the contact of duration T."""
    law = Law3D(TILT)
    rng = np.random.default_rng(7)
    for _ in range(20):
        v_i = np.array([*rng.normal(0.0, 0.15, 2), -rng.uniform(2.0, 4.0)])
        v_ref = np.array([*rng.normal(0.0, 0.15, 2), rng.uniform(2.0, 4.0)])
        e = rng.uniform(0.6, 0.85)
        cmd = law.step(Law3DInput(v_ref, v_i, e, 9.81 * T))
        n = cmd.normal
        rel = float((v_i - cmd.v_p) @ n)
        J_m = -(1 + e) * rel + 9.81 * T * n[2]
        v_o = v_i + J_m * n - np.array([0.0, 0.0, 9.81 * T])
        assert v_o == pytest.approx(v_ref, abs=1e-9)
        assert cmd.v_o == pytest.approx(v_o, abs=1e-9)
        if T > 0.02:  # without the term the horizontal velocity is off by g T tan(tilt)
            old = law.step(Law3DInput(v_ref, v_i, e))
            rel = float((v_i - old.v_p) @ old.normal)
            J_m = -(1 + e) * rel + 9.81 * T * old.normal[2]
            v_old = v_i + J_m * old.normal - np.array([0.0, 0.0, 9.81 * T])
            assert not np.allclose(v_old, v_ref, atol=1e-4)
    # and in 1D it is the 1D law's platform speed: gravity changes nothing along z
    one = law.step(Law3DInput(np.array([0, 0, 3.0]), np.array([0, 0, -3.0]), 0.75, 0.1))
    assert one.u == pytest.approx((3.0 + 0.75 * -3.0) / 1.75)
    assert impact_outgoing(np.array([0, 0, -3.0]), one.v_p, one.normal, 0.75)[2] == pytest.approx(
        3.0
    )


# ------------------------------------------------------------------ closed loop
@dataclass
class CompliantPlant3D(IdealCorPlant3D):
    """:class:`IdealCorPlant3D` on a platform that gives way: over a contact its tilt
    turns by ``c`` times the moment impulse the ball has given it so far (a servo's
    rotational stiffness, without its dynamics; the simulated T-Flex: about 0.1 by the
    contact's end), and back once the ball has left. The impulse follows the normal at
    each instant (frictionless); the encoders see the turned platform."""

    c: float = 0.1
    _grid: tuple[FloatArray, ...] | None = field(default=None, init=False)
    _grid_t0: float = field(default=math.nan, init=False)

    def _deflection(self, d: float) -> FloatArray:
        """Rotation vector added to the commanded tilt ``d`` s into the contact."""
        s = self.s
        A, T, w = s.J / self.T_c, self.T_c, 2 * math.pi / self.T_c
        d = min(max(d, 0.0), T)
        imp = A * (d - math.sin(w * d) / w)
        out = np.zeros(3)
        out[:2] = self.c * moment_impulse(s.r, s.n * imp)
        return out

    def platform(self, t: float) -> tuple[FloatArray, FloatArray]:
        pose, tw = super().platform(t)
        s = self.s
        if s.mode == "contact" and s.t0 <= t <= s.t0 + self.T_c:
            pose = pose.copy()
            pose[3:6] += self._deflection(t - s.t0)
        return pose, tw

    def _precompute(self) -> None:
        """The ball's motion over the contact, the impulse along the turning normal
        (trapezoidal quadrature on a fine grid)."""
        s = self.s
        d = np.linspace(0.0, self.T_c, 801)
        A, w = s.J / self.T_c, 2 * math.pi / self.T_c
        f = A * (1 - np.cos(w * d))
        n = np.array([_rot(self.platform(s.t0 + x)[0][3:6])[:, 2] for x in d])
        a = f[:, None] * n / self.m_b
        dv = np.zeros_like(a)
        dv[1:] = np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(d)[:, None], axis=0)
        dx = np.zeros_like(a)
        dx[1:] = np.cumsum(0.5 * (dv[1:] + dv[:-1]) * np.diff(d)[:, None], axis=0)
        self._grid = (d, f, dv, dx)
        self._grid_t0 = s.t0

    def _advance(self, t: float) -> None:
        super()._advance(t)
        if self.s.mode == "contact" and self._grid_t0 != self.s.t0:
            self._precompute()

    def _ball(self, t: float) -> tuple[FloatArray, FloatArray, float]:
        s = self.s
        if s.mode != "contact" or self._grid is None or self._grid_t0 != s.t0:
            return super()._ball(t)
        d_all, f_all, dv, dx = self._grid
        d = min(t - s.t0, self.T_c)
        gz = np.array([0.0, 0.0, self.g])
        iv = np.array([np.interp(d, d_all, dv[:, k]) for k in range(3)])
        ix = np.array([np.interp(d, d_all, dx[:, k]) for k in range(3)])
        f = float(np.interp(d, d_all, f_all)) if t - s.t0 < self.T_c else 0.0
        return s.b0 + s.v0 * d - 0.5 * gz * d * d + ix, s.v0 - gz * d + iv, f

    def snapshot(self) -> tuple[object, ...]:  # type: ignore[override]
        return (super().snapshot(), self._grid, self._grid_t0)

    def restore(self, snap: tuple[object, ...]) -> None:  # type: ignore[override]
        base, grid, t0 = snap
        super().restore(base)  # type: ignore[arg-type]
        self._grid, self._grid_t0 = grid, float(t0)  # type: ignore[assignment, arg-type]


def _run_compliant(compliance: Literal["learn", "off"]) -> Loop:
    b = Bouncer(
        BounceParams(
            mode="2d", force_sample="instant", reference_height=0.75, tilt_compliance=compliance
        ),
        LIMITS,
        1e-3,
    )
    p = CompliantPlant3D()
    b.arm(1.0)
    p.drop(1.0, 0.05, 0.0)
    loop = Loop(b, p)
    loop.run_until(10.0)
    return loop


def test_compliant_platform_lands_on_target_with_the_compensation() -> None:
    """The platform turns by about 2 mrad over a contact 50 mm off centre. With the
    compliance learnt and commanded away the landings are as accurate as on the rigid
    plant; taking the commanded tilt as the one the impulse sees, they are not."""
    learn, off = _run_compliant("learn"), _run_compliant("off")
    lands, apex, est = landings(learn)
    assert not any(isinstance(e, Lost) for e in learn.events)
    err = landing_errors(lands, est)[2:]
    lo, _ao, eo = landings(off)
    err_off = landing_errors(lo, eo)[2:]
    assert len(err) >= 8 and len(err_off) >= 8
    assert np.median(err) <= 0.0015
    assert np.median(err_off) > 2.0 * np.median(err)
    assert np.all(np.abs(apex[2:] - 0.75) <= 0.05 * 0.75)
    # the deflection it learnt is the plant's: seen minus commanded at the impacts
    bes = [e for e in learn.events if isinstance(e, BounceEstimate)]
    seen = np.array([e.tilt_seen[1] for e in bes[3:]])
    wanted = np.array([a.tilt[1] + a.tilt_deflection[1] for a in bes[2:-1]])
    assert np.max(np.abs(np.array([a.tilt_deflection[1] for a in bes[3:]]))) > 5e-4
    assert np.median(np.abs(seen - wanted)) < 1e-4


# ------------------------------------------------------------------ horizontal drag
@pytest.mark.parametrize(("v0", "v_t"), [(3.1, 22.0), (4.0, 12.0), (2.0, 8.0)])
def test_horizontal_flight_under_drag_matches_the_ode(v0: float, v_t: float) -> None:
    """Quadratic drag on a ball launched with a small horizontal speed: distance flown
    and horizontal speed on arrival against scipy's integration of the full 2D ODE."""
    from scipy.integrate import solve_ivp

    g, vx0 = 9.81, 0.17
    k = g / v_t**2

    def rhs(_t: float, y: FloatArray) -> list[float]:
        sp = math.hypot(y[2], y[3])
        return [y[2], y[3], -k * sp * y[2], -g - k * sp * y[3]]

    tau = 0.9 * 2.0 * v0 / g
    sol = solve_ivp(rhs, (0.0, tau), [0.0, 0.0, vx0, v0], rtol=1e-11, atol=1e-13)
    x_end, vx_end = float(sol.y[0, -1]), float(sol.y[2, -1])
    hf = horizontal_flight(v0, tau, g, v_t, vx0)
    assert vx0 * hf.time == pytest.approx(x_end, abs=2e-6)  # micrometres
    assert vx0 * hf.decay == pytest.approx(vx_end, abs=2e-5)
    assert vx0 * tau - x_end > 20 * abs(vx0 * hf.time - x_end)  # drag matters here
    assert horizontal_flight(v0, tau, g) == HorizontalFlight(tau, 1.0)
