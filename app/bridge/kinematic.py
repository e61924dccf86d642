"""An ideal platform without a ball, for commissioning the bridge link.

:class:`KinematicPlant` follows its setpoints exactly (pose interpolated as the plant
contract says, twist from the setpoints) and feels no contact wrench. It is a real
Plant, paced, one tick per read; it exercises the protocol, the target's deadlines and
the ramp to neutral without the cost or the randomness of the physics
(``tflex target --plant kinematic``). The physics live in sim/.
"""

from __future__ import annotations

import numpy as np

from app.bridge.track import SetpointTrack
from app.plant import PlantSpec, PlatformLimits, SampleBatch, SetpointHorizon
from app.tflex.description import TFLEX

KINEMATIC_LIMITS = PlatformLimits(
    stroke=(0.05, 0.05, 0.05),  # T-Flex: +-50 mm simultaneous in x, y, z (thesis sec. 2)
    tilt=0.2007,  # +-11.5 deg (physics.md, the 2D law's tilt limit)
    velocity=2.0,  # m/s; the thesis gives none; a 1 m bounce needs < 1 m/s (eq. 3.15)
    acceleration=176.0,  # 18 g, the T-Flex's potential acceleration (thesis sec. 1)
    stroke_single=0.1,  # 100 mm along one axis
    angular_velocity=TFLEX.max_angular_velocity,  # the T-Flex's (app.tflex.description)
    angular_acceleration=TFLEX.max_angular_acceleration,
)


class KinematicPlant:
    """Platform pose = setpoint, twist = setpoint twist (or the finite difference of the
    interpolated pose where none was given), wrench = 0. No ball: drop_ball is False."""

    def __init__(self, tick: float = 0.001, limits: PlatformLimits = KINEMATIC_LIMITS) -> None:
        if not tick > 0:
            raise ValueError(f"tick {tick} s, must be > 0")
        self._spec = PlantSpec("kinematic", tick, "wrench", limits)
        self._track = SetpointTrack()
        self._k = 0

    @property
    def spec(self) -> PlantSpec:
        return self._spec

    def read(self, until: float | None = None) -> SampleBatch:
        self._k += 1
        t = self._k * self._spec.tick
        pose = self._track.at(t)
        twist = self._track.twist_at(t)
        if twist is None:
            twist = (pose - self._track.at(t - self._spec.tick)) / self._spec.tick
        self._track.prune(t - 2 * self._spec.tick)
        return SampleBatch(
            np.array([t]), pose[None, :], twist[None, :], np.zeros((1, 6)), faults=()
        )

    def command(self, horizon: SetpointHorizon) -> None:
        self._track.replace(horizon)

    def drop_ball(self, height: float, x: float = 0.0, y: float = 0.0) -> bool:
        return False

    def reset(self) -> None:
        self._track.clear()
        self._k = 0

    def close(self) -> None:
        pass
