"""The package's modules talk through public names only: no module imports another module's
underscore names or reads an underscore attribute that its own source does not define (a
module's classes may share their private state among themselves, as the coupling's schemes
share the Coupling's). A scene's rows across ranks go through ``sim.domain``
(femdem/dem/domain.py), not through the scene's internals."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = sorted([*ROOT.joinpath("femdem").rglob("*.py"), *ROOT.joinpath("cases").glob("*.py")])


def private(name):
    return name.startswith("_") and not name.startswith("__")


def defined_here(tree):
    """The underscore names a module defines: functions, classes, assignments at any level
    (``self._x = ...`` included) and function parameters."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    return {n for n in names if private(n)}


def foreign_private_uses(path):
    """(line, text) of each use of another module's underscore name in the file ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    mine = defined_here(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for a in node.names:
                if private(a.name):
                    found.append((node.lineno, f"from {node.module} import {a.name}"))
        elif isinstance(node, ast.Attribute) and private(node.attr) and node.attr not in mine:
            owner = ast.unparse(node.value)
            if owner not in ("self", "cls", "super()"):
                found.append((node.lineno, f"{owner}.{node.attr}"))
    return found


def test_the_check_finds_what_it_looks_for(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from femdem.dem.kernels import _hidden\n"
        "def f(sim):\n    return sim._owned_rows() + sim._mine\n"
        "class A:\n    def __init__(self):\n        self._mine = 1\n"
    )
    assert [text for _, text in foreign_private_uses(bad)] == [
        "from femdem.dem.kernels import _hidden",
        "sim._owned_rows",
    ]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_uses_another_modules_private_names(path):
    assert foreign_private_uses(path) == []
