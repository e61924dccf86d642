"""What the benchmarks share: their figures written as JSON (``--json FILE``)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np


def _plain(value: object) -> object:
    """``value`` as JSON takes it: numpy scalars as numbers, NaN and infinity as null."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str, figures: Mapping[str, object]) -> None:
    """Write ``figures`` to ``path`` as indented JSON."""
    Path(path).write_text(json.dumps(_plain(figures), indent=2) + "\n")


def latency(xs: list[float]) -> dict[str, float | int | None]:
    """The figures ``_station.summary`` prints, as numbers (ms)."""
    if not xs:
        return {"n": 0}
    a = np.asarray(xs)
    return {
        "n": len(xs),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }
