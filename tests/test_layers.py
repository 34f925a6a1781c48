"""No module imports from a layer above its own (shared/LAYOUT.md), counting imports inside functions too.

From the bottom: the simulator; the model library, the classical robots and the file helpers; the run
directories' files read as data (the run spec, safe loading, digests); the VecEnv bridge; the paper's evaluation
protocol; one training run; the experiments that run many trainings or evaluations; the command line and the package
root (the public API, which registers the policy aliases). A module may import its own layer and those below.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"sb3_multisoc": ROOT / "sb3_multisoc", "multicrowdnav": ROOT / "envs" / "multicrowdnav"}

#: the layers, bottom first: each a name and the modules in it (a package stands for its modules; the most specific
#: entry wins, and the package root ``sb3_multisoc`` stands for its ``__init__`` only)
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("simulator", ("multicrowdnav",)),
    ("model library and classical robots", ("sb3_multisoc.policies", "sb3_multisoc.baselines", "sb3_multisoc.files")),
    ("run files as data", ("sb3_multisoc.run.spec", "sb3_multisoc.run.safe_load", "sb3_multisoc.run.integrity")),
    ("vec env", ("sb3_multisoc.vec_env",)),
    ("evaluation", ("sb3_multisoc.evaluation",)),
    ("training", ("sb3_multisoc.run",)),
    ("experiments", ("sb3_multisoc.experiments", "sb3_multisoc.run.tune")),
    ("command line and public API", ("sb3_multisoc.run.cli", "sb3_multisoc.__main__", "sb3_multisoc")),
)

#: imports of a higher layer that are known and why; the list may only shrink
ALLOWED_UPWARD = {
    # imports the package root so that RecurrentPPO knows the policy aliases before it loads a model; registering
    # the aliases where the policies are defined removes it
    ("sb3_multisoc.evaluation.controllers", "sb3_multisoc"),
}


def module_name(package: str, root: Path, path: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    parts = parts[:-1] if parts[-1] == "__init__" else parts
    return ".".join((package, *parts))


def all_modules() -> dict[str, Path]:
    return {module_name(package, root, path): path for package, root in PACKAGES.items() for path in root.rglob("*.py")}


def imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of :data:`PACKAGES` that ``name`` imports, relative or absolute, anywhere in its file."""
    base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - node.level + 1]
                target = ".".join([*anchor, *(node.module.split(".") if node.module else [])])
            else:
                target = node.module or ""
            candidates = [f"{target}.{alias.name}" for alias in node.names]
            found.update(c for c in candidates if c in modules)
            if target in modules and not any(c in modules for c in candidates):
                found.add(target)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name in modules)
    return found - {name}


def layer_of(module: str) -> int:
    best, best_length = None, -1
    for index, (_, members) in enumerate(LAYERS):
        for member in members:
            matches = module == member if member == "sb3_multisoc" else (
                module == member or module.startswith(member + "."))
            if matches and len(member) > best_length:
                best, best_length = index, len(member)
    assert best is not None, f"{module} is in no layer of LAYERS"
    return best


def upward_imports() -> list[tuple[str, str]]:
    modules = all_modules()
    found = []
    for name, path in sorted(modules.items()):
        for target in sorted(imports(name, path, modules)):
            if layer_of(target) > layer_of(name) and (name, target) not in ALLOWED_UPWARD:
                found.append((name, target))
    return found


def test_every_module_is_in_a_layer() -> None:
    for name in all_modules():
        layer_of(name)


def test_no_module_imports_from_a_higher_layer() -> None:
    found = upward_imports()
    assert not found, "imports from a higher layer:\n" + "\n".join(
        f"  {name} ({LAYERS[layer_of(name)][0]}) imports {target} ({LAYERS[layer_of(target)][0]})"
        for name, target in found)


def test_the_allowed_upward_imports_still_exist() -> None:
    """An exception that is gone is removed from :data:`ALLOWED_UPWARD`, so that it cannot come back unseen."""
    modules = all_modules()
    for name, target in ALLOWED_UPWARD:
        assert target in imports(name, modules[name], modules), f"{name} no longer imports {target}: drop it"


@pytest.mark.parametrize("source, expected", [
    ("from .training import train", {"sb3_multisoc.run.training"}),
    ("from ..experiments.grid import run_grid", {"sb3_multisoc.experiments.grid"}),
    ("def f():\n    from sb3_multisoc.experiments import grid", {"sb3_multisoc.experiments.grid"}),
    ("import sb3_multisoc", {"sb3_multisoc"}),
])
def test_the_scan_sees_imports_of_every_form(tmp_path: Path, source: str, expected: set[str]) -> None:
    path = tmp_path / "probe.py"
    path.write_text(source + "\n")
    found = imports("sb3_multisoc.run.probe", path, all_modules())
    assert found == expected
    assert any(layer_of(target) > layer_of("sb3_multisoc.evaluation.protocol") for target in found)


#: private functions or constants imported across modules that are known; the list may only shrink (issue 46)
ALLOWED_PRIVATE: set[tuple[str, str]] = set()


def _is_private_class_name(name: str) -> bool:
    """``_EndToEnd``: a private class, whose name committed resumable states record (importing it may stay)."""
    rest = name.lstrip("_")
    return rest[:1].isupper() and not rest.isupper()


def private_imports() -> list[tuple[str, str]]:
    """``(module, name)`` for each ``from x import _name`` of a function or constant (not a class), anywhere."""
    found = []
    for name, path in sorted(all_modules().items()):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                found.extend((name, alias.name) for alias in node.names
                             if alias.name.startswith("_") and not alias.name.startswith("__")
                             and not _is_private_class_name(alias.name))
    return found


def test_no_private_function_or_constant_is_imported_across_modules() -> None:
    found = [item for item in private_imports() if item not in ALLOWED_PRIVATE]
    assert not found, "private names imported across modules (give them a public name in the owner):\n" + "\n".join(
        f"  {name} imports {imported}" for name, imported in found)


def test_the_allowed_private_imports_still_exist() -> None:
    found = set(private_imports())
    for item in ALLOWED_PRIVATE:
        assert item in found, f"{item[0]} no longer imports {item[1]}: drop it from ALLOWED_PRIVATE"


#: the engine classes, by module: their private methods and attributes are used by their own module only (issue 46)
ENGINES: dict[str, tuple[str, ...]] = {
    "multicrowdnav.batched": ("BatchedMultiCrowdNav",),
    "multicrowdnav.distribution": ("SceneMixtureEngine",),
}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def engine_private_names() -> set[str]:
    """The private names the engine classes define: ``def _name`` and ``self._name = ...`` in their bodies."""
    modules = all_modules()
    names: set[str] = set()
    for module, classes in ENGINES.items():
        for node in ast.walk(ast.parse(modules[module].read_text())):
            if not (isinstance(node, ast.ClassDef) and node.name in classes):
                continue
            for item in ast.walk(node):
                if isinstance(item, ast.FunctionDef) and _is_private(item.name):
                    names.add(item.name)
                elif (isinstance(item, ast.Attribute) and isinstance(item.ctx, ast.Store)
                      and isinstance(item.value, ast.Name) and item.value.id == "self" and _is_private(item.attr)):
                    names.add(item.attr)
    return names


def private_uses(source: str, names: set[str]) -> list[str]:
    """The expressions ``x._name`` of ``source`` with ``_name`` in ``names``, on anything but ``self`` or ``cls``
    (a module's own classes reach their own private names through those)."""
    return [ast.unparse(node) for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.Attribute) and node.attr in names
            and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))]


def test_no_private_engine_name_is_used_across_modules() -> None:
    names = engine_private_names()
    assert {"_advance", "_reset_world", "_has_reset"} <= names  # the scan still finds the engine's private names
    found = [(module, use) for module, path in sorted(all_modules().items()) if module not in ENGINES
             for use in private_uses(path.read_text(), names)]
    assert not found, "private engine names used outside the engine (give them a public name on the engine):\n" + (
        "\n".join(f"  {module}: {use}" for module, use in found))


@pytest.mark.parametrize("source, expected", [
    ("engine._advance(v)", ["engine._advance"]),
    ("self.engine._has_reset", ["self.engine._has_reset"]),
    ("self._advance(v)", []),
    ("engine.advance(v, copy=False)", []),
])
def test_the_scan_sees_private_engine_uses(source: str, expected: list[str]) -> None:
    assert private_uses(source, {"_advance", "_has_reset"}) == expected
