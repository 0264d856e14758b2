"""Reading a long decay: the vectorised text reader on a 1e7-line file.

    .venv/bin/python benchmarks/bench_read_decay.py [LINES]

Writes a two-column file (time, angle) of LINES lines (default 1e7, about
250 MB) in a temporary folder, reads it with `ident.read_recording`, and
prints the wall time and the peak resident memory of the read (ru_maxrss
before and after; the file's writing is done in chunks so that it does not
set the peak). The machine may be loaded: compare with a reference run in the
same session.
"""

import math
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ident import ReadOptions, read_recording


def main(n: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "long.txt"
        t0 = time.perf_counter()
        with open(p, "w") as f:
            f.write("time angle\n")
            for a in range(0, n, 1_000_000):
                t = np.arange(a, min(n, a + 1_000_000)) * 1e-5
                y = 0.3 * np.exp(-0.05 * t) * np.cos(2 * math.pi * 1.2 * t)
                np.savetxt(f, np.c_[t, y], fmt="%.5f %.7f")
        write_s = time.perf_counter() - t0
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        rec = read_recording(p, ReadOptions())[0]
        read_s = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(
            f"{n} lines ({p.stat().st_size / 1e6:.0f} MB, written in {write_s:.1f} s): "
            f"read in {read_s:.2f} s, {rec.t_s.size} samples, peak RSS {peak:.0f} MB "
            f"(before the read {before:.0f} MB)"
        )


if __name__ == "__main__":
    main(int(float(sys.argv[1])) if len(sys.argv) > 1 else 10_000_000)
