"""One way to set a parameter: a flat name found in two sections is an error that names
both; ``plant.NAME`` / ``controller.NAME`` (or a ``[plant]`` table) says which."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.headless.scenarios import ScenarioError, load_scenario, where, with_params
from app.headless.sweep import group_by_plant


def test_a_shared_name_must_say_where_it_goes() -> None:
    base = load_scenario("thesis-1d")
    with pytest.raises(ScenarioError, match=r"plant\.m_b or controller\.m_b"):
        with_params(base, {"m_b": 0.058})
    hexa = load_scenario("hexapod-1d")
    with pytest.raises(ScenarioError, match=r"plant\.impulse_gain or controller\.impulse_gain"):
        with_params(hexa, {"impulse_gain": 0.69})


def test_a_section_prefix_sets_that_section_only() -> None:
    base = load_scenario("thesis-1d")
    s = with_params(base, {"plant.m_b": 0.058})
    assert s.plant_params["m_b"] == 0.058 and "m_b" not in s.controller
    c = with_params(base, {"controller.m_b": 0.059})
    assert c.controller["m_b"] == 0.059 and "m_b" not in c.plant_params
    assert where(base, "k_c") == ("plant", "k_c")
    assert where(base, "reference_height") == ("run", "reference_height")


def test_unknown_sections_and_fields_are_named() -> None:
    base = load_scenario("thesis-1d")
    with pytest.raises(ScenarioError, match=r"'ball' is not one of run, plant, controller"):
        with_params(base, {"ball.m_b": 0.058})
    with pytest.raises(ScenarioError, match=r"unknown parameter 'plant.sigma'"):
        with_params(base, {"plant.sigma": 0.05})


def test_a_scenario_file_addresses_sections_by_table(tmp_path: Path) -> None:
    f = tmp_path / "heavy.toml"
    f.write_text('scenario = "thesis-1d"\nk_c = 2500\n[plant]\nm_b = 0.058\n')
    s = load_scenario(str(f))
    assert s.plant_params["m_b"] == 0.058 and s.plant_params["k_c"] == 2500
    f.write_text('scenario = "thesis-1d"\nm_b = 0.058\n')
    with pytest.raises(ScenarioError, match="more than one place"):
        load_scenario(str(f))


def test_sweep_groups_prefixed_plant_parameters_by_plant() -> None:
    base = load_scenario("thesis-1d")
    cases = [{"plant.k_c": k, "sigma": s} for k in (2000.0, 5000.0) for s in (0.03, 0.05)]
    groups = group_by_plant(base, cases)
    assert [[c["plant.k_c"] for c in g] for g in groups] == [[2000.0, 2000.0], [5000.0, 5000.0]]
