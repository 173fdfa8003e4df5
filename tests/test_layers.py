"""The package's layers never import upward (issue 8): read every import with ast.

Each module belongs to a layer by its place in the package; a module may import modules of
its own layer or of layers below it, never above, and lazy imports inside functions count
the same as those at the top. The package root (``tigrid/__init__.py``, the public API)
and ``__main__`` sit on top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "tigrid"

# Bottom to top. A module's layer is the first entry that its dotted name starts with.
LAYERS = [
    ("base", ("tigrid._version", "tigrid.errors", "tigrid.files", "tigrid.tolerances",
              "tigrid.units", "tigrid.runtime", "tigrid._affinity")),
    ("model", ("tigrid.model",)),
    ("check", ("tigrid.check",)),
    ("planning", ("tigrid.planning",)),
    ("pipeline", ("tigrid.pipeline",)),
    ("report", ("tigrid.report",)),
    ("study", ("tigrid.study",)),
    ("cli", ("tigrid.cli",)),
    ("api", ("tigrid.__main__", "tigrid")),
]


def _layer(module: str) -> int:
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                return rank
    raise AssertionError(f"module {module} belongs to no layer: add it to LAYERS")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every tigrid import in ``path``, lazy ones included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path) if path.name == "__init__.py" else \
        _module_name(path).rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                # `from tigrid import runtime` imports the submodule tigrid.runtime;
                # `from tigrid import __version__` reads the package root (the API).
                sub = PACKAGE.parent / module.replace(".", "/") / alias.name
                if sub.with_suffix(".py").exists() or sub.is_dir():
                    found.append((node.lineno, f"{module}.{alias.name}"))
                else:
                    found.append((node.lineno, module))
    return [(line, name) for line, name in found if name == "tigrid" or
            name.startswith("tigrid.")]


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_no_layer_imports_upward(path):
    me = _module_name(path)
    upward = []
    for line, target in _imports(path):
        if target == "tigrid" and me != "tigrid":
            # Importing the package root runs the public API module: only the API may.
            upward.append(f"line {line}: {target} (the public API, above every layer)")
            continue
        if target == "tigrid":
            continue
        if _layer(target) > _layer(me):
            upward.append(f"line {line}: {target} ({LAYERS[_layer(target)][0]})")
    assert not upward, f"{me} ({LAYERS[_layer(me)][0]}) imports upward: " + "; ".join(upward)


def test_every_module_has_a_layer():
    for path in MODULES:
        _layer(_module_name(path))


def test_the_check_finds_an_upward_import(tmp_path):
    # The test itself must be able to fail: a model module that imports the planner.
    bad = PACKAGE / "model" / "_upward_probe.py"
    assert not bad.exists()
    bad.write_text("def f():\n    from tigrid.planning import planner\n")
    try:
        imports = _imports(bad)
        assert any(_layer(name) > _layer(_module_name(bad)) for _, name in imports)
    finally:
        bad.unlink()
