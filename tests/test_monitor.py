"""interreality monitor: the live view, in headless Chromium (Debian's chromium and
chromium-driver, selenium from PyPI; nothing is downloaded), and its refusals.

The page must load from the package alone (no request leaves the server),
grow while a real-time run of 10 s writes its record (at least 9 s of samples
seen before the record closed), and end its stream cleanly when the run
stops: after the run completes, and after it is interrupted.
"""

import json
import shutil
import signal
import time
import urllib.error
import urllib.request

import pytest
from conftest import cli as _cli
from conftest import cli_process, steps

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
try:
    import selenium  # noqa: F401

    HAVE_SELENIUM = True
except ImportError:  # pragma: no cover
    HAVE_SELENIUM = False

needs_browser = pytest.mark.skipif(
    not (CHROMIUM and DRIVER and HAVE_SELENIUM),
    reason="chromium, chromium-driver (apt) and selenium (pip) are installed by .ci/run",
)


def _browser(tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'chromium-profile'}",
    ):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(DRIVER), options=opts)


def _start_run(tmp_path, duration, name):
    """`interreality run --realtime --live` as the user starts it; returns (process, url)."""
    rec = tmp_path / f"{name}.csv"
    p = cli_process(
        "run",
        *("--wbar", "0.98", "--abar", "0.19", "--realtime", "--duration", str(duration)),
        *("--live", "--out", str(rec), "--json"),
    )
    line = ""
    t0 = time.monotonic()
    while "live view: " not in line and time.monotonic() - t0 < 90:
        line = p.stderr.readline()
        if not line and p.poll() is not None:
            break
    assert "live view: http://127.0.0.1:" in line, line + p.stderr.read()
    return p, line.split("live view: ", 1)[1].strip(), rec


def _state(driver):
    return driver.execute_script(
        "const m = window.monitor; return {rows: m.rows, liveTmax: m.liveTmax, ended: m.ended,"
        " endWhy: m.endWhy, closed: m.closed, errors: m.errors, kind: m.kind, status: m.status,"
        " drawn: m.drawn, resources: performance.getEntriesByType('resource').map(e => e.name),"
        " ready: typeof EventSource}"
    )


@pytest.mark.slow
@needs_browser
def test_live_view_follows_a_real_time_run_and_ends_cleanly(tmp_path):
    driver = _browser(tmp_path)
    try:
        # -- a 10 s real-time run, watched from its start
        p, url, rec = _start_run(tmp_path, 10, "watched")
        driver.get(url)
        page = urllib.request.urlopen(url, timeout=5).read().decode()
        seen = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 40:
            s = _state(driver)
            seen.append((time.monotonic() - t0, s["rows"], s["drawn"]))
            if s["ended"]:
                break
            time.sleep(0.5)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 0, err
        assert s["ended"] and s["closed"] and "completed" in s["endWhy"], s
        assert s["kind"] == "record" and s["errors"] == [], s["errors"]
        # the plot grew while the run wrote: rows and drawn samples increased over several polls
        counts = sorted({r for _, r, _ in seen if r})
        assert len(counts) >= 5, seen
        assert max(d for _, _, d in seen) > 0
        # every row of the record reached the page, 9 s or more of them before it closed
        d = json.loads(out)
        assert s["rows"] == d["steps"] == steps(10)
        assert s["liveTmax"] >= 9.0, s["liveTmax"]
        # the page came from the package alone: every request went to this server
        origin = url.rstrip("/")
        assert s["resources"] and all(r.startswith(origin) for r in s["resources"]), s["resources"]
        assert "http://" not in page and "https://" not in page
        from importlib import resources

        shipped = resources.files("reports").joinpath("static", "monitor.html").read_text()
        assert page == shipped
        logs = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert logs == [], logs

        # -- a run stopped after about 2 s (SIGTERM, as Ctrl-C): the record closes, the
        #    stream ends
        p, url, rec = _start_run(tmp_path, 60, "interrupted")
        driver.get(url)
        t0 = time.monotonic()
        while _state(driver)["rows"] < 50 and time.monotonic() - t0 < 30:
            time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 130, err
        t0 = time.monotonic()
        while not (s := _state(driver))["ended"] and time.monotonic() - t0 < 10:
            time.sleep(0.2)
        assert s["ended"] and s["closed"] and "interrupted" in s["endWhy"], s
        assert s["status"]["stopped"] == "interrupted" and s["errors"] == []
        meta = json.loads(rec.with_suffix(".json").read_text())
        assert s["rows"] == meta["rows"] > 50
        assert driver.execute_script("return window.monitor.ended && 2") == 2
    finally:
        driver.quit()


def _serve(target, *extra):
    p = cli_process("monitor", str(target), "--json", "-q", *extra)
    line = p.stdout.readline()
    assert line, p.stderr.read()
    return p, json.loads(line)["url"]


def _events(url, timeout=30):
    """The event stream of /events as (name, data) until it ends."""
    out = []
    with urllib.request.urlopen(url + "events", timeout=timeout) as r:
        name = None
        for raw in r:
            line = raw.decode().rstrip("\n")
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                out.append((name, json.loads(line[6:])))
                if name == "end":
                    break
    return out


@pytest.mark.slow
def test_a_sweep_fills_the_phase_diagram_over_the_theory(tmp_path, capsys):
    store = tmp_path / "s.zarr"
    code, so, err = _cli(
        capsys, "sweep", "--wbar", "0.8:1.2:5", "--abar", "0.1:0.3:3", "--out", str(store)
    )
    assert code == 0, err
    p, url = _serve(store)
    try:
        ev = _events(url)
        # a page of another site whose name resolves to 127.0.0.1 must not read the view
        req = urllib.request.Request(url, headers={"Host": "attacker.example"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=5)
        assert e.value.code == 403
        assert urllib.request.urlopen(url, timeout=5).status == 200
    finally:
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=10)
    names = [n for n, _ in ev]
    assert names[0] == "meta" and names[-1] == "end" and "theory" in names
    grid = [d for n, d in ev if n == "grid"][-1]
    assert grid["done"] == grid["points"] == 15
    import xarray as xr

    ds = xr.open_zarr(store, consolidated=False)
    assert grid["state"] == ds["state"].values.tolist()
    th = [d for n, d in ev if n == "theory"][0]
    # the theory's sampled curve reaches its tip: its lowest abar is the tip's
    from stability import TongueRequest, compute_tongue

    tip = compute_tongue(TongueRequest(dt=0.035, abar=[0.3])).tip
    assert min(th["sampled"]["abar"]) == pytest.approx(tip.abar, abs=1e-9)


def test_other_addresses_are_refused_without_host(capsys, tmp_path):
    from reports.monitor import MonitorRequest, MonitorTarget

    t = MonitorTarget("record", tmp_path / "r.csv")
    with pytest.raises(ValueError, match="127.0.0.1 only.*needs --host"):
        MonitorRequest(t, host="0.0.0.0")
    assert not MonitorRequest(t, host="0.0.0.0", host_explicit=True).local
    code, out, err = _cli(capsys, "monitor", str(tmp_path / "r.csv"), "--http-port", "70000")
    assert code == 2 and "--http-port: expected a whole number 0..65535" in err
    code, out, err = _cli(capsys, "monitor", str(tmp_path / "nothing.txt"))
    assert code == 2 and "expected a run record (.csv)" in err and "Traceback" not in err
    code, out, err = _cli(capsys, "monitor", str(tmp_path / "r.csv"), "--host", "example")
    assert code == 2 and "--host: expected an IP address" in err
