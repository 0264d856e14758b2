"""The built AVR firmware, executed: simavr runs firmware/interreality.elf on an
ATmega328P inside firmware/sim/irr_board.c, which bridges its UART to a
pseudo-terminal, turns a scripted quadrature encoder on pins D2/D3 and logs
the MCP4725 DAC's I2C writes. The host's serial backend talks to it as to an
Arduino on /dev/ttyACM0.

simavr does not keep pace with the wall clock (on this shared machine it runs
at about half of real time; the board never lets it run ahead), so these
tests assert behaviour: the handshake, whole encoder counts that follow the
script, every drive command reaching the DAC as the code the rig file maps it
to, and the firmware's watchdog zeroing the DAC. Never lateness or drift.
"""

import json
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import cli, emulator

from rig import BackendError, RigDescription, SerialBackend, read_record, spec

ROOT = Path(__file__).resolve().parents[1]

#: the board's encoder script (irr_board --ampl --period): a triangle wave of
#: AMPL counts and PERIOD s of device time, restarted at each START
AMPL, PERIOD = 200, 2.0


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """The firmware (avr-gcc) and the simavr board (gcc), built once."""
    assert shutil.which("avr-gcc"), "avr-gcc not found: apt-get install gcc-avr avr-libc"
    assert Path("/usr/include/simavr/sim_avr.h").exists(), (
        "simavr headers not found: apt-get install simavr libsimavr-dev libsimavrparts1"
    )
    out = tmp_path_factory.mktemp("firmware")
    r = subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), f"OUT={out}", "sim"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    return out


class Board:
    """irr_board running the firmware; .path is its pty, .dac() its DAC writes so far."""

    def __init__(self, build: Path, log: Path):
        self.log = log
        self.proc = subprocess.Popen(
            [str(build / "irr_board"), str(build / "interreality.elf"), "--dac-log", str(log)]
            + ["--ampl", str(AMPL), "--period", str(PERIOD)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.path = None
        for line in self.proc.stdout:  # simavr prints what it loaded first
            if line.startswith("pty "):
                self.path = line.split()[1]
                break
        assert self.path, self.proc.stderr.read()

    def dac(self, at_least: int = 0, timeout_s: float = 20.0) -> list[int]:
        """DAC codes written so far (waiting for ``at_least`` of them)."""
        t = time.monotonic()
        while True:
            codes = [int(x.split()[1]) for x in self.log.read_text().splitlines()]
            if len(codes) >= at_least or time.monotonic() - t > timeout_s:
                return codes
            time.sleep(0.05)

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(10)
        finally:
            self.proc.stdout.close()
            self.proc.stderr.close()


@pytest.fixture
def board(build, tmp_path):
    b = Board(build, tmp_path / "dac.log")
    yield b
    assert b.stop() == 0, "the firmware crashed under simavr"


def _triangle(t_s: np.ndarray) -> np.ndarray:
    """The board's script: 0 -> +AMPL -> 0 -> -AMPL -> 0 over PERIOD [counts]."""
    u = np.mod(t_s / PERIOD, 1.0)
    tri = np.where(u < 0.25, 4 * u, np.where(u < 0.75, 2 - 4 * u, 4 * u - 4))
    return np.rint(AMPL * tri)


def test_handshake_with_the_firmware(board):
    be = SerialBackend(board.path, RigDescription(), timeout_s=5.0)
    # the firmware's constants (firmware/interreality.c, firmware/README.md)
    assert be.connect() == {
        "version": spec()["version"],
        "cpr": 4096,
        "dt_us": 35000,
        "clock": 1000,
        "dac_zero": 2048,
        "dac_max": 4095,
    }
    assert be.clock_scale == 1.0
    be.ping(12345)  # PONG with the same token, or BackendError
    be.close()
    assert board.dac(1)[0] == 2048  # main() puts the DAC at zero drive before anything


def test_coupled_run_on_the_firmware(board, capsys, tmp_path):
    rig = RigDescription()
    # phi0 = 0: the actuator starts at zero, so no positioning before the clock
    code, out, err = cli(
        capsys,
        "run",
        "--backend",
        f"serial:{board.path}",
        "--wbar",
        "1",
        "--abar",
        "0.3",
        "--phi0",
        "0",
        "--duration",
        "2",
        "--out",
        str(tmp_path / "r.csv"),
        "--json",
    )
    assert code == 0, err
    d = json.loads(out)
    n = d["steps"]
    assert n == round(2 / 0.035)
    rec = read_record(d["record"])
    raw = rec["theta_rad"] / rig.resolution_rad
    # whole encoder counts, decoded by the firmware's x4 table from the board's edges
    # (the record's decimal text keeps theta to far better than 1e-6 of a count)
    assert np.abs(raw - np.rint(raw)).max() < 1e-6
    counts = np.rint(raw)
    # sample k is taken k dt after START (device time), within the ~1 ms the START line
    # takes to reach the firmware: at 4 AMPL / PERIOD = 400 counts/s, one count
    expected = _triangle(np.arange(n) * 0.035)
    assert np.abs(counts - expected).max() <= 1
    assert counts.max() > 0.9 * AMPL and counts.min() < -0.9 * AMPL  # both directions
    # every drive command reached the DAC as the rig's code for it, in order, between
    # the boot's zero and the safe state's D at zero and STOP
    sent = [rig.code(x) for x in rec["drive_rad"]]
    assert len(set(sent)) > 10  # the loop did drive
    assert board.dac(n + 3) == [2048, *sent, 2048, 2048]
    meta = json.loads((tmp_path / "r.json").read_text())
    assert meta["stopped"] == "completed" and meta["final_drive"] == 0.0


def test_firmware_watchdog_zeroes_the_drive(board):
    rig = RigDescription()
    be = SerialBackend(board.path, rig, timeout_s=5.0)
    be.open(dt_s=0.035)
    for _ in range(3):  # samples 0, 1, 2 answered
        be.read_angle()
        be.write_drive(0.2)
    k = spec()["watchdog_samples"]
    with pytest.raises(BackendError, match=f"watchdog stopped it at sample {2 + 1 + k}"):
        # the host goes silent: samples 3 .. 7 unanswered, then W 8 (firmware's sample())
        for _ in range(k + 2):
            be.read_angle()
    # the DAC went back to its zero code before the W line left the firmware
    assert board.dac(5) == [2048, rig.code(0.2), rig.code(0.2), rig.code(0.2), 2048]
    be.close()


#: lines whose replies do not depend on time: the emulator must answer as the firmware
CONFORMANCE = [
    b"HELLO 1\n",
    b"PING 42\n",
    b"D 0 2100\n",  # before START: E 3 (not started)
    b"START 500\n",  # below 1000 us: E 2
    b"START 300000\n",  # above 250000 us: E 2
    b"START 0\n",
    b"FOO\n",  # E 1
    b"ZERO\n",
    b"STOP\n",
]


def _replies(path: str, lines) -> list[bytes]:
    import serial

    s = serial.Serial(path, spec()["baud"], timeout=0.05)
    out = []
    try:
        time.sleep(0.2)  # a board boots before it listens
        s.reset_input_buffer()
        for line in lines:
            s.write(line)
            t = time.monotonic()
            buf = b""
            while not buf.endswith(b"\n") and time.monotonic() - t < 10:
                buf += s.read(64)
            out.append(buf)
    finally:
        s.close()
    return out


def test_emulator_answers_as_the_firmware(board):

    firmware = _replies(board.path, CONFORMANCE)
    with emulator() as emu:
        emulated = _replies(emu.path, CONFORMANCE)
        assert emu.proc.poll() is None  # START 0 did not kill it
    assert firmware[0] == b"IRR 1 4096 35000 1000 2048 4095\n"
    assert firmware[2:7] == [b"E 3\n", b"E 2\n", b"E 2\n", b"E 2\n", b"E 1\n"]
    assert emulated == firmware
