"""Reference outgoing velocity (thesis eq. 3.14, the block CRV of figure 3.4).

.. math:: v_{ref} = \\sqrt{2 g (z_{ref} - z_o)}

``z_ref`` is the wanted apex (ball-centre height above its neutral contact height),
``z_o`` the launch height; with drag (terminal speed ``v_t``) the closed form
:math:`v_{ref} = v_t \\sqrt{\\exp(2 g (z_{ref} - z_o)/v_t^2) - 1}` (physics.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.bounce.ballistics import launch_speed_for_rise


@dataclass(frozen=True, slots=True)
class ReferenceInput:
    z_ref: float  # wanted apex, m
    z_o: float = 0.0  # launch height, m (the thesis: neutral)


class Reference:
    """Outgoing ball speed that reaches the reference apex."""

    def __init__(self, g: float, v_t: float = math.inf) -> None:
        self.g = g
        self.v_t = v_t

    def step(self, inp: ReferenceInput) -> float:
        return launch_speed_for_rise(inp.z_ref - inp.z_o, self.g, self.v_t)
