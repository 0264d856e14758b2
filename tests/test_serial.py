"""The serial backend against the device emulator on a real pseudo-terminal,
bring-up, the fault table, and the firmware build."""

import json
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import cli as _cli
from conftest import cli_process, emulator, steps

from rig import (
    BackendError,
    RigDescription,
    RunSpec,
    SerialBackend,
    SimOptions,
    firmware_header,
    read_record,
    run_experiment,
    write_rig,
)
from stability import LoopParameters

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def emu_factory():
    started = []

    def make(*args):
        e = emulator(*args)
        started.append(e)
        return e

    yield make
    for e in started:
        e.stop()


@pytest.fixture
def rigfile(tmp_path):
    return str(write_rig(RigDescription(), tmp_path / "rig.toml"))


def test_handshake(emu_factory):
    e = emu_factory("--speed", "4")
    be = SerialBackend(e.path, RigDescription())
    hs = be.connect()
    assert hs == {
        "version": 1,
        "cpr": 4096,
        "dt_us": 35000,
        "clock": 4000,
        "dac_zero": 2048,
        "dac_max": 4095,
    }
    assert be.clock_scale == 4.0
    assert be.ping(7) < 0.1
    be.close()


@pytest.mark.slow
def test_run_against_emulator_agrees_with_sim(emu_factory, capsys, tmp_path, rigfile):
    e = emu_factory("--speed", "5", "--rig", rigfile)
    code, out, err = _cli(
        capsys,
        "run",
        "--backend",
        f"serial:{e.path}",
        "--rig",
        rigfile,
        "--wbar",
        "0.98",
        "--abar",
        "0.19",
        "--duration",
        "45",
        "--out",
        str(tmp_path / "s.csv"),
        "--json",
    )
    assert code == 0, err
    d = json.loads(out)
    assert d["a_r"] == pytest.approx(RigDescription().a_r)  # the lever sets a_r
    assert d["sources"]["a_r"] == "rig"
    # late replies are counted by the device; on this shared 2-core machine a
    # few can happen while the test suite runs beside it
    assert d["timing"]["overruns"] <= 3 and d["steps"] == steps(45)
    sim = run_experiment(
        RunSpec(
            LoopParameters.from_abar(0.98, 0.19, a_r=d["a_r"]),
            duration_s=45.0,
            sim=SimOptions(counts_per_rev=4096),
        ),
        tmp_path / "sim.csv",
    ).to_dict()
    assert d["state"] == sim["state"] == "mixed"
    assert d["X"] == pytest.approx(sim["X"], rel=0.05)  # the DAC's 12 bits differ from sim
    rec = read_record(d["record"])
    assert rec.metadata["backend"] == "serial" and rec.metadata["port"] == e.path


def test_watchdog(emu_factory):
    e = emu_factory("--speed", "8")
    be = SerialBackend(e.path, RigDescription(), timeout_s=1.0)
    be.open(dt_s=0.035)
    for _ in range(3):
        be.read_angle()
        be.write_drive(0.1)
    with pytest.raises(BackendError, match="watchdog"):
        # keep reading, stop answering: the emulated watchdog trips after 5 samples and
        # the real device's 5 dt of host time (175 ms), 40 samples at a clock 8x faster
        for _ in range(80):
            be.read_angle()
    be.close()


def test_wrong_protocol_version(emu_factory, capsys, tmp_path):
    e = emu_factory("--protocol-version", "2")
    code, out, err = _cli(
        capsys,
        "run",
        "--backend",
        f"serial:{e.path}",
        "--wbar",
        "1",
        "--abar",
        "0.2",
        "--out",
        str(tmp_path / "v.csv"),
    )
    assert code == 1 and "speaks protocol version 2; expected 1" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_disconnect_mid_run(emu_factory, tmp_path):
    e = emu_factory("--speed", "4")
    out = tmp_path / "x.csv"
    proc = cli_process(
        "run",
        "--backend",
        f"serial:{e.path}",
        "--max-overruns",
        "20",  # rig.late_reply_limit(4): the fault asserted is the device vanishing
        "--wbar",
        "0.98",
        "--abar",
        "0.19",
        "--out",
        str(out),
    )
    t = time.time()
    while not (out.exists() and len(out.read_text().splitlines()) > 50):
        assert time.time() - t < 30
        time.sleep(0.05)
    e.proc.kill()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "serial:" in err and "record kept" in err and "Traceback" not in err
    meta = json.loads((tmp_path / "x.json").read_text())
    assert meta["stopped"] == "fault" and meta["final_drive"] == 0.0
    assert meta["rows"] == len(pd.read_csv(out)) >= 50


class FakeDevice(threading.Thread):
    """A pty peer answering HELLO with a given line, then sending given lines."""

    def __init__(self, hello: bytes, then: list[bytes]):
        super().__init__(daemon=True)
        import tty

        self.m, self.s = os.openpty()
        tty.setraw(self.s)
        self.path = os.ttyname(self.s)
        self.hello, self.then = hello, then
        self.stop = False

    def run(self):
        buf = b""
        while not self.stop:
            try:
                data = os.read(self.m, 1024)
            except OSError:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.startswith(b"HELLO"):
                    os.write(self.m, self.hello)
                elif line.startswith(b"START"):
                    os.write(self.m, b"OK\n")
                    for x in self.then:
                        os.write(self.m, x)


HELLO = b"IRR 1 4096 35000 1000 2048 4095\n"

FAULTS = [
    (HELLO, [b"S 0 0 12 0\n", b"S 1 35000 banana 0\n"], "malformed line"),
    (HELLO, [b"Q 1 2 3\n"], "unknown message"),
    (HELLO, [b"S 0 0 99999999 0\n"], "out of range"),
    (HELLO, [b"S 0 0 1 0\n", b"S 5 175000 1 0\n"], "lost samples"),
    (HELLO, [], "no answer to sampling"),  # a silent, late device
    (b"garbage\n", [], "malformed line"),
    (b"IRR 1 1024 35000 1000 2048 4095\n", [], "counts 1024 per revolution"),
]


@pytest.mark.parametrize("hello,then,message", FAULTS)
def test_fault_table_device_lines(tmp_path, hello, then, message):
    dev = FakeDevice(hello, then)
    dev.start()
    be = SerialBackend(dev.path, RigDescription(), timeout_s=0.5)
    with pytest.raises(BackendError, match=message):
        be.open(dt_s=0.035)
        for _ in range(5):
            be.read_angle()
            be.write_drive(0.0)
    be.close()
    dev.stop = True


def test_whole_turns_before_a_run_are_history_not_angle(tmp_path):
    # a run that went over the top leaves the encoder two turns on; the next run
    # starts with the pendulum hanging at rest, at angle 0 (plus 5 counts), not 4 pi
    dev = FakeDevice(HELLO, [b"S 0 0 8197 0\n", b"S 1 35000 8200 0\n"])
    dev.start()
    be = SerialBackend(dev.path, RigDescription(), timeout_s=0.5)
    be.open(dt_s=0.035)
    a0 = be.read_angle()
    be.write_drive(0.0)
    a1 = be.read_angle()
    be.close()
    dev.stop = True
    q = 2 * np.pi / 4096
    assert a0 == pytest.approx(5 * q) and a1 == pytest.approx(8 * q)


def test_a_spinning_pendulum_is_not_a_bad_count(tmp_path):
    # over the top, turn after turn (200 counts a sample, five turns in all): angles;
    # a jump of a quarter turn in one sample: not a pendulum, a bad count
    spin = [f"S {k} {k * 35000} {200 * k} 0\n".encode() for k in range(110)]
    dev = FakeDevice(HELLO, spin)
    dev.start()
    be = SerialBackend(dev.path, RigDescription(), timeout_s=0.5)
    be.open(dt_s=0.035)
    angles = []
    for _ in range(110):
        angles.append(be.read_angle())
        be.write_drive(0.0)
    be.close()
    dev.stop = True
    assert angles[-1] == pytest.approx(109 * 200 * 2 * np.pi / 4096)
    dev = FakeDevice(HELLO, [b"S 0 0 0 0\n", b"S 1 35000 1100 0\n"])
    dev.start()
    be = SerialBackend(dev.path, RigDescription(), timeout_s=0.5)
    be.open(dt_s=0.035)
    be.read_angle()
    be.write_drive(0.0)
    with pytest.raises(BackendError, match="out of range"):
        be.read_angle()
    be.close()
    dev.stop = True


def test_fault_table_ports(capsys, tmp_path, emu_factory):
    code, _, err = _cli(
        capsys,
        "run",
        "--backend",
        "serial:/dev/does-not-exist",
        "--wbar",
        "1",
        "--abar",
        "0.2",
        "--out",
        str(tmp_path / "p.csv"),
    )
    assert code == 1 and "cannot open /dev/does-not-exist" in err
    assert len(err.strip().splitlines()) == 1
    # the message names the port, not a class, and no empty record is left behind
    assert err.startswith("interreality: serial: cannot open") and "Error:" not in err
    assert not (tmp_path / "p.csv").exists() and not (tmp_path / "p.json").exists()
    e = emu_factory()
    hold = SerialBackend(e.path, RigDescription())
    hold.connect()
    try:
        code, _, err = _cli(
            capsys,
            "run",
            "--backend",
            f"serial:{e.path}",
            "--wbar",
            "1",
            "--abar",
            "0.2",
            "--out",
            str(tmp_path / "b.csv"),
        )
        assert code == 1 and "cannot open" in err  # busy: opened exclusively
    finally:
        hold.close()
    code, _, err = _cli(capsys, "run", "--backend", "serial:", "--wbar", "1", "--abar", "0.2")
    assert code == 2 and "--backend: expected sim or serial:PORT" in err


@pytest.mark.parametrize(
    "sign,ar,expect_ok", [("1", None, True), ("-1", None, False), ("1", "0.35", False)]
)
def test_check_rig(emu_factory, capsys, tmp_path, sign, ar, expect_ok):
    rig = tmp_path / "rig.toml"
    extra = ["--ar", ar] if ar else []
    for _ in range(3):
        # a pulse answered late was applied a sample late: check-rig says so
        # (late_replies, a problem) and the measurement is repeated on a fresh rig
        write_rig(RigDescription(), rig)
        e = emu_factory("--speed", "4", "--sign", sign, "--zero-offset", "321", *extra)
        code, out, err = _cli(
            capsys, "check-rig", "--backend", f"serial:{e.path}", "--rig", str(rig), "--json"
        )
        d = json.loads(out)
        if d["late_replies"] == 0:
            break
        assert "late during the pulse" in err and code == 1
    assert d["late_replies"] == 0, "the host was late in every attempt"
    assert d["zero_count"] == 321 and d["still_counts"] <= 1
    assert d["ok"] is expect_ok and code == (0 if expect_ok else 1)
    true_ar = float(ar) if ar else RigDescription().a_r
    assert abs(d["a_r_estimate"]) == pytest.approx(true_ar, rel=0.05)
    assert (d["a_r_estimate"] > 0) is (sign == "1")
    text = rig.read_text()
    assert "zero_count = 321" in text and "[bringup]" in text
    if sign == "-1":
        assert "sign = -1" in text and "reversed" in err


def test_firmware_header_matches_the_protocol():
    assert (ROOT / "firmware" / "protocol.h").read_text() == firmware_header()


def test_firmware_builds(tmp_path):
    # Debian's AVR toolchain is installed by .ci/run; without it this fails.
    assert shutil.which("avr-gcc"), "avr-gcc not found: apt-get install gcc-avr avr-libc"
    r = subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), f"OUT={tmp_path}"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    hexfile = tmp_path / "interreality.hex"
    assert hexfile.read_text().startswith(":") and hexfile.stat().st_size > 1000
    size = (
        subprocess.run(
            ["avr-size", str(tmp_path / "interreality.elf")], capture_output=True, text=True
        )
        .stdout.splitlines()[1]
        .split()
    )
    assert int(size[0]) + int(size[1]) < 32 * 1024  # fits the ATmega328P's flash


def test_record_decay_on_the_emulator(emu_factory, capsys, tmp_path):
    e = emu_factory("--speed", "8", "--theta0", "0.3")
    code, out, err = _cli(
        capsys,
        "record-decay",
        "--backend",
        f"serial:{e.path}",
        "--max-overruns",
        "40",  # rig.late_reply_limit(8): the emulator's clock is 8 times real time
        "--duration",
        "8",
        "--out",
        str(tmp_path / "d.csv"),
        "--json",
    )
    assert code == 0, err
    df = pd.read_csv(tmp_path / "d.csv")
    assert df["theta_rad"].abs().max() == pytest.approx(0.3, abs=0.01)
    assert (df["drive_rad"] == 0).all()
    d = json.loads(out)
    assert d["release_s"] == 0.0  # started displaced: released when sampling starts
    assert json.loads((tmp_path / "d.json").read_text())["release_s"] == 0.0


def _first_response(make, n=30, k0=5, tries=3):
    """Send a drive step at sample k0; return the first sample where theta moved.

    ``make()`` starts an emulator at rest and returns its path. A reply the device
    counted late was applied a sample later than sent, which shifts the response
    by one: on a loaded machine such a measurement is repeated on a fresh
    emulator (at most ``tries`` times) rather than trusted.
    """
    for _ in range(tries):
        be = SerialBackend(make(), RigDescription(), timeout_s=1.0)
        be.open(dt_s=0.035)
        th = []
        for k in range(n):
            th.append(be.read_angle())
            be.write_drive(0.3 if k >= k0 else 0.0)
        late = be.late_replies
        be.close()
        if late == 0:
            break
    assert late == 0, "every measurement had a late reply"
    return int(np.nonzero(np.abs(np.array(th)) > 0)[0][0])


def test_emulator_actuator_delay(emu_factory):
    # The actuator follows the DAC d samples late: the response starts d samples later.
    # At twice real time (17.5 ms a sample) a loaded machine still answers in time.
    k_now = _first_response(lambda: emu_factory("--speed", "2").path)
    k_late = _first_response(lambda: emu_factory("--speed", "2", "--actuator-delay", "2").path)
    assert k_late - k_now == 2


def test_emulated_transient_matches_the_sim_backend(emu_factory, capsys, tmp_path):
    # With the actuator positioned at phi_0 before the clock starts, the emulated
    # run follows the simulated one from its first sample (same realism: encoder
    # counts and actuator delay); only the DAC's 12 bits differ.
    e = emu_factory("--speed", "8", "--actuator-delay", "1", "--ar", "0.25")
    code, out, err = _cli(
        capsys,
        "run",
        "--backend",
        f"serial:{e.path}",
        "--max-overruns",
        "40",  # rig.late_reply_limit(8)
        "--wbar",
        "1.0",
        "--abar",
        "0.25",
        "--ar",
        "0.25",
        "--duration",
        "6",
        "--out",
        str(tmp_path / "e.csv"),
        "--json",
    )
    assert code == 0, err
    d = json.loads(out)
    sim = run_experiment(
        RunSpec(
            LoopParameters.from_abar(1.0, 0.25, a_r=0.25),
            duration_s=6.0,
            sim=SimOptions(counts_per_rev=4096, actuator_delay_steps=1),
        ),
        tmp_path / "s.csv",
    )
    a = read_record(d["record"])["theta_rad"][:100]
    b = read_record(sim.record)["theta_rad"][:100]
    # the first 3.5 s (the growing transient) agree to the encoder's counts; later the
    # DAC's quantisation, amplified by the instability, makes them drift apart
    assert np.abs(a - b).max() < 0.02 * np.abs(b).max()


def test_a_stale_encoder_zero_is_caught_at_start(emu_factory, capsys, tmp_path):
    # the emulator's pendulum hangs at count 300 (0.46 rad of a 4096-count encoder from 0)
    e = emu_factory("--speed", "8", "--zero-offset", "300")
    stale = tmp_path / "stale.toml"
    write_rig(RigDescription(), stale)  # zero_count 0: stale
    args = ["run", "--backend", f"serial:{e.path}", "--wbar", "1", "--abar", "0.2"]
    code, _, err = _cli(capsys, *args, "--rig", str(stale), "--out", str(tmp_path / "s.csv"))
    assert code == 1 and "stale encoder zero" in err and "300 counts" in err
    assert not (tmp_path / "s.csv").exists()  # nothing recorded, no empty record left
    fresh = tmp_path / "fresh.toml"
    write_rig(RigDescription(zero_count=300), fresh)
    code, out, err = _cli(
        capsys, *args, "--rig", str(fresh), "--duration", "2", "--out", str(tmp_path / "f.csv")
    )
    assert code == 0, err
