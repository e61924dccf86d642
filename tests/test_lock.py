"""The lock files: every dependency pinned exactly, the booth's runtime lock the same
versions as the tested one, and this environment installed from them."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PIN = re.compile(r"^([A-Za-z0-9._-]+)==([^ ;\\]+)\s*(?:;\s*([^\\]+?))?\s*\\?$")


def pins(path: Path) -> dict[str, str]:
    """name -> version of the lines whose marker applies to this interpreter."""
    env = default_environment()
    out: dict[str, str] = {}
    for line in path.read_text().splitlines():
        m = PIN.match(line)
        if not m:
            continue
        name, version, marker = m.groups()
        applies = Requirement(f"x; {marker}").marker if marker else None
        if applies is not None and not applies.evaluate(env):
            continue
        out[canonicalize_name(name)] = version
    return out


def declared() -> tuple[list[Requirement], list[Requirement]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = [Requirement(r) for r in project["dependencies"]]
    extras = [Requirement(r) for rs in project["optional-dependencies"].values() for r in rs]
    return runtime, extras


def test_every_declared_dependency_is_pinned_within_its_range() -> None:
    runtime, extras = declared()
    run_lock, test_lock = pins(ROOT / "requirements.lock"), pins(ROOT / "requirements-test.lock")
    for req, lock in [*((r, run_lock) for r in runtime), *((r, test_lock) for r in extras)]:
        name = canonicalize_name(req.name)
        assert name in lock, f"{req.name} is declared in pyproject.toml but not locked"
        assert req.specifier.contains(lock[name], prereleases=True), (
            f"{req.name}=={lock[name]} in the lock is outside pyproject's {req.specifier}"
        )


def test_runtime_lock_is_the_tested_versions() -> None:
    run_lock, test_lock = pins(ROOT / "requirements.lock"), pins(ROOT / "requirements-test.lock")
    assert len(run_lock) > 20
    different = {n: (v, test_lock.get(n)) for n, v in run_lock.items() if test_lock.get(n) != v}
    assert not different, f"runtime lock differs from the test lock: {different}"


def test_this_environment_is_installed_from_the_lock() -> None:
    test_lock = pins(ROOT / "requirements-test.lock")
    wrong = {}
    for name, version in test_lock.items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = None
        if have != version:
            wrong[name] = (version, have)
    assert not wrong, f"installed versions differ from requirements-test.lock: {wrong}"
