"""Tolerances live in tigrid/tolerances.py, each with a comment; no stray epsilon elsewhere."""

import ast
from pathlib import Path

import tigrid.tolerances as tolerances

PACKAGE = Path(tolerances.__file__).resolve().parent
# Below this a float literal is a tolerance, not a physical value or a factor.
SMALL = 1e-4


def small_literals(path: Path) -> list[tuple[int, float]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, float)
            and 0 < abs(node.value) < SMALL]


def test_no_tolerance_outside_the_tolerances_module():
    found = {str(path.relative_to(PACKAGE)): small_literals(path)
             for path in sorted(PACKAGE.rglob("*.py")) if path.name != "tolerances.py"}
    assert {name: hits for name, hits in found.items() if hits} == {}


def test_every_tolerance_has_a_comment():
    lines = Path(tolerances.__file__).read_text().splitlines()
    names = [name for name in vars(tolerances) if name.isupper()]
    assert names
    for name in names:
        (index,) = [i for i, line in enumerate(lines) if line.startswith(f"{name} = ")]
        assert lines[index - 1].startswith("# "), f"{name} has no comment above it"
        assert 0 < getattr(tolerances, name) < SMALL


def test_the_scan_finds_a_stray_epsilon(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def close(a, b):\n    return abs(a - b) < 1e-9\n")
    assert small_literals(probe) == [(2, 1e-9)]
