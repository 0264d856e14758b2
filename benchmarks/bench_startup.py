"""Start-up of the command line (issue: a command line that starts at once).

    python benchmarks/bench_startup.py [--repeat N]

Wall time of fresh processes, best and worst of N, and their CPU time
(user + sys, best and worst) (targets: ``--help`` and ``--version`` under
0.3 s, ``tongue --abar 0.364 --json`` under 1 s warm, i.e. with the
derivation's generated code in the user's cache folder and numba's cache
filled), against ``python -c "import numpy"`` measured in the same run; the
sweep command's fixed start (``sweep`` of one point written to a new Zarr
store: imports, numba's cache loaded, the store made, the process ended;
reported); and a single 45 s fast run through ``rig.run_experiment`` with
its record written (target < 5 ms).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

CASES = {
    "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
    "interreality --help": [sys.executable, "-m", "reports.cli", "--help"],
    "interreality --version": [sys.executable, "-m", "reports.cli", "--version"],
    "interreality tongue --abar 0.364 --json": [
        sys.executable,
        "-m",
        "reports.cli",
        "tongue",
        "--abar",
        "0.364",
        "--json",
    ],
    "interreality sweep --wbar 1 --abar 0.2 --out S.zarr --json": [
        sys.executable,
        "-m",
        "reports.cli",
        "sweep",
        "--wbar",
        "1",
        "--abar",
        "0.2",
        "--out",
        "{out}",
        "--quiet",
        "--json",
    ],
}


def _run(cmd, folder: Path):
    """(wall [s], CPU [s]) of ``cmd`` in a fresh process; ``{out}`` is a new store in ``folder``."""
    import subprocess

    out = folder / "S.zarr"
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([a.replace("{out}", str(out)) for a in cmd], check=True, capture_output=True)
    wall = time.perf_counter() - t
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    shutil.rmtree(out, ignore_errors=True)
    return wall, c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime


def bytecode_note() -> str:
    """Whether the project's own modules start from cached bytecode or are compiled each time.

    With ``PYTHONDONTWRITEBYTECODE`` set and no ``.pyc`` beside the sources
    (an editable install in such an environment), every start compiles them
    again (40-60 ms of a sweep's start on this machine); an installed package
    has its ``.pyc``.
    """
    import importlib.util
    import os

    root = Path(__file__).resolve().parents[1]
    sources = [p for pkg in ("stability", "rig", "reports") for p in (root / pkg).glob("*.py")]
    cached = sum(Path(importlib.util.cache_from_source(str(p))).is_file() for p in sources)
    flag = "set" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "not set"
    return (
        f"the project's bytecode: {cached} of {len(sources)} modules have a .pyc "
        f"(PYTHONDONTWRITEBYTECODE {flag})"
    )


def main() -> None:
    import os

    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    print(bytecode_note(), flush=True)
    bar = None
    with tempfile.TemporaryDirectory() as d:
        for cmd in CASES.values():  # warm: caches filled
            _run(cmd, Path(d))
        for name, cmd in CASES.items():
            got = [_run(cmd, Path(d)) for _ in range(a.repeat)]
            w, c = [g[0] for g in got], [g[1] for g in got]
            bar = bar or (min(w), min(c))  # the first case, numpy's import
            print(
                f"{name}: wall {min(w):.3f} .. {max(w):.3f} s, CPU {min(c):.3f} .. {max(c):.3f} s"
                f" (best: {min(w) / bar[0]:.2f} x and {min(c) / bar[1]:.2f} x numpy's import; "
                f"load {os.getloadavg()[0]:.1f})",
                flush=True,
            )
    from rig import RunSpec, run_experiment
    from stability import LoopParameters

    spec = RunSpec(LoopParameters.from_abar(0.98, 0.19))
    with tempfile.TemporaryDirectory() as d:
        run_experiment(spec, Path(d) / "w.csv")
        ts = []
        for k in range(20):
            t = time.perf_counter()
            run_experiment(spec, Path(d) / f"r{k}.csv")
            ts.append(time.perf_counter() - t)
    ts.sort()
    print(
        f"one 45 s fast run, record written: median {ts[10] * 1e3:.1f} ms, "
        f"best {ts[0] * 1e3:.1f} ms"
    )


if __name__ == "__main__":
    main()
