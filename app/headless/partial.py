"""A sweep's partial JSON: its definition and every case finished so far, for ``--resume``.

While a sweep runs with ``--json FILE``, FILE holds::

    {"sweep": NAME, "partial": true, "format": 1, "cases": N, "completed": n,
     "definition": {...the sweep: base scenario, grid, random design...},
     "results": [{"index": i, "case": {...}, "summary": {...}, "errors": {...},
                  "apex_errors": [...]} | {"index": i, "case": {...}, "error": "..."}]}

written atomically (a temporary file beside it, then ``os.replace``), at most once per
``every`` seconds (and per 50 times the last write's own time) and once at the end; the
finished sweep's JSON then replaces it. Floats round-trip exactly through JSON
(``repr``), so the cases read back aggregate to the same figures as the cases kept in
memory.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.headless.scenarios import ScenarioError, Sweep

FORMAT = 1

Result = dict[str, Any] | str
"""A case's result (``{"summary", "errors", "apex_errors"}``) or the error it crashed with."""


def _encode(index: int, case: dict[str, Any], res: Result) -> dict[str, Any]:
    if isinstance(res, str):
        return {"index": index, "case": case, "error": res}
    return {
        "index": index,
        "case": case,
        "summary": res["summary"],
        "errors": {k: np.asarray(v).tolist() for k, v in res["errors"].items()},
        "apex_errors": np.asarray(res["apex_errors"]).tolist(),
    }


def _decode(row: dict[str, Any]) -> Result:
    if "error" in row:
        return str(row["error"])
    return {
        "summary": row["summary"],
        "errors": {k: np.asarray(v, dtype=float) for k, v in row["errors"].items()},
        "apex_errors": np.asarray(row["apex_errors"], dtype=float),
    }


def write_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` whole or not at all: a temporary file, then a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class PartialWriter:
    """Writes a sweep's partial JSON as its cases finish (every ``every`` seconds at most)."""

    def __init__(self, path: Path, sweep: Sweep, cases: list[dict[str, Any]], every: float = 2.0):
        self.path, self.sweep, self.cases, self.every = path, sweep, cases, every
        self._last = -float("inf")
        self._cost = 0.0  # the last write's seconds: writes take at most 2 % of the time

    def update(self, results: dict[int, Result], force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < max(self.every, 50 * self._cost):
            return
        self._last = now
        doc = {
            "sweep": self.sweep.name,
            "partial": True,
            "format": FORMAT,
            "cases": len(self.cases),
            "completed": len(results),
            "definition": self.sweep.model_dump(mode="json"),
            "results": [_encode(i, self.cases[i], results[i]) for i in sorted(results)],
        }
        write_atomic(self.path, json.dumps(doc) + "\n")
        self._cost = time.monotonic() - now


def read_partial(path: Path) -> tuple[Sweep, dict[int, Result]]:
    """The sweep and its finished cases from a partial JSON (ScenarioError names what is
    wrong: not a partial sweep, or cases that differ from the sweep's definition)."""
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{path}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("partial") is not True:
        raise ScenarioError(
            f'{path}: not a partial sweep (no "partial": true); a finished sweep has nothing '
            "to resume"
        )
    if doc.get("format") != FORMAT:
        raise ScenarioError(f"{path}: partial format {doc.get('format')!r}, expected {FORMAT}")
    try:
        sweep = Sweep.model_validate(doc["definition"])
        rows = list(doc["results"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{path}: malformed partial sweep: {exc}") from None
    cases = sweep.cases()
    results: dict[int, Result] = {}
    for row in rows:
        i = row.get("index") if isinstance(row, dict) else None
        if not isinstance(i, int) or not 0 <= i < len(cases):
            raise ScenarioError(f"{path}: results hold a case index {i!r} outside the sweep")
        if row.get("case") != cases[i]:
            raise ScenarioError(
                f"{path}: case {i} is {row.get('case')!r}, the sweep's definition gives "
                f"{cases[i]!r}"
            )
        results[i] = _decode(row)
    return sweep, results
