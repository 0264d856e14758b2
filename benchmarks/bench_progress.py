"""Benchmark: the progress display of a real-time run leaves the loop's lateness as it is.

    python benchmarks/bench_progress.py [--pairs 3] [--duration 8] [--dt 0.005]

The user's path: ``interreality run --realtime`` as a subprocess whose stderr
is a pseudo-terminal (so the follower's display is on), against the same
command with ``-q`` (no display), alternated in pairs so that a load that
changes over time affects both alike. The lateness is what each run's record
says (its sidecar's timing: p50, p99, max of the start of each step minus
its deadline). Prints one line per run and the ratio of the p99 medians.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import statistics
import struct
import subprocess
import sys
import tempfile
import termios
import threading
from pathlib import Path


def one(out: Path, display: bool, duration: float, dt: float) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "reports.cli",
        "run",
        "--wbar",
        "1.0",
        "--abar",
        "0.25",
        "--realtime",
        "--dt",
        str(dt),
        "--duration",
        str(duration),
        "--max-overruns",
        "100000",
        "--out",
        str(out),
    ]
    if not display:
        cmd.append("-q")
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    got = bytearray()

    def drain():
        while True:
            try:
                b = os.read(master, 4096)
            except OSError:
                return
            if not b:
                return
            got.extend(b)

    t = threading.Thread(target=drain, daemon=True)
    t.start()
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=slave, check=False)
    os.close(slave)
    t.join(timeout=2)
    os.close(master)
    if p.returncode != 0:
        raise SystemExit(f"run failed ({p.returncode}): {bytes(got)[-400:]!r}")
    tm = json.loads(out.with_suffix(".json").read_text())["timing"]
    return {
        "display": display,
        "bar_seen": b"steps [" in got,
        "p50_ms": tm["lateness_p50_s"] * 1e3,
        "p99_ms": tm["lateness_p99_s"] * 1e3,
        "max_ms": tm["lateness_max_s"] * 1e3,
        "overruns": tm["overruns"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--dt", type=float, default=0.005)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.pairs):
            for display in (False, True) if i % 2 == 0 else (True, False):
                r = one(Path(d) / f"r{i}{int(display)}.csv", display, a.duration, a.dt)
                rows.append(r)
                print(
                    f"display={'on ' if display else 'off'} bar_seen={r['bar_seen']!s:5} "
                    f"p50 {r['p50_ms']:.4f} ms  p99 {r['p99_ms']:.4f} ms  "
                    f"max {r['max_ms']:.3f} ms  overruns {r['overruns']}",
                    flush=True,
                )
    on = statistics.median(r["p99_ms"] for r in rows if r["display"])
    off = statistics.median(r["p99_ms"] for r in rows if not r["display"])
    print(
        f"median p99 lateness: display on {on:.4f} ms, off {off:.4f} ms, "
        f"ratio on/off {on / off if off else float('nan'):.2f} "
        f"({a.pairs} pairs of {a.duration:g} s runs at dt = {a.dt:g} s)"
    )


if __name__ == "__main__":
    main()
