"""``tflex soak``: the day's script from its seed, and a short day on the lumped plant
through the station's runtime (the real MuJoCo plant, the real loop and state machine)."""

from __future__ import annotations

import json
import math

import pytest

from app.cli import main
from app.headless.soak import Soak, contact_damping, plant_params
from app.headless.soak_script import (
    BALL_COR_RANGE,
    BALL_MASS_RANGE,
    FAULTS,
    ScriptParams,
    World,
    day_script,
)
from app.station.limits import PIN_HOLES

SHORT = ScriptParams(
    run_s=(12.0, 18.0),
    idle_s=(1.0, 2.0),
    change_s=(5.0, 8.0),
    p_estop=0.3,
    p_swap=0.5,
    p_toggle=0.5,
    p_2d=0.0,
)
"""Runs of a few seconds: a short day still has stops, e-stops, swaps and changes."""


def test_script_is_reproducible_from_its_seed() -> None:
    a = day_script(2.0, seed=7)
    assert a == day_script(2.0, seed=7)
    assert a != day_script(2.0, seed=8)
    assert sum(r.idle_s + r.length_s for r in a) >= 2 * 3600
    assert {r.drop_height for r in a} <= set(PIN_HOLES)
    refs = [r.reference for r in a] + [ref for r in a for _, ref in r.changes]
    assert min(refs) >= 0.25 and max(refs) <= 1.0
    assert {r.end for r in a} == {"stop", "estop"}
    assert {r.mode for r in a} == {"1d", "2d"}
    assert any(r.swapped for r in a) and any(r.toggled for r in a)
    for r in a:
        assert BALL_MASS_RANGE[0] <= r.world.m_b <= BALL_MASS_RANGE[1]
        assert r.world.cor == 0.75 or BALL_COR_RANGE[0] <= r.world.cor <= BALL_COR_RANGE[1]
        assert set(r.world.faults) <= set(FAULTS)
        assert all(0 < t < r.length_s for t, _ in r.changes)


def test_script_keeps_to_the_plant() -> None:
    runs = day_script(1.0, seed=1, reference_range=(0.15, 0.6), two_d=False, faults=False)
    assert {r.mode for r in runs} == {"1d"}
    assert all(not r.world.faults for r in runs)
    assert max(r.reference for r in runs) <= 0.6
    with pytest.raises(ValueError, match="hours"):
        day_script(0.0, seed=1)
    with pytest.raises(ValueError, match="reference range"):
        day_script(1.0, seed=1, reference_range=(1.5, 2.0))


def test_ball_swap_parameters() -> None:
    """The lumped ball's damping for its COR (the spring-damper's closed form), the
    faults only where the plant has them."""
    d = contact_damping(0.75, 3000.0, 0.057)
    zeta = d / (2 * math.sqrt(3000.0 * 0.057))
    assert math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta)) == pytest.approx(0.75)
    world = World(0.058, 0.72, ("impulse_gain", "latency"))
    lumped = plant_params("lumped-1d", world, {}, seed=3)
    assert lumped["m_b"] == 0.058 and "impulse_gain" not in lumped
    hexapod = plant_params("hexapod", world, {"ball": "tube"}, seed=3)
    assert hexapod["impulse_gain"] == FAULTS["impulse_gain"]
    assert hexapod["latency"] == FAULTS["latency"] and "tube_mass" not in hexapod
    assert hexapod["ball_draw"] == 0 and "ball_mass" not in hexapod


def _figures(out: dict[str, object]) -> dict[str, object]:
    timing = ("wall_seconds", "rss_mb", "cpu_seconds")
    rates = ("simulated_hours_per_wall_hour", "simulated_hours_per_cpu_hour")
    return {k: v for k, v in out.items() if k not in timing + rates}


def test_short_day_on_the_lumped_plant_is_sane_and_reproducible() -> None:
    hours = 50.0 / 3600.0
    first = Soak(hours, "lumped", seed=2, script=SHORT)
    out = first.run()
    assert out["simulated_hours"] >= hours
    assert out["runs"] >= 3
    assert out["bounces"] >= 30
    assert out["unplanned_losses"] == 0
    assert 0 < out["longest_streak"] <= out["bounces"]
    assert out["settled_apexes"] > 0 and 0.5 <= out["apex_within_5pct"] <= 1.0
    assert isinstance(out["faults"], dict)
    rss = out["rss_mb"]
    assert rss["start"] > 10 and rss["end"] > 10
    assert out["wall_seconds"] > 0
    assert first.rec.events, "the script's events are recorded"
    json.dumps(out)  # JSON as it is
    again = Soak(hours, "lumped", seed=2, script=SHORT).run()
    assert _figures(again) == _figures(out)


def test_cli_refuses_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["soak", "--hours", "0"]) == 2
    assert "hours" in capsys.readouterr().err
    assert main(["soak", "--hours", "1", "--json", "/nonexistent-dir/x.json"]) == 2
    err = capsys.readouterr().err
    assert "--json" in err and len(err.strip().splitlines()) == 1
