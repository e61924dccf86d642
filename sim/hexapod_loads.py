"""Weights put on the simulated T-Flex's plate (thesis 5.2): each a point mass at (x, y) in
the platform frame whose weight ``-m G`` acts on the platform at its COM with the moment
of the offset, ramped on and off over ``LOAD_RAMP``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.constants import G
from app.plant import FloatArray
from app.tflex.description import TFlexDescription
from app.tflex.kinematics import rotvec_to_matrix

LOAD_RAMP = 0.1
"""s: a hand puts a weight down (or lifts it) over about 0.1 s."""


@dataclass(frozen=True)
class _Load:
    mass: float
    x: float
    y: float
    j_on: int
    j_off: int | None = None


def quat_to_rotvec(q: FloatArray) -> FloatArray:
    """MuJoCo quaternions (n, 4) w, x, y, z -> rotation vectors (n, 3)."""
    w = np.clip(q[:, 0], -1.0, 1.0)
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=1)
    ang = 2.0 * np.arctan2(s, w)
    f = np.where(s < 1e-12, 2.0, ang / np.where(s < 1e-12, 1.0, s))
    return np.asarray(v * f[:, None])


class PlateLoads:
    """The weights on the plate of one simulated T-Flex, by handle."""

    def __init__(self, desc: TFlexDescription, tick: float) -> None:
        self.desc = desc
        self._tick = tick
        self._loads: list[_Load] = []

    def clear(self) -> None:
        self._loads = []

    def place(self, mass: float, x: float, y: float, j: int) -> int:
        """A weight of ``mass`` kg at (x, y) from tick ``j`` on; returns its handle."""
        if not (0 < mass <= 5) or not (math.hypot(x, y) <= self.desc.platform_disc_radius):
            raise ValueError(f"load {mass} kg at ({x}, {y}) m: mass in (0, 5] kg, on the plate")
        self._loads.append(_Load(mass, x, y, j))
        return len(self._loads) - 1

    def remove(self, handle: int, j: int) -> None:
        """Lift weight ``handle`` from tick ``j`` on."""
        ld = self._loads[handle]
        if ld.j_off is not None:
            raise ValueError(f"load {handle} already removed")
        self._loads[handle] = _Load(ld.mass, ld.x, ld.y, ld.j_on, j)

    def forces(
        self, js: np.ndarray, state: FloatArray, plat_q: int, plat_body: int, nbody: int
    ) -> FloatArray | None:
        """The weights' forces on the platform body ``plat_body`` at ticks ``js`` (rows of
        MuJoCo's ``xfrc_applied``, flattened), the platform's pose taken from the full
        physics ``state`` (its free joint at ``qpos[plat_q]``); None without weights."""
        if not self._loads:
            return None
        tick = self._tick
        out = np.zeros((len(js), nbody, 6))
        ps = state
        pq = 1 + plat_q
        pos = ps[pq : pq + 3]
        R = rotvec_to_matrix(quat_to_rotvec(ps[None, pq + 3 : pq + 7]))[0]
        com = pos + R @ np.array(self.desc.platform_body.com)
        for ld in self._loads:
            w = np.clip((js - ld.j_on) * tick / LOAD_RAMP, 0.0, 1.0)
            if ld.j_off is not None:
                w = w * (1.0 - np.clip((js - ld.j_off) * tick / LOAD_RAMP, 0.0, 1.0))
            f = -ld.mass * G * w
            arm = pos + R @ np.array([ld.x, ld.y, 0.0]) - com
            out[:, plat_body, 2] += f
            out[:, plat_body, 3] += arm[1] * f
            out[:, plat_body, 4] += -arm[0] * f
        return out.reshape(len(js), -1)
