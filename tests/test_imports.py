"""The packages' modules import each other without cycles (counting imports inside functions too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"sb3_multisoc": ROOT / "sb3_multisoc", "multicrowdnav": ROOT / "envs" / "multicrowdnav"}


def _module_name(package: str, root: Path, path: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    parts = parts[:-1] if parts[-1] == "__init__" else parts
    return ".".join((package, *parts))


def import_graph(package: str, root: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (``from . import x`` and ``from .x import y``)."""
    modules = {_module_name(package, root, p): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        base = name.split(".") if is_package else name.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                anchor = base[: len(base) - node.level + 1]
                target = ".".join([*anchor, *(node.module.split(".") if node.module else [])])
                candidates = [target] + [f"{target}.{alias.name}" for alias in node.names]
                deps.update(c for c in candidates if c in modules and c != name)
            elif isinstance(node, ast.Import):
                deps.update(alias.name for alias in node.names if alias.name in modules and alias.name != name)
        graph[name] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the stack, 2: done

    def visit(node: str, stack: list[str]) -> list[str] | None:
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state:
                found = visit(dep, [*stack, dep])
                if found:
                    return found
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node, [node])
            if found:
                return found
    return None


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_import_cycles(package: str) -> None:
    graph = {k: {d for d in v if not d == package} for k, v in import_graph(package, PACKAGES[package]).items()}
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


def test_find_cycle_sees_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_modules_of_the_flat_layout_still_import_as_the_modules_they_moved_to() -> None:
    """SB3 ``.zip`` files pickle class paths of the flat layout (``sb3_multisoc.attngraph.AttnGraphPolicy``) and user
    code imports them: each old name is the new module itself, whose own spec is kept."""
    import importlib

    import sb3_multisoc

    assert len(sb3_multisoc.MOVED_MODULES) == 22
    for old, new in sb3_multisoc.MOVED_MODULES.items():
        assert not (ROOT / (old.replace(".", "/") + ".py")).exists(), f"{old} is still a file"
        module = importlib.import_module(old)
        assert module is importlib.import_module(new)
        assert module.__name__ == new and module.__spec__.name == new
    from sb3_multisoc.attngraph import AttnGraphPolicy
    from sb3_multisoc.policies import MultiSocPolicy

    assert AttnGraphPolicy is sb3_multisoc.AttnGraphPolicy and MultiSocPolicy is sb3_multisoc.MultiSocPolicy


def test_the_package_shows_its_architecture() -> None:
    """The top level holds the public API, the VecEnv bridge and the file helpers; the rest is in subpackages."""
    top = sorted(p.name for p in (ROOT / "sb3_multisoc").glob("*.py"))
    assert top == ["__init__.py", "__main__.py", "files.py", "vec_env.py"]
    subpackages = sorted(p.parent.name for p in (ROOT / "sb3_multisoc").glob("*/__init__.py"))
    assert subpackages == ["baselines", "evaluation", "experiments", "policies", "run"]
