"""Named simulators for headless runs and the station: name -> (params model, plant)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from app.plant import Plant

PLANTS: tuple[str, ...] = ("lumped-1d", "lumped-2d", "hexapod", "bridge")
ALIASES = {"lumped": "lumped-1d"}


def canonical(name: str) -> str:
    name = ALIASES.get(name, name)
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; known: {', '.join(PLANTS)}")
    return name


def params_model(name: str) -> type[BaseModel]:
    """The pydantic model of a plant's parameters (field names as in the thesis)."""
    name = canonical(name)
    if name == "lumped-1d":
        from sim.lumped import LumpedParams

        return LumpedParams
    if name == "lumped-2d":
        from sim.lumped2d import Lumped2DParams

        return Lumped2DParams
    if name == "bridge":
        from app.bridge.client import BridgeParams

        return BridgeParams
    from sim.hexapod import HexapodParams

    return HexapodParams


def make_plant(name: str, params: dict[str, Any], lookahead: bool = False) -> Plant:
    """Build a simulator (or the bridge to the robot's target: ``target`` HOST:PORT);
    ``params`` are validated by its parameter model."""
    name = canonical(name)
    if name == "bridge":
        from app.bridge.client import make_bridge

        return make_bridge(params)
    model = params_model(name)
    p = model(**params)
    if name == "lumped-1d":
        from sim.lumped import LumpedPlant1D

        return LumpedPlant1D(p, lookahead=lookahead)  # type: ignore[arg-type]
    if name == "lumped-2d":
        from sim.lumped2d import LumpedPlant2D

        return LumpedPlant2D(p, lookahead=lookahead)  # type: ignore[arg-type]
    from sim.hexapod import HexapodPlant

    return HexapodPlant(p, lookahead=lookahead)  # type: ignore[arg-type]
