"""Headless runs: scenarios, parameters by name, scoring, sweeps, and the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.headless.run import (
    Record,
    _joined,
    apexes,
    estimate_errors,
    run_scenario,
    settle_index,
    true_contacts,
)
from app.headless.scenarios import (
    ScenarioError,
    load_scenario,
    load_sweep,
    parse_value,
    with_params,
)
from app.headless.sweep import TAIL_PIECE, group_by_plant, run_sweep, tasks_for


def _tflex(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=120
    )


# --- scoring on synthetic signals -------------------------------------------------------
def test_true_contacts_finds_runs_of_positive_force() -> None:
    f = np.array([0, 0, 3, 5, 0, 0, 0, 2, 2, 2, 0], dtype=float)
    c = true_contacts(f)
    assert [(x.k0, x.k1) for x in c] == [(2, 3), (7, 9)]
    assert true_contacts(np.zeros(5)) == []


def test_true_contacts_at_the_record_ends_and_single_samples() -> None:
    f = np.array([1, 2, 0, 4, 0, 0, 5, 6], dtype=float)
    assert [(x.k0, x.k1) for x in true_contacts(f)] == [(0, 1), (3, 3), (6, 7)]
    assert [(x.k0, x.k1) for x in true_contacts(np.ones(3))] == [(0, 2)]
    assert true_contacts(np.zeros(0)) == []
    assert true_contacts(np.array([-1.0, np.nan, 0.0])) == []


def test_joined_parts_end_at_the_run_and_keep_the_sensed_push() -> None:
    parts = {
        "t": [np.array([0.0, 1.0]), np.array([2.0, 3.0])],
        "force_measured": [np.array([1.0, -2.0]), np.array([0.0, 3.0])],
        "ball_y": [],
    }
    cat = _joined(parts, 2.0 + 1e-9)
    assert cat["t"].tolist() == [0.0, 1.0, 2.0]
    assert cat["force_measured"].tolist() == [-1.0, 2.0, -0.0]
    assert cat["ball_y"].shape == (0,)


def test_apexes_of_a_ballistic_flight() -> None:
    t = np.arange(0, 2.0, 1e-3)
    z = np.zeros_like(t)
    force = np.zeros_like(t)
    force[100:110] = 1.0  # contact, then a 0.8 s flight, then a contact
    fl = slice(110, 910)
    s = t[fl] - t[110]
    z[fl] = 3.924 * s - 0.5 * 9.81 * s**2  # apex 0.7848 m at s = 0.4
    force[910:920] = 1.0
    rec = Record(t, z, z * 0, z * 0, force, force, z * 0, z * 0)
    at, ah = apexes(rec, true_contacts(force))
    assert len(ah) == 1
    assert ah[0] == pytest.approx(3.924**2 / (2 * 9.81), rel=1e-5)
    assert at[0] == pytest.approx(t[110] + 0.4, abs=1e-3)


def test_a_ball_at_rest_gives_no_relative_errors_and_no_crash() -> None:
    """A contact whose true speeds are 0 (the ball lying on the still platform) has no
    relative error to take: it is left out, not divided by."""
    from types import SimpleNamespace

    t = np.arange(0, 0.5, 1e-3)
    z = np.zeros_like(t)
    force = np.zeros_like(t)
    force[100:400] = 0.56  # the ball's weight
    est = SimpleNamespace(index=1, t_i=t[100], v_i=-1.0, v_o=1.0, v_i_pred=-1.0, dt_pred=0.5)
    rec = Record(t, z, z * 0, z * 0, force, force, z * 0, z * 0, estimates=[est])  # type: ignore[list-item]
    errors = estimate_errors(rec, true_contacts(force))
    assert all(len(v) == 0 for v in errors.values())


def test_settle_index() -> None:
    ref = 1.0
    assert settle_index(np.array([0.5, 0.9, 0.97, 1.02, 0.99]), ref, 5.0) == 2
    assert settle_index(np.array([0.5, 0.97, 1.2, 1.01]), ref, 5.0) == 1
    assert settle_index(np.array([0.5, 0.8, 1.2]), ref, 5.0) is None
    assert settle_index(np.array([1.0, 1.01]), ref, 5.0) == 0


# --- scenarios and parameters -----------------------------------------------------------
def test_set_parameters_by_thesis_name_reach_their_owner() -> None:
    s = load_scenario("thesis-1d", {"k_c": 2000, "sigma": 0.02, "reference_height": 1.0})
    assert s.plant_params["k_c"] == 2000
    assert s.controller["sigma"] == 0.02
    assert s.run.reference_height == 1.0


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ({"k_cc": 1}, "unknown parameter 'k_cc'"),
        ({"k_c": -5}, "k_c"),
        ({"reference_height": 9.0}, "reference_height"),
        ({"sigma": "abc"}, "sigma"),
    ],
)
def test_bad_parameters_name_what_is_wrong(values: dict[str, object], words: str) -> None:
    base = load_scenario("thesis-1d")
    with pytest.raises(ScenarioError, match=words.replace("(", r"\(")):
        with_params(base, values)


def test_parse_value_reads_numbers_bools_and_text() -> None:
    assert parse_value("3000") == 3000
    assert parse_value("0.5") == 0.5
    assert parse_value("true") is True
    assert parse_value("thesis") == "thesis"


def test_scenario_and_sweep_files(tmp_path: Path) -> None:
    sc = tmp_path / "soft.toml"
    sc.write_text('scenario = "thesis-1d"\nk_c = 2000\nduration = 3.0\n')
    s = load_scenario(str(sc))
    assert s.name == "soft" and s.plant_params["k_c"] == 2000 and s.run.duration == 3.0
    sw = tmp_path / "grid.toml"
    sw.write_text('scenario = "thesis-1d"\n[grid]\nk_c = [2000, 5000]\nd_c = [2, 4]\n')
    assert len(load_sweep(str(sw)).cases()) == 4
    bad = tmp_path / "bad.toml"
    bad.write_text("k_c = = 3")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(str(bad))
    nogrid = tmp_path / "nogrid.toml"
    nogrid.write_text('scenario = "thesis-1d"\n')
    with pytest.raises(ScenarioError, match=r"\[grid\]"):
        load_sweep(str(nogrid))
    badval = tmp_path / "badval.toml"
    badval.write_text('scenario = "thesis-1d"\n[grid]\nk_c = [2000, -1]\n')
    with pytest.raises(ScenarioError, match="k_c"):
        load_sweep(str(badval))


def test_builtin_sweep_is_table_3_1() -> None:
    sw = load_sweep("thesis-1d")
    cases = sw.cases()
    assert len(cases) == 1728
    assert {c["k_c"] for c in cases} == {2000.0, 3000.0, 4000.0, 5000.0}
    assert {c["reference_height"] for c in cases} == {0.5, 0.75, 1.0}


# --- closed loop on the lumped plant ----------------------------------------------------
def test_thesis_1d_closed_loop_reaches_the_reference() -> None:
    r = run_scenario(load_scenario("thesis-1d"))
    s = r.summary
    assert s["sustained"]
    assert s["bounces"] >= 15
    assert s["settled"]
    assert abs(s["apex_rel_error_median"]) < 3.0
    for key, value in s["rel_error_median"].items():
        assert value is not None and abs(value) < 1.0, key
    assert s["evaluated_bounces"]["v_in"] >= 10
    # the spread: each estimate's |error| percentiles from its per-bounce errors, within 1 %
    for key, errs in r.errors.items():
        p50, p95 = np.percentile(np.abs(errs), [50, 95])
        got = s["abs_rel_error"][key]
        assert got["p50"] == pytest.approx(p50) and got["p95"] == pytest.approx(p95), key
        assert got["bounces"] == len(errs) == s["evaluated_bounces"][key]
        assert got["p95"] < 1.0, key
    # every true contact detected once, no detection without one
    assert s["missed_impacts"] == 0 and s["false_impacts"] == 0
    assert s["detected_impacts"] == s["bounces"]
    # the settled apexes: from the listed apexes (rounded to 0.01 mm), from the settling on
    ref = s["reference_height"]
    rel = 100.0 * (np.array(s["apexes"]) - ref) / ref
    settled = rel[s["settle_bounces"] :]
    np.testing.assert_allclose(r.apex_errors, settled, atol=1e-2)
    assert s["apex_abs_error_p95"] == pytest.approx(np.percentile(np.abs(settled), 95), abs=1e-2)
    assert s["tracking"] == bool(np.all(np.abs(rel[-5:]) <= 5.0))
    assert s["tracking"]


def test_low_drop_high_reference_climbs_instead_of_losing_the_ball() -> None:
    """Table 3.1's hardest corner: the wanted v_p is saturated, the ball climbs."""
    s = load_scenario(
        "thesis-1d", {"drop_height": 0.25, "reference_height": 1.0, "k_c": 2000, "d_c": 4}
    )
    r = run_scenario(s)
    assert r.summary["sustained"]
    assert max(r.summary["apexes"]) > 0.9


def test_sweep_pools_every_bounce_of_every_case(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two cases: 15 s (sustained, tracking) and 6 s (too few bounces to be sustained, its
    last five apexes within 5 % all the same). The spread pools the bounces of both, the
    signed medians those of the sustained case only (the thesis's figure), and the 6 s
    case counts as outside in ``apex_within_5pct``."""
    import app.headless.sweep as sweep_mod
    from app.headless.report import plot_sweep

    calls: list[int] = []
    rates = iter([100.0, 300.0, 250.0])  # before the cases, after them, one thread

    def fake_bare_rate(base: object, workers: int, seconds: float = 3.0) -> float:
        calls.append(workers)
        return next(rates)

    monkeypatch.setattr(sweep_mod, "bare_rate", fake_bare_rate)
    sw = tmp_path / "two.toml"
    sw.write_text('scenario = "thesis-1d"\n[grid]\nduration = [15.0, 6.0]\n')
    res = run_sweep(load_sweep(str(sw)), workers=2, show_progress=False)
    by_duration = {c["duration"]: r for c, r in res["_cases"]}
    long, short = by_duration[15.0], by_duration[6.0]
    assert long["summary"]["tracking"] and long["summary"]["sustained"]
    assert not short["summary"]["sustained"] and short["summary"]["last5_within_5pct"]
    assert not short["summary"]["tracking"]  # a case that is not sustained is not tracking
    assert res["cases"] == 2 and res["sustained"] == 1 and res["tracking_cases"] == 1
    assert res["apex_within_5pct"] == 0.5
    assert [c["duration"] for c in res["failed"]] == [6.0]
    assert res["steps"] == 15_000 + 6_000
    for key in ("v_in", "v_out", "v_in_pred", "dt_pred"):
        both = np.abs(np.concatenate([long["errors"][key], short["errors"][key]]))
        assert len(short["errors"][key]) > 0, key
        p50, p95 = np.percentile(both, [50, 95])
        got = res["abs_rel_error"][key]
        assert got["bounces"] == len(both), key
        assert got["p50"] == pytest.approx(p50) and got["p95"] == pytest.approx(p95), key
        assert res["evaluated_bounces"][key] == len(long["errors"][key]), key
        assert res["rel_error_median"][key] == pytest.approx(np.median(long["errors"][key]))
    apex = np.abs(np.concatenate([long["apex_errors"], short["apex_errors"]]))
    assert res["apex_abs_error_p95"] == pytest.approx(np.percentile(apex, 95))
    assert res["settled_apexes"] == len(apex)
    for key in ("missed_impacts", "false_impacts", "detected_impacts"):
        assert res[key] == long["summary"][key] + short["summary"][key], key
    assert res["missed_impacts"] == 0 and res["false_impacts"] == 0
    assert res["detected_impacts"] == long["summary"]["bounces"] + short["summary"]["bounces"]
    # the yardstick: the mean of a sample before and one after the cases with all the
    # workers, then one thread alone; the speed ratio against that mean
    assert calls == [2, 2, 1]
    assert res["bare_steps_per_second_samples"] == [100.0, 300.0]
    assert res["bare_steps_per_second"] == 200.0
    assert res["bare_steps_per_second_one_thread"] == 250.0
    assert res["speed_ratio"] == pytest.approx(res["steps_per_second"] / 200.0)
    png = tmp_path / "sweep.png"
    plot_sweep(res, png)
    assert png.stat().st_size > 10_000


def test_sweep_tasks_cover_every_case_once_in_grid_order() -> None:
    sw = load_sweep("thesis-1d")
    groups = group_by_plant(sw.base, sw.cases())
    tasks = tasks_for(groups, 2)
    assert [c for t in tasks for c in t] == sw.cases()
    assert tasks[: len(groups) - 4] == groups[:-4]
    assert all(len(t) == TAIL_PIECE for t in tasks[len(groups) - 4 :])
    assert tasks_for(groups, 1) == groups
    assert tasks_for(groups[:1], 2) == [groups[0][k : k + TAIL_PIECE] for k in range(0, 12, 3)]


# --- the command line ---------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
        (["run", "thesis-1d", "--set", "k_x=3"], "unknown parameter 'k_x'"),
        (["run", "thesis-1d", "--set", "k_c=-1"], "k_c"),
        (["run", "thesis-1d", "--set", "k_c"], "NAME=VALUE"),
        (["sweep", "no-such-sweep"], "unknown sweep"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(args: list[str], words: str) -> None:
    p = _tflex(*args)
    assert p.returncode == 2, p.stderr
    assert words in p.stderr
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_cli_malformed_toml(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\n")
    p = _tflex("sweep", str(bad))
    assert p.returncode == 2 and "malformed TOML" in p.stderr and "Traceback" not in p.stderr


def test_cli_run_writes_json_and_plot(tmp_path: Path) -> None:
    js, png = tmp_path / "r.json", tmp_path / "r.png"
    p = _tflex("run", "thesis-1d", "--set", "duration=3", "--json", str(js), "--plot", str(png))
    assert p.returncode == 0, p.stderr
    import json

    data = json.loads(js.read_text())
    for key in ("bounces", "sustained", "apexes", "apex_rel_error_median", "settle_bounces"):
        assert key in data
    assert set(data["rel_error_median"]) == {"v_in", "v_out", "v_in_pred", "dt_pred"}
    assert set(data["abs_rel_error"]) == set(data["rel_error_median"])
    for spread in data["abs_rel_error"].values():
        assert set(spread) == {"p50", "p95", "bounces"}
    for key in ("missed_impacts", "false_impacts", "tracking", "apex_abs_error_p95"):
        assert key in data
    assert data["tracking"] is False  # 3 s: too few bounces to be sustained
    assert "|rel error| v_in (%)" in p.stdout  # the spread in the summary table
    assert png.stat().st_size > 10_000


def test_a_reset_plant_runs_a_case_exactly_as_a_new_one() -> None:
    """Sweeps reuse one plant for the cases that share its parameters."""
    from app.plants import make_plant

    a = load_scenario("thesis-1d", {"duration": 3.0, "reference_height": 0.5})
    b = load_scenario("thesis-1d", {"duration": 3.0, "drop_height": 0.5})
    fresh = run_scenario(b)
    plant = make_plant(a.plant, a.plant_params, lookahead=True)
    try:
        run_scenario(a, plant=plant)
        reused = run_scenario(b, plant=plant)
    finally:
        plant.close()
    np.testing.assert_array_equal(reused.record.ball_z, fresh.record.ball_z)
    np.testing.assert_array_equal(reused.record.force_measured, fresh.record.force_measured)
    assert reused.summary["apexes"] == fresh.summary["apexes"]
