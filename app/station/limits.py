"""What the operator may ask of a plant: drop height, reference height, landing target, mode.

The one table of the operator's ranges. Derived from the plant's
:class:`~app.plant.PlantSpec`, so a plant with other limits gets other ranges; the API
checks every operator setting against these (422 naming the range) and GET /api/info
hands the same values to the pages, which take their ranges from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import get_args

from app.constants import G
from app.plant import PlantSpec
from app.station.state import Mode

MODES: tuple[Mode, ...] = get_args(Mode)
"""Every mode of the station; a plant without both tilts offers only the first, 1D."""

PIN_HOLES: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
"""Drop heights of the tube's pin holes (m), design.md."""

COR_NOMINAL = 0.73
"""Lower end of the tennis ball's COR (physics.md: 0.73-0.76); the lower end gives the
smaller, safe reachable apex."""

TUBE_APEX_MAX = 1.2
"""The 1D tube is about this tall above the platform (m): higher apexes leave the tube.
Where the thesis is silent: chosen from the largest drop height (1.0 m) plus a margin."""

APEX_MIN = 0.15
"""Below ~0.15 m successive contacts come < 0.35 s apart and the platform trajectory
(dip, accelerate, window, return: physics.md, 0.33 s for 0.2 m) no longer fits."""

PLATE_HALF_WIDTH = 0.1
"""The plate's usable half width (m): the landing target stays inside it."""


@dataclass(frozen=True, slots=True)
class OperatorLimits:
    """Allowed operator settings for one plant.

    ``reference_max`` is the steady-state apex the platform's top speed can sustain:
    with v_i = -v_o at steady state, the impact law v_o = -e v_i + (1 + e) v_p gives
    v_o = v_p (1 + e) / (1 - e) and apex v_o^2 / (2 g) (derived, see physics.md
    "Control (1D)"), capped by the tube height.
    """

    drop_heights: tuple[float, ...]
    drop_min: float
    drop_max: float
    reference_min: float
    reference_max: float
    x_target_max: float
    modes: tuple[Mode, ...]

    @staticmethod
    def from_spec(spec: PlantSpec) -> OperatorLimits:
        v = spec.limits.velocity
        e = COR_NOMINAL
        v_o = v * (1 + e) / (1 - e)
        apex = v_o * v_o / (2 * G)
        ref_max = round(min(TUBE_APEX_MAX, apex), 3)
        tilts = "rx" in spec.dofs and "ry" in spec.dofs
        # Landing target: inside the stroke in x and reachable by the tilt limit at the
        # smallest apex (Δx = 4 Δz / tan γ, physics.md "Control (2D)"), chosen as the
        # smaller of the x stroke and the plate's usable half width.
        x_max = min(spec.limits.stroke[0], PLATE_HALF_WIDTH) if tilts else 0.0
        return OperatorLimits(
            drop_heights=PIN_HOLES,
            drop_min=min(PIN_HOLES),
            drop_max=max(PIN_HOLES),
            reference_min=APEX_MIN,
            reference_max=max(APEX_MIN, ref_max),
            x_target_max=x_max,
            modes=MODES if tilts else MODES[:1],
        )

    def check_drop(self, h: float, can_drop_ball: bool) -> str | None:
        """None if allowed, else a message naming the allowed values."""
        if not math.isfinite(h):
            return "drop_height must be a finite number"
        if can_drop_ball:
            if not self.drop_min <= h <= self.drop_max:
                return (
                    f"drop_height {h} m is outside the allowed range "
                    f"[{self.drop_min}, {self.drop_max}] m"
                )
            return None
        if not any(abs(h - p) < 1e-9 for p in self.drop_heights):
            holes = ", ".join(f"{p}" for p in self.drop_heights)
            return f"drop_height {h} m is not a pin hole of the tube; allowed: {holes} m"
        return None

    def check_reference(self, h: float) -> str | None:
        if not math.isfinite(h) or not self.reference_min <= h <= self.reference_max:
            return (
                f"reference_height {h} m is outside the allowed range "
                f"[{self.reference_min}, {self.reference_max}] m"
            )
        return None

    def check_x_target(self, x: float) -> str | None:
        if not math.isfinite(x) or abs(x) > self.x_target_max:
            return (
                f"x_target {x} m is outside the allowed range "
                f"[{-self.x_target_max}, {self.x_target_max}] m"
            )
        return None

    def check_mode(self, mode: str) -> str | None:
        if mode not in self.modes:
            return f"mode {mode!r} is not available on this plant; allowed: {', '.join(self.modes)}"
        return None
