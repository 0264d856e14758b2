"""Helper processes end when the process they serve is killed (rig.parent).

The truth is the process table: a script (the "parent") starts the helper
the toolkit's way, prints the helpers' process ids and is then killed with
SIGKILL, which it cannot handle; every helper must be gone (no such process,
or a zombie awaiting its reaper) within a bound set by the watch's poll
(0.5 s) and the helper's own stop. While the parent lives, its helpers stay.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(d.name))
    return out


def _kill_parent_and_wait(script: str, tmp_path, bound_s: float, stay_s: float = 1.0):
    """Run ``script`` as the parent; it prints a JSON list of pids when its helpers run."""
    parent = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        pids = json.loads(parent.stdout.readline())
        pids = sorted(set(pids) | set(_children(parent.pid)))
        assert pids and all(_alive(p) for p in pids)
        time.sleep(stay_s)  # several polls: nothing ends while the parent lives
        assert all(_alive(p) for p in pids), [p for p in pids if not _alive(p)]
    finally:
        parent.kill()
        parent.wait()
    t0 = time.monotonic()
    while any(_alive(p) for p in pids) and time.monotonic() - t0 < bound_s:
        time.sleep(0.05)
    left = [p for p in pids if _alive(p)]
    for p in left:  # leave nothing behind, whatever the outcome
        os.kill(p, signal.SIGKILL)
    assert left == [], f"still running {time.monotonic() - t0:.1f} s after the parent's kill"
    return time.monotonic() - t0


def test_a_watched_process_ends_when_its_parent_is_killed(tmp_path):
    # the helper itself: SIGTERM (its default action) once its parent is gone
    script = f"""
        import json, subprocess, sys
        child = subprocess.Popen([sys.executable, "-c",
            "import os, time; from rig.parent import exit_with_parent; "
            "exit_with_parent(os.getppid(), poll_s=0.05); print('ok', flush=True); time.sleep(60)"],
            stdout=subprocess.PIPE, text=True, cwd={str(Path.cwd())!r})
        assert child.stdout.readline() == "ok\\n"
        print(json.dumps([child.pid]), flush=True)
        import time; time.sleep(60)
    """
    assert _kill_parent_and_wait(script, tmp_path, bound_s=3.0) < 3.0


def test_a_watched_process_that_ignores_sigterm_is_ended_after_its_grace(tmp_path):
    script = f"""
        import json, subprocess, sys
        child = subprocess.Popen([sys.executable, "-c",
            "import os, signal, time; from rig.parent import exit_with_parent; "
            "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
            "exit_with_parent(os.getppid(), poll_s=0.05, grace_s=0.5); "
            "print('ok', flush=True); time.sleep(60)"],
            stdout=subprocess.PIPE, text=True, cwd={str(Path.cwd())!r})
        assert child.stdout.readline() == "ok\\n"
        print(json.dumps([child.pid]), flush=True)
        import time; time.sleep(60)
    """
    took = _kill_parent_and_wait(script, tmp_path, bound_s=5.0)
    assert 0.5 <= took < 5.0  # the grace, then os._exit


def test_a_sweeps_worker_processes_end_when_the_sweep_is_killed(tmp_path):
    # rig.executors.ProcessExecutor, as `sweep --processes` makes it: its spawned workers
    # (and multiprocessing's resource tracker) are this script's children
    script = f"""
        import json, sys
        sys.path.insert(0, {str(Path.cwd())!r})
        from rig.executors import ProcessExecutor
        ex = ProcessExecutor(2)
        print(json.dumps([]), flush=True)
        import time; time.sleep(60)
    """
    _kill_parent_and_wait(script, tmp_path, bound_s=5.0)


def test_the_emulator_of_an_experiment_ends_when_its_host_is_killed(tmp_path):
    # reports.emulated.EmulatorProcess (the report's emulated experiment): the emulator is
    # `interreality emulate`, which stops on its SIGTERM
    script = f"""
        import json, sys
        sys.path.insert(0, {str(Path.cwd())!r})
        from reports.emulated import EmulatorProcess
        emu = EmulatorProcess(args=("--speed", "4"))
        assert emu.path
        print(json.dumps([emu.proc.pid]), flush=True)
        import time; time.sleep(60)
    """
    _kill_parent_and_wait(script, tmp_path, bound_s=5.0)


def test_the_live_view_ends_when_its_run_is_killed(tmp_path):
    # reports.monitor.LiveView (`run --live`): the monitor's web server
    script = f"""
        import json, sys
        sys.path.insert(0, {str(Path.cwd())!r})
        from reports.monitor import LiveView
        view = LiveView("r.csv")
        print(json.dumps([view.process.pid]), flush=True)
        import time; time.sleep(60)
    """
    _kill_parent_and_wait(script, tmp_path, bound_s=5.0)


def test_a_child_of_the_command_line_watches_its_parent_and_does_not_pass_it_on():
    from rig import PARENT_ENV, exit_with_parent, parent_env

    assert parent_env({"A": "1"}) == {"A": "1", PARENT_ENV: str(os.getpid())}
    code = (
        "import os, threading; from reports.cli import _serve_parent; "
        f"os.environ[{PARENT_ENV!r}] = str(os.getppid()); _serve_parent(); "
        "print(os.environ.get(" + repr(PARENT_ENV) + "), "
        "[t.name for t in threading.enumerate() if t.daemon])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "None ['interreality-parent-watch']"
    with pytest.raises(ValueError, match="pid: expected"):
        exit_with_parent(1)
