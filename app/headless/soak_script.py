"""The booth day's script for ``tflex soak``: what the operator does, and what the day
does to the ball and the robot, drawn from one seed.

The day is a list of :class:`Run` s, each a few simulated minutes: a pause at idle, then
the operator's settings (mode, a drop from one of the tube's pin holes, a reference
height), arm and drop, new reference heights every minute or two, and an end (stop, or an
e-stop now and then) followed by a reset. Between runs the world may change
(:class:`World`): another ball (its mass within the ITF range, 56.0-59.4 g, and its COR)
and plant faults switched on or off (impulse gain 0.69, tube mass, force drift, latency:
the simulated T-Flex's fault parameters, ``sim.hexapod_params``). A plant without a fault
parameter (the lumped models) keeps only the ball swaps.

Pure: :func:`day_runs` depends on its arguments alone (``numpy.random.default_rng``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from app.station.limits import PIN_HOLES

REFERENCE_RANGE = (0.25, 1.0)
"""The day's reference heights, m (issue 16), within the plant's operator range."""

BALL_MASS_RANGE = (0.056, 0.0594)
"""A tennis ball's mass, kg (ITF rules: 56.0-59.4 g)."""

BALL_COR_RANGE = (0.70, 0.80)
"""A tennis ball's COR at the booth, new to worn (ITF: 0.73-0.76 new; felt wear lowers it)."""

FAULTS: dict[str, Any] = {
    "impulse_gain": 0.69,  # thesis 5.5: the torque-based impulse 31 % low
    "tube_mass": 0.3,  # kg on the platform that the model does not know
    "model_drift": 0.02,  # N/s of sensed Fz (a few newtons over minutes)
    "latency": 0.002,  # s of sensor latency
}
"""Each fault at its 'on' value (the simulated T-Flex's parameter names); off is the
parameter's default (no fault)."""

End = Literal["stop", "estop"]


@dataclass(frozen=True, slots=True)
class World:
    """What the plant is during a run: the ball and the faults that are on."""

    m_b: float = 0.057
    cor: float = 0.75
    faults: tuple[str, ...] = ()
    draw: int = 0
    """the ball's number in the day (a plant that draws its own balls, the T-Flex's
    realistic world, takes ball ``draw`` of its seed instead of ``m_b`` and ``cor``)"""

    def fault_params(self, known: frozenset[str]) -> dict[str, Any]:
        """The 'on' faults' plant parameters, for a plant whose parameters are ``known``."""
        return {k: FAULTS[k] for k in self.faults if k in known}


@dataclass(frozen=True, slots=True)
class Run:
    """One run of the day: ``idle_s`` at idle first, then the drop, ``changes`` as
    (seconds after the drop, new reference), and the ``end`` after ``length_s``."""

    idle_s: float
    mode: Literal["1d", "2d"]
    drop_height: float
    reference: float
    length_s: float
    changes: tuple[tuple[float, float], ...]
    end: End
    world: World
    swapped: bool = False
    """the ball was changed before this run"""
    toggled: tuple[str, ...] = field(default=())
    """faults switched (on or off) before this run"""


@dataclass(frozen=True, slots=True)
class ScriptParams:
    """How the day is drawn (defaults: the booth day of issue 16)."""

    run_s: tuple[float, float] = (120.0, 360.0)
    """a run's length, s (every few minutes something happens)"""
    idle_s: tuple[float, float] = (5.0, 20.0)
    change_s: tuple[float, float] = (45.0, 120.0)
    """between reference changes within a run, s"""
    p_estop: float = 0.1
    p_swap: float = 0.15
    p_toggle: float = 0.2
    p_2d: float = 0.25


def _reference(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 3)


def _world(rng: np.random.Generator, w: World, p: ScriptParams, faults: bool) -> World:
    if rng.random() < p.p_swap:
        w = World(
            round(float(rng.uniform(*BALL_MASS_RANGE)), 5),
            round(float(rng.uniform(*BALL_COR_RANGE)), 3),
            w.faults,
            w.draw + 1,
        )
    if faults and rng.random() < p.p_toggle:
        name = str(rng.choice(sorted(FAULTS)))
        on = set(w.faults) ^ {name}
        w = World(w.m_b, w.cor, tuple(sorted(on)), w.draw)
    return w


def day_runs(
    seed: int,
    *,
    reference_range: tuple[float, float] = REFERENCE_RANGE,
    two_d: bool = True,
    faults: bool = True,
    params: ScriptParams | None = None,
) -> Iterator[Run]:
    """The day's runs one after another, without end, drawn from ``seed``.
    ``reference_range``: the day's range clipped to the plant's operator range;
    ``two_d``: the plant offers 2D; ``faults``: it has fault parameters."""
    lo = max(REFERENCE_RANGE[0], reference_range[0])
    hi = min(REFERENCE_RANGE[1], reference_range[1])
    if not lo < hi:
        raise ValueError(f"reference range {reference_range} leaves none of {REFERENCE_RANGE}")
    p = params or ScriptParams()
    rng = np.random.default_rng(seed)
    world = World()
    first = True
    while True:
        new = world if first else _world(rng, world, p, faults)
        first = False
        length = round(float(rng.uniform(*p.run_s)), 1)
        changes: list[tuple[float, float]] = []
        t = float(rng.uniform(*p.change_s))
        while t < length - 10.0:
            changes.append((round(t, 1), _reference(rng, lo, hi)))
            t += float(rng.uniform(*p.change_s))
        yield Run(
            idle_s=round(float(rng.uniform(*p.idle_s)), 1),
            mode="2d" if two_d and rng.random() < p.p_2d else "1d",
            drop_height=float(rng.choice(PIN_HOLES)),
            reference=_reference(rng, lo, hi),
            length_s=length,
            changes=tuple(changes),
            end="estop" if rng.random() < p.p_estop else "stop",
            world=new,
            swapped=new.draw != world.draw,
            toggled=tuple(sorted(set(new.faults) ^ set(world.faults))),
        )
        world = new


def day_script(hours: float, seed: int, **kwargs: Any) -> list[Run]:
    """The first runs of :func:`day_runs` whose idle and run times add up to at least
    ``hours`` simulated hours (a day where every run goes to its end)."""
    if not hours > 0:
        raise ValueError(f"hours must be positive, got {hours}")
    out: list[Run] = []
    total = 0.0
    for run in day_runs(seed, **kwargs):
        if total >= hours * 3600.0:
            break
        out.append(run)
        total += run.idle_s + run.length_s
    return out
