"""Sweeps beyond one machine: a Dask cluster on loopback, random designs, ``--resume``.

The cluster is Dask distributed's own (a scheduler and two one-thread worker processes
behind their nannies, on 127.0.0.1), started by the test and bounded in time: waits of at
most 60 s for its workers and for a killed worker's absence.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import main
from app.headless import sweep as sweep_mod
from app.headless.partial import PartialWriter, read_partial
from app.headless.scenarios import Sweep, load_sweep
from app.headless.sweep import run_sweep
from tests.support.golden import _without_timing

BOUND = 60.0
"""Seconds the cluster may take to start, or to notice a killed worker."""

GRID = """scenario = "thesis-1d"
duration = 3.0
[grid]
k_c = [2000.0, 4000.0]
d_s = [10.0, 30.0]
drop_height = [0.5, 1.0]
"""
"""8 short cases on 4 plants: 2 chunks of 4 cases (tasks_for's tail pieces, packed)."""


def _by_case(result: dict[str, Any]) -> list[Any]:
    """Each case's own figures, in the result's order, without the machine's speed."""
    rows = [
        {
            "case": case,
            "summary": _without_timing(r["summary"]),
            "errors": {k: np.asarray(v).tolist() for k, v in r["errors"].items()},
            "apex_errors": np.asarray(r["apex_errors"]).tolist(),
        }
        for case, r in result["_cases"]
    ]
    return json.loads(json.dumps(rows))  # as the JSON holds them


def _public(result: dict[str, Any]) -> dict[str, Any]:
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    return json.loads(json.dumps(_without_timing(public)))


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> Sweep:
    path = tmp_path_factory.mktemp("sweep") / "grid.toml"
    path.write_text(GRID)
    return load_sweep(str(path))


@pytest.fixture(scope="module")
def local(grid: Sweep) -> dict[str, Any]:
    return run_sweep(grid, workers=2, show_progress=False, yardstick=False)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # none of the machine's fixed ports
        ) as lc,
        Client(lc, set_as_default=False) as client,
    ):
        client.wait_for_workers(2, timeout=BOUND)
        yield client


def test_dask_cluster_gives_the_local_results_case_for_case(
    grid: Sweep, local: dict[str, Any], cluster: Any
) -> None:
    res = run_sweep(grid, show_progress=False, scheduler=cluster.scheduler.address, yardstick=False)
    assert res["workers"] == 2 and res["cases"] == 8
    assert len(res["_cases"]) == 8  # every case ran (none crashed or was lost)
    assert not [c for c in res["failed"] if "error" in c]
    assert _by_case(res) == _by_case(local)
    assert _public(res) == _public(local)


def _kill_a_busy_worker(client: Any, killed: list[tuple[str, int, int]]) -> None:
    """SIGKILL the process of the first worker seen running one of the sweep's chunks."""
    deadline = time.monotonic() + BOUND
    pids = client.run(os.getpid)
    while time.monotonic() < deadline:
        busy = {w: keys for w, keys in client.processing().items() if keys}
        sweep_keys = {w: k for w, k in busy.items() if any("tflex-sweep" in str(x) for x in k)}
        if sweep_keys:
            worker, keys = next(iter(sweep_keys.items()))
            os.kill(pids[worker], signal.SIGKILL)
            killed.append((worker, pids[worker], len(keys)))
            return
        time.sleep(0.005)


def test_a_worker_killed_mid_sweep_loses_no_case(
    grid: Sweep, local: dict[str, Any], cluster: Any
) -> None:
    killed: list[tuple[str, int, int]] = []
    killer = threading.Thread(target=_kill_a_busy_worker, args=(cluster, killed))
    killer.start()
    res = run_sweep(grid, show_progress=False, scheduler=cluster.scheduler.address, yardstick=False)
    killer.join(BOUND)
    assert killed, "no worker was seen running a chunk"
    worker, _pid, n_chunks = killed[0]
    assert n_chunks >= 1
    assert len(res["_cases"]) == 8 and not [c for c in res["failed"] if "error" in c]
    # it is gone from the cluster: its chunks ran again on the other worker (or its heir)
    assert worker not in cluster.scheduler_info()["workers"]
    assert _by_case(res) == _by_case(local)
    assert _public(res) == _public(local)
    cluster.wait_for_workers(2, timeout=BOUND)  # the nanny brings one back for what follows


RANDOM = """scenario = "thesis-1d"
duration = 3.0
[random]
cases = 40
seed = {seed}
k_c = {{ uniform = {{ low = 2000.0, high = 5000.0 }} }}
d_s = {{ normal = {{ mean = 20.0, sd = 3.0 }} }}
drop_height = {{ choice = {{ values = [0.5, 0.75, 1.0] }} }}
"""


def test_a_random_design_is_reproduced_from_its_seed(tmp_path: Path) -> None:
    paths = []
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        paths.append(tmp_path / f"{name}.toml")
        paths[-1].write_text(RANDOM.format(seed=seed))
    np.random.seed(123)  # the global state plays no part
    a = load_sweep(str(paths[0])).cases()
    np.random.seed(321)
    b = load_sweep(str(paths[1])).cases()
    c = load_sweep(str(paths[2])).cases()
    assert a == b and a != c and len(a) == 40
    rng = np.random.default_rng(7)  # the documented draws: the parameters in file order
    assert [x["k_c"] for x in a] == rng.uniform(2000.0, 5000.0, 40).tolist()
    assert [x["d_s"] for x in a] == rng.normal(20.0, 3.0, 40).tolist()
    assert [x["drop_height"] for x in a] == [[0.5, 0.75, 1.0][i] for i in rng.integers(0, 3, 40)]
    assert all(2000.0 <= x["k_c"] <= 5000.0 for x in a)
    # with a grid as well: every grid combination inside every draw
    both = tmp_path / "both.toml"
    both.write_text(RANDOM.format(seed=7) + "[grid]\nreference_height = [0.5, 0.75]\n")
    crossed = load_sweep(str(both)).cases()
    assert crossed == [{**d, "reference_height": h} for d in a for h in (0.5, 0.75)]


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ("cases = 4\nseed = 1\nk_c = { unifrom = { low = 1.0, high = 2.0 } }", "random.k_c"),
        ("cases = 4\nseed = 1\nk_c = { uniform = { low = 3000.0, high = 2000.0 } }", "low"),
        ("seed = 1\nk_c = { uniform = { low = 2000.0, high = 3000.0 } }", "random.cases"),
        ("cases = 4\nk_c = { uniform = { low = 2000.0, high = 3000.0 } }", "random.seed"),
        ("cases = 4\nseed = 1\nk_c = { normal = { mean = 2000.0 } }", "random.k_c.normal.sd"),
        ("cases = 4\nseed = 1\nk_x = { uniform = { low = 1.0, high = 2.0 } }", "k_x"),
        ("cases = 4\nseed = 1\nk_c = { uniform = { low = -2.0, high = -1.0 } }", "draw 0"),
    ],
)
def test_a_bad_random_table_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], table: str, words: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(f'scenario = "thesis-1d"\n[random]\n{table}\n')
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err
    if words == "random.k_c":
        assert "unknown distribution 'unifrom'" in err


def test_the_shipped_sweep_files_load() -> None:
    files = sorted((Path(__file__).resolve().parents[1] / "sweeps").glob("*.toml"))
    counts = {f.stem: len(load_sweep(str(f)).cases()) for f in files}
    assert counts == {"thesis-1d-mismatch": 300, "thesis-1d-random": 500}


SIDEWAYS = """scenario = "thesis-2d"
duration = 2.0
[grid]
k_c = [1500.0, 3000.0]
drop_height = [0.75, 1.5]
x_amplitude = [0.03, 0.05]
"""
"""8 short sideways cases (lumped 2D: no bare-rollout yardstick to wait for)."""


class _Interrupted(PartialWriter):
    """A partial writer after whose first write the sweep is interrupted (Ctrl-C)."""

    def update(self, results: dict[int, Any], force: bool = False) -> None:
        super().update(results, force)
        raise KeyboardInterrupt


def test_resume_after_an_interruption_equals_the_full_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    toml = tmp_path / "sideways.toml"
    toml.write_text(SIDEWAYS)
    full, part = tmp_path / "full.json", tmp_path / "part.json"
    assert main(["sweep", str(toml), "--json", str(full), "--workers", "2"]) == 0
    with monkeypatch.context() as m:
        m.setattr(sweep_mod, "PartialWriter", _Interrupted)
        assert main(["sweep", str(toml), "--json", str(part), "--workers", "2"]) == 130
    sweep, previous = read_partial(part)
    assert 0 < len(previous) < 8, len(previous)
    # the cases read back aggregate, case for case, as an uninterrupted run's
    resumed = run_sweep(sweep, workers=2, show_progress=False, previous=previous)
    whole = run_sweep(load_sweep(str(toml)), workers=2, show_progress=False)
    assert _by_case(resumed) == _by_case(whole)
    # and through the command line: the final JSON in place of the partial one
    assert main(["sweep", "--resume", str(part)]) == 0
    got, want = json.loads(part.read_text()), json.loads(full.read_text())
    assert "partial" not in got
    assert _without_timing(got) == _without_timing(want)
    assert got["cases"] == 8 and len(got["failed"]) == 8 - got["sustained"]
    # a finished sweep has nothing to resume
    assert main(["sweep", "--resume", str(part)]) == 2
