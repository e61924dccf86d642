"""The platform's plans, one per pose column (axis): where the plan being executed has
the platform (a new plan continues it), every axis's way to rest, and the plans sampled
on the plant's tick grid as the :class:`~app.plant.SetpointHorizon` the bouncer sends."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from app.bounce.trajectory import AxisState, PlatformPlan, TrajectoryGenerator
from app.plant import PlatformStates, SetpointHorizon


class AxisPlans:
    """The plan of each planned pose column (``plans``: column -> plan; z is column 2),
    ``tick`` the plant's period (s) and ``generator`` the plan generator of a column."""

    def __init__(self, tick: float, generator: Callable[[int], TrajectoryGenerator]) -> None:
        self.tick = tick
        self.generator = generator
        self.plans: dict[int, PlatformPlan] = {}

    def commanded(self, states: PlatformStates, k: int, axis: int = 2) -> AxisState:
        """Where the current plan has the platform's ``axis`` (pose column) at sample
        ``k``: the new plan continues the setpoint stream in position, velocity and
        acceleration. Before any plan the station has commanded rest at neutral (the
        loop's guard starts there), not the measured pose: a plate the ball has just
        pushed is not where it was sent."""
        t0 = float(states.t[k])
        plan = self.plans.get(axis)
        if plan is not None:
            return AxisState(*plan.at(t0))
        return AxisState(0.0, 0.0, 0.0)

    def to_rest(self, states: PlatformStates, k: int) -> SetpointHorizon:
        """Every planned axis from its commanded state at sample ``k`` to rest at neutral."""
        t0 = float(states.t[k])
        axes = set(self.plans) | {2}
        self.plans = {
            a: self.generator(a).to_rest(t0, self.commanded(states, k, a), "lost") for a in axes
        }
        return self.horizon(t0)

    def horizon(self, t0: float) -> SetpointHorizon:
        """Setpoints at the plant tick from one tick after ``t0`` until every axis is at
        rest at neutral (at least one setpoint)."""
        h = self.tick
        t_rest = max(pl.t_rest for pl in self.plans.values())
        m = max(1, math.ceil((t_rest - t0) / h - 1e-9))
        # on the tick grid n·h, so that two plans name the same tick by the same float
        n0 = round(t0 / h)
        times = h * np.arange(n0 + 1, n0 + m + 1, dtype=np.float64)
        pose = np.zeros((m, 6))
        twist = np.zeros((m, 6))
        for axis, plan in self.plans.items():
            z, v, _a = plan.sample_increasing(times)
            pose[:, axis] = z
            twist[:, axis] = v
        return SetpointHorizon(times, pose, twist)
