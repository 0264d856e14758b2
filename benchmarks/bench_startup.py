"""Start-up of the command line (issue: a command line that starts at once).

    python benchmarks/bench_startup.py [--repeat N]

Wall time of fresh processes, best and worst of N (targets: ``--help`` and
``--version`` under 0.3 s, ``tongue --abar 0.364 --json`` under 1 s warm,
i.e. with the derivation's generated code in the user's cache folder and
numba's cache filled), against ``python -c "import numpy"`` measured in the
same run; and a single 45 s fast run through ``rig.run_experiment`` with its
record written (target < 5 ms).
"""

from __future__ import annotations

import argparse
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
}


def main() -> None:
    import subprocess

    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    for cmd in CASES.values():  # warm: caches filled
        subprocess.run(cmd, check=True, capture_output=True)
    for name, cmd in CASES.items():
        ts = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            ts.append(time.perf_counter() - t)
        print(f"{name}: {min(ts):.3f} .. {max(ts):.3f} s", flush=True)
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
