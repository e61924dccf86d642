"""The stack has no upward import: every import in app/, sim/ and benchmarks/ goes down."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS: list[tuple[str, ...]] = [
    ("app.constants", "app.plant", "app.geometry", "app.realtime"),
    ("app.bounce",),
    ("app.tflex",),
    ("sim", "app.bridge"),
    ("app.plants", "app.estimation", "app.recording"),
    ("app.station",),
    ("app.api", "app.scene"),
    ("app.serve", "app.target", "app.replay"),
    ("app.headless",),
    ("app.cli", "app.__main__"),
    ("benchmarks",),
]


def layer_of(module: str) -> tuple[int, str] | None:
    """The layer of a module of the project (the longest matching prefix), or None."""
    if module == "app":  # the package itself: nothing but its docstring
        return (0, "app")
    best: tuple[int, str] | None = None
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and (
                best is None or len(name) > len(best[1])
            ):
                best = (i, name)
    return best


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in a file, at any depth (lazy imports count)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else module_name(path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def upward_imports() -> list[str]:
    bad = []
    for top in ("app", "sim", "benchmarks"):
        for path in sorted((ROOT / top).rglob("*.py")):
            me = layer_of(module_name(path))
            assert me is not None, f"{module_name(path)} is in no layer of the stack"
            for line, mod in imports(path):
                other = layer_of(mod)
                if other is not None and other[0] > me[0]:
                    where = f"{path.relative_to(ROOT)}:{line} ({me[1]})"
                    bad.append(f"{where} imports {mod} ({other[1]})")
    return sorted(set(bad))


def test_no_import_runs_upward() -> None:
    bad = upward_imports()
    assert not bad, "imports that run upward in the stack:\n" + "\n".join(bad)


def test_the_check_sees_an_upward_import() -> None:
    assert layer_of("app.bounce.bouncer") == (1, "app.bounce")
    assert layer_of("app.station.loop")[0] > layer_of("sim.lumped")[0]  # type: ignore[index]
    assert layer_of("numpy") is None
