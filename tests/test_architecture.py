"""The house rules of docs/ARCHITECTURE.md, checked on the source itself (ast, no imports).

- Layers one way: `systems/` imports nothing from `diagrams/`, `analysis/` or `pbdr/`;
  `diagrams/` nothing from `analysis/` or `pbdr/`; `analysis/` nothing from `pbdr/` (the
  command line sits on top of everything).
- No module reads another object's underscore names: `x._name` only for x = self / cls, and
  no `from m import _name`. Dunder names (`__init__`, `__dict__`) are Python's, not private.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("systems", "diagrams", "analysis", "pbdr")
# package -> the packages it must not import
FORBIDDEN = {
    "systems": ("diagrams", "analysis", "pbdr"),
    "diagrams": ("analysis", "pbdr"),
    "analysis": ("pbdr",),
    "pbdr": (),
}


def _sources(packages=PACKAGES + ("benchmarks",)):
    for package in packages:
        for path in sorted((ROOT / package).glob("*.py")):
            yield package, path


def _imported_modules(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


def layer_violations():
    """(file:line, imported module) for every import against the layers."""
    found = []
    for package, path in _sources(PACKAGES):
        tree = ast.parse(path.read_text(), str(path))
        for lineno, module in _imported_modules(tree):
            top = module.split(".")[0]
            if top in FORBIDDEN[package]:
                found.append((f"{path.relative_to(ROOT)}:{lineno}", module))
    return found


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_reads():
    """(file:line, expression) for every read of another object's underscore name."""
    found = []
    for _, path in _sources():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _is_private(node.attr):
                owner = node.value
                if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
                    continue
                found.append((f"{path.relative_to(ROOT)}:{node.lineno}", ast.unparse(node)))
            elif isinstance(node, ast.ImportFrom):
                for alias in node.names:
                    if _is_private(alias.name):
                        found.append((f"{path.relative_to(ROOT)}:{node.lineno}",
                                      f"from {node.module} import {alias.name}"))
    return found


def test_the_checker_sees_a_layer_violation_and_a_private_read(tmp_path, monkeypatch):
    bad = tmp_path / "systems"
    bad.mkdir()
    (bad / "x.py").write_text("from diagrams.scenario import ScenarioConfig\n"
                              "def f(core):\n    return core._gate, self._ok\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert layer_violations() == [("systems/x.py:1", "diagrams.scenario")]
    assert private_reads() == [("systems/x.py:3", "core._gate")]


def test_layers_run_one_way():
    assert layer_violations() == []


def test_no_module_reads_another_objects_underscore_names():
    assert private_reads() == []


if __name__ == "__main__":  # prints today's violations: python tests/test_architecture.py
    for where, what in layer_violations():
        print("layer  ", where, what)
    for where, what in private_reads():
        print("private", where, what)
    print(len(layer_violations()), "layer violations,", len(private_reads()), "private reads")
