"""Numba's BLAS probe answered without importing all of scipy.linalg.

At the first compiled call (a function compiled or loaded from numba's
cache), numba sets up its CPU target and imports ``numba.np.arraymath``,
which asks once whether BLAS is there (its ``_HAVE_BLAS``, read only when
``np.dot`` or ``np.vdot`` is typed) by importing
``scipy.linalg.cython_blas``. Importing that module runs
``scipy/linalg/__init__`` first: the whole of scipy.linalg, with its
array-API layer, which looks up every attribute of numpy and so imports
``numpy.f2py`` and ``numpy.testing``: 0.11-0.15 s of a sweep command's
0.6 s start on this machine, for code the loop step never calls.

`install` puts a finder on `sys.meta_path` that waits for
``numba.np.arraymath`` (and leaves once that module has run): while that one module executes (after
``numba.np.linalg``, in numba's own order), ``numba.np.linalg.ensure_blas``
is a probe that finds the ``cython_blas`` extension module among scipy's
files without importing scipy.linalg, and runs numba's own check that the
installed scipy's BLAS has the integer width numba was built for
(``numba.np.linalg._check_lapack_int_width``, which reads
``scipy.__config__``). numba's ``ensure_blas`` is put back as soon as the
module has run, so every linear-algebra function numba compiles later makes
its usual check and imports scipy.linalg then; the BLAS wrappers of
``numba._helperlib`` look the functions up in ``scipy.linalg.cython_blas``
when first called, importing it then. The answer is numba's own whenever
scipy.linalg imports (it is a dependency): BLAS is there. Nothing compiled
changes (the bits of every result are the same: tests/test_startup.py).
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

__all__ = ["install"]

_TARGET = "numba.np.arraymath"
_REAL: list = []  # numba's own ensure_blas while the probe stands in for it


def _cython_blas_present() -> bool:
    """Whether scipy's ``linalg/cython_blas`` extension module is installed (nothing imported)."""
    spec = importlib.util.find_spec("scipy")
    if spec is None:
        return False
    for where in spec.submodule_search_locations or ():
        folder = Path(where, "linalg")
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            if (folder / f"cython_blas{suffix}").is_file():
                return True
    return False


def _light_ensure_blas():
    """numba's ``ensure_blas``, the import of scipy.linalg replaced by a look at its files.

    A numba without the integer-width check this relies on gets its own
    ``ensure_blas`` (scipy.linalg imported, as without the probe).
    """
    linalg = sys.modules["numba.np.linalg"]
    check = getattr(linalg, "_check_lapack_int_width", None)
    if check is None:
        return _REAL[0]()
    if not _cython_blas_present():
        raise ImportError("scipy 0.16+ is required for linear algebra")
    check()


class _Loader:
    """The real loader of ``numba.np.arraymath``, run with the light probe in place.

    (A loader and a finder need only their methods, not `importlib.abc`'s base
    classes, whose import brings `importlib.resources`.)
    """

    def __init__(self, real):
        self._real = real

    def __getattr__(self, name):  # get_source, get_code, get_filename ...: the real loader's
        return getattr(self._real, name)

    def create_module(self, spec):
        return self._real.create_module(spec)

    def exec_module(self, module):
        linalg = sys.modules.get("numba.np.linalg")
        real = getattr(linalg, "ensure_blas", None)
        if real is None:  # not numba's order (or another numba): leave numba to itself
            return self._real.exec_module(module)
        _REAL[:] = [real]
        linalg.ensure_blas = _light_ensure_blas
        try:
            self._real.exec_module(module)
        finally:
            linalg.ensure_blas = real
            if getattr(module, "ensure_blas", None) is _light_ensure_blas:
                module.ensure_blas = real  # its own name for numba's function, put back too
        if _FINDER in sys.meta_path:  # done: no import looks at the finder any more
            sys.meta_path.remove(_FINDER)


class _Finder:
    """Finds ``numba.np.arraymath`` as the path finder does, with `_Loader` around its loader."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _TARGET:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _Loader(spec.loader)
        return spec


_FINDER = _Finder()


def install() -> None:
    """Put the finder on `sys.meta_path` (once); no effect once numba's target is set up."""
    if _TARGET not in sys.modules and _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)
