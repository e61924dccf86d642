"""The plant registry: every plant by name, the only place that knows them all.

A caller names a plant; this module knows its aliases, its parameter model (field names
as in the thesis), how to build it, which mode uses which simulator, and the controller
settings the plant implies. Explicit controller parameters always override what a plant
implies (scenarios, the station's settings).

========== ============================================= ===============================
name       what                                          serves in
========== ============================================= ===============================
lumped-1d  the thesis's 1D lumped model (table 3.1);     runs, sweeps, ``tflex serve``,
           alias ``lumped``                              a virtual target
lumped-2d  the thesis's 2D lumped model (table 4.1)      the same
hexapod    the MuJoCo T-Flex with servo and sensing      the same
bridge     the real robot over the bridge protocol       ``tflex serve``, runs
kinematic  an ideal platform without a ball              a virtual target (commissioning)
========== ============================================= ===============================

The MuJoCo T-Flex's world is a plant parameter: ``profile = "realistic"`` draws the ball
(mass, COR, felt wear, drag), the robot (masses, flexures, joint offsets) and the drive's
signals (rates from the quantised encoders, sample-time jitter) from ``seed``, unknown to
the controller, and ``ball_draw`` picks another ball of that world; ``profile =
"nominal"`` is the ideal plant of the controller's own model (``sim.hexapod_world``).
``make_plant("hexapod", {"profile": "realistic", "seed": 7})`` builds one; a live plant
takes another ball between runs with ``HexapodPlant.swap_ball``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from app.plant import Plant, PlantSpec

V_TERMINAL_AIR = 22.0
"""A tennis ball's terminal speed in free air, m/s (physics.md: C_d 0.55)."""


@dataclass(frozen=True, slots=True)
class PlantEntry:
    """One plant: its parameter model and builder (imported only when used)."""

    name: str
    params: Callable[[], type[BaseModel]]
    build: Callable[[Any, bool], Plant]
    """``build(params, lookahead)`` with ``params`` validated by the model."""


def _lumped_1d_params() -> type[BaseModel]:
    from sim.lumped import LumpedParams

    return LumpedParams


def _lumped_1d(p: Any, lookahead: bool) -> Plant:
    from sim.lumped import LumpedPlant1D

    return LumpedPlant1D(p, lookahead=lookahead)


def _lumped_2d_params() -> type[BaseModel]:
    from sim.lumped2d import Lumped2DParams

    return Lumped2DParams


def _lumped_2d(p: Any, lookahead: bool) -> Plant:
    from sim.lumped2d import LumpedPlant2D

    return LumpedPlant2D(p, lookahead=lookahead)


def _hexapod_params() -> type[BaseModel]:
    from sim.hexapod_params import HexapodParams

    return HexapodParams


def _hexapod(p: Any, lookahead: bool) -> Plant:
    from sim.hexapod import HexapodPlant

    return HexapodPlant(p, lookahead=lookahead)


def _bridge_params() -> type[BaseModel]:
    from app.bridge.client import BridgeParams

    return BridgeParams


def _bridge(p: Any, lookahead: bool) -> Plant:
    from app.bridge.client import make_bridge

    return make_bridge(p.model_dump())


class KinematicParams(BaseModel):
    """The ideal commissioning platform's one parameter."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    tick: float = Field(0.001, gt=0.0, le=0.02, description="sample period, s")


def _kinematic_params() -> type[BaseModel]:
    return KinematicParams


def _kinematic(p: Any, lookahead: bool) -> Plant:
    from app.bridge.kinematic import KinematicPlant

    return KinematicPlant(tick=p.tick)


REGISTRY: dict[str, PlantEntry] = {
    e.name: e
    for e in (
        PlantEntry("lumped-1d", _lumped_1d_params, _lumped_1d),
        PlantEntry("lumped-2d", _lumped_2d_params, _lumped_2d),
        PlantEntry("hexapod", _hexapod_params, _hexapod),
        PlantEntry("bridge", _bridge_params, _bridge),
        PlantEntry("kinematic", _kinematic_params, _kinematic),
    )
}
ALIASES = {"lumped": "lumped-1d"}

PLANTS: tuple[str, ...] = ("lumped-1d", "lumped-2d", "hexapod", "bridge")
"""What runs, sweeps and the station can name."""
SIMULATORS: tuple[str, ...] = ("hexapod", "lumped-1d", "lumped-2d", "kinematic")
"""What a virtual target can serve (``tflex target --plant``)."""
STATION_PLANTS: tuple[str, ...] = ("hexapod", "lumped", "bridge")
"""What ``tflex serve --plant`` offers (the lumped station switches 1D/2D itself)."""


def canonical(name: str, among: tuple[str, ...] = PLANTS) -> str:
    """The plant's own name for ``name`` (an alias resolved); ValueError naming the
    known ones for any other."""
    full = ALIASES.get(name, name)
    if full not in among:
        raise ValueError(f"unknown plant {name!r}; known: {', '.join(among)}")
    return full


def params_model(name: str) -> type[BaseModel]:
    """The pydantic model of a plant's parameters (field names as in the thesis)."""
    return REGISTRY[canonical(name, tuple(REGISTRY))].params()


def make_plant(name: str, params: dict[str, Any] | None = None, lookahead: bool = False) -> Plant:
    """Build a plant by name; ``params`` validated by its parameter model."""
    entry = REGISTRY[canonical(name, tuple(REGISTRY))]
    return entry.build(entry.params()(**(params or {})), lookahead)


def plant_for_mode(name: str, mode: str) -> str:
    """The simulator a mode runs on: the lumped models are one per mode (the thesis's
    1D and 2D models); every other plant serves all modes."""
    if canonical(name, tuple(REGISTRY)) in ("lumped-1d", "lumped-2d"):
        return "lumped-1d" if mode == "1d" else "lumped-2d"
    return canonical(name, tuple(REGISTRY))


def implied_controller(name: str, spec: PlantSpec) -> dict[str, Any]:
    """Controller settings the plant implies (explicit controller parameters override):
    on the robot and its simulator the ball flies in air (a tennis ball's terminal
    speed, physics.md; the tube's extra drag is the calibration's); the simulated T-Flex
    steps MuJoCo once a tick, so a force sample is the force at its instant (a contact
    starts within the tick before its first sample and ends within the tick after its
    last: tests/test_bounce_impacts.py measures it against the simulator's true
    contacts)."""
    out: dict[str, Any] = {}
    if spec.sensing == "joint":
        out["v_terminal"] = V_TERMINAL_AIR
    if canonical(name, tuple(REGISTRY)) == "hexapod":
        out["force_sample"] = "instant"
    return out


def implied_by_mode(mode: str, spec: PlantSpec) -> dict[str, Any]:
    """Controller settings a mode implies: sideways landings alternate (thesis eq. 4.19)
    or go round a circle (3D); on the open plate of the robot or its simulator, the
    ball's free-air drag."""
    out: dict[str, Any] = {"mode": mode}
    if mode != "1d":
        out["landing"] = "alternate" if mode == "2d" else "circle"
        if spec.sensing == "joint":
            out["v_terminal"] = V_TERMINAL_AIR
    return out
