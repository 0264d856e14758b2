"""The ``serial`` backend: a microcontroller on a serial port (pyserial).

Device-clocked pacing: the device's timer sets the sample instants and sends
``S seq t_us count late``; `read_angle` waits for that line, `write_drive`
answers ``D seq code`` at once. A reply that reaches the device after its
next sample is counted by the device (the ``late`` field) and reported, never
hidden; the loop stops a run with more consecutive ones than its
``max_overruns``. Drift is the device's clock against the host's. The
handshake (HELLO repeated while a board boots) checks the protocol version,
the clock scale and default period against the protocol's ranges
(``clock_range``, ``dt_us_range``), and the counts per revolution and the
DAC's zero and largest codes against the rig file.

Faults (port missing or busy, no or wrong handshake, malformed lines, the
device vanishing, a silent device) raise `BackendError` with one line that
says what happened; the loop then puts the drive at zero and keeps the
record.
"""

from __future__ import annotations

import time

import serial

from .backends import Backend, BackendError
from .description import RigDescription
from .protocol import ProtocolError, format_line, parse, spec

__all__ = ["SerialBackend"]


class _Silent(BackendError):
    """No line from the device within the time allowed."""


#: Whole turns from the zero accepted (beyond: a bad count, not a pendulum).
MAX_TURNS = 256

#: A coupled run starts with the pendulum hanging at rest: an encoder count further
#: than this from the rig file's zero_count (whole turns aside) is a stale zero [rad].
ZERO_TOLERANCE_RAD = 0.05


class SerialBackend(Backend):
    """A serial device speaking the protocol of ``rig/protocol.json``.

    Parameters
    ----------
    port : str
        Device path (/dev/ttyUSB0, or the emulator's pty).
    rig : RigDescription
        Encoder zero and resolution, DAC codes, drive sign.
    timeout_s : float
        How long to wait for the handshake and for each sample beyond its
        expected time [s].
    """

    name = "serial"
    device_clocked = True

    def __init__(self, port: str, rig: RigDescription | None = None, *, timeout_s: float = 2.0):
        super().__init__()
        self.port = port
        self.rig = rig or RigDescription()
        #: Check the first sample against the rig's zero_count (`ZERO_TOLERANCE_RAD`);
        #: set by a coupled run, whose pendulum hangs at rest when it starts [rad], or None.
        self.zero_check_rad: float | None = None
        self.timeout_s = float(timeout_s)
        self._ser = None
        self.handshake = None
        self.clock_scale = 1.0
        self.seq = None
        self.t_us = None
        self.sample_arrival = None
        self.late_replies = 0
        self._buf = b""
        self._turns = None
        self._last_count = None

    # -- low level ------------------------------------------------------------
    def connect(self) -> dict:
        """Open the port and check the handshake; returns its fields."""
        try:
            self._ser = serial.Serial(self.port, spec()["baud"], timeout=0.05, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            msg = str(exc).split(":")[0] if "could not open" in str(exc) else str(exc)
            raise BackendError(
                f"serial: cannot open {self.port} ({msg}); expected an existing, free serial device"
            ) from exc
        self._ser.reset_input_buffer()
        m = self._hello()
        f = m.fields
        if f["version"] != spec()["version"]:
            raise BackendError(
                f"serial: {self.port} speaks protocol version "
                f"{f['version']}; expected {spec()['version']}"
            )
        self._check_handshake(f)
        self.handshake = dict(f)
        self.clock_scale = f["clock"] / 1000.0
        return self.handshake

    def _hello(self):
        """Send HELLO until the device answers, within ``timeout_s``.

        A board that resets when its port is opened (an Arduino's DTR line)
        misses what arrives while it boots; HELLO has no effect on the device's
        state, so it is repeated (every 0.25 s) rather than waited for once.
        """
        deadline = time.perf_counter() + self.timeout_s
        while True:
            self._send(format_line("HELLO", spec()["version"]))
            wait = min(0.25, max(0.0, deadline - time.perf_counter()))
            try:
                return self._expect("IRR", wait, what="the handshake")
            except _Silent:
                if time.perf_counter() >= deadline:
                    raise BackendError(
                        f"serial: no answer to the handshake from {self.port} within "
                        f"{self.timeout_s:g} s; expected a device speaking protocol "
                        f"{spec()['name']} {spec()['version']}"
                    ) from None

    def _check_handshake(self, f: dict) -> None:
        """Refuse a handshake whose values the host cannot run with safely."""
        lo, hi = spec()["clock_range"]
        if not lo <= f["clock"] <= hi:
            raise BackendError(
                f"serial: {self.port} announces a clock scale of {f['clock']} (x1000); "
                f"expected {lo} to {hi} (x{lo / 1000:g} to x{hi / 1000:g} real time)"
            )
        lo, hi = spec()["dt_us_range"]
        if not lo <= f["dt_us"] <= hi:
            raise BackendError(
                f"serial: {self.port} announces a default period of {f['dt_us']} us; "
                f"expected {lo} to {hi} us"
            )
        if f["cpr"] != self.rig.counts_per_rev:
            raise BackendError(
                f"serial: the device counts {f['cpr']} per revolution, the "
                f"rig file says {self.rig.counts_per_rev}"
            )
        if (f["dac_zero"], f["dac_max"]) != (self.rig.dac_zero_code, self.rig.dac_max_code):
            # the zero-drive code is what the watchdog and every safe state send
            raise BackendError(
                f"serial: the device's DAC has zero code {f['dac_zero']} and largest code "
                f"{f['dac_max']}, the rig file says {self.rig.dac_zero_code} and "
                f"{self.rig.dac_max_code}"
            )

    def _send(self, data: bytes) -> None:
        try:
            self._ser.write(data)
            self._ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise BackendError(f"serial: {self.port} vanished ({exc})") from exc

    def _line(self, deadline: float) -> bytes | None:
        while b"\n" not in self._buf:
            if time.perf_counter() > deadline:
                return None
            try:
                chunk = self._ser.read(self._ser.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise BackendError(f"serial: {self.port} vanished ({exc})") from exc
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line + b"\n"

    def _expect(self, command: str, timeout: float, what: str):
        deadline = time.perf_counter() + timeout
        while True:
            line = self._line(deadline)
            if line is None:
                raise _Silent(
                    f"serial: no answer to {what} from {self.port} within "
                    f"{timeout:g} s; expected a device speaking protocol "
                    f"{spec()['name']} {spec()['version']}"
                )
            try:
                m = parse(line, "device_to_host")
            except ProtocolError as exc:
                raise BackendError(f"serial: malformed line from {self.port}: {exc}") from exc
            if m.command == command:
                return m
            if m.command == "W":
                raise BackendError(
                    f"serial: the device's watchdog stopped it at sample "
                    f"{m.fields['seq']} (no drive commands)"
                )
            if m.command == "E":
                raise BackendError(
                    f"serial: the device reports error {m.fields['code']} "
                    f"({spec()['errors'].get(str(m.fields['code']), '?')})"
                )

    def ping(self, token: int) -> float:
        """Round-trip time of a PING [s]."""
        t = time.perf_counter()
        self._send(format_line("PING", token))
        m = self._expect("PONG", self.timeout_s, what="PING")
        if m.fields["token"] != token:
            raise BackendError(f"serial: PONG {m.fields['token']} for PING {token}")
        return time.perf_counter() - t

    # -- Backend ----------------------------------------------------------------
    def _open(self, *, initial_drive: float, dt_s: float) -> None:
        dt_us = int(round(dt_s * 1e6))
        lo, hi = spec()["dt_us_range"]
        if not lo <= dt_us <= hi:
            raise BackendError(
                f"serial: a loop period of {dt_s:g} s is outside what the device accepts "
                f"({lo / 1e6:g} to {hi / 1e6:g} s)"
            )
        if self._ser is None:
            self.connect()
        self._dt = dt_s
        self._send(format_line("START", dt_us))
        self._expect("OK", self.timeout_s, what="START")
        self.seq = None
        self._turns = None
        self._last_count = None
        if initial_drive != 0.0:
            self._preposition(initial_drive)

    def _preposition(
        self, drive: float, ramp_s: float = 1.0, still_s: float = 1.0, timeout_s: float = 60.0
    ) -> None:
        """Ramp the actuator to the loop's initial drive and wait for rest.

        The loop starts from the history drive_-1 = drive_-2 = phi_0 (the
        actuator already at phi_0, the paper's convention); a real actuator
        starts at zero, so it is moved there first, smoothly (raised cosine
        over ``ramp_s``), and the run starts once the encoder has been still
        to one count for ``still_s`` (device time).
        """
        import math as _m

        n_ramp = max(1, int(round(ramp_s / self._dt)))
        n_still = max(3, int(round(still_s / self._dt)))
        counts = []
        k = 0
        while True:
            th = self._read()
            frac = min(1.0, k / n_ramp)
            self._write(drive * 0.5 * (1.0 - _m.cos(_m.pi * frac)))
            counts.append(round(th / self.rig.resolution_rad))
            k += 1
            if (
                k > n_ramp
                and len(counts) >= n_still
                and max(counts[-n_still:]) - min(counts[-n_still:]) <= 1
            ):
                return
            if k * self._dt > timeout_s:
                raise BackendError(
                    f"serial: the pendulum did not come to rest within "
                    f"{timeout_s:g} s after positioning the actuator"
                )

    def _read(self) -> float:
        wait = self.timeout_s + self._dt / self.clock_scale
        m = self._expect("S", wait, what="sampling")
        f = m.fields
        if self.seq is not None and f["seq"] != self.seq + 1:
            raise BackendError(f"serial: sample {f['seq']} after {self.seq} (lost samples)")
        self.seq = f["seq"]
        self.t_us = f["t_us"]
        self.late_replies = f["late"]
        self.sample_arrival = time.perf_counter()
        cpr = self.rig.counts_per_rev
        if self._turns is None:
            # the pendulum hangs at rest when sampling starts: whole turns counted by the
            # encoder before (a run that went over the top) are history, not angle
            turns = round((f["count"] - self.rig.zero_count) / cpr)
            if abs(turns) > MAX_TURNS:
                raise BackendError(f"serial: encoder count {f['count']} out of range")
            off = f["count"] - turns * cpr - self.rig.zero_count
            tol = self.zero_check_rad
            if tol is not None and abs(off) * self.rig.resolution_rad > tol:
                raise BackendError(
                    f"serial: stale encoder zero: at rest the device reads {f['count']} "
                    f"counts, {off} from the rig file's zero_count {self.rig.zero_count} "
                    f"({off * self.rig.resolution_rad:.3g} rad, more than {tol:g}); let the "
                    "pendulum hang still and run interreality check-rig --rig FILE to "
                    "measure the zero again"
                )
            self._turns = turns
        count = f["count"] - self._turns * cpr
        jump = None if self._last_count is None else abs(count - self._last_count)
        if abs(count - self.rig.zero_count) > MAX_TURNS * cpr or (jump or 0) > cpr // 4:
            # a pendulum may spin (a runaway goes over the top, turn after turn),
            # but it cannot move a quarter turn in one sample
            raise BackendError(f"serial: encoder count {f['count']} out of range")
        self._last_count = count
        return self.rig.angle(count)

    def _write(self, drive: float) -> None:
        self._send(format_line("D", self.seq, self.rig.code(drive)))

    @property
    def drive_limit_rad(self) -> float:
        """The rig's largest |drive| [rad] (its DAC range and actuator travel)."""
        return self.rig.drive_limit_rad

    def _safe(self) -> None:
        if self._ser is None:
            return
        try:
            if self.seq is not None:
                self._ser.write(format_line("D", self.seq, self.rig.dac_zero_code))
            self._ser.write(format_line("STOP"))
            self._ser.flush()
        except (serial.SerialException, OSError):
            pass  # the device is gone; its watchdog zeroes the DAC

    def _close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
            self._ser = None

    def warm_up(self) -> None:
        pass

    @property
    def resolution_rad(self):
        return self.rig.resolution_rad

    def info(self) -> dict:
        return {
            "backend": "serial",
            "port": self.port,
            "handshake": self.handshake,
            "clock_scale": self.clock_scale,
        }
