"""The hardware fault matrix: serial device, emulator and drive limits, one table.

Each row is (case, device, command line, exit status, message fragment, files
left, drive state). ``device`` is what stands on the port: ``"emu200"`` the
emulator at a clock 200 times real time, ``("late", counts)`` a scripted device
whose sample lines carry those running totals of late replies (deterministic:
a quiet host may answer an accelerated emulator in time), a handshake line for
a fake device that answers HELLO with it, or None. ``{port}`` and ``{d}`` in the
command are the device's path and the test's folder. ``drive`` is what the
record's sidecar must say: "zero" (the run ended in the safe state, final
drive 0), "completed", or None (no record: refused before the first sample,
the device never driven); a number is a clamp the record's drive must reach
and never exceed [rad].
"""

import json
import os
import threading
import tty
from pathlib import Path

import numpy as np
import pytest
from conftest import cli, emulator

from rig import read_record

W = ["--wbar", "1", "--abar", "0.2"]

#: the firmware's handshake (firmware/README.md), with one field changed per case
IRR = "IRR 1 4096 35000 {clock} {zero} 4095\n"

CASES = [
    # -- item 4: --max-overruns on the serial backend ------------------------------------
    (
        "late replies beyond --max-overruns",
        # a device that saw every reply late from sample 32 on (samples 0-29 are the
        # actuator's positioning and the wait for rest, rig/serial_backend.py _preposition)
        ("late", [0] * 32 + list(range(1, 60))),
        ["run", "--backend", "serial:{port}", *W, "--duration", "0.28"]
        + ["--max-overruns", "0", "--out", "{d}/r.csv"],
        1,
        "consecutive late replies to the device (more than the 0 allowed)",
        ["r.csv", "r.json"],
        "zero",
    ),
    (
        "late replies within a limit that suits x200",
        "emu200",
        ["run", "--backend", "serial:{port}", *W, "--duration", "10"]
        + ["--max-overruns", "100000", "--out", "{d}/r.csv"],
        0,
        "",
        ["r.csv", "r.json"],
        "completed",
    ),
    # -- item 4: a handshake the host cannot run with ------------------------------------
    (
        "device announces a clock of 0",
        IRR.format(clock=0, zero=2048),
        ["run", "--backend", "serial:{port}", *W, "--out", "{d}/c.csv"],
        1,
        "announces a clock scale of 0 (x1000); expected 1 to 1000000",
        [],  # refused before the first sample: no record (rig.run)
        None,
    ),
    (
        "device announces an absurd clock",
        IRR.format(clock=10**12, zero=2048),
        ["run", "--backend", "serial:{port}", *W, "--out", "{d}/c.csv"],
        1,
        "announces a clock scale of 1000000000000",
        [],  # refused before the first sample: no record (rig.run)
        None,
    ),
    (
        "device's DAC zero differs from the rig file's",
        IRR.format(clock=1000, zero=2000),
        ["run", "--backend", "serial:{port}", *W, "--out", "{d}/z.csv"],
        1,
        "zero code 2000 and largest code 4095, the rig file says 2048 and 4095",
        [],  # refused before the first sample: no record (rig.run)
        None,
    ),
    (
        "a period the firmware refuses (1000-250000 us)",
        None,
        ["run", "--backend", "serial:/dev/null", *W, "--dt", "0.0005", "--out", "{d}/p.csv"],
        2,
        "--dt: a serial device samples every 0.001 to 0.25 s, found 0.0005",
        [],
        None,
    ),
    (
        "an emulator clock the host would refuse",
        None,
        ["emulate", "--speed", "0.0001"],
        2,
        "--speed: expected 0.001 to 1000, found '0.0001'",
        [],
        None,
    ),
    # -- item 4: sweep --drive-limit ----------------------------------------------------
    (
        "sweep --drive-limit not a number",
        None,
        ["sweep", *W, "--drive-limit", "abc", "--out", "{d}/s.zarr"],
        2,
        "--drive-limit: expected a number, found 'abc'",
        [],
        None,
    ),
    (
        "sweep --drive-limit not positive",
        None,
        ["sweep", *W, "--drive-limit", "0", "--out", "{d}/s.zarr"],
        2,
        "--drive-limit: expected a number > 0, found '0'",
        [],
        None,
    ),
    (
        "sweep --max-overruns without a real-time loop",
        None,
        ["sweep", *W, "--max-overruns", "3", "--out", "{d}/s.zarr"],
        2,
        "--max-overruns: applies to a campaign on a serial device",
        [],
        None,
    ),
    (
        "sweep --drive-limit applied (a campaign of clamped runs)",
        None,
        ["sweep", "--wbar", "1", "--abar", "0.3", "--drive-limit", "0.05"]
        + ["--duration", "10", "--out", "{d}/s.zarr", "--quiet"],
        0,
        "",
        ["s.zarr", "s.zarr.runs"],
        0.05,
    ),
]


class _FakeDevice(threading.Thread):
    """A pty peer that answers HELLO with one given line, START with OK and then lines."""

    def __init__(self, hello: str, then=()):
        super().__init__(daemon=True)
        self.m, s = os.openpty()
        tty.setraw(s)
        self.path = os.ttyname(s)
        self.hello = hello.encode()
        self.then = [x.encode() for x in then]

    def run(self):
        buf = b""
        while True:
            try:
                buf += os.read(self.m, 1024)
            except OSError:
                return
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.startswith(b"HELLO"):
                    os.write(self.m, self.hello)
                elif line.startswith(b"START"):
                    os.write(self.m, b"OK\n" + b"".join(self.then))


@pytest.mark.parametrize(
    "case,device,args,status,message,files,drive", CASES, ids=[c[0] for c in CASES]
)
def test_hardware_fault(capsys, tmp_path, case, device, args, status, message, files, drive):
    emu = None
    port = "/dev/null"
    if device == "emu200":
        emu = emulator("--speed", "200")
        port = emu.path
    elif isinstance(device, tuple):  # a scripted device: its sample lines' late counts
        lines = [f"S {k} {k * 35000} 0 {x}\n" for k, x in enumerate(device[1])]
        fake = _FakeDevice(IRR.format(clock=1000, zero=2048), lines)
        fake.start()
        port = fake.path
    elif device is not None:
        fake = _FakeDevice(device)
        fake.start()
        port = fake.path
    try:
        argv = [a.format(port=port, d=tmp_path) for a in args]
        code, out, err = cli(capsys, *argv)
    finally:
        if emu is not None:
            emu.stop()
    assert code == status, err
    assert message in err and "Traceback" not in err
    if status:
        assert len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(files)
    if drive in ("zero", "completed"):
        csv = next(tmp_path / f for f in files if f.endswith(".csv"))
        meta = json.loads(csv.with_suffix(".json").read_text())
        assert meta["final_drive"] == 0.0 and meta["safe_state"] is True
        assert meta["stopped"] == ("fault" if drive == "zero" else "completed")
        if drive == "zero":
            assert message in meta["message"]  # the reason is in the sidecar
            assert meta["rows"] < round(45 / 0.035)  # stopped early, at the fault
        assert meta["rows"] == len(read_record(csv)["n"])  # every finished step kept
    elif drive is not None:
        runs = sorted((tmp_path / "s.zarr.runs").glob("*.csv"))
        peak = max(np.abs(read_record(r)["drive_rad"]).max() for r in runs)
        assert peak == pytest.approx(drive)  # the run wanted more, and got the limit


def test_late_reply_limit_scales_with_the_clock():
    # the real device's watchdog tolerates watchdog_samples = 5 silent samples
    # (rig/protocol.json); at a clock K times faster the same host stall is 5 K samples
    from rig import late_reply_limit, spec

    assert spec()["watchdog_samples"] == 5
    assert late_reply_limit(1.0) == 5 and late_reply_limit(16.0) == 80
    assert late_reply_limit(0.5) == 5 and late_reply_limit(2.5) == 13
    with pytest.raises(ValueError, match="clock_scale"):
        late_reply_limit(0.0)


@pytest.mark.parametrize(
    "late,max_overruns,stop_step,consecutive",
    [
        # the device's running total; an increment is one more late reply
        ([0, 1, 1, 2, 3, 4, 4, 4], 2, 5, 3),  # 1, reset, 1, 2, 3 > 2 at step 5
        ([0, 0, 3, 3, 3, 3, 3, 3], 2, 2, 3),  # three at once (a host stall) > 2
        ([0, 1, 1, 2, 2, 3, 3, 4], 1, None, None),  # never two in a row: completes
    ],
)
def test_consecutive_late_replies_are_counted_from_increments(
    tmp_path, late, max_overruns, stop_step, consecutive
):
    from rig import LoopConfig, RigDescription, RigFault, RunRecord, SerialBackend, run_loop
    from stability import LoopParameters

    lines = [f"S {k} {k * 35000} 0 {x}\n" for k, x in enumerate(late)]
    dev = _FakeDevice(IRR.format(clock=1000, zero=2048), lines)
    dev.start()
    be = SerialBackend(dev.path, RigDescription(), timeout_s=0.5)
    params = LoopParameters.from_abar(1.0, 0.2)
    cfg = LoopConfig(len(late), phi0_rad=0.0, max_overruns=max_overruns)
    rec = RunRecord(tmp_path / "l.csv", {"kind": "test"})
    if stop_step is None:
        r = run_loop(be, params, cfg, record=rec)
        assert r.stopped == "completed" and r.timing.overruns == late[-1]
        return
    with pytest.raises(RigFault) as exc:
        run_loop(be, params, cfg, record=rec)
    r = exc.value.result
    assert r.stopped == "fault" and r.steps == stop_step + 1  # the step that saw it is kept
    assert f"{consecutive} consecutive late replies" in r.message
    assert f"at step {stop_step}" in r.message and r.timing.overruns == late[stop_step]


@pytest.mark.parametrize(
    "line,reply",
    [
        # the firmware's answers (firmware/interreality.c handle(); the same lines are
        # checked against the executed firmware in test_firmware_sim.py)
        (b"START 0\n", b"E 2\n"),  # a zero period: no busy loop, no dead emulator
        (b"START 999\n", b"E 2\n"),
        (b"START 250001\n", b"E 2\n"),
        (b"START -35000\n", b"E 2\n"),
        (b"D 0 2048\n", b"E 3\n"),  # not started
        (b"START 1000\n", b"OK\n"),  # the shortest period accepted
    ],
)
def test_emulator_refuses_what_the_firmware_refuses(line, reply):
    from rig import Emulator, EmulatorConfig

    emu = Emulator(EmulatorConfig())
    path = emu.open()
    t = threading.Thread(target=emu.serve, args=(1.0,), daemon=True)
    t.start()
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)

        def ask(data):
            os.write(fd, data)
            buf = b""
            while not buf.endswith(b"\n"):
                buf += os.read(fd, 1)
            return buf

        assert ask(line) == reply
        if reply == b"OK\n":  # sampling every 1 ms (unanswered: the watchdog's W), then STOPPED
            got = [ask(b"STOP\n")]
            while got[-1] != b"STOPPED\n" and len(got) < 10000:
                got.append(ask(b""))
            assert got[-1] == b"STOPPED\n" and all(g[:2] in (b"S ", b"W ") for g in got[:-1])
        else:  # still alive and answering
            assert ask(b"PING 7\n") == b"PONG 7\n"
    finally:
        t.join(5)  # serve() returns after its 1 s
        os.close(fd)
        emu.close()


def test_hardware_counts_match_readme():
    """The hardware guide (docs/rig.md, linked from the README) says how many cases this
    file checks, by kind."""
    import re

    root = Path(__file__).parents[1]
    readme = (root / "README.md").read_text() + (root / "docs" / "rig.md").read_text()
    text = " ".join(readme.split())
    by_status = {s: sum(c[3] == s for c in CASES) for s in (0, 1, 2)}
    assert (
        f"{len(CASES)} command-line cases ({by_status[1]} device or limit faults stopped "
        f"safely, {by_status[2]} inputs refused, {by_status[0]} limits applied"
    ) in text
    n_rule = len(test_consecutive_late_replies_are_counted_from_increments.pytestmark[0].args[1])
    n_lines = len(test_emulator_refuses_what_the_firmware_refuses.pytestmark[0].args[1])
    assert re.search(rf"plus {n_rule} cases of the late-reply rule", text)
    assert re.search(rf"and {n_lines} protocol lines the emulator", text)
