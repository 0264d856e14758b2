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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from rig import (
    RigDescription,
    RunSpec,
    SimOptions,
    SweepSpec,
    campaign,
    late_reply_limit,
    parent_env,
    record_decay,
    run_experiment,
    wait_for_rest,
    write_rig,
)
from stability import LoopParameters, grid_axis

__all__ = [
    "EmulatedRig",
    "EmulatorProcess",
    "EmulatedExperiment",
    "EmulatedTongue",
    "run_emulated_experiment",
    "emulated_tongue",
]


#: Clock scale of the emulator when none is asked: the fastest with no late
#: reply in a 20 s run on this machine (benchmarks/bench_serial.py).
DEFAULT_SPEED = 16.0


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
    speed : float or None
        Clock scale of the emulator (device seconds per host second); None:
        `DEFAULT_SPEED` (the report uses its grids' speed then).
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
    noise_rad: float = 2.5e-4
    actuator_delay_steps: int = 1
    a_r: float = 0.364
    speed: float | None = None
    theta0_rad: float = 0.3
    seed: int = 1
    rig: RigDescription = field(default_factory=lambda: _lever_for(0.364))

    @property
    def clock_speed(self) -> float:
        """The emulator's clock scale: ``speed``, or `DEFAULT_SPEED`."""
        return DEFAULT_SPEED if self.speed is None else float(self.speed)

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
        floats = {
            "--beta": self.true_beta_per_s,
            "--fr": self.true_f_r_hz,
            "--quadratic": self.quadratic_per_rad,
            "--coulomb": self.coulomb_rad_per_s2,
            "--noise": self.noise_rad,
        }
        out = ["--rig", str(rig_file)]
        for flag, v in floats.items():
            out += [flag, repr(v)]
        out += ["--actuator-delay", str(self.actuator_delay_steps)]
        out += ["--theta0", repr(self.theta0_rad), "--speed", repr(self.clock_speed)]
        return [*out, "--seed", str(self.seed)]

    def to_dict(self) -> dict:
        """The truth, as the report states it."""
        d = asdict(self)
        d["rig"] = {
            "a_r": self.rig.a_r,
            "drive_limit_rad": self.rig.drive_limit_rad,
            "counts_per_rev": self.rig.counts_per_rev,
        }
        return d


def child_command(module: str, *args: str) -> list:
    """The command line of a child Python running ``module`` of the installed toolkit.

    ``-P`` (Python >= 3.11) keeps the current folder off the child's
    ``sys.path``: a folder holding a ``reports/`` package of its own does not
    get its code run. (``-I`` would also drop PYTHONPATH and user site
    packages, which an installation may need.)
    """
    return [sys.executable, "-P", "-m", module, *args]


class EmulatorProcess:
    """``interreality emulate`` as a subprocess; ``path`` is its device.

    Use as a context manager: the emulator is stopped (SIGTERM) on exit.

    Parameters
    ----------
    emulated : EmulatedRig or None
        The pendulum and rig to emulate; None: the emulator's own defaults
        (then ``args`` say everything).
    rig_file : str or Path, optional
        Where the rig file is written for the emulator (and for the record);
        needed with ``emulated``.
    args : sequence of str
        More arguments of ``interreality emulate``, after those of ``emulated``
        (``("--speed", "4")``, ``("--rig", path)``).
    """

    def __init__(self, emulated: EmulatedRig | None = None, rig_file=None, *, args=()):
        self.emulated = emulated
        own = []
        self.rig_file = None
        if emulated is not None:
            if rig_file is None:
                raise ValueError("rig_file: expected a path for the emulated rig's file")
            self.rig_file = write_rig(emulated.rig, rig_file)
            own = emulated.emulate_args(self.rig_file)
        self.args = ["interreality", "emulate", *own, *(str(a) for a in args)]
        self.proc = subprocess.Popen(
            child_command("reports.cli", *self.args[1:]),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=parent_env(),  # it ends when this process does, even killed (rig.parent)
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


@dataclass(frozen=True)
class EmulatedExperiment:
    """What `run_emulated_experiment` recorded (paths), and the commands that redo it.

    Attributes
    ----------
    decay : str
        Free-decay record through the serial backend.
    runs : list of str
        Coupled-run records through the serial backend (the Fig. 2 points).
    response : str
        Campaign store along the response line (serial backend).
    commands : dict
        name -> the ``interreality`` command line of each step.
    clock_speed : float
        The emulator's clock scale at the end (lower than asked when the host
        did not keep up).
    slowdowns : list of str
        Each time the clock was slowed, and why.
    """

    decay: str
    runs: list
    response: str
    commands: dict
    clock_speed: float = DEFAULT_SPEED
    slowdowns: list = field(default_factory=list)


def _grid_text(g) -> str:
    return f"{g[0]:g}:{g[1]:g}:{g[2]}"


#: Slowest emulator clock the main job falls back to (real time).
MIN_SPEED = 1.0

#: Fraction of late replies in a step above which the next steps run at half the clock.
LATE_FRACTION = 0.02


class _AdaptiveEmulator:
    """The emulator of the main job, restarted at half its clock when the host falls behind.

    Each serial step runs through `step`: a step that fails (the device's
    watchdog, too many late replies, no reply) is retried on an emulator at
    half the clock, down to `MIN_SPEED`; a step that succeeds with more than
    `LATE_FRACTION` late replies slows the clock for the steps after it.
    """

    def __init__(self, emulated: EmulatedRig, rig_file, emulator=None, say=None):
        self.emulated = emulated
        self.rig_file = rig_file
        self.emu = emulator if emulator is not None else EmulatorProcess(emulated, rig_file)
        self.say = say or (lambda m: None)
        self.slowdowns: list[str] = []

    @property
    def speed(self) -> float:
        return self.emu.emulated.clock_speed

    @property
    def port(self) -> str:
        return self.emu.path

    def slow_down(self, why: str) -> bool:
        """Restart the emulator at half the clock; False when already at `MIN_SPEED`."""
        old = self.speed
        if old <= MIN_SPEED:
            return False
        new = max(MIN_SPEED, old / 2)
        note = f"the host did not keep up at x{old:g} ({why}); clock slowed to x{new:g}"
        self.slowdowns.append(note)
        self.say(note)
        self.emu.stop()
        self.emu = EmulatorProcess(replace(self.emu.emulated, speed=new), self.rig_file)
        return True

    def step(self, fn):
        """``fn(port)`` with retries at slower clocks; its result."""
        from rig import RigFault

        while True:
            try:
                out = fn(self.port)
            except (RigFault, TimeoutError, RuntimeError, ConnectionError) as exc:
                why = " ".join(str(exc).split())[:160]
                if not self.slow_down(why):
                    raise
                continue
            timing = getattr(getattr(out, "result", None), "timing", None)
            steps = getattr(getattr(out, "result", None), "steps", 0) or 0
            if timing is not None and steps and timing.overruns > LATE_FRACTION * steps:
                self.slow_down(f"{timing.overruns} late replies in {steps} samples")
            return out

    def stop(self) -> None:
        self.emu.stop()


def run_emulated_experiment(
    emulated: EmulatedRig,
    base: LoopParameters,
    folder,
    *,
    points,
    response_abar: float,
    response_wbar,
    decay_s: float,
    duration_s: float,
    phi0_rad: float,
    campaign_duration_s: float | None = None,
    log=None,
    emulator: EmulatorProcess | None = None,
) -> EmulatedExperiment:
    """The experiment of the main job, as hardware would run it, on the emulator.

    A free decay, coupled runs at ``points`` and a response campaign go
    through the serial backend to the emulator (a subprocess on a
    pseudo-terminal at ``emulated.clock_speed`` times real time). The grid
    campaign on the sim backend with the same realism is `emulated_tongue`.
    The host is watched as it goes: a step the host could not keep up with
    (a device fault, a watchdog stop) is redone on an emulator at half the
    clock, and a step with many late replies slows the clock for the rest
    (`_AdaptiveEmulator`), down to real time before giving up.

    Parameters
    ----------
    emulated : EmulatedRig
    base : LoopParameters
        Nominal beta, f_r, dt of the loop (the virtual pendulum's and the
        theory's); the emulated pendulum's truth is ``emulated``'s.
    folder : str or Path
        Where the records, stores and the rig file go.
    points : sequence of (wbar, abar)
        Coupled runs through the serial backend.
    response_abar : float
    response_wbar : (start, stop, count)
        Grid of the response campaign.
    decay_s, duration_s, phi0_rad : float
        Length of the decay [s], of each coupled run [s], initial virtual angle [rad].
    campaign_duration_s : float, optional
        Length of each run of the response campaign [s] (default ``duration_s``).
    log : callable, optional
        ``log(message)`` before each step.
    emulator : EmulatorProcess, optional
        One already started (its rig file in ``folder``), so that its
        start-up overlaps other work; it is stopped here either way.

    Returns
    -------
    EmulatedExperiment

    Raises
    ------
    rig.RigFault, TimeoutError, RuntimeError
        A step still failed with the emulator at real time.
    """
    say = log or (lambda m: None)
    run_s = duration_s if campaign_duration_s is None else campaign_duration_s
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rig = emulated.rig
    a_r = rig.a_r
    rig_file = folder / "rig.toml"
    ad = _AdaptiveEmulator(emulated, rig_file, emulator, say)
    rig_file = ad.emu.rig_file
    cmds = {}
    runs = []
    common = f"--backend serial:PORT --rig {rig_file}"

    def late() -> int:  # the host's stalls, scaled to the clock the emulator runs at now
        return late_reply_limit(ad.speed)

    def limits() -> str:
        return f"--max-overruns {late()}"

    def serial_spec(port, params, seconds, phi0):
        return RunSpec(
            params,
            seconds,
            phi0,
            backend=f"serial:{port}",
            rig=rig,
            drive_limit_rad=rig.drive_limit_rad,
            max_overruns=late(),
            sources={"a_r": "rig"},
        )

    try:
        say(f"emulated decay ({decay_s:g} s at x{ad.speed:g}) on {ad.port}")
        decay = folder / "decay.csv"
        free = base.replace(wbar=1.0, a_v=0.0, a_r=0.0)
        ad.step(lambda port: record_decay(serial_spec(port, free, decay_s, 0.0), decay, force=True))
        cmds["decay"] = (
            f"interreality record-decay {common} {limits()} --duration {decay_s:g} --json"
        )
        for w, a in points:
            say(f"emulated run at wbar = {w:g}, abar = {a:g} (x{ad.speed:g})")
            path = folder / f"run-w{w:g}-a{a:g}.csv"
            params = base.replace(wbar=float(w), a_v=a * a / a_r, a_r=a_r)

            def one_run(port, params=params, path=path):
                wait_for_rest(port, rig, base.dt_s)
                return run_experiment(
                    serial_spec(port, params, duration_s, phi0_rad), path, force=True
                )

            ad.step(one_run)
            runs.append(str(path))
            cmds[f"run w{w:g} a{a:g}"] = (
                f"interreality run {common} {limits()} --wbar {w:g} --abar {a:g} --json"
            )
        resp = folder / "response.zarr"
        say(
            f"emulated response campaign at abar = {response_abar:g}, wbar {response_wbar} "
            f"(x{ad.speed:g})"
        )
        spec = SweepSpec(
            grid_axis(*response_wbar[:2], int(response_wbar[2])),
            np.array([response_abar]),
            base,
            a_r,
            run_s,
            phi0_rad,
            sources={"a_r": "rig"},
        )
        ad.step(
            lambda port: campaign(
                spec, f"serial:{port}", rig, resp, force=True, max_overruns=late()
            )
        )
        cmds["response"] = (
            f"interreality sweep {common} {limits()} --wbar {_grid_text(response_wbar)} "
            f"--abar {response_abar:g} --duration {run_s:g} --json"
        )
        cmds = {"emulate": " ".join(ad.emu.args) + " &  # prints its device, PORT", **cmds}
    finally:
        ad.stop()
    return EmulatedExperiment(str(decay), runs, str(resp), cmds, ad.speed, ad.slowdowns)


@dataclass(frozen=True)
class EmulatedTongue:
    """The emulated tongue's store and the command that redoes it."""

    path: str
    command: str


def emulated_tongue(
    emulated: EmulatedRig, base: LoopParameters, folder, *, wbar, abar, duration_s, phi0_rad
) -> EmulatedTongue:
    """The experimental tongue on the sim backend with the emulated pendulum's realism.

    A campaign (`rig.campaign`) over the grid ``wbar`` x ``abar`` (each
    (start, stop, count)) with a_r fixed by the emulated rig's lever; every
    run's record is kept. It needs no emulator, so it may run beside one.

    Returns
    -------
    EmulatedTongue
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rig = emulated.rig
    rig_file = folder / "rig.toml"
    if not rig_file.exists():
        write_rig(rig, rig_file)
    tongue = folder / "tongue.zarr"
    spec = SweepSpec(
        grid_axis(*wbar[:2], int(wbar[2])),
        grid_axis(*abar[:2], int(abar[2])),
        base,
        rig.a_r,
        duration_s,
        phi0_rad,
        sources={"a_r": "rig"},
    )
    o = emulated.sim_options()
    campaign(spec, "sim", rig, tongue, sim=o, force=True)
    cmd = (
        f"interreality sweep --rig {rig_file} --wbar {_grid_text(wbar)} "
        f"--abar {_grid_text(abar)} --duration {duration_s:g} "
        f"--counts-per-rev {o.counts_per_rev} "
        f"--noise {o.noise_rad!r} --actuator-delay {o.actuator_delay_steps} "
        f"--quadratic {o.quadratic_per_rad!r} --coulomb {o.coulomb_rad_per_s2!r} "
        f"--true-beta {o.true_beta_per_s!r} --true-fr {o.true_f_r_hz!r} --seed {o.seed} "
        "--json"
    )
    return EmulatedTongue(str(tongue), cmd)
