"""Online calibration of the impulse gain and of the ball's effective drag, from the flight
times alone (physics.md, "The thesis's experimental anomalies").

The thesis measured impulses 31 % below the truth on the robot. The flight times need no
force measurement: the flight from contact A to contact B gives, by the backward estimate,
the ball's arrival velocity at B, ``v_i[B]``; the flight from B to C gives its launch
velocity ``v_o[B]`` (physics.md, corrected thesis eq. 3.8; with drag the closed forms of
``app.bounce.ballistics``). The force integral over B's (padded) contact window is then

.. math:: J_{true}[B] = m_b (v_o[B] - v_i[B]) + m_b g T[B]

(gravity acts during the contact; the flights are measured between the same padded edges,
so the padding cancels), and the measured impulse is ``J[B] = k J_true[B]``. The gain is
the least-squares slope through the origin over a window of bounces,

.. math:: \\hat k = \\frac{\\sum_b x_b y_b}{\\sum_b x_b^2}, \\quad x = J_{true}, \\; y = J

The drag (terminal speed ``v_t``) changes ``x``: a flight of a given duration means a
faster launch with drag than without, more so for higher flights. Over a window whose
flights differ in height, the ``v_t`` whose ``x`` are most nearly proportional to the
measured ``y`` is the drag estimate (a grid, refined by a parabola); with flights of one
height the drag and the gain cannot be told apart and the prior ``v_t`` is kept.

The first contact after a drop has no previous flight: its arrival velocity follows from
the known drop height (``fall``), so the very first bounces already count.

Block: :class:`ImpulseGainCalibrator` (pure ``update(state, contact) -> (state,
estimate)``); :class:`OnlineCalibration` keeps the state, takes the bouncer's ``Impact``
events and hands the gain to ``Bouncer.set_impulse_gain``.

Bounded over hours: a gain estimate outside ``GAIN_PLAUSIBLE`` is no sensor's; the window
is then emptied, the bouncer's gain returns to its nominal value and the estimate
re-converges from the next bounces. The force baseline's drift rate (the least-squares
slope of the detector's baseline over the window's contacts, :class:`BaselineDrift`) is
bounded by ``DRIFT_PLAUSIBLE``: beyond it the impulses were measured against a baseline
moving faster than any torque model drifts, and the window is emptied the same way.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.bounce.ballistics import fall, launch_from_flight_time
from app.bounce.events import Impact
from app.constants import G
from app.plant import FloatArray

V_T_GRID: tuple[float, ...] = (
    math.inf,
    60.0,
    40.0,
    30.0,
    24.0,
    20.0,
    17.0,
    14.5,
    12.5,
    11.0,
    9.5,
    8.0,
    7.0,
    6.0,
    5.0,
)
"""Terminal speeds tried, m/s (free air ~22 m/s; the loose piston in the tube far less)."""


GAIN_PLAUSIBLE: tuple[float, float] = (0.5, 1.5)
"""Measured impulse / true impulse that a working sensor can give: the thesis's robot
measured 0.69 (31 % low, its torque model); outside a factor of 1.5 either way the
estimate is taken as gone wrong (merged bounces, a changed ball, a wrong drag)."""

DRIFT_PLAUSIBLE = 1.0
"""|d baseline / dt| a torque model drifts at most, N/s (the thesis's Dahl-hysteresis
offset: a few newtons over minutes; the simulated T-Flex's drift fault reaches 1 N/s)."""


@dataclass(frozen=True, slots=True)
class Contact:
    """What calibration needs of one detected contact (``app.bounce.impacts.Impact``):
    padded start and end, measured impulse (N s), platform z at both edges (m)."""

    t_start: float
    t_end: float
    impulse: float
    z_start: float
    z_end: float
    merged: bool = False

    @staticmethod
    def of(impact: Any) -> Contact:
        return Contact(
            float(impact.t_start),
            float(impact.t_end),
            float(impact.impulse),
            float(impact.pose_start[2]),
            float(impact.pose_end[2]),
            bool(impact.merged),
        )


@dataclass(frozen=True, slots=True)
class Flights:
    """The flights around contact B: A -> B (or the drop, ``dt1`` None) and B -> C."""

    z_a_end: float
    z_b_start: float
    dt1: float | None
    drop: float | None  # height fallen to B when B is the first contact after a drop
    z_b_end: float
    z_c_start: float
    dt2: float
    contact: float  # B's (padded) contact time, s


@functools.lru_cache(maxsize=1024)  # the window's flights (2 a pair, each grid speed)
def flight_velocities(
    z_o: float, z_i: float, dt: float, g: float, v_t: float
) -> tuple[float, float]:
    """Launch and arrival velocities of the flight from ``z_o`` to ``z_i`` taking ``dt``
    (:func:`~app.bounce.ballistics.launch_from_flight_time`); cached: the flight B -> C
    of one pair is the flight A -> B of the next."""
    return launch_from_flight_time(z_o, z_i, dt, g, v_t)


def true_integral(f: Flights, v_t: float, m_b: float, g: float) -> float:
    """``J_true[B] = m_b (v_o[B] - v_i[B]) + m_b g T[B]`` for terminal speed ``v_t``
    (module docstring)."""
    if f.dt1 is not None:
        _, v_i = flight_velocities(f.z_a_end, f.z_b_start, f.dt1, g, v_t)
    else:
        _, v_i = fall(max(f.drop or 0.0, 0.0), g, v_t)
    v_o, _ = flight_velocities(f.z_b_end, f.z_c_start, f.dt2, g, v_t)
    return m_b * (v_o - v_i) + m_b * g * f.contact


@functools.lru_cache(maxsize=64)  # the window's pairs (20): more only held memory
def grid_row(f: Flights, grid: tuple[float, ...], m_b: float, g: float) -> FloatArray:
    """:func:`true_integral` of one pair for every terminal speed of ``grid``; cached: a
    pair stays in the window for many bounces, so its row is computed once (read-only:
    the window's matrix is stacked from the rows at once)."""
    row = np.array([true_integral(f, v, m_b, g) for v in grid])
    row.flags.writeable = False
    return row


@dataclass(frozen=True, slots=True)
class Pair:
    """One usable contact B: its measured impulse, its flights (the true force integral
    follows for any terminal speed, :func:`true_integral`) and that integral ``x`` at
    the prior terminal speed."""

    t: float
    y: float
    flights: Flights
    x: float


@dataclass(frozen=True, slots=True)
class CalibrationState:
    drop_height: float | None
    before: Contact | None  # contact A
    last: Contact | None  # contact B (waiting for C)
    first_after_drop: bool  # B is the first contact after the drop
    pairs: tuple[Pair, ...]

    @staticmethod
    def initial(drop_height: float | None = None) -> CalibrationState:
        return CalibrationState(drop_height, None, None, drop_height is not None, ())


@dataclass(frozen=True, slots=True)
class CalibrationEstimate:
    """Impulse gain (measured = gain x true) with its standard error, the terminal speed
    used (``inf``: no drag), whether the drag was identified, and the bounces used."""

    gain: float
    gain_std: float
    v_terminal: float
    drag_identified: bool
    bounces: int


@dataclass(frozen=True, slots=True)
class CalibrationParams:
    m_b: float = 0.057
    g: float = G
    window: int = 20
    """bounces in the least-squares window (older ones are forgotten)"""
    min_bounces: int = 3
    v_terminal_prior: float = 22.0
    """m/s: free air for a tennis ball (physics.md)"""
    identify_drag: bool = True
    height_spread: float = 1.4
    """identify the drag only when the window's largest true force integral is this many
    times its smallest (flights of clearly different heights)"""
    min_flight: float = 0.05
    max_flight: float = 2.0


class ImpulseGainCalibrator:
    """Impulse gain (and drag) from flight times; see the module docstring.

    Inputs: one :class:`Contact` per detected impact, in order. Output: a
    :class:`CalibrationEstimate` once ``min_bounces`` usable contacts are in, else None.
    """

    def __init__(self, params: CalibrationParams | None = None) -> None:
        self.p = params if params is not None else CalibrationParams()
        self.grid = tuple(sorted({*V_T_GRID, self.p.v_terminal_prior}, reverse=True))

    def update(
        self, state: CalibrationState, c: Contact
    ) -> tuple[CalibrationState, CalibrationEstimate | None]:
        p = self.p
        pairs = state.pairs
        B, A = state.last, state.before
        if c.merged or not math.isfinite(c.impulse):
            # a merged double contact breaks the chain of flights
            return replace(state, before=None, last=None, first_after_drop=False), self.estimate(
                pairs
            )
        if B is not None and not B.merged:
            dt2 = c.t_start - B.t_end
            ok2 = p.min_flight <= dt2 <= p.max_flight
            if ok2 and (A is not None or state.first_after_drop):
                dt1 = None if A is None else B.t_start - A.t_end
                if dt1 is None or p.min_flight <= dt1 <= p.max_flight:
                    assert A is not None or state.drop_height is not None
                    f = Flights(
                        A.z_end if A is not None else 0.0,
                        B.z_start,
                        dt1,
                        None if A is not None else (state.drop_height or 0.0) - B.z_start,
                        B.z_end,
                        c.z_start,
                        dt2,
                        B.t_end - B.t_start,
                    )
                    x = true_integral(f, p.v_terminal_prior, p.m_b, p.g)
                    if B.impulse > 0 and x > 0:
                        pairs = (*pairs, Pair(B.t_start, B.impulse, f, x))[-p.window :]
        new = CalibrationState(state.drop_height, B, c, B is None and state.first_after_drop, pairs)
        return new, self.estimate(pairs)

    def estimate(self, pairs: tuple[Pair, ...]) -> CalibrationEstimate | None:
        p = self.p
        if len(pairs) < p.min_bounces:
            return None
        y = np.array([q.y for q in pairs])
        prior = [q.x for q in pairs]  # the grid's prior column: the same true_integral
        identify = p.identify_drag and max(prior) / min(prior) >= p.height_spread
        grid = self.grid
        if not identify:
            grid = (p.v_terminal_prior,)  # one height: drag and gain cannot be told apart
            X = np.array(prior)[:, None]
        else:
            X = np.array([grid_row(q.flights, grid, p.m_b, p.g) for q in pairs])
        col = y[:, None]
        sxx = (X * X).sum(axis=0)
        k = (X * col).sum(axis=0) / sxx
        res = ((col - X * k) ** 2).sum(axis=0)
        i_prior = grid.index(p.v_terminal_prior)
        i = i_prior
        identified = False
        if identify:
            j = int(np.argmin(res))
            if res[j] < 0.8 * res[i_prior]:
                i, identified = j, True
        v_t = grid[i]
        gain = float(k[i])
        if identified and 0 < i < len(grid) - 1 and all(map(math.isfinite, grid[i - 1 : i + 2])):
            # parabola through the three residuals in 1/v_t^2 (the drag coefficient)
            u = np.array([1 / grid[i - 1] ** 2, 1 / grid[i] ** 2, 1 / grid[i + 1] ** 2])
            r = res[i - 1 : i + 2]
            a, b, _ = np.polyfit(u, r, 2)
            if a > 0:
                u_min = float(np.clip(-b / (2 * a), u.min(), u.max()))
                v_t = 1 / math.sqrt(u_min)
                w = (u_min - u[0]) / (u[2] - u[0]) if u[2] != u[0] else 0.0
                gain = float((1 - w) * k[i - 1] + w * k[i + 1]) if 0 <= w <= 1 else gain
        n = len(pairs)
        sigma2 = float(res[i]) / max(n - 1, 1)
        std = math.sqrt(sigma2 / float(sxx[i]))
        return CalibrationEstimate(gain, std, v_t, identified, n)


class BaselineDrift:
    """The force baseline's drift rate, N/s: the least-squares slope of the detector's
    baseline ``b`` over the last ``window`` contacts' start times ``t``,
    :math:`\\hat r = \\sum (t - \\bar t)(b - \\bar b) / \\sum (t - \\bar t)^2`."""

    def __init__(self, window: int = 20) -> None:
        self.window = window
        self.points: list[tuple[float, float]] = []

    def add(self, t: float, baseline: float) -> None:
        if not (math.isfinite(t) and math.isfinite(baseline)):
            return
        if self.points and t <= self.points[-1][0]:
            self.points.clear()  # the plant's clock restarted (a reset)
        self.points.append((t, baseline))
        del self.points[: -self.window]

    def rate(self) -> float:
        """The slope, N/s; 0 with fewer than three contacts."""
        if len(self.points) < 3:
            return 0.0
        t = np.array([p[0] for p in self.points])
        b = np.array([p[1] for p in self.points])
        dt = t - t.mean()
        sxx = float((dt * dt).sum())
        return float((dt * (b - b.mean())).sum() / sxx) if sxx > 0 else 0.0


class OnlineCalibration:
    """The calibrator with its state, fed with the bouncer's events.

    ``observe(events)`` takes every ``Impact`` in the events of a loop tick; with
    ``bouncer`` given and ``apply`` true, the gain goes to ``bouncer.set_impulse_gain``
    once it is known to ``max_rel_std``. An estimate outside ``plausible``, or a
    baseline drifting faster than ``drift_max``, is a recovery (module docstring): the
    window emptied, the bouncer's gain back to ``nominal`` (None: its parameter
    ``impulse_gain``), counted in ``recoveries``."""

    def __init__(
        self,
        params: CalibrationParams | None = None,
        apply: bool = True,
        max_rel_std: float = 0.03,
        plausible: tuple[float, float] = GAIN_PLAUSIBLE,
        drift_max: float = DRIFT_PLAUSIBLE,
        nominal: float | None = None,
    ) -> None:
        if not 0 < plausible[0] < plausible[1]:
            raise ValueError(f"impulse-gain plausibility bounds {plausible} are not 0 < lo < hi")
        self.block = ImpulseGainCalibrator(params)
        self.state = CalibrationState.initial()
        self.estimate: CalibrationEstimate | None = None
        self.apply = apply
        self.max_rel_std = max_rel_std
        self.plausible = plausible
        self.drift = BaselineDrift(self.block.p.window)
        self.drift_max = drift_max
        self.nominal = nominal
        self.recoveries = 0

    def arm(self, drop_height: float) -> None:
        """A new drop from ``drop_height`` (m above the neutral contact height)."""
        self.state = replace(CalibrationState.initial(drop_height), pairs=self.state.pairs)

    def observe(self, events: tuple[object, ...] | list[object], bouncer: Any = None) -> None:
        for ev in events:
            if isinstance(ev, Impact):
                self.state, est = self.block.update(self.state, Contact.of(ev))
                self.drift.add(float(ev.t_start), float(ev.baseline))
                if est is not None:
                    self.estimate = est
                if self._implausible():
                    self._recover(bouncer)
        est = self.estimate
        if (
            self.apply
            and bouncer is not None
            and est is not None
            and est.gain > 0
            and est.gain_std <= self.max_rel_std * est.gain
        ):
            bouncer.set_impulse_gain(est.gain)

    def _implausible(self) -> bool:
        est = self.estimate
        lo, hi = self.plausible
        gain_bad = est is not None and not lo <= est.gain <= hi
        return gain_bad or abs(self.drift.rate()) > self.drift_max

    def _recover(self, bouncer: Any) -> None:
        """Empty the window, forget the estimate and the drift, and give the bouncer
        its nominal gain again; the estimate re-converges from the next bounces."""
        self.recoveries += 1
        self.state = replace(self.state, pairs=())
        self.estimate = None
        self.drift.points.clear()
        if self.apply and bouncer is not None:
            nominal = self.nominal if self.nominal is not None else bouncer.params.impulse_gain
            bouncer.set_impulse_gain(nominal)
