"""Sweeps: every case of a parameter grid through the headless runner, on all cores.

Aggregates as the thesis's table 3.1 study (section 3.8.2): sustained cases and the
signed median relative estimation errors over every evaluated bounce of the sustained cases
(the bias, as the thesis reports it; ``apex_rel_error_median`` stays the median of the
sustained cases' own medians). The spread pools every evaluated bounce of every case
(not medians of per-case figures): the 50th and 95th percentiles of each estimate's
|relative error|, the 95th of the settled apexes' |error|; missed and false impacts and
everything else left out of the figures are summed over all cases. A case is tracking when
it is sustained and its last five apexes are within +-5 % of the reference;
``apex_within_5pct`` is the tracking cases' share of all cases (a case that lost the ball,
or crashed, counts as outside). The speed figure is set beside a bare C-loop rollout of
the same model, measured in the same run with the same number of workers: the mean of a
sample before the cases and one after (``speed_ratio``: the sweep's steps per second over
it).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from app.headless.partial import PartialWriter, Result
from app.headless.run import ERROR_KEYS, run_scenario, spread
from app.headless.scenarios import Scenario, Sweep, where, with_params


def _run_group(
    base: Scenario, cases: list[dict[str, Any]]
) -> list[tuple[dict[str, Any], dict[str, Any] | str]]:
    """Cases that share their plant parameters, on one plant (reset between cases:
    building the MuJoCo model costs more than a short case's own Python)."""
    from app.plants import make_plant

    out: list[tuple[dict[str, Any], dict[str, Any] | str]] = []
    first = with_params(base, cases[0])
    plant = make_plant(first.plant, first.plant_params, lookahead=True)
    try:
        for case in cases:
            try:
                result = run_scenario(with_params(base, case), plant=plant)
                res = {"summary": result.summary, "errors": result.errors}
                out.append((case, {**res, "apex_errors": result.apex_errors}))
            except Exception as exc:  # a case that crashed is a result, not the end
                out.append((case, f"{type(exc).__name__}: {exc}"))
    finally:
        plant.close()
    return out


def run_chunk(
    base: Scenario, chunk: list[list[dict[str, Any]]]
) -> list[tuple[dict[str, Any], dict[str, Any] | str]]:
    """Several tasks in one (a Dask task): each on its own plant, as :func:`_run_group`."""
    return [row for cases in chunk for row in _run_group(base, cases)]


def plant_groups(base: Scenario, cases: list[dict[str, Any]]) -> list[list[int]]:
    """Indices of the cases grouped by the values of their plant parameters, in grid order."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, case in enumerate(cases):
        key = tuple(sorted((k, v) for k, v in case.items() if where(base, k)[0] == "plant"))
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def group_by_plant(base: Scenario, cases: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """Cases grouped by the values of their plant parameters, in grid order."""
    return [[cases[i] for i in g] for g in plant_groups(base, cases)]


TAIL_PIECE = 3
"""Cases per task among a sweep's last groups. A worker that runs out of tasks idles until
the others finish theirs, up to a whole group (12 cases of table 3.1, ~0.8 s); tasks of 3
cases (~0.2 s) bound that wait for a plant build each (~5 ms)."""

T = TypeVar("T")


def tasks_for(groups: list[list[T]], workers: int) -> list[list[T]]:
    """The workers' tasks: the groups in grid order, the last ``2 * workers`` of them in
    pieces of :data:`TAIL_PIECE` cases (one worker: the groups as they are)."""
    if workers < 2:
        return groups
    n_head = max(len(groups) - 2 * workers, 0)
    tail = [g[k : k + TAIL_PIECE] for g in groups[n_head:] for k in range(0, len(g), TAIL_PIECE)]
    return groups[:n_head] + tail


def pack(tasks: list[list[T]], min_cases: int) -> list[list[list[T]]]:
    """Consecutive tasks packed into chunks of at least ``min_cases`` cases (each task
    stays whole: its cases still share one plant); ``min_cases`` 0: a task a chunk."""
    chunks: list[list[list[T]]] = []
    size = min_cases  # the first task opens a chunk
    for task in tasks:
        if size >= min_cases:
            chunks.append([])
            size = 0
        chunks[-1].append(task)
        size += len(task)
    return chunks


def bare_rate(base: Scenario, workers: int, seconds: float = 3.0) -> float | None:
    """Steps per second of a bare C rollout of the sweep's model (all workers together)."""
    if base.plant != "lumped-1d":
        return None
    from sim.lumped import LumpedParams, bare_steps_per_second

    # 2 s of wall time: a short sample of this shared machine scatters by +-30 %
    params = LumpedParams(**base.plant_params)
    return float(bare_steps_per_second(params, seconds, workers, min_wall=2.0))


Rows = list[tuple[dict[str, Any], Result]]


class CasePool(Protocol):
    """Where the chunks run: this machine's processes or a Dask cluster."""

    workers: int
    pack_cases: int

    @property
    def yardstick_workers(self) -> int: ...

    def __enter__(self) -> object: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(
        self, fn: Callable[..., Rows], base: Scenario, chunks: list[list[list[dict[str, Any]]]]
    ) -> Iterator[tuple[int, Rows | None, str]]: ...


class LocalPool:
    """The chunks on this machine's processes (a ProcessPoolExecutor of ``workers``)."""

    pack_cases = 0  # a task a chunk: the pool's own overhead is a fraction of a millisecond

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.yardstick_workers = self.workers
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalPool:
        self._pool = ProcessPoolExecutor(max_workers=self.workers)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)

    def run(
        self, fn: Callable[..., Rows], base: Scenario, chunks: list[list[list[dict[str, Any]]]]
    ) -> Iterator[tuple[int, Rows | None, str]]:
        assert self._pool is not None
        futures = {self._pool.submit(fn, base, c): k for k, c in enumerate(chunks)}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result(), ""
            except Exception as exc:  # the worker itself died
                yield futures[fut], None, f"{type(exc).__name__}: {exc}"


def _run_missing(
    pool: CasePool,
    sweep: Sweep,
    cases: list[dict[str, Any]],
    results: dict[int, Result],
    partial: PartialWriter | None,
    show_progress: bool,
) -> set[int]:
    """Every case not in ``results`` through ``pool``, into ``results`` (by case index) as
    its chunk finishes; the indices of the cases whose chunk could not run (lost)."""
    groups = [[i for i in g if i not in results] for g in plant_groups(sweep.base, cases)]
    tasks = tasks_for([g for g in groups if g], pool.workers)
    chunks = pack(tasks, pool.pack_cases)
    lost: set[int] = set()
    columns = (
        TextColumn(f"sweep {sweep.name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, disable=not show_progress) as bar:
        task = bar.add_task("cases", total=len(cases), completed=len(results))
        as_cases = [[[cases[i] for i in t] for t in chunk] for chunk in chunks]
        for k, rows, error in pool.run(run_chunk, sweep.base, as_cases):
            indices = [i for t in chunks[k] for i in t]
            if rows is None:  # not a result of the cases: not kept in the partial JSON
                lost.update(indices)
                rows = [(cases[i], error) for i in indices]
            for i, (_, res) in zip(indices, rows, strict=True):
                results[i] = res
            bar.advance(task, len(indices))
            if partial is not None:
                partial.update({i: r for i, r in results.items() if i not in lost})
    if partial is not None:
        partial.update({i: r for i, r in results.items() if i not in lost}, force=True)
    return lost


def run_sweep(
    sweep: Sweep,
    workers: int | None = None,
    show_progress: bool = True,
    *,
    scheduler: str | None = None,
    partial: Path | None = None,
    previous: dict[int, Result] | None = None,
    yardstick: bool = True,
) -> dict[str, Any]:
    """Every case of ``sweep`` on ``workers`` local processes, or on the Dask cluster at
    ``scheduler``; ``partial``: the JSON file the finished cases are written to as they
    finish (for ``--resume``); ``previous``: cases already finished, by index (not run
    again); ``yardstick``: measure the bare rollout beside the cases."""
    cases = sweep.cases()
    pool: CasePool
    if scheduler is not None:
        from app.headless.cluster import DaskPool

        pool = DaskPool(scheduler)
    else:
        pool = LocalPool(workers)
    results: dict[int, Result] = dict(previous or {})
    writer = PartialWriter(partial, sweep, cases) if partial is not None else None
    with pool:
        n_yard = pool.yardstick_workers
        # the yardstick before and after the cases: the speed of this shared machine moves
        # by tens of percent within a minute (the second core's share most), one 2 s sample
        # after a minute of cases need not be the speed the cases ran at
        bare_before = bare_rate(sweep.base, n_yard) if yardstick else None
        wall0 = time.perf_counter()
        _run_missing(pool, sweep, cases, results, writer, show_progress)
        wall = time.perf_counter() - wall0
    bare_after = bare_rate(sweep.base, n_yard) if yardstick else None
    samples = [b for b in (bare_before, bare_after) if b is not None]
    bare = sum(samples) / len(samples) if samples else None
    # one thread beside all of them: what the machine's second core adds just now (its
    # speed, and so the wall time, moves by tens of percent on a shared machine)
    bare_one = bare_rate(sweep.base, 1) if n_yard > 1 and yardstick else bare
    # in the order of the one-worker run (grid order by plant group), however they finished
    order = [i for g in plant_groups(sweep.base, cases) for i in g]
    done = [(cases[i], r) for i in order if isinstance(r := results[i], dict)]
    failed_to_run = [{**cases[i], "error": r} for i in order if isinstance(r := results[i], str)]
    steps = sum(r["summary"]["steps"] for _, r in done)
    rate = steps / wall if wall > 0 else None
    return {
        "sweep": sweep.name,
        **aggregate(done, failed_to_run, len(cases), sideways=sweep.base.controller.get("mode")),
        "workers": pool.workers,
        "wall_seconds": wall,
        "steps": steps,
        "steps_per_second": rate,
        "bare_steps_per_second": bare,
        "bare_steps_per_second_samples": samples,  # before and after the cases
        "bare_steps_per_second_one_thread": bare_one,
        "speed_ratio": rate / bare if rate is not None and bare else None,
    }


Done = list[tuple[dict[str, Any], dict[str, Any]]]


def _sum(done: Done, key: str) -> int:
    return sum(int(r["summary"].get(key, 0)) for _, r in done)


def aggregate(
    done: Done, failed_to_run: list[dict[str, Any]], n_cases: int, sideways: Any = None
) -> dict[str, Any]:
    """The sweep's figures from its cases' results (``{"summary", "errors",
    "apex_errors"}`` each); ``failed_to_run``: the cases that crashed, with their error.
    ``sideways``: the controller's mode (2D/3D adds the landing figures)."""
    sustained = [(c, r) for c, r in done if r["summary"]["sustained"]]
    failed = [c for c, r in done if not r["summary"]["sustained"]] + failed_to_run
    errs = {k: _pooled([r["errors"][k] for _, r in done]) for k in ERROR_KEYS}
    errs_sustained = {k: _pooled([r["errors"][k] for _, r in sustained]) for k in ERROR_KEYS}
    apex = _pooled([r.get("apex_errors", np.zeros(0)) for _, r in done])
    apex_err = [
        r["summary"]["apex_rel_error_median"]
        for _, r in sustained
        if r["summary"]["apex_rel_error_median"] is not None
    ]
    tracking = sum(1 for _, r in done if r["summary"]["tracking"])
    unscored: dict[str, int] = {}
    for _, r in done:
        for reason, count in r["summary"]["unscored_estimates"].items():
            unscored[reason] = unscored.get(reason, 0) + count
    return {
        "cases": n_cases,
        "sustained": len(sustained),
        "failed": failed,
        "tracking_cases": tracking,
        "rel_error_median": {
            k: float(np.median(v)) if len(v) else None for k, v in errs_sustained.items()
        },
        "evaluated_bounces": {k: len(v) for k, v in errs_sustained.items()},
        "abs_rel_error": {k: {**spread(v), "bounces": len(v)} for k, v in errs.items()},
        "apex_within_5pct": tracking / n_cases if n_cases else 0.0,
        "apex_rel_error_median": float(np.median(apex_err)) if apex_err else None,
        "apex_abs_error_p95": spread(apex)["p95"],
        "settled_apexes": len(apex),
        "detected_impacts": _sum(done, "detected_impacts"),
        "missed_impacts": _sum(done, "missed_impacts"),
        "false_impacts": _sum(done, "false_impacts"),
        "unestimated_impacts": _sum(done, "unestimated_impacts"),
        "late_contacts": _sum(done, "late_contacts"),
        "unscored_estimates": unscored,
        "saturated_bounces": _sum(done, "saturated_bounces"),
        **(_sideways(done, sustained) if sideways not in (None, "1d") else {}),
        "_errors": errs,
        "_apex_errors": apex,
        "_cases": done,
    }


def _pooled(parts: list[Any]) -> Any:
    return np.concatenate(parts) if parts else np.zeros(0)


def _sideways(done: Done, sustained: Done) -> dict[str, Any]:
    landing = [
        r["summary"]["landing_error_median_mm"]
        for _, r in sustained
        if r["summary"].get("landing_error_median_mm") is not None
    ]
    return {
        "landing_error_median_mm": float(np.median(landing)) if landing else None,
        "landing_error_worst_case_mm": float(np.max(landing)) if landing else None,
        "cases_with_intermediate_bounces": sum(
            1 for _, r in done if r["summary"].get("intermediate_bounces", 0) > 0
        ),
        "intermediate_bounces": _sum(done, "intermediate_bounces"),
    }
