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


PACKAGES = ("stability", "ident", "rig", "reports")


def _cross_package_names(path, package):
    """(line, module, name) of each name one package takes from another's modules."""
    tree = ast.parse(path.read_text())
    aliases = {}  # local name -> module path, for `import other.mod as m`
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            root = node.module.split(".")[0]
            if root in PACKAGES and root != package:
                for a in node.names:
                    yield node.lineno, node.module, a.name
        elif isinstance(node, ast.Import):
            for a in node.names:
                root = a.name.split(".")[0]
                if root in PACKAGES and root != package:
                    aliases[a.asname or root] = a.asname and a.name or root
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            chain, base = [node.attr], node.value
            while isinstance(base, ast.Attribute):
                chain.append(base.attr)
                base = base.value
            if isinstance(base, ast.Name) and base.id in aliases:
                parts = [aliases[base.id], *reversed(chain)]
                yield node.lineno, ".".join(parts[:-1]), parts[-1]


def _public(module: str, name: str) -> bool:
    import importlib

    if name.startswith("_") or any(part.startswith("_") for part in module.split(".")):
        return False  # a private name, or a name of a private module
    mod = importlib.import_module(module)
    if name in getattr(mod, "__all__", ()):
        return True
    try:  # a submodule is public when its name is
        importlib.import_module(f"{module}.{name}")
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("package", PACKAGES)
def test_no_private_names_across_packages(package):
    # One package takes from another only names the other lists in __all__ (of the
    # package or of the module named): no `from stability.step import PAR_AV` (unlisted),
    # no `from stability.tongue import _x`, no `stability.tongue._x`.
    checked = 0
    bad = []
    for f in sorted((ROOT / package).rglob("*.py")):
        for line, module, name in _cross_package_names(f, package):
            checked += 1
            if name != "*" and not _public(module, name):
                bad.append(f"{f.relative_to(ROOT)}:{line}: {module}.{name}")
    assert not bad, "private or unlisted names across packages:\n" + "\n".join(bad)
    if package != "stability":  # the ground floor imports nothing of the others
        assert checked > 10


def test_private_name_check_catches_a_private_import(tmp_path):
    # the check itself: a file taking an unlisted constant, a private helper and an
    # attribute of a private module of another package is caught on each line
    f = tmp_path / "m.py"
    f.write_text(
        "import stability.tongue\n"
        "from stability.step import PAR_AV\n"
        "from stability.tongue import closed_form_edges, _compiled\n"
        "from stability._cubic_forms import P0\n"
        "x = stability.tongue._compiled\n"
    )
    found = [(m, n) for _, m, n in _cross_package_names(f, "rig") if not _public(m, n)]
    assert sorted(found) == [
        ("stability._cubic_forms", "P0"),
        ("stability.step", "PAR_AV"),
        ("stability.tongue", "_compiled"),
        ("stability.tongue", "_compiled"),
    ]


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


#: Longest module, in lines, that needs no reason ("about 500").
MODULE_LINES = 520


def _size_problem(path, rel: str) -> str | None:
    """Why ``path`` (``rel`` in the tree) breaks the size rule, or None."""
    text = path.read_text()
    n = len(text.splitlines())
    if n <= MODULE_LINES or text.startswith('"""Generated by'):
        return None
    doc = ast.get_docstring(ast.parse(text)) or ""
    if any(line.startswith("Size:") and len(line) > 12 for line in doc.splitlines()):
        return None
    return f"{rel} ({n} lines): split it, or say why in a 'Size:' line of its docstring"


def test_modules_are_short_or_say_why():
    # One module per job: a module over MODULE_LINES lines says in its docstring why it
    # is one module (a line starting "Size:"), or is generated code. Counts what it
    # looked at, so that an empty walk cannot pass.
    files = [f for p in ("stability", "ident", "rig", "reports") for f in (ROOT / p).rglob("*.py")]
    problems = [_size_problem(f, f.relative_to(ROOT).as_posix()) for f in sorted(files)]
    assert len(files) > 80
    assert not [p for p in problems if p], [p for p in problems if p]


def test_the_size_check_catches_a_long_module(tmp_path):
    body = "x = 1\n" * (MODULE_LINES + 1)
    cases = {
        "short.py": ('"""A module."""\n' + "x = 1\n", False),
        "bare.py": ('"""A module."""\n' + body, True),
        "said.py": (
            '"""A module.\n\nSize: one kernel family sharing its state.\n"""\n' + body,
            False,
        ),
        "empty_reason.py": ('"""A module.\n\nSize:\n"""\n' + body, True),
        "generated.py": ('"""Generated by a tool: do not edit."""\n' + body, False),
    }
    for name, (text, bad) in cases.items():
        (tmp_path / name).write_text(text)
        assert (_size_problem(tmp_path / name, name) is not None) is bad, name
