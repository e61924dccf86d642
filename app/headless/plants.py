"""The plant registry's names for the virtual target until it takes a plant from the
command line (app.plants is the registry)."""

from __future__ import annotations

from app.plants import ALIASES, PLANTS, canonical, make_plant, params_model

__all__ = ["ALIASES", "PLANTS", "canonical", "make_plant", "params_model"]
