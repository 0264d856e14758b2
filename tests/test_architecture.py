"""The floors of the project: who may import whom, and public names documented."""

import ast
import inspect
from pathlib import Path

import pytest

import ident
import reports
import rig
import stability

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "stability": {"ident", "rig", "reports"},
    "ident": {"rig", "reports"},
    "rig": {"ident", "reports"},
}


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layering(package):
    for f in (ROOT / package).rglob("*.py"):
        bad = set(_imports(f)) & FORBIDDEN[package]
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("mod", [stability, ident, rig, reports])
def test_public_names_exist_and_are_documented(mod):
    for name in mod.__all__:
        obj = getattr(mod, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert obj.__doc__ and len(obj.__doc__.strip()) > 10, f"{mod.__name__}.{name}"


def test_loop_step_defined_once():
    # The loop step and the pendulum's acceleration are defined in step.py only.
    checked = 0
    for f in ROOT.rglob("*.py"):
        if ".venv" in f.parts or f.name == "step.py":
            continue
        tree = ast.parse(f.read_text())
        names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert not names & {"loop_step", "pendulum_accel", "rk5_pendulum"}, f
        checked += 1
    # every module of the four packages and the tests was read
    assert checked >= sum(len(list((ROOT / p).rglob("*.py"))) for p in FORBIDDEN) + 30


def test_repository_stands_alone():
    # Nothing in the repository may point outside it: a user clones only this. Walks the
    # files (CI runs on a copy without .git), leaving out what tools make on the machine.
    import os

    outside = "../" + "shared"
    skip = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", "_build"}
    checked = 0
    for folder, dirs, names in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in skip and not d.endswith(".egg-info")]
        for name in names:
            path = Path(folder) / name
            if path.suffix in {".mat", ".png", ".pdf", ".pyc", ".nbi", ".nbc"}:
                continue
            try:
                text = path.read_text()
            except (UnicodeDecodeError, OSError):
                continue
            checked += 1
            assert outside not in text, f"{path.relative_to(ROOT)} refers to a path outside"
    assert checked > 50


def _local_imports(package):
    """module -> the modules of the same package it imports (at any depth of the file).

    Imports under ``if TYPE_CHECKING:`` are left out: they are never executed, so they
    cannot make an import cycle (they only name a type for annotations).
    """
    names = {f.stem for f in (ROOT / package).glob("*.py")}
    graph = {}
    for f in (ROOT / package).glob("*.py"):
        deps = set()
        tree = ast.parse(f.read_text())
        typing_only = {
            id(n)
            for block in ast.walk(tree)
            if isinstance(block, ast.If)
            and isinstance(block.test, ast.Name)
            and block.test.id == "TYPE_CHECKING"
            for stmt in block.body
            for n in ast.walk(stmt)
        }
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(package + "."):
                deps.add(node.module.split(".")[1])
        graph[f.stem] = (deps & names) - {f.stem}
    return graph


def test_no_two_rig_modules_import_each_other():
    # the serial backend builds on rig.backends; the choice between backends lives in
    # rig.registry, so that no cycle (not even through a function-level import) remains
    graph = _local_imports("rig")
    assert "serial_backend" in graph["registry"] and "backends" in graph["serial_backend"]

    def reaches(a, b, seen=()):
        return any(d == b or (d not in seen and reaches(d, b, (*seen, d))) for d in graph[a])

    cycles = sorted((a, b) for a in graph for b in graph[a] if reaches(b, a))
    assert cycles == []


def test_every_backend_attribute_the_loop_reads_is_declared_on_backend():
    # the loop and its pacers read a backend only through what Backend declares
    # (no getattr with a default, no attribute only a subclass sets)
    from rig import Backend

    read = set()
    for name in ("loop.py", "pacing.py"):
        tree = ast.parse((ROOT / "rig" / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and (
                (isinstance(node.value, ast.Name) and node.value.id == "backend")
                or (isinstance(node.value, ast.Attribute) and node.value.attr == "backend")
            ):
                read.add(node.attr)
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "getattr":
                arg = node.args[0]
                assert not (isinstance(arg, ast.Name) and arg.id == "backend"), name
    assert {"device_clocked", "late_replies", "sample_arrival", "clock_scale"} <= read
    base = Backend()  # the class's declarations and what its __init__ sets on every instance
    undeclared = sorted(a for a in read if not hasattr(base, a))
    assert undeclared == []
