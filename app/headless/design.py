"""Random designs of a sweep: a distribution per parameter, ``cases`` draws, one seed.

A sweep file's ``[random]`` table, beside (or instead of) its ``[grid]``::

    [random]
    cases = 200
    seed = 1
    k_c = { uniform = { low = 2000.0, high = 5000.0 } }
    d_s = { normal = { mean = 20.0, sd = 3.0 } }
    ball = { choice = { values = ["tube", "plate"] } }

The draws come from one ``numpy.random.Generator`` (PCG64) seeded with ``seed``: the
parameters in the file's order, ``cases`` draws of each (``Generator.uniform``,
``Generator.normal``, ``Generator.integers`` for an index into ``values``), so the same
file gives the same cases on every machine. With a grid as well, every draw runs with every
grid combination (the grid's combinations inside each draw).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "sd"),
    "choice": ("values",),
}
"""Each distribution's fields, all required."""

MAX_CASES = 1_000_000


class DesignError(ValueError):
    """A ``[random]`` table that cannot be drawn from; the message names the key."""


class Distribution(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Literal["uniform", "normal", "choice"]
    low: float = 0.0
    high: float = 0.0
    mean: float = 0.0
    sd: float = 0.0
    values: list[Any] = []


class RandomDesign(BaseModel):
    """``cases`` draws of every parameter in ``params`` (in order) from ``seed``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cases: int
    seed: int
    params: dict[str, Distribution]

    def draws(self) -> list[dict[str, Any]]:
        """The design's cases, in draw order (the same for the same seed)."""
        rng = np.random.default_rng(self.seed)
        columns: dict[str, list[Any]] = {}
        for name, d in self.params.items():
            if d.kind == "uniform":
                columns[name] = [float(v) for v in rng.uniform(d.low, d.high, self.cases)]
            elif d.kind == "normal":
                columns[name] = [float(v) for v in rng.normal(d.mean, d.sd, self.cases)]
            else:
                picks = rng.integers(0, len(d.values), self.cases)
                columns[name] = [d.values[int(i)] for i in picks]
        return [{name: col[i] for name, col in columns.items()} for i in range(self.cases)]


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DesignError(f"{key} must be a number, got {value!r}")
    if not np.isfinite(value):
        raise DesignError(f"{key} must be finite, got {value!r}")
    return float(value)


def _distribution(key: str, spec: Any) -> Distribution:
    """One parameter's ``{kind = {fields}}`` table, checked."""
    if not isinstance(spec, dict) or len(spec) != 1:
        raise DesignError(
            f"{key} must be one distribution, e.g. {{ uniform = {{ low = 1, high = 2 }} }}"
            f" (one of {', '.join(DISTRIBUTIONS)}), got {spec!r}"
        )
    ((kind, fields),) = spec.items()
    if kind not in DISTRIBUTIONS:
        raise DesignError(
            f"{key}: unknown distribution {kind!r}; known: {', '.join(DISTRIBUTIONS)}"
        )
    where = f"{key}.{kind}"
    if not isinstance(fields, dict):
        raise DesignError(f"{where} must be a table of {', '.join(DISTRIBUTIONS[kind])}")
    for name in fields:
        if name not in DISTRIBUTIONS[kind]:
            raise DesignError(
                f"{where}.{name}: unknown field; {kind} has {', '.join(DISTRIBUTIONS[kind])}"
            )
    for name in DISTRIBUTIONS[kind]:
        if name not in fields:
            raise DesignError(f"{where}.{name}: missing")
    if kind == "choice":
        values = fields["values"]
        if not isinstance(values, list) or not values:
            raise DesignError(f"{where}.values must be a non-empty list, got {values!r}")
        if any(isinstance(v, dict | list) for v in values):
            raise DesignError(f"{where}.values must hold single values, got {values!r}")
        return Distribution(kind="choice", values=values)
    nums = {name: _number(f"{where}.{name}", fields[name]) for name in DISTRIBUTIONS[kind]}
    if kind == "uniform" and nums["low"] > nums["high"]:
        raise DesignError(f"{where}: low {nums['low']!r} > high {nums['high']!r}")
    if kind == "normal" and nums["sd"] < 0:
        raise DesignError(f"{where}.sd must be >= 0, got {nums['sd']!r}")
    if kind == "uniform":
        return Distribution(kind="uniform", low=nums["low"], high=nums["high"])
    return Distribution(kind="normal", mean=nums["mean"], sd=nums["sd"])


def _count(key: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DesignError(f"{key} must be an integer, got {value!r}")
    if not low <= value <= high:
        raise DesignError(f"{key} must be in [{low}, {high}], got {value!r}")
    return value


def parse_random(table: Any, where: str = "random") -> RandomDesign:
    """A sweep file's ``[random]`` table as a design (DesignError names the bad key)."""
    if not isinstance(table, dict):
        raise DesignError(f"{where} must be a table")
    if "cases" not in table:
        raise DesignError(f"{where}.cases: missing (how many cases to draw)")
    if "seed" not in table:
        raise DesignError(f"{where}.seed: missing (the design is reproduced from its seed)")
    cases = _count(f"{where}.cases", table["cases"], 1, MAX_CASES)
    seed = _count(f"{where}.seed", table["seed"], 0, 2**63 - 1)
    params = {
        name: _distribution(f"{where}.{name}", spec)
        for name, spec in table.items()
        if name not in ("cases", "seed")
    }
    if not params:
        raise DesignError(f"{where}: needs at least one parameter's distribution")
    return RandomDesign(cases=cases, seed=seed, params=params)
