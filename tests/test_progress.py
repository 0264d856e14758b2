"""Progress on a terminal, silence in pipes, with --json and with -q; -v through logging.

The terminal is a real pseudo-terminal (stderr of the command), so what is
asserted is what a user sees: the bar of a real-time run, fed by the record
follower, with the elapsed time, theta, phi and the state so far, and its
count of steps equal to what the record says.
"""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import termios
import threading

import pytest
from conftest import cli_run, steps

RUN = ["run", "--wbar", "1.0", "--abar", "0.25", "--realtime", "--dt", "0.01"]
RUN += ["--duration", "1", "--max-overruns", "1000"]


def _on_terminal(args, cwd):
    """Run the CLI with stderr on a pseudo-terminal; returns (code, stdout, terminal text)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))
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
    p = cli_run(*args, stdout=subprocess.PIPE, stderr=slave, cwd=cwd, timeout=120)
    os.close(slave)
    t.join(timeout=5)
    os.close(master)
    return p.returncode, p.stdout, got.decode(errors="replace")


def test_real_time_run_shows_progress_from_its_record(tmp_path):
    out = tmp_path / "r.csv"
    code, so, term = _on_terminal([*RUN, "--out", str(out)], tmp_path)
    assert code == 0, term
    meta = json.loads(out.with_suffix(".json").read_text())
    n = meta["rows"]
    assert n == steps(1, 0.01)
    # the last state of the bar: every row of the record counted, with the values
    last = term.replace("\r", "\n").strip().splitlines()
    bars = [ln for ln in last if "steps [" in ln]
    assert bars, term
    assert f"100% {n}/{n} steps" in bars[-1]
    from rig import read_record

    r = read_record(out)
    th, ph = r["theta_rad"][-1], r["phi_rad"][-1]
    assert f"t={r['t_s'][-1]:.1f} s theta={th:+.3f} phi={ph:+.3f} state=" in bars[-1]
    assert "record:" in so  # the summary on stdout, the bar on the terminal


@pytest.mark.parametrize("flag", ["--json", "-q"])
def test_no_progress_with_json_or_quiet(tmp_path, flag):
    code, so, term = _on_terminal([*RUN, "--out", str(tmp_path / "q.csv"), flag], tmp_path)
    assert code == 0 and "steps [" not in term and term.strip() == "", term


def test_no_progress_in_a_pipe(tmp_path):
    p = cli_run(*RUN, "--out", str(tmp_path / "p.csv"), cwd=tmp_path, timeout=120)
    assert p.returncode == 0 and p.stderr == "", p.stderr


def test_verbose_notes_and_quiet_through_logging(tmp_path, capsys):
    from reports.cli import main

    rec = []
    for k in range(2):
        out = tmp_path / f"d{k}.csv"
        assert main(["record-decay", "--duration", "6", "--seed", str(k), "--out", str(out)]) == 0
        rec.append(str(out))
    capsys.readouterr()
    cal = ["calibrate", *rec, "--damping", "linear", "--force", "--json"]
    cal += ["--out", str(tmp_path / "c.json")]
    for flag, expect in (("-v", True), ("-q", False), (None, False)):
        assert main(cal + ([flag] if flag else [])) == 0
        so, se = capsys.readouterr()
        said = [ln for ln in se.splitlines() if ln.startswith("interreality: calibrated")]
        assert (len(said) == 2) is expect, (flag, se)
        json.loads(so)  # stdout stays one JSON object


def test_report_steps_stay_in_the_log_without_a_terminal(capsys):
    from reports.report import _Steps

    lines = []
    step = _Steps(2, lines.append)
    step("theory and simulation computed")
    step("written")
    assert re.fullmatch(r"\[1/2\] theory and simulation computed \(\d+\.\d s\)", lines[0])
    assert lines[1].startswith("[2/2] written (")


def test_response_curve_reports_each_run():
    from reports.cli import build_parser
    from reports.commands.sweep import spec_from_args
    from rig import response_curve

    args = build_parser().parse_args(
        ["response", "--abar", "0.2", "--wbar", "0.9:1.1:3", "--duration", "5"]
    )
    calls = []
    r = response_curve(spec_from_args(args), "both", progress=lambda d, t: calls.append((d, t)))
    assert calls == [(k, 6) for k in range(1, 7)]
    assert len(r.up["wbar"]) == len(r.down["wbar"]) == 3
