"""Backward and forward estimation, and the COR filter (thesis section 3.5, corrected
as in physics.md, "Estimation").

Velocities are the state; each estimate carries its variance, so the backward
measurement and the forward prediction can be fused by inverse-variance weighting and
the COR filter can weigh each bounce by how well it was measured.

Where the variances come from (each a parameter with a default in ``BounceParams``):

- a contact time is known to one sample: uniform within a tick, variance ``h²/12``,
  plus the detector's own jitter ``sigma_t``; ``Δt`` has twice that variance;
- the measured impulse has relative standard deviation ``impulse_rel_sigma`` (the
  robot's torque-based impulse was 31 % off in the thesis; the lumped simulator's
  impulse is exact up to the force sampling);
- platform poses come from the encoders and are taken as exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.bounce.ballistics import arrival, fall, launch_from_flight_time


@dataclass(frozen=True, slots=True)
class Flight:
    """A ball in flight after leaving the platform: where and when it left, how fast."""

    t_o: float
    z_o: float
    v_o: float
    var_v_o: float


@dataclass(frozen=True, slots=True)
class BackwardInput:
    t_i: float  # contact start
    z_i: float  # ball-centre height at the contact start (= platform z in this frame)
    previous: Flight | None  # the flight that ends here; None: first bounce after a drop
    drop_height: float | None = None  # known release height (first bounce)


@dataclass(frozen=True, slots=True)
class BackwardEstimate:
    """Incoming velocity at the contact start."""

    v_i: float  # fused
    var: float
    v_i_meas: float  # from the flight time alone (or the drop height)
    var_meas: float
    v_i_pred: float  # the forward prediction, evaluated at the actual contact height
    var_pred: float  # inf: no usable prediction
    dt: float  # measured flight time (nan for the first bounce)
    apex: float  # apex of the flight that ended here
    consistent: bool  # measurement and prediction agree within the gate


@dataclass(frozen=True, slots=True)
class ForwardInput:
    v_i: float
    var_v_i: float
    t_start: float
    t_end: float
    z_start: float  # ball height at the contact start
    impulse: float  # measured, N s
    impulse_moment: float  # measured ∫ (t_end - t) F dt
    z_n: float = 0.0  # height where the next arrival is predicted (neutral)


@dataclass(frozen=True, slots=True)
class ForwardEstimate:
    """Outgoing velocity, and the prediction of the next arrival at ``z_n``."""

    flight: Flight  # t_o, z_o, v_o, var_v_o
    dp: float  # momentum change of the ball, impulse/gain - m g T
    tau: float  # predicted flight time to z_n (Δt̂ of the next bounce)
    var_tau: float
    v_i_pred: float
    var_v_i_pred: float
    apex_pred: float
    reaches: bool  # False: the ball will not even rise to z_n


class BackwardEstimator:
    """Incoming velocity from the flight time, fused with the prediction.

    Measurement (physics.md, corrected thesis eq. 3.8; drag: closed forms, bisection):
    :math:`v_i = (z_i - z_o)/\\Delta t - g \\Delta t / 2`, with variance
    :math:`(\\partial v_i/\\partial \\Delta t)^2 \\operatorname{var}(\\Delta t)`,
    :math:`\\partial v_i/\\partial \\Delta t = -(z_i - z_o)/\\Delta t^2 - g/2`.
    First bounce (thesis eq. 3.13): :math:`v_i = -\\sqrt{2 g (z_{drop} - z_i)}`.

    Prediction: the previous flight evaluated at the actual contact height ``z_i`` (not
    at neutral), variance propagated from ``var(v_o)`` by :math:`\\partial v_i/\\partial
    v_o = v_o / v_i` (energy). Fusion by inverse-variance weighting (the thesis takes the
    plain average, which lets the noisier of the two dominate): the minimum-variance
    unbiased combination of two independent estimates. When the two disagree by more
    than ``gate`` combined standard deviations (a missed or merged bounce), the
    measurement alone is used: the flight time is the more robust of the two.
    """

    def __init__(
        self,
        g: float,
        tick: float,
        sigma_t: float,
        v_t: float = math.inf,
        drop_rel_sigma: float = 0.01,
        gate: float = 5.0,
    ) -> None:
        self.g = g
        self.var_time = tick * tick / 12.0 + sigma_t * sigma_t
        self.v_t = v_t
        self.drop_rel_sigma = drop_rel_sigma
        self.gate = gate

    def step(self, inp: BackwardInput) -> BackwardEstimate:
        g = self.g
        prev = inp.previous
        if prev is None:
            if inp.drop_height is None:
                raise ValueError("backward estimate: neither a previous flight nor a drop height")
            d = max(inp.drop_height - inp.z_i, 0.0)
            _, v = fall(d, g, self.v_t)
            # the drop height is known to drop_rel_sigma: var(v) = (v/2 · rel)²
            var = (0.5 * v * self.drop_rel_sigma) ** 2 + 1e-12
            return BackwardEstimate(
                v, var, v, var, math.nan, math.inf, math.nan, inp.drop_height, True
            )
        dt = inp.t_i - prev.t_o
        if dt <= 0.0:
            raise ValueError(f"backward estimate: flight time {dt} s is not positive")
        v_o_meas, v_meas = launch_from_flight_time(prev.z_o, inp.z_i, dt, g, self.v_t)
        dvdt = -(inp.z_i - prev.z_o) / (dt * dt) - 0.5 * g
        var_meas = dvdt * dvdt * 2.0 * self.var_time + 1e-12
        arr = arrival(prev.z_o, prev.v_o, inp.z_i, g, self.v_t)
        if arr.reaches and arr.v < 0.0:
            v_pred = arr.v
            k = prev.v_o / min(arr.v, -1e-6)
            var_pred = k * k * prev.var_v_o + 1e-12
        else:
            v_pred, var_pred = math.nan, math.inf
        consistent = math.isfinite(var_pred) and abs(v_meas - v_pred) <= self.gate * math.sqrt(
            var_meas + var_pred
        )
        if consistent:
            w_m, w_p = 1.0 / var_meas, 1.0 / var_pred
            v = (w_m * v_meas + w_p * v_pred) / (w_m + w_p)
            var = 1.0 / (w_m + w_p)
        else:
            v, var = v_meas, var_meas
        apex = arrival(prev.z_o, v_o_meas, inp.z_i, g, self.v_t).apex
        return BackwardEstimate(v, var, v_meas, var_meas, v_pred, var_pred, dt, apex, consistent)


class ForwardEstimator:
    """Outgoing velocity and the next arrival (physics.md; thesis eqs. 3.9-3.12 corrected).

    Momentum change of the ball over the contact (gravity acts during it):
    :math:`\\Delta p = J / k_J - m_b g T`, with ``k_J`` the impulse gain (measured =
    gain x true; 1 by default, set by a calibration), ``T = t_end - t_start``.
    :math:`v_o = v_i + \\Delta p / m_b`. The ball leaves from
    :math:`z_o = z_{start} + v_i T - g T^2/2 + M_J / (k_J m_b)`, ``M_J`` the impulse's
    first moment (the ball's motion integrated over the contact; includes its
    compression where the force reaches zero). Next arrival at ``z_n``:
    :math:`\\tau = (v_o + \\sqrt{v_o^2 - 2 g (z_n - z_o)})/g`, :math:`\\hat v_i = v_o - g\\tau`
    (drag: closed forms of :mod:`app.bounce.ballistics`).
    """

    def __init__(
        self,
        m_b: float,
        g: float,
        impulse_rel_sigma: float,
        v_t: float = math.inf,
        impulse_gain: float = 1.0,
    ) -> None:
        if impulse_gain <= 0:
            raise ValueError(f"impulse gain must be positive, got {impulse_gain}")
        self.m_b = m_b
        self.g = g
        self.rel = impulse_rel_sigma
        self.v_t = v_t
        self.gain = impulse_gain

    def step(self, inp: ForwardInput) -> ForwardEstimate:
        m, g = self.m_b, self.g
        T = max(inp.t_end - inp.t_start, 0.0)
        J = inp.impulse / self.gain
        dp = J - m * g * T
        v_o = inp.v_i + dp / m
        z_o = inp.z_start + inp.v_i * T - 0.5 * g * T * T + inp.impulse_moment / (self.gain * m)
        var_v_o = inp.var_v_i + (self.rel * J / m) ** 2 + 1e-12
        arr = arrival(z_o, v_o, inp.z_n, g, self.v_t)
        flight = Flight(inp.t_end, z_o, v_o, var_v_o)
        if not arr.reaches:
            return ForwardEstimate(
                flight, dp, arr.tau, math.inf, math.nan, math.inf, arr.apex, False
            )
        v_pred = arr.v
        # dτ/dv_o = (1 + v_o/|v̂|)/g and dv̂/dv_o = v_o/v̂ (no-drag sensitivities)
        vp = min(v_pred, -1e-6)
        dtau = (1.0 + v_o / -vp) / g
        var_tau = dtau * dtau * var_v_o
        var_vp = (v_o / vp) ** 2 * var_v_o
        return ForwardEstimate(flight, dp, arr.tau, var_tau, v_pred, var_vp, arr.apex, True)


COR_PLAUSIBLE: tuple[float, float] = (0.5, 0.95)
"""Where a filtered COR can be, physically: a tennis ball's is 0.73-0.76 new (ITF type 2,
thesis 3.2.1) and falls with felt wear, never near 0.5 while it still bounces a metre;
0.95 is above any ball (a superball's 0.9). The apparent COR against a platform of
mass ``M`` is ``(e - mu)/(1 + mu)``, ``mu = m/M`` under 0.01 here (docstring below)."""


@dataclass(frozen=True, slots=True)
class CORState:
    e: float
    var: float
    n: int  # accepted bounces
    rejected: int  # consecutive rejections
    e0: float = 0.75
    """the nominal COR the filter started from (``initial``), where a recovery restarts"""
    recoveries: int = 0
    """times the estimate left ``COR_PLAUSIBLE`` and was restarted from ``e0``"""


@dataclass(frozen=True, slots=True)
class CORMeasurement:
    e: float  # this bounce's COR, (v_o - v_p)/(v_p - v_i)
    var: float
    accepted: bool


class CORFilter:
    """Per-bounce COR (thesis eq. 3.1, with the platform velocity at contact start):

    .. math:: e = \\frac{v_o - v_p}{v_p - v_i}

    and a scalar Kalman filter across bounces: the COR is modelled as a random walk
    (process standard deviation ``q`` per bounce: it changes slowly with the impact speed
    and the ball's warming), each bounce's measurement weighted by its variance
    (propagated from ``var(v_i)`` and the impulse's). Why this filter: it is the running
    mean that trusts well-measured bounces more and forgets at a known rate; a plain
    last-bounce COR (the thesis) lets one poor bounce steer the next platform velocity.
    Measurements outside ``[e_min, e_max]`` or more than ``gate`` standard deviations
    from the estimate (merged bounces, misdetections) are rejected; after ``reset_after``
    rejections in a row the filter restarts from the measurement (a different ball).

    Plausibility: a filtered COR outside ``plausible`` (``COR_PLAUSIBLE``, physical
    bounds) is no ball's; the filter then restarts from its nominal ``e0`` with the
    initial variance and re-converges on the next bounces (``recoveries`` counts it).

    Measured against the platform velocity before the impact, the COR also absorbs the
    platform's own reaction: for a free platform of mass ``M`` and a ball ``m``
    (``μ = m/M``) with true COR ``e``, the apparent COR is ``(e - μ)/(1 + μ)``, and the
    1D law with the apparent COR is exact (see ``law.py``).
    """

    def __init__(
        self,
        q: float = 0.01,
        gate: float = 4.0,
        e_min: float = 0.05,
        e_max: float = 1.2,
        reset_after: int = 3,
        var_floor: float = 1e-6,
        plausible: tuple[float, float] = COR_PLAUSIBLE,
    ) -> None:
        if not plausible[0] < plausible[1]:
            raise ValueError(f"COR plausibility bounds {plausible} are not increasing")
        self.plausible = plausible
        self.q = q
        self.gate = gate
        self.e_min = e_min
        self.e_max = e_max
        self.reset_after = reset_after
        self.var_floor = var_floor

    @staticmethod
    def initial(e_init: float, sigma_init: float = 0.1, recoveries: int = 0) -> CORState:
        return CORState(e_init, sigma_init * sigma_init, 0, 0, e_init, recoveries)

    @staticmethod
    def measure(
        v_i: float, var_v_i: float, v_o: float, dp_var_over_m2: float, v_p: float
    ) -> tuple[float, float]:
        """One bounce's COR and its variance (``v_o = v_i + Δp/m``, Δp independent)."""
        den = v_p - v_i
        if den <= 1e-6:
            return math.nan, math.inf
        e = (v_o - v_p) / den
        de_dvi = (v_o - v_i) / (den * den)
        de_ddv = 1.0 / den
        return e, de_dvi * de_dvi * var_v_i + de_ddv * de_ddv * dp_var_over_m2

    def update(self, state: CORState, e_meas: float, var_meas: float) -> tuple[CORState, bool]:
        """The filtered COR after one bounce; the flag says whether it was accepted. An
        estimate leaving ``plausible`` restarts the filter from ``state.e0``."""
        new, ok = self._update(state, e_meas, var_meas)
        lo, hi = self.plausible
        if not lo <= new.e <= hi:
            return CORFilter.initial(state.e0, recoveries=state.recoveries + 1), ok
        return new, ok

    def _update(self, state: CORState, e_meas: float, var_meas: float) -> tuple[CORState, bool]:
        P = state.var + self.q * self.q
        R = max(var_meas, self.var_floor)
        keep = (state.e0, state.recoveries)
        if not (math.isfinite(e_meas) and self.e_min <= e_meas <= self.e_max):
            return CORState(state.e, P, state.n, state.rejected + 1, *keep), False
        if state.n > 0 and abs(e_meas - state.e) > self.gate * math.sqrt(P + R):
            if state.rejected + 1 >= self.reset_after:
                return CORState(e_meas, R + self.q * self.q, 1, 0, *keep), True
            return CORState(state.e, P, state.n, state.rejected + 1, *keep), False
        K = P / (P + R)
        e = state.e + K * (e_meas - state.e)
        return CORState(e, (1.0 - K) * P, state.n + 1, 0, *keep), True
