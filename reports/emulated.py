"""The emulated experiment of the main job: a rig whose pendulum is not quite nominal.

`EmulatedRig` describes the device and the pendulum inside the emulator:
encoder and DAC of a rig file (quantisation), measurement noise, an
actuator one sample late, friction beyond linear damping, and a true beta
and f_r that differ a little from the nominal ones, as a real pendulum's
would. `EmulatorProcess` runs ``interreality emulate`` with it as a
subprocess on a pseudo-terminal, at an accelerated clock, so that the
serial backend drives it as it would drive hardware.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import asdict, dataclass, field

from rig import RigDescription, SimOptions, write_rig

__all__ = ["EmulatedRig", "EmulatorProcess"]


def _lever_for(a_r: float) -> RigDescription:
    """The default rig with its pendulum arm lengthened to give coupling a_r."""
    base = RigDescription()
    return base.replace(pendulum_arm_m=base.pendulum_arm_m * a_r / base.a_r, travel_m=0.05)


@dataclass(frozen=True)
class EmulatedRig:
    """The emulated rig and its pendulum's truth.

    Attributes
    ----------
    true_beta_per_s : float
        Linear damping of the emulated pendulum [1/s] (nominal: the paper's 0.45).
    true_f_r_hz : float
        Its natural frequency [Hz] (nominal 1.57).
    quadratic_per_rad : float
        Quadratic (air) damping [1/rad].
    coulomb_rad_per_s2 : float
        Coulomb (pivot) friction [rad/s^2].
    noise_rad : float
        Encoder noise, standard deviation [rad].
    actuator_delay_steps : int
        The actuator follows the DAC this many samples late.
    a_r : float
        Coupling of the lever (the rig file's arm is chosen to give it).
    speed : float
        Clock scale of the emulator (device seconds per host second).
    theta0_rad : float
        Angle from which the pendulum is released for the decay [rad].
    seed : int
        Seed of the noise.
    rig : RigDescription
        Encoder (4096 counts per revolution), 12-bit DAC, lever.
    """

    true_beta_per_s: float = 0.48
    true_f_r_hz: float = 1.55
    quadratic_per_rad: float = 0.02
    coulomb_rad_per_s2: float = 0.005
    noise_rad: float = 7e-4
    actuator_delay_steps: int = 1
    a_r: float = 0.364
    speed: float = 16.0
    theta0_rad: float = 0.3
    seed: int = 1
    rig: RigDescription = field(default_factory=lambda: _lever_for(0.364))

    def sim_options(self) -> SimOptions:
        """The same pendulum as realism options of the sim backend."""
        return SimOptions(
            counts_per_rev=self.rig.counts_per_rev,
            noise_rad=self.noise_rad,
            actuator_delay_steps=self.actuator_delay_steps,
            quadratic_per_rad=self.quadratic_per_rad,
            coulomb_rad_per_s2=self.coulomb_rad_per_s2,
            true_beta_per_s=self.true_beta_per_s,
            true_f_r_hz=self.true_f_r_hz,
            seed=self.seed,
        )

    def emulate_args(self, rig_file) -> list[str]:
        """Arguments of ``interreality emulate`` for this pendulum."""
        return [
            "--rig",
            str(rig_file),
            "--beta",
            repr(self.true_beta_per_s),
            "--fr",
            repr(self.true_f_r_hz),
            "--quadratic",
            repr(self.quadratic_per_rad),
            "--coulomb",
            repr(self.coulomb_rad_per_s2),
            "--noise",
            repr(self.noise_rad),
            "--actuator-delay",
            str(self.actuator_delay_steps),
            "--theta0",
            repr(self.theta0_rad),
            "--speed",
            repr(self.speed),
            "--seed",
            str(self.seed),
        ]

    def to_dict(self) -> dict:
        """The truth, as the report states it."""
        d = asdict(self)
        d["rig"] = {"a_r": self.rig.a_r, "drive_limit_rad": self.rig.drive_limit_rad}
        return d


class EmulatorProcess:
    """``interreality emulate`` as a subprocess; ``path`` is its device.

    Use as a context manager: the emulator is stopped (SIGTERM) on exit.

    Parameters
    ----------
    emulated : EmulatedRig
    rig_file : str or Path
        Where the rig file is written for the emulator (and for the record).
    """

    def __init__(self, emulated: EmulatedRig, rig_file):
        self.emulated = emulated
        self.rig_file = write_rig(emulated.rig, rig_file)
        self.args = ["interreality", "emulate", *emulated.emulate_args(self.rig_file)]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "reports.cli", *self.args[1:]],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._path = None

    @property
    def path(self) -> str:
        """The device path (waits for the emulator to announce it)."""
        if self._path is None:
            first = self.proc.stdout.readline()
            if not first:
                err = (self.proc.stderr.read() or "").strip().splitlines()
                raise RuntimeError("emulator: did not start" + (f" ({err[-1]})" if err else ""))
            self._path = first.split()[-1]
        return self._path

    def stop(self) -> None:
        """Stop the emulator (SIGTERM: SIGINT is ignored in background jobs)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
