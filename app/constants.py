"""Physical constants shared by every layer (the bottom of the stack, beside app.plant).

Each is defined here once; a module that needs one imports it from here.
"""

from __future__ import annotations

G = 9.81
"""Gravitational acceleration, m/s^2, positive (physics.md, "Notation": z up)."""
