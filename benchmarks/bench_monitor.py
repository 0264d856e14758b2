"""Benchmark of the live view's cost to the real-time loop. Prints its figures.

    python benchmarks/bench_monitor.py [--runs 3] [--duration 45] [--client browser|sse]

The user's path, twice: ``interreality run --wbar 0.98 --abar 0.19 --realtime
--duration 45 --json`` unwatched, and the same with ``--live`` and the page
open in headless Chromium (selenium + chromedriver; ``--client sse`` reads the
event stream from Python instead). The runs alternate (unwatched, watched, ...)
so that both see the same load of a shared machine. Each run's lateness is the
loop's own measurement in the record's sidecar. Targets: best-of-three p99
lateness with the view open under 1 ms and within 2x of the unwatched runs'.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import urllib.request
from pathlib import Path


def _browser(profile: Path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
    ):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)


def _sse_reader(url: str, seen: dict) -> None:
    with urllib.request.urlopen(url + "events", timeout=120) as r:
        for raw in r:
            seen["bytes"] = seen.get("bytes", 0) + len(raw)
            if raw.startswith(b"event: end"):
                return


def one_run(folder: Path, k: int, duration: float, watched: bool, client: str, driver) -> dict:
    rec = folder / f"{'watched' if watched else 'alone'}-{k}.csv"
    argv = [sys.executable, "-m", "reports.cli", "run", "--wbar", "0.98", "--abar", "0.19"]
    argv += ["--realtime", "--duration", f"{duration:g}", "--out", str(rec), "--json", "-q"]
    if watched:
        argv.append("--live")
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict = {}
    if watched:
        line = ""
        while "live view: " not in line:
            line = p.stderr.readline()
            if not line:
                raise RuntimeError("the run printed no live view address: " + p.stderr.read())
        url = line.split("live view: ", 1)[1].strip()
        if client == "browser":
            driver.get(url)
        else:
            threading.Thread(target=_sse_reader, args=(url, seen), daemon=True).start()
    out, err = p.communicate()
    if p.returncode != 0:
        raise RuntimeError(err)
    t = json.loads(out)["timing"]
    if watched and client == "browser":
        seen["rows"] = driver.execute_script("return window.monitor.rows")
        seen["ended"] = driver.execute_script("return window.monitor.ended")
    return {"timing": t, "seen": seen}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=45.0)
    ap.add_argument("--client", choices=("browser", "sse"), default="browser")
    a = ap.parse_args()
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start "
        "(shared with other work: the ratios, measured in the same minutes, are what counts)"
    )
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        driver = _browser(folder / "profile") if a.client == "browser" else None
        try:
            res = {False: [], True: []}
            for k in range(a.runs):
                for watched in (False, True):
                    r = one_run(folder, k, a.duration, watched, a.client, driver)
                    res[watched].append(r)
                    t = r["timing"]
                    extra = f", page saw {r['seen'].get('rows')} rows" if watched else ""
                    print(
                        f"run {k + 1} {'watched' if watched else 'alone  '}: lateness p50 "
                        f"{t['lateness_p50_s'] * 1e3:.3f} ms, "
                        f"p99 {t['lateness_p99_s'] * 1e3:.3f} ms, "
                        f"max {t['lateness_max_s'] * 1e3:.3f} ms, overruns {t['overruns']}, "
                        f"scheduler {t.get('scheduler')}{extra}",
                        flush=True,
                    )
        finally:
            if driver is not None:
                driver.quit()
    best = {w: min(r["timing"]["lateness_p99_s"] for r in res[w]) for w in res}
    ratio = best[True] / best[False] if best[False] > 0 else float("inf")
    print(
        f"best of {a.runs}: p99 alone {best[False] * 1e6:.1f} us, "
        f"watched {best[True] * 1e6:.1f} us "
        f"(target < 1 ms), ratio {ratio:.2f} (target <= 2); load average at the end "
        f"{os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
