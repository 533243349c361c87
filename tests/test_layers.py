"""The layers of ``pirem/`` only point down, read from the source's imports (docs/architecture.md).

Every import of a ``pirem`` module, at module level or inside a function, is an edge; an edge
between two packages must go to a lower layer, no group of modules imports itself in a circle,
and an import inside a function is there only for the reasons named in ``LAZY``.
"""
import ast
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Lower layers first; a package may import only packages of lower rank (and itself).
LAYERS = {"pirem": 0, "network": 1, "registry": 1, "gaussian": 1, "features": 2, "kinematics": 2, "gp": 3, "control": 4, "belief": 5, "spec": 6,
          "spec_doc": 7, "dataset": 7, "systems": 7, "store": 8, "algorithms": 9, "report": 10, "sweep": 10, "remote": 10}

#: Imports inside functions that stay there, and why: PyBullet is loaded only where a plant or a
#: renderer is built (it prints on import and costs a second); a sweep worker sets its BLAS
#: threads before numpy is first imported; Ray is an optional extra.
LAZY = {
    ("pirem.systems", "pirem.systems.ball_plate"): "PyBullet",
    ("pirem.systems.ball_plate", "pirem.systems.bullet.plant"): "PyBullet",
    ("pirem.algorithms.build", "pirem.systems.bullet.iiwa"): "PyBullet",
    ("pirem.algorithms.build", "pirem.systems.bullet.plant"): "PyBullet",
    ("pirem.sweep.task", "pirem.spec"): "BLAS threads",
    ("pirem.sweep.task", "pirem.algorithms"): "BLAS threads",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@lru_cache(maxsize=1)
def imports() -> list[tuple[str, str, bool]]:
    """``(importer, imported, inside a function)`` for every import of a pirem module."""
    edges = []
    for path in sorted((ROOT / "pirem").rglob("*.py")):
        mod = module_name(path)
        package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        tree = ast.parse(path.read_text())
        nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  for n in ast.walk(f) if n is not f}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    targets = [".".join(base + ([node.module] if node.module else []))]
                else:
                    targets = [node.module or ""]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for target in targets:
                if target == "pirem" or target.startswith("pirem."):
                    edges.append((mod, target, id(node) in nested))
    return edges


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "pirem"


@pytest.mark.fast
def test_every_package_is_in_a_layer():
    assert {layer(m) for m, _, _ in imports()} <= set(LAYERS)


@pytest.mark.fast
def test_imports_between_packages_point_down():
    up = [(a, b) for a, b, _ in imports() if layer(a) != layer(b) and LAYERS[layer(b)] >= LAYERS[layer(a)]]
    assert not up, f"imports that point up or sideways: {up}"


@pytest.mark.fast
def test_no_module_imports_itself_in_a_circle():
    graph: dict[str, set[str]] = {}
    for a, b, _ in imports():
        graph.setdefault(a, set()).add(b)
    # a module imports its package's __init__ when it names it: only the submodules count here
    circles = []
    for start in graph:
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph.get(node, ()):
                if nxt == start and len(path) > 1 and not start.startswith(path[1] + "."):
                    circles.append(path + [start])
                elif nxt not in seen and nxt in graph:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
    circles = [c for c in circles if not any(c[i + 1].startswith(c[i] + ".") or c[i].startswith(c[i + 1] + ".")
                                             for i in range(len(c) - 1))]
    assert not circles, f"import circles: {circles[:5]}"


@pytest.mark.fast
def test_imports_inside_functions_only_where_they_must_be():
    lazy = sorted({(a, b) for a, b, inside in imports() if inside} - set(LAZY))
    assert not lazy, f"imports inside functions (dodging a circle or hiding a layer): {lazy}"
