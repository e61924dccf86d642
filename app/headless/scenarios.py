"""Scenarios and sweeps: built-in names or TOML files, parameters set by their thesis names.

A scenario is a plant, its parameters, the controller's parameters and the run's own
(``duration``, ``drop_height``, ``reference_height``, ...). Every parameter is addressed by
one flat name (``k_c``, ``d_s``, ``a_max``, ``sigma``, ``drop_height``); a name is looked up
in the run's fields, then the plant's, then the controller's, and a name found nowhere, or a
value out of its range, is an error naming it.

Scenario file (TOML)::

    scenario = "thesis-1d"     # the base (optional; default thesis-1d)
    name = "soft contact"      # optional
    k_c = 2000
    reference_height = 1.0

Sweep file (TOML); parameters outside the grid hold for every case::

    scenario = "thesis-1d"
    duration = 10.0
    [grid]
    k_c = [2000, 3000]
    drop_height = [0.25, 1.0]

A ``[random]`` table beside or instead of ``[grid]`` draws ``cases`` designs from a
distribution per parameter, reproduced from its ``seed`` (:mod:`app.headless.design`).
"""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app import plants
from app.headless.design import DesignError, RandomDesign, parse_random


class ScenarioError(ValueError):
    """A scenario or sweep that cannot be built; the message names what is wrong."""


class RunSettings(BaseModel):
    """The run's own parameters (not the plant's, not the controller's)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    duration: float = Field(default=15.0, gt=0, le=3600, description="simulated time, s")
    drop_height: float = Field(default=1.0, gt=0, le=3, description="ball's release height, m")
    reference_height: float = Field(default=0.75, gt=0, le=3, description="wanted apex, m")
    drop_x: float = Field(default=0.0, ge=-0.1, le=0.1, description="release point x, m")
    drop_y: float = Field(default=0.0, ge=-0.1, le=0.1, description="release point y, m")
    settle_band: float = Field(default=5.0, gt=0, le=50, description="apex band for settling, %")


class Scenario(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    kind: Literal["bounce", "weights"] = "bounce"
    plant: str = "lumped-1d"
    run: RunSettings = RunSettings()
    plant_params: dict[str, Any] = {}
    controller: dict[str, Any] = {}
    description: str = ""


def _bounce_params_fields() -> dict[str, Any]:
    """The controller's parameters by name (their pydantic fields)."""
    from app.bounce.bouncer import BounceParams

    return BounceParams.model_fields


BUILTIN_SCENARIOS: dict[str, Scenario] = {
    "thesis-1d": Scenario(
        name="thesis-1d",
        plant="lumped-1d",
        run=RunSettings(duration=15.0, drop_height=1.0, reference_height=0.75),
        plant_params={"k_c": 3000.0, "d_c": 3.0, "k_s": 2000.0, "d_s": 20.0},
        description="thesis table 3.1's lumped 1D plant, one case",
    ),
    "hexapod-1d": Scenario(
        name="hexapod-1d",
        plant="hexapod",
        run=RunSettings(duration=60.0, drop_height=0.5, reference_height=0.5),
        plant_params={"ball": "tube", "profile": "nominal"},
        description="tennis ball in the tube on the simulated T-Flex, sensed through the motors",
    ),
    "thesis-2d": Scenario(
        name="thesis-2d",
        plant="lumped-2d",
        run=RunSettings(duration=30.0, drop_height=1.5, reference_height=0.75, drop_x=0.1),
        plant_params={"k_c": 1500.0, "d_c": 1.0, "k_s": 1000.0, "d_s": 10.0},
        controller={"mode": "2d", "landing": "alternate", "x_amplitude": 0.05},
        description="thesis table 4.1: sideways between x = -0.05 and +0.05 m (eq. 4.19)",
    ),
    "hexapod-2d": Scenario(
        name="hexapod-2d",
        plant="hexapod",
        run=RunSettings(duration=60.0, drop_height=0.5, reference_height=0.5, drop_x=0.05),
        plant_params={"ball": "plate", "profile": "nominal"},
        # v_terminal: a tennis ball's free-air terminal speed (physics.md, C_d 0.55)
        controller={"mode": "2d", "landing": "alternate", "x_amplitude": 0.05, "v_terminal": 22.0},
        description="tennis ball on the open plate of the simulated T-Flex, +-50 mm in x",
    ),
    "hexapod-1d-realistic": Scenario(
        name="hexapod-1d-realistic",
        plant="hexapod",
        run=RunSettings(duration=60.0, drop_height=0.5, reference_height=0.5),
        plant_params={"ball": "tube", "profile": "realistic"},
        description="hexapod-1d in a world drawn from plant.seed: ball, robot and the drive's "
        "signals off the controller's model (sim.hexapod_world)",
    ),
    "hexapod-2d-realistic": Scenario(
        name="hexapod-2d-realistic",
        plant="hexapod",
        run=RunSettings(duration=60.0, drop_height=0.5, reference_height=0.5, drop_x=0.05),
        plant_params={"ball": "plate", "profile": "realistic"},
        controller={"mode": "2d", "landing": "alternate", "x_amplitude": 0.05, "v_terminal": 22.0},
        description="hexapod-2d in a world drawn from plant.seed (sim.hexapod_world)",
    ),
    "hexapod-3d": Scenario(
        name="hexapod-3d",
        plant="hexapod",
        run=RunSettings(duration=60.0, drop_height=0.5, reference_height=0.5, drop_x=0.04),
        plant_params={"ball": "plate", "profile": "nominal"},
        controller={
            "mode": "3d",
            "landing": "circle",
            "circle_radius": 0.04,
            "circle_points": 5,
            "v_terminal": 22.0,
        },
        description="the ball visits five points on a 40 mm circle in turn, sensed in 3D",
    ),
    "weights": Scenario(
        name="weights",
        kind="weights",
        plant="hexapod",
        run=RunSettings(duration=10.0),
        plant_params={"profile": "nominal"},
        description="thesis 5.2: 100 g and 200 g weights at the corners and the centre",
    ),
}

THESIS_1D_GRID: dict[str, list[Any]] = {
    "k_c": [2000.0, 3000.0, 4000.0, 5000.0],
    "d_c": [2.0, 3.0, 4.0],
    "k_s": [1500.0, 2000.0, 2500.0, 3000.0],
    "d_s": [10.0, 20.0, 30.0],
    "drop_height": [0.25, 0.5, 0.75, 1.0],
    "reference_height": [0.5, 0.75, 1.0],
}

THESIS_2D_GRID: dict[str, list[Any]] = {
    "k_c": [1500.0, 3000.0, 5000.0],
    "d_c": [1.0, 2.0, 3.0],
    "drop_height": [0.75, 1.5],
    "reference_height": [0.5, 0.75],
    "x_amplitude": [0.03, 0.05],
}

BUILTIN_SWEEPS: dict[str, tuple[str, dict[str, list[Any]]]] = {
    "thesis-1d": ("thesis-1d", THESIS_1D_GRID),
    "thesis-2d": ("thesis-2d", THESIS_2D_GRID),
}


def parse_value(text: str) -> Any:
    """A command-line value as TOML would read it (number, bool, string), else the text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


RUN_SETS_CONTROLLER = frozenset({"reference_height"})
"""Run settings the run hands to the controller at its start: one parameter, the run's."""

SECTIONS = ("run", "plant", "controller")


def _fields(scenario: Scenario) -> dict[str, set[str]]:
    return {
        "run": set(RunSettings.model_fields),
        "plant": set(plants.params_model(scenario.plant).model_fields),
        "controller": set(_bounce_params_fields()) - RUN_SETS_CONTROLLER,
    }


def where(scenario: Scenario, name: str) -> tuple[str, str]:
    """(section, field) of a parameter: ``plant.m_b`` names its section; a flat name
    must be found in exactly one section (an error names every section that has it)."""
    fields = _fields(scenario)
    section, dot, field = name.partition(".")
    if dot:
        if section not in SECTIONS:
            raise ScenarioError(
                f"parameter {name!r}: {section!r} is not one of {', '.join(SECTIONS)}"
            )
        if field not in fields[section]:
            raise ScenarioError(
                f"unknown parameter {name!r} for scenario {scenario.name!r}; {section} has: "
                + ", ".join(sorted(fields[section]))
            )
        return section, field
    found = [sec for sec in SECTIONS if name in fields[sec]]
    if len(found) == 1:
        return found[0], name
    if found:
        raise ScenarioError(
            f"parameter {name!r} exists in more than one place; say which: "
            + " or ".join(f"{sec}.{name}" for sec in found)
        )
    raise ScenarioError(
        f"unknown parameter {name!r} for scenario {scenario.name!r}; known: "
        + ", ".join(sorted(set().union(*fields.values())))
    )


def with_params(scenario: Scenario, values: dict[str, Any]) -> Scenario:
    """A copy of ``scenario`` with parameters set by name, validated (ScenarioError)."""
    run = scenario.run.model_dump()
    plant = dict(scenario.plant_params)
    ctrl = dict(scenario.controller)
    name = scenario.name
    for key, value in values.items():
        if key == "name":
            name = str(value)
            continue
        section, field = where(scenario, key)
        {"run": run, "plant": plant, "controller": ctrl}[section][field] = value
    try:
        out = Scenario(
            name=name,
            kind=scenario.kind,
            plant=scenario.plant,
            run=RunSettings(**run),
            plant_params=plant,
            controller=ctrl,
            description=scenario.description,
        )
        validate(out)
    except ValidationError as exc:
        raise ScenarioError(_one_line(exc)) from None
    return out


def validate(scenario: Scenario) -> None:
    """Validate plant and controller parameters against their models (ValidationError)."""
    from app.bounce.bouncer import BounceParams

    plants.params_model(scenario.plant)(**scenario.plant_params)
    BounceParams(**scenario.controller)


def _one_line(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "value"
        parts.append(f"{loc}: {err['msg']} (got {err.get('input')!r})")
    return "; ".join(parts)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None


def _flat(path: Path, data: dict[str, Any]) -> dict[str, Any]:
    """A scenario file's parameters by name; a ``[plant]`` table (or ``plant.m_b = ...``)
    addresses its section, as ``--set plant.m_b=...`` does."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and key in SECTIONS:
            for sub, v in value.items():
                if isinstance(v, dict | list):
                    raise ScenarioError(f"{path}: parameter {key}.{sub} must be a single value")
                out[f"{key}.{sub}"] = v
        elif isinstance(value, dict | list):
            raise ScenarioError(f"{path}: parameter {key!r} must be a single value")
        else:
            out[key] = value
    return out


def _builtin(name: str) -> Scenario:
    if name not in BUILTIN_SCENARIOS:
        raise ScenarioError(
            f"unknown scenario {name!r}; built-in: {', '.join(BUILTIN_SCENARIOS)} (or a .toml file)"
        )
    return BUILTIN_SCENARIOS[name]


def load_scenario(ref: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """A built-in name or a TOML file, then ``overrides`` (``--set``)."""
    path = Path(ref)
    if ref.endswith(".toml") or path.is_file():
        data = _read_toml(path)
        base = data.pop("scenario", "thesis-1d")
        if not isinstance(base, str):
            raise ScenarioError(f"{path}: 'scenario' must be a name, got {base!r}")
        data = _flat(path, data)
        data.setdefault("name", path.stem)
        scenario = with_params(_builtin(base), data)
    else:
        scenario = _builtin(ref)
    return with_params(scenario, overrides or {}) if overrides else scenario


class Sweep(BaseModel):
    """A sweep's cases: every combination of ``grid``, inside every draw of ``random``."""

    model_config = ConfigDict(frozen=True)

    name: str
    base: Scenario
    grid: dict[str, list[Any]]
    random: RandomDesign | None = None

    def cases(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        combos = [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*self.grid.values())
        ]
        if self.random is None:
            return combos
        return [{**draw, **combo} for draw in self.random.draws() for combo in combos]


def _sweep_file(path: Path) -> tuple[str, str, dict[str, Any], RandomDesign | None, Scenario]:
    """(name, base name, grid, random design, base scenario) of a sweep file."""
    data = _read_toml(path)
    base_name = data.get("scenario", "thesis-1d")
    grid = data.get("grid", {})
    design = None
    if "random" in data:
        try:
            design = parse_random(data["random"])
        except DesignError as exc:
            raise ScenarioError(f"{path}: {exc}") from None
    if not isinstance(grid, dict) or not (grid or design):
        raise ScenarioError(
            f"{path}: needs a non-empty [grid] table of parameter lists or a [random] table"
        )
    name = str(data.get("name", path.stem))
    if not isinstance(base_name, str):
        raise ScenarioError(f"{path}: 'scenario' must be a name, got {base_name!r}")
    fixed = {k: v for k, v in data.items() if k not in ("scenario", "grid", "random", "name")}
    for key, value in fixed.items():
        if isinstance(value, dict | list):
            raise ScenarioError(f"{path}: parameter {key!r} must be a single value")
    return name, base_name, grid, design, load_scenario(base_name, fixed)


def _check_design(name: str, base: Scenario, design: RandomDesign, grid: dict[str, Any]) -> None:
    """Every drawn value valid on its own, no parameter both drawn and in the grid."""
    for key in design.params:
        if key in grid:
            raise ScenarioError(f"sweep {name!r}: random.{key} is also in the grid; use one")
        where(base, key)  # an unknown name fails once, not once per draw
    for i, draw in enumerate(design.draws()):
        for key, value in draw.items():
            try:
                with_params(base, {key: value})
            except ScenarioError as exc:
                raise ScenarioError(
                    f"sweep {name!r}: random.{key}, draw {i} ({value!r}): {exc}"
                ) from None


def load_sweep(ref: str) -> Sweep:
    """A built-in sweep name or a TOML file with ``scenario`` and a ``[grid]`` or
    ``[random]`` table."""
    path = Path(ref)
    design: RandomDesign | None = None
    if ref.endswith(".toml") or path.is_file():
        name, base_name, grid, design, base = _sweep_file(path)
    elif ref in BUILTIN_SWEEPS:
        base_name, grid = BUILTIN_SWEEPS[ref]
        base, name = _builtin(base_name), ref
    else:
        raise ScenarioError(
            f"unknown sweep {ref!r}; built-in: {', '.join(BUILTIN_SWEEPS)} (or a .toml file)"
        )
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"sweep {name!r}: grid.{key} must be a non-empty list")
        for v in values:  # every value valid on its own: fail before running anything
            with_params(base, {key: v})
    if design is not None:
        _check_design(name, base, design, grid)
    return Sweep(name=name, base=base, grid=grid, random=design)
