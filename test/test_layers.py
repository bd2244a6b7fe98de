"""The package's layers: a module imports only from its own layer or lower ones, and no module
outgrows a newcomer's reading (400 lines)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "icgrasp_ros"
# lowest first; a module may import its own layer and those before it
LAYERS = [
    "allocator",
    "provenance",
    "geometry",
    "io",
    "sim",
    "model",
    "planning",
    "visual",
    "evaluation",
    "training",
    "bench",
    "ros",
    "cli",
]
RANK = {name: max(0, i - 2) for i, name in enumerate(LAYERS)}  # the first three share rank 0
MAX_LINES = 400


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _layer(parts: list[str]) -> str | None:
    """The layer of a dotted name under the package (``['model', 'policy']`` -> 'model')."""
    return parts[0] if parts and parts[0] in RANK else None


def _imports(path: Path) -> set[str]:
    """Every icgrasp_ros module named by an import anywhere in the file, lazy ones included."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "icgrasp_ros":
                names |= {f"icgrasp_ros.{a.name}" for a in node.names}
            elif node.module.startswith("icgrasp_ros."):
                names.add(node.module)
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.startswith("icgrasp_ros.")}
    return names


def _own_layer(path: Path) -> str | None:
    rel = path.relative_to(PACKAGE).with_suffix("").parts
    return _layer(list(rel))


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_from_a_higher_layer(path):
    own = _own_layer(path)
    if own is None:
        return  # the package's own __init__
    higher = sorted(
        name
        for name in _imports(path)
        if (layer := _layer(name.split(".")[1:])) and RANK[layer] > RANK[own]
    )
    assert not higher, f"{path.name} ({own}) imports from a higher layer: {higher}"


def test_every_module_belongs_to_a_layer():
    stray = [
        p.name
        for p in _modules()
        if p.parent == PACKAGE and p.stem not in RANK and p.name != "__init__.py"
    ]
    assert not stray


def test_the_check_sees_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from icgrasp_ros.planning.planner import GraspPlanner\n")
    assert "icgrasp_ros.planning.planner" in _imports(bad)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_size(path):
    assert len(path.read_text().splitlines()) <= MAX_LINES
