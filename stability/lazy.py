"""Lazy public names of a package: each submodule is imported on first use.

A package's ``__init__`` lists its submodules (cheapest first) and gets a
module ``__getattr__`` (PEP 562): ``from stability import LoopParameters``
imports `stability.params` (and the two small modules it builds on) only,
so that the command line starts without numba, sympy, python-control or
xarray unless the job needs them. The
public names stay those of the submodules' ``__all__``.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

__all__ = ["lazy_package"]


def lazy_package(package: str, modules, namespace: dict):
    """``(__getattr__, __dir__)`` for the package ``package`` with submodules ``modules``.

    Parameters
    ----------
    package : str
        The package's name.
    modules : sequence of str
        Its submodules, searched in this order for a public name (put the
        cheap ones first).
    namespace : dict
        The package's ``globals()``: a name found is stored there, so the
        search happens once per name.
    """
    modules = tuple(modules)
    folder = Path(namespace["__file__"]).parent
    index: dict = {}

    def _module(m):
        return importlib.import_module(f"{package}.{m}")

    def _static_names(m):
        # the literal ``__all__ = [...]`` of a submodule, read without importing it
        try:
            text = (folder / f"{m}.py").read_text()
            found = _ALL.search(text)
            return None if found is None else list(ast.literal_eval(found.group(1)))
        except (OSError, ValueError, SyntaxError):
            return None

    def _where(name):
        if not index:
            for m in modules:
                for n in _static_names(m) or ():
                    index.setdefault(n, m)
        return index.get(name)

    def __getattr__(name):
        if name in modules:
            return _module(name)
        if name == "__all__":
            names = [n for m in modules for n in _module(m).__all__]
            namespace["__all__"] = names
            return names
        if name.startswith("__"):
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        m = _where(name)
        if m is not None and name in _module(m).__all__:
            value = getattr(_module(m), name)
            namespace[name] = value
            return value
        for m in modules:  # a name not listed literally: search the modules in order
            mod = _module(m)
            if name in mod.__all__:
                value = getattr(mod, name)
                namespace[name] = value
                return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(modules) | set(__getattr__("__all__")))

    return __getattr__, __dir__


_ALL = re.compile(r"^__all__\s*=\s*(\[[^\]]*\])", re.MULTILINE)
