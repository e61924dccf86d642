"""The simulated T-Flex's ball in play: which ball (drawn from the world's seed, or set by
the parameters), its contact damping, and its age with the felt wear it has reached.

The contact damping is the set one, the nominal plant's, or the one that gives the ball's
COR at its age (``contact_damping_for``); the ball's COR falls with its age in play and is
stepped every ``WEAR_STEP`` (:mod:`sim.hexapod_world`), so a recomputed stretch of a run sees
the same ball.
"""

from __future__ import annotations

from sim.hexapod_params import HexapodParams
from sim.hexapod_world import WEAR_STEP, Ball, World, contact_damping_for, draw_ball

NOMINAL_DAMPING = 3.15
"""Ns/m: the nominal plant's contact damping (COR 0.75 with 5 kN/m, measured)."""


class BallInPlay:
    """The ball on the plate of one simulated T-Flex and its age in ticks: ``age0`` ticks in
    play before tick ``born``."""

    def __init__(self, params: HexapodParams, world: World) -> None:
        p = params
        self.params = p
        ball = world.ball
        self.ball = Ball(
            mass=ball.mass if p.ball_mass is None else p.ball_mass,
            cor=ball.cor if p.ball_cor is None else p.ball_cor,
            wear=ball.wear,
            cd=ball.cd if p.ball_cd is None else p.ball_cd,
        )
        # the contact damping: set, or the nominal one, or from the ball's (worn) COR
        self.damping: float | None = p.contact_damping
        if self.damping is None and p.profile == "nominal" and p.ball_cor is None:
            self.damping = NOMINAL_DAMPING
        self.ball_draw = p.ball_draw
        self.age0 = 0  # ticks the ball was in play before tick born
        self.born = 0
        self.wear_ticks = round(WEAR_STEP / p.tick)

    def damping_at(self, age: float) -> float:
        """The contact damping: the set (or nominal) one, else the one that gives the
        ball's COR at ``age`` s in play (``contact_damping_for``)."""
        if self.damping is not None:
            return self.damping
        return contact_damping_for(
            self.ball.cor_at(age), self.params.contact_stiffness, self.ball.mass
        )

    def wear_age(self, age_ticks: int) -> float:
        """The ball's age that its felt wear has reached (s): held over each step."""
        return (age_ticks // self.wear_ticks) * self.wear_ticks * self.params.tick

    def age_ticks(self, j: int) -> int:
        """The ball's age in play at tick ``j``, ticks."""
        return self.age0 + j - self.born

    def cor_at(self, j: int) -> float:
        """The ball's COR at tick ``j`` with its felt wear (``Ball.cor_at``)."""
        return self.ball.cor_at(self.wear_age(self.age_ticks(j)))

    def solref_at(self, j: int) -> tuple[tuple[float, float], int] | None:
        """The contact's ``solref`` (``-k / m_b``, ``-d / m_b``) for the ball's COR at tick
        ``j`` and the ticks until its COR steps next (``WEAR_STEP``); None when it never
        changes."""
        if self.damping is not None or self.ball.wear == 0.0:
            return None
        age = self.age_ticks(j)
        d = self.damping_at(self.wear_age(age))
        k, mb = self.params.contact_stiffness, self.ball.mass
        return (-k / mb, -d / mb), self.wear_ticks - age % self.wear_ticks

    def restart(self, j: int) -> None:
        """The clock goes back to tick 0 at tick ``j``: the ball keeps its age."""
        self.age0, self.born = self.age_ticks(j), 0

    def swap(self, ball_draw: int | None, j: int) -> Ball:
        """Ball ``ball_draw`` of the world's seed (the next one when not given), new, in
        play from tick ``j``; a set ``contact_damping`` holds for every ball."""
        k = self.ball_draw + 1 if ball_draw is None else ball_draw
        if not 0 <= k <= 1_000_000:
            raise ValueError(f"swap_ball: ball_draw {k!r} outside [0, 1000000]")
        self.ball_draw = k
        self.ball = draw_ball(self.params.seed, k)
        if self.params.contact_damping is None:
            self.damping = None  # the new ball's own COR
        self.age0, self.born = 0, j
        return self.ball
