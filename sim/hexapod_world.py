"""The simulated T-Flex's world: what the real ball and robot are, drawn from a seed.

The station's controller and sensing know only the nominal robot (``app.tflex.description``)
and the nominal tennis ball (physics.md). The ``realistic`` profile draws, per seed, a
world they do not know exactly; the ``nominal`` profile is that ideal world itself.

========================= ====================================== ==========================
what                      drawn (uniform)                        source
========================= ====================================== ==========================
ball mass                 56.0 - 59.4 g                          ITF rules, appendix I
ball COR (new)            0.72 - 0.80                            ITF rebound 135-147 cm
                                                                 from 254 cm: e 0.73-0.76
felt wear (COR lost)      0 - 0.02 over the ball's life,         bounded: e stays >= 0.70
                          e(a) = e0 - w (1 - exp(-a / 4 h))
ball drag coefficient     0.50 - 0.60                            Mehta & Pallis 2001:
                                                                 C_d 0.55 - 0.6 new balls
link masses (each)        nominal x (1 +- 5 %)                   the brief's tolerance
platform mass             nominal x (1 +- 5 %)
flexure stiffness (each)  nominal x (1 +- 10 %)
joint offsets (each)      +- 3 mrad                              encoder zero vs the crank
sample-time jitter        5 us RMS (clipped at 3 sigma)          the drive's sample instant
joint rates               finite difference of the quantised     the drive's velocity
                          encoders, low-passed at 1 kHz          estimate
========================= ====================================== ==========================

The ball's COR falls with its age in play ``a`` (simulated time since it was taken out of
the box); the plant steps it every ``WEAR_STEP`` so that a recomputed stretch of a run
sees the same ball. Every draw comes from ``numpy.random.default_rng`` seeded with
``(seed, stream)`` (PCG64: the same numbers on every machine); a ball is drawn from its own stream
``(seed, BALL_STREAM, ball_draw)``, so another ball of the same world is another
``ball_draw``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Profile = Literal["realistic", "nominal"]

BALL_MASS_RANGE = (0.0560, 0.0594)
"""kg: ITF rules of tennis, appendix I (type 1-3 balls)."""
BALL_COR_RANGE = (0.72, 0.80)
"""A new ball's COR; with its felt wear it stays in 0.70-0.80 (``COR_FLOOR``)."""
COR_FLOOR = 0.70
WEAR_MAX = 0.02
"""Most COR a ball loses to felt wear over its life."""
WEAR_TIME = 4.0 * 3600.0
"""s: the felt wear's time constant (half the loss in about 2.8 h of play)."""
WEAR_STEP = 60.0
"""s: the COR changes once a simulated minute (a step function of the ball's age)."""
BALL_CD_RANGE = (0.50, 0.60)
MASS_SPREAD = 0.05
STIFFNESS_SPREAD = 0.10
JOINT_OFFSET_MAX = 3e-3
"""rad."""
SAMPLE_JITTER = 5e-6
"""s RMS: the realistic drive's sample instant around its tick (a distributed-clock
fieldbus latches within a few us). The controller copes with 5 us and loses the ball with
20 us (hexapod-1d-realistic, 20 s: 560 false impacts)."""
QD_FILTER_HZ = 1000.0
"""The realistic drive's velocity low-pass cut-off. With 250 Hz (0.76 ms lag) the
station's inverse dynamics, which takes the rate as exact, sees false impacts and loses
the ball even on the nominal robot."""
BALL_STREAM = 1
ROBOT_STREAM = 2


@dataclass(frozen=True, slots=True)
class Ball:
    """One tennis ball: mass (kg), COR when new, the COR it loses to felt wear over its
    life (``e(a) = cor - wear (1 - exp(-a / WEAR_TIME))``) and its drag coefficient."""

    mass: float
    cor: float
    wear: float
    cd: float

    def cor_at(self, age: float) -> float:
        """The COR at ``age`` s in play (the plant holds it over each ``WEAR_STEP``)."""
        return self.cor - self.wear * (1.0 - math.exp(-max(age, 0.0) / WEAR_TIME))


NOMINAL_BALL = Ball(mass=0.057, cor=0.75, wear=0.0, cd=0.55)
"""physics.md's tennis ball (ITF type 2). Its COR is what the nominal contact damping
gives (``contact_damping`` 3.15 Ns/m); the nominal plant keeps that damping itself."""


@dataclass(frozen=True, slots=True)
class Robot:
    """The real robot against its description: scales of the six crank and six rod
    masses and of the platform's, of the twelve U-flexure stiffnesses (leg-major: 0a,
    0b, 1a, ...), and the six joint offsets (rad: the crank stands at its encoder's
    reading plus the offset)."""

    crank_mass: tuple[float, ...]
    rod_mass: tuple[float, ...]
    platform_mass: float
    flex_stiffness: tuple[float, ...]
    joint_offset: tuple[float, ...]

    @property
    def ideal(self) -> bool:
        return self == NOMINAL_ROBOT


NOMINAL_ROBOT = Robot((1.0,) * 6, (1.0,) * 6, 1.0, (1.0,) * 12, (0.0,) * 6)


@dataclass(frozen=True, slots=True)
class World:
    """A drawn world: its profile, the robot, the ball and the drive's signals."""

    profile: Profile
    robot: Robot
    ball: Ball
    sample_jitter: float
    """s RMS."""
    qd_filter_hz: float | None
    """The drive's velocity low-pass; None: the exact joint rate (the nominal plant)."""


def _rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng([seed, *stream])


def draw_ball(seed: int, ball_draw: int = 0) -> Ball:
    """Ball ``ball_draw`` of the world ``seed``: mass, COR, felt wear and drag coefficient,
    uniform in their ranges (the module's table)."""
    r = _rng(seed, BALL_STREAM, ball_draw)
    mass = float(r.uniform(*BALL_MASS_RANGE))
    cor = float(r.uniform(*BALL_COR_RANGE))
    wear = float(r.uniform(0.0, min(WEAR_MAX, cor - COR_FLOOR)))
    cd = float(r.uniform(*BALL_CD_RANGE))
    return Ball(mass, cor, wear, cd)


def draw_robot(seed: int) -> Robot:
    """The robot of the world ``seed``: every link, the platform and every flexure off its
    nominal value, uniform within its spread; the joint offsets uniform within +-3 mrad."""
    r = _rng(seed, ROBOT_STREAM)

    def scales(n: int, spread: float) -> tuple[float, ...]:
        return tuple(float(x) for x in 1.0 + r.uniform(-spread, spread, n))

    crank = scales(6, MASS_SPREAD)
    rod = scales(6, MASS_SPREAD)
    platform = scales(1, MASS_SPREAD)[0]
    flex = scales(12, STIFFNESS_SPREAD)
    offset = tuple(float(x) for x in r.uniform(-JOINT_OFFSET_MAX, JOINT_OFFSET_MAX, 6))
    return Robot(crank, rod, platform, flex, offset)


def draw_world(profile: Profile, seed: int, ball_draw: int = 0) -> World:
    """The world of ``profile``: ``nominal`` is the ideal one (the seed only picks the
    sensor noise), ``realistic`` draws the robot and ball ``ball_draw`` from ``seed``."""
    if profile == "nominal":
        return World("nominal", NOMINAL_ROBOT, NOMINAL_BALL, 0.0, None)
    if profile != "realistic":
        raise ValueError(f"unknown plant profile {profile!r}; known: realistic, nominal")
    return World(
        "realistic", draw_robot(seed), draw_ball(seed, ball_draw), SAMPLE_JITTER, QD_FILTER_HZ
    )


def contact_damping_for(cor: float, stiffness: float, mass: float) -> float:
    """Damping d (Ns/m) of a linear spring-damper contact (k, d) on a ball of mass m that
    gives the coefficient of restitution ``cor``: the half-period of the damped oscillator
    ``m x'' + d x' + k x = 0`` leaves ``e = exp(-pi zeta / sqrt(1 - zeta^2))``, so
    ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` and ``d = 2 zeta sqrt(k m)`` (e.g. Stronge,
    Impact Mechanics, 2000, sec. 4.2; the contact's end taken where x returns to 0).
    Checked against the simulated bounces in tests/test_hexapod_world.py."""
    if not 0.0 < cor < 1.0:
        raise ValueError(f"COR {cor!r} outside (0, 1)")
    ln_e = math.log(cor)
    zeta = -ln_e / math.sqrt(math.pi**2 + ln_e**2)
    return 2.0 * zeta * math.sqrt(stiffness * mass)
