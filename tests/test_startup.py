"""Start-up: the command line imports only what a job needs; the derivation's code is cached."""

import json
import os
import subprocess
import sys

import numpy as np

HEAVY = ("sympy", "control", "scipy.signal", "numba", "xarray", "matplotlib", "dask")


def _modules_after(code: str, env=None) -> set:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    ).stdout.splitlines()[-1]
    return set(json.loads(out))


def test_help_and_version_import_none_of_the_heavy_packages():
    code = (
        "from reports.cli import build_parser, main\n"
        "build_parser().format_help()\n"
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()): main(['--version'])\n"
    )
    mods = _modules_after(code)
    assert not {m for m in HEAVY if m in mods}, sorted(m for m in HEAVY if m in mods)


def test_continuous_tongue_from_the_cache_needs_no_sympy(tmp_path):
    # first process: derives with sympy and writes the generated code (sealed);
    # second: evaluates the closed forms from the cache, without sympy or control;
    # a cache file altered is ignored (its seal does not match) and rewritten
    env = {**os.environ, "INTERREALITY_CACHE_DIR": str(tmp_path)}
    code = (
        "from stability import critical_wbar, tongue_tip\n"
        "r = critical_wbar([0.364]).rows()[0]\n"
        "print(r['wbar_low'], r['wbar_high'], tongue_tip().abar)\n"
    )

    def run():
        return subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        ).stdout.split()

    first = run()
    files = list(tmp_path.glob("tongue-*.py"))
    assert len(files) == 1 and files[0].read_text().startswith("# sha256 ")
    mods = _modules_after(code, env)
    assert "sympy" not in mods and "control" not in mods
    assert run() == first
    # README's reference values: wbar_low 0.69528, wbar_high 1.45201, tip abar 0.09114
    lo, hi, tip = (float(x) for x in first)
    np.testing.assert_allclose([lo, hi, tip], [0.69528, 1.45201, 0.09114], atol=5e-6)
    files[0].write_text(files[0].read_text().replace("return", "return 2 *", 1))
    assert "sympy" in _modules_after(code, env)  # the altered file is not trusted
    assert run() == first
    assert files[0].read_text().startswith("# sha256 ") and "2 *" not in files[0].read_text()


def test_cached_functions_equal_sympys_lambdify(tmp_path, monkeypatch):
    import sympy as sp

    from stability import _derived_cache
    from stability.symbolic import SYMBOLS, derive

    monkeypatch.setenv("INTERREALITY_CACHE_DIR", str(tmp_path))
    args = (SYMBOLS["wbar"], SYMBOLS["beta_v"], SYMBOLS["beta_r"], SYMBOLS["omega_0"])
    expr = derive().abar_c2

    def build():
        return {"abar_c2": (args, expr)}

    fresh = _derived_cache.derived_functions("t", [__file__], build)["abar_c2"]
    cached = _derived_cache.derived_functions("t", [__file__], lambda: 1 / 0)["abar_c2"]
    w = np.linspace(0.3, 3.0, 101)
    ref = sp.lambdify(args, expr, "numpy")(w, 0.45, 0.45, 9.86)
    np.testing.assert_array_equal(fresh(w, 0.45, 0.45, 9.86), ref)
    np.testing.assert_array_equal(cached(w, 0.45, 0.45, 9.86), ref)


def test_band_and_derivation_text_from_the_cache_need_no_sympy(tmp_path):
    # the report's theory (compute_tongue with a band and the derivation): the first
    # process derives with sympy and caches; the second gives the same JSON without sympy
    env = {**os.environ, "INTERREALITY_CACHE_DIR": str(tmp_path)}
    code = (
        "import json\n"
        "from stability import ParameterUncertainty, PAPER, TongueRequest, compute_tongue\n"
        "from stability import ModelParameters\n"
        "req = TongueRequest.of(ModelParameters(0.45, 1.57, 0.0),\n"
        "    ParameterUncertainty(0.2, 0.01), 'default', abar=[0.2, 0.3, 0.364])\n"
        "r = compute_tongue(req, derive_=True)\n"
        "print(json.dumps(r.to_dict(), sort_keys=True))\n"
    )

    def run():
        return subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        ).stdout.splitlines()[-1]

    first = run()
    assert sorted(p.name.split("-")[0] for p in tmp_path.glob("*-*.*")).count("derivation") == 1
    assert "sympy" not in _modules_after(code, env)
    assert run() == first
    d = json.loads(first)
    assert d["derivation"]["errata"] and "abar" in d["derivation"]["critical_wbar_low"]


def test_numbas_blas_probe_imports_no_scipy_linalg_and_answers_as_numba_does():
    # numba's target set-up asks once whether BLAS is there (numba.np.arraymath._HAVE_BLAS)
    # by importing scipy.linalg (0.11-0.15 s); stability._blas_probe answers from scipy's
    # files. The truth: numba's own answer in a process without the probe; and numba's
    # linear algebra compiled afterwards still gives numpy's closed-form results
    code = (
        "import sys\n"
        "import stability\n"
        "if sys.argv[1] == 'off':\n"
        "    sys.meta_path.remove(stability._blas_probe._FINDER)\n"
        "from stability import loop_lanes\n"  # numba and the step imported
        "import numba, numpy as np\n"
        "f = numba.njit(lambda x: x + 1.0)\n"
        "f(1.0)\n"  # the CPU target set up: numba.np.arraymath imported
        "assert stability._blas_probe._FINDER not in sys.meta_path\n"  # gone once used
        "import numba.np.arraymath as am, numba.np.linalg as la\n"
        "before = 'scipy.linalg' in sys.modules\n"
        "a = np.arange(1.0, 101.0)\n"
        "dot = numba.njit(lambda x, y: np.dot(x, y))(a, np.ones(100))\n"
        "inv = numba.njit(lambda m: np.linalg.inv(m))(np.array([[2.0, 1.0], [1.0, 1.0]]))\n"
        "print(am._HAVE_BLAS, before, 'scipy.linalg' in sys.modules, dot, inv.tolist(),\n"
        "      am.ensure_blas is la.ensure_blas, la.ensure_blas.__module__)\n"
    )

    def run(mode):
        return (
            subprocess.run(
                [sys.executable, "-c", code, mode], capture_output=True, text=True, check=True
            )
            .stdout.strip()
            .split(maxsplit=4)
        )

    on, off = run("on"), run("off")
    assert off[:2] == ["True", "True"]  # numba without the probe: BLAS there, scipy.linalg in
    assert on[:3] == ["True", "False", "True"]  # the same answer; scipy.linalg imported only
    # when numba's linear algebra is compiled (its own ensure_blas, put back)
    # sum of 1..100 = 5050; the inverse of [[2, 1], [1, 1]] is [[1, -1], [-1, 2]]
    assert on[3:] == off[3:] == ["5050.0", "[[1.0, -1.0], [-1.0, 2.0]] True numba.np.linalg"]


def test_numbas_blas_probe_leaves_a_numba_it_does_not_know_to_itself():
    # a numba without the integer-width check the probe calls (numba.np.linalg's
    # _check_lapack_int_width): the probe runs numba's own ensure_blas instead, here a
    # stand-in that imports scipy's BLAS, so the answer is numba's own (True, the import done)
    code = (
        "import sys, importlib\n"
        "import stability\n"
        "import numba.np.linalg as la\n"
        "del la._check_lapack_int_width\n"
        "la.ensure_blas = lambda: importlib.import_module('scipy.linalg.cython_blas')\n"
        "import numba\n"
        "numba.njit(lambda x: x + 1.0)(1.0)\n"
        "import numba.np.arraymath as am\n"
        "print(am._HAVE_BLAS, 'scipy.linalg' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]


def test_the_sweep_command_imports_no_scipy_but_its_package():
    # a sweep needs no part of scipy (numba's BLAS probe, above) but what importing the
    # package itself brings (numba reads its version, and scipy.__config__ for BLAS's width)
    code = (
        "import sys, tempfile, os\n"
        "from reports.cli import main\n"
        "with tempfile.TemporaryDirectory() as d:\n"
        "    rc = main(['sweep', '--wbar', '0.9:1.1:3', '--abar', '0.2', '--out',\n"
        "               os.path.join(d, 's.zarr'), '--quiet'])\n"
        "assert rc == 0\n"
    )
    sweep = {m for m in _modules_after(code) if m.split(".")[0] == "scipy"}
    package = {m for m in _modules_after("import scipy.__config__") if m.split(".")[0] == "scipy"}
    assert "scipy" in package and sweep <= package, sorted(sweep - package)


def test_a_simulated_sweep_runs_numpys_blas_on_one_thread_unless_the_user_says(tmp_path):
    # the console script (main() without arguments) sets OPENBLAS_NUM_THREADS=1 before
    # numpy is imported, for a simulated sweep only; a value already set stands
    from reports.cli import build_parser
    from reports.commands import sweep as command

    def one(*flags):
        return command.one_blas_thread(build_parser().parse_args(["sweep", *flags]))

    assert one("--wbar", "1", "--abar", "0.2") and one("--trace", "--abar", "0.2")
    assert not one("--wbar", "1", "--abar", "0.2", "--noise", "0.001")  # emulated campaign
    assert not one("--wbar", "1", "--abar", "0.2", "--backend", "serial:/dev/null")
    code = (
        "import os, sys\n"
        "from reports import cli\n"
        f"sys.argv = ['interreality', 'sweep', '--wbar', '1', '--abar', '0.2', '--out', "
        f"{str(tmp_path / 'o.zarr')!r}, '--quiet', '--force']\n"
        "real = cli.COMMANDS['sweep'].run\n"
        "def run(args):\n"
        "    print(os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)\n"
        "    return real(args)\n"
        "cli.COMMANDS['sweep'].run = run\n"
        "sys.exit(cli.main())\n"
    )

    def seen(**env):
        e = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"} | env
        p = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=e
        )
        return p.stdout.splitlines()[0]

    assert seen() == "1 False"
    assert seen(OPENBLAS_NUM_THREADS="2") == "2 False"
