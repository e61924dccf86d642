"""What the sideways tests share: the tilting platform's limits they bounce on, and the true
landings and apexes of a closed-loop run against the bouncer's aims."""

from __future__ import annotations

import itertools
import math

import numpy as np

from app.bounce.bouncer import BounceEstimate
from app.plant import PlatformLimits
from tests.support.bounce_sim import Loop, true_contacts

TILT = math.radians(11.5)
LIMITS = PlatformLimits(stroke=(0.1, 0.1, 0.1), tilt=TILT, velocity=2.0, acceleration=39.0)


def landings(loop: Loop) -> tuple[np.ndarray, np.ndarray, list[BounceEstimate]]:
    """True landing points and apexes, and the estimates (an estimate's ``target`` is where
    the next landing was aimed; ``target_after`` the aim chosen at it)."""
    smp = loop.joined()
    cs = true_contacts(smp.force)
    lands = np.array([smp.ball_xy[a] for a, _ in cs])
    apex = np.array([smp.ball_z[a[1] + 1 : b[0]].max() for a, b in itertools.pairwise(cs)])
    est = [e for e in loop.events if isinstance(e, BounceEstimate)]
    return lands, apex, est


def landing_errors(lands: np.ndarray, est: list[BounceEstimate]) -> np.ndarray:
    for k in range(len(est) - 1):
        assert est[k + 1].target == est[k].target_after
    return np.array(
        [
            np.linalg.norm(lands[k + 1] - np.array(e.target))
            for k, e in enumerate(est)
            if k >= 1 and k + 1 < len(lands)
        ]
    )
