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
    for f in ROOT.rglob("*.py"):
        if ".venv" in f.parts or f.name == "step.py":
            continue
        tree = ast.parse(f.read_text())
        names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert not names & {"loop_step", "pendulum_accel", "rk5_pendulum"}, f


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
