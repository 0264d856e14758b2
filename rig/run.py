"""The rig's jobs: one coupled run (`run_experiment`) and a free decay (`record_decay`).

Both write a record (`rig.record`) as they go, to the file given as ``out``
(the command line gives ``runs/<time>-run.csv``, `default_record_path`),
and return a `RunOutcome`. Without ``out`` nothing is left on disk: the
record is written to a temporary folder, read back into
``RunOutcome.data`` and removed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from stability import (
    PAPER,
    LoopParameters,
    ModelParameters,
    ResultDisplay,
    default_output_path,
    provenance,
)
from stability.records import (
    RecordData,
    RunRecord,
    read_record,
    release_time,
    sidecar_path,
    update_sidecar,
)

from .backends import SimOptions
from .classify import ClassifierConfig
from .loop import LoopConfig, LoopResult, RigFault, run_loop
from .registry import make_backend

__all__ = [
    "RunSpec",
    "RunOutcome",
    "run_experiment",
    "record_decay",
    "default_record_path",
    "n_steps_for",
    "run_text",
]


def n_steps_for(duration_s: float, dt_s: float) -> int:
    """round(duration / dt), the number of loop steps (at least 1)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration: expected a number > 0, found {duration_s!r}")
    steps = duration_s / dt_s
    if not steps <= MAX_STEPS:
        raise ValueError(
            f"duration: {duration_s!r} s is {steps:.3g} steps of {dt_s:g} s; expected at most "
            f"{MAX_STEPS} steps"
        )
    return max(1, int(round(steps)))


#: Most loop steps of one run (2**31: 2.4 years at dt = 35 ms).
MAX_STEPS = 2**31


def default_record_path(kind: str, folder: str | Path = "runs") -> Path:
    """runs/YYYYmmdd-HHMMSS[-k]-KIND.csv, a name not yet taken (nor its sidecar)."""
    return default_output_path(folder, kind, ".csv", companions=(sidecar_path,))


_GIVEN = object()  # a RunSpec argument not given: the LoopConfig's (or its default)


def _from_loop(name: str, doc: str) -> property:
    """A read-only attribute of RunSpec that is its LoopConfig's ``name``."""
    return property(lambda self: getattr(self.loop, name), doc=doc)


@dataclass(frozen=True, init=False)
class RunSpec:
    """Everything that defines a run.

    Parameters
    ----------
    params : LoopParameters
        Nominal parameters (wbar, a_v, a_r, beta, f_r, dt).
    duration_s : float
        Run length [s]; the loop makes round(duration / dt) steps.
    phi0_rad : float
        Initial virtual angle [rad].
    backend : str
        Backend name ("sim").
    sim : SimOptions
        Realism options of the simulated pendulum.
    realtime : bool
        Pace at dt on the host clock.
    drive_limit_rad : float or None
        Clamp of |drive| [rad].
    max_overruns : int
        Consecutive overruns tolerated.
    sources : dict
        Where each parameter came from ("flag", "calibration", "default").
    rt_priority : int
        SCHED_FIFO priority asked for in real time (0: do not ask).
    inputs : dict
        name -> path of input files (a calibration, a rig file), recorded with their SHA-256.
    rig : RigDescription or None
        The rig (serial backend).
    loop : LoopConfig, optional
        The loop's configuration as a whole, instead of ``phi0_rad``,
        ``realtime``, ``drive_limit_rad``, ``max_overruns`` and
        ``rt_priority`` (any of those given as well wins); its ``n_steps`` is
        set from ``duration_s``.

    Attributes
    ----------
    loop : LoopConfig
        The loop's configuration, held once (`loop_config`); ``phi0_rad``,
        ``realtime``, ``drive_limit_rad``, ``max_overruns``, ``rt_priority``
        and ``n_steps`` read it.
    """

    params: LoopParameters
    duration_s: float
    backend: str
    sim: SimOptions
    sources: dict
    inputs: dict
    rig: object
    loop: LoopConfig

    def __init__(
        self,
        params: LoopParameters,
        duration_s: float = PAPER.duration_s,
        phi0_rad=_GIVEN,
        backend: str = "sim",
        sim: SimOptions | None = None,
        realtime=_GIVEN,
        drive_limit_rad=_GIVEN,
        max_overruns=_GIVEN,
        sources: dict | None = None,
        rt_priority=_GIVEN,
        inputs: dict | None = None,
        rig=None,
        *,
        loop: LoopConfig | None = None,
    ):
        n = n_steps_for(duration_s, params.dt_s)
        given = {
            k: v
            for k, v in (
                ("phi0_rad", phi0_rad),
                ("realtime", realtime),
                ("drive_limit_rad", drive_limit_rad),
                ("max_overruns", max_overruns),
                ("rt_priority", rt_priority),
            )
            if v is not _GIVEN
        }
        if loop is None:
            loop = LoopConfig(n, **{"phi0_rad": PAPER.phi0_rad, **given})
        else:
            loop = replace(loop, n_steps=n, **given)
        for k, v in (
            ("params", params),
            ("duration_s", duration_s),
            ("backend", backend),
            ("sim", SimOptions() if sim is None else sim),
            ("sources", {} if sources is None else sources),
            ("inputs", {} if inputs is None else inputs),
            ("rig", rig),
            ("loop", loop),
        ):
            object.__setattr__(self, k, v)

    n_steps = _from_loop("n_steps", "round(duration / dt) (`LoopConfig.n_steps`).")
    phi0_rad = _from_loop("phi0_rad", "Initial virtual angle [rad] (`LoopConfig.phi0_rad`).")
    realtime = _from_loop("realtime", "Host pacing at dt (`LoopConfig.realtime`).")
    drive_limit_rad = _from_loop(
        "drive_limit_rad", "Clamp of |drive| [rad], or None (`LoopConfig.drive_limit_rad`)."
    )
    max_overruns = _from_loop(
        "max_overruns", "Consecutive overruns tolerated (`LoopConfig.max_overruns`)."
    )
    rt_priority = _from_loop(
        "rt_priority", "SCHED_FIFO priority asked for in real time (`LoopConfig.rt_priority`)."
    )

    def loop_config(self, *, zero_drive: bool = False) -> LoopConfig:
        """The loop's configuration for this run (`loop`; nothing of it is dropped).

        Parameters
        ----------
        zero_drive : bool
            A free decay: the drive stays 0 and the loop starts from phi0 = 0.
        """
        if not zero_drive:
            return self.loop
        return replace(self.loop, phi0_rad=0.0, zero_drive=True)

    def damping(self):
        """What the run uses of the damping model (`stability.DampingUse`).

        On the sim backend the simulated pendulum integrates the whole model
        (linear beta or --true-beta, --quadratic, --coulomb or a
        calibration's terms); on a device only the virtual pendulum's beta.
        """
        from stability import simulated_damping

        from .backends import sim_damping

        if self.backend == "sim":
            model = sim_damping(self.params, self.sim)
            return simulated_damping(model, self.sources.get("damping", "default"))
        return simulated_damping(
            self.params.damping_r, self.sources.get("damping", "default"), simulated=False
        )

    def parameter_dict(self) -> dict:
        """The run's parameters, as records and JSON state them."""
        p = self.params
        return {
            "wbar": p.wbar,
            "abar": p.abar,
            "a_v": p.a_v,
            "a_r": p.a_r,
            **ModelParameters.of(p).to_dict(),  # beta, f_r, dt, delay_steps, velocity, beta_r
            "duration": self.duration_s,
            "phi0": self.phi0_rad,
        }

    def metadata(self, kind: str) -> dict:
        """The record's metadata: parameters with sources, backend, seed, version."""
        params = self.parameter_dict()
        params.update(
            steps=self.n_steps,
            drive_limit=self.drive_limit_rad,
            realtime=self.realtime,
            max_overruns=self.max_overruns,
            rt_priority=self.rt_priority,
        )
        meta = provenance(params, dict(self.sources), dict(self.inputs))
        meta.update(
            {
                "kind": kind,
                "backend": self.backend.partition(":")[0],
                "port": self.backend.partition(":")[2] or None,
                "rig": None if self.rig is None else asdict(self.rig),
                "backend_options": asdict(self.sim),
                "damping": self.damping().to_dict(),
                "seed": self.sim.seed,
                "start_time": meta["time"],
            }
        )
        return meta


@dataclass(frozen=True, repr=False)
class RunOutcome(ResultDisplay):
    """A finished run: the loop's result plus the parameters it used."""

    spec: RunSpec
    result: LoopResult
    record: str | None
    release_s: float | None = None
    data: RecordData | None = None
    theta_start_rad: float | None = None

    def samples(self) -> RecordData:
        """The run's samples: ``data``, or the record read back from its file."""
        return self.data if self.data is not None else read_record(self.record)

    def summary(self) -> str:
        """The facts ``interreality run`` prints: parameters, state, timing, record."""
        return run_text(self.to_dict())

    def _facts(self) -> str:
        d = self.to_dict()
        st = d["state"] or "-"
        x = "" if d["X"] is None else f", X = {d['X']:.4g} rad"
        return (
            f"wbar = {d['wbar']:g}, abar = {d['abar']:g}, {d['steps']} steps on "
            f"{d['backend']}: {st}{x}"
        )

    def to_dict(self) -> dict:
        """The JSON object of ``interreality run --json``."""
        r = self.result
        f = r.final
        d = {
            "state": None if f is None else f.state,
            "X": None if f is None else f.X_rad,
            "reason": None if f is None else f.reason,
            **self.spec.parameter_dict(),
            "steps": r.steps,
            "theta_final": r.theta_final_rad,
            "phi_final": r.phi_final_rad,
            "freq_hz": None if f is None else f.freq_hz,
            "phase_rad": None if f is None else f.phase_rad,
            "corr": None if f is None else f.corr,
            "growth_per_s": None if f is None else f.growth_per_s,
            "amplitude_rad": None if f is None else f.amplitude_rad,
            "floor_rad": None if f is None else f.floor_rad,
            "backend": self.spec.backend,
            "seed": self.spec.sim.seed,
            "sources": dict(self.spec.sources),
            "damping": self.spec.damping().to_dict(),
            "record": self.record,
            "timing": None if r.timing is None else r.timing.to_dict(),
        }
        return d


def _g(x, fmt=".4g"):
    return "-" if x is None else format(x, fmt)


def run_text(d: dict) -> str:
    """The human summary of a run from its JSON object (`RunOutcome.to_dict`)."""
    lines = [
        f"run at wbar = {d['wbar']:g}, abar = {d['abar']:g} (a_v = {d['a_v']:g}, "
        f"a_r = {d['a_r']:g}), {d['steps']} steps of {d['dt']:g} s on {d['backend']}"
    ]
    dm = d.get("damping")
    if dm is not None and dm["model"] != "linear":
        lines.append(f"damping: {dm['model']} ({dm['source']}): {dm['used']}")
    if d["state"] is None:
        lines.append(f"state: - ({d['reason']})")
    else:
        lines.append(
            f"state: {d['state']}, X = {_g(d['X'])} rad, growth = {_g(d['growth_per_s'])} 1/s"
        )
    if d["state"] == "undetermined":
        g = d["growth_per_s"] or 0.0
        lines.append(
            f"undetermined: still {'growing' if g > 0 else 'decaying'} after "
            f"{d['duration']:g} s, too close to an edge to come to rest or lock in that "
            "time; a longer --duration decides it"
        )
    if d["state"] == "mixed":
        lines.append(
            f"locked: {_g(d['freq_hz'])} Hz, phase(theta - phi) = {_g(d['phase_rad'])} rad, "
            f"corr = {_g(d['corr'], '.3f')}"
        )
    t = d["timing"]
    if t:
        lines.append(
            f"timing: lateness p50 {t['lateness_p50_s'] * 1e3:.3f} ms, p99 "
            f"{t['lateness_p99_s'] * 1e3:.3f} ms, max {t['lateness_max_s'] * 1e3:.3f} ms, "
            f"overruns {t['overruns']}, drift {t['drift_s'] * 1e3:.3f} ms"
        )
    lines.append(f"record: {d['record']}")
    return "\n".join(lines) + "\n"


def _classifier_for(spec: RunSpec, backend) -> ClassifierConfig:
    floor = ClassifierConfig.amplitude_floor(backend.resolution_rad, backend.noise_rad)
    return ClassifierConfig.for_loop(spec.params.dt_s, spec.params.f_r_hz, floor)


def run_experiment(spec: RunSpec, out=None, *, force: bool = False) -> RunOutcome:
    """One coupled run of the paper's experiment, recorded and classified.

    Parameters
    ----------
    spec : RunSpec
    out : str or Path, optional
        The record's CSV (`default_record_path` gives a new name under
        ``runs/``). None: no file is kept; the samples are in
        ``RunOutcome.data`` and ``RunOutcome.record`` is None.
    force : bool
        Overwrite an existing record.

    Returns
    -------
    RunOutcome

    Raises
    ------
    rig.RunInterrupted, rig.RigFault
        With the partial result; the record (with ``out``) is closed and kept.
    """
    if out is None:
        return _in_memory(run_experiment, spec, "run")
    backend = make_backend(spec.backend, spec.params, spec.sim, spec.rig)
    if hasattr(backend, "zero_check_rad"):  # a device: the pendulum hangs at rest now
        from .serial_backend import ZERO_TOLERANCE_RAD

        backend.zero_check_rad = ZERO_TOLERANCE_RAD
    path = Path(out)
    cfg = spec.loop_config()
    # a run that is not paced (fast mode on the sim backend) writes its lines in batches
    fast = not cfg.realtime and not getattr(backend, "device_clocked", False)
    rec = RunRecord(path, spec.metadata("run"), force=force, buffer_rows=4096 if fast else 0)
    with _no_empty_record(rec):
        result = run_loop(
            backend, spec.params, cfg, record=rec, classifier=_classifier_for(spec, backend)
        )
    return RunOutcome(spec, result, str(path))


class _no_empty_record:
    """A run that faults before its first sample (a port that does not open) leaves no record.

    The record's files, just created and holding only a header, are removed
    and the fault re-raised without a record; a record with samples is kept.
    """

    def __init__(self, rec: RunRecord):
        self.rec = rec

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, RigFault) and exc.result.steps == 0 and self.rec.rows == 0:
            import dataclasses

            for p in (self.rec.path, self.rec.sidecar):
                if p.exists():
                    p.unlink()
            bare = dataclasses.replace(exc.result, record=None)
            raise RigFault(str(exc), bare) from exc.__cause__
        return False


def _in_memory(job, spec, kind, **kw) -> RunOutcome:
    """Run ``job`` with its record in a temporary folder, kept only in memory."""
    import dataclasses
    import tempfile

    with tempfile.TemporaryDirectory(prefix="interreality-") as d:
        o = job(spec, Path(d) / f"{kind}.csv", **kw)
        return dataclasses.replace(o, record=None, data=read_record(o.record))


def record_decay(spec: RunSpec, out=None, *, force: bool = False, on_sample=None) -> RunOutcome:
    """A free decay with zero drive, in the run-record format, for calibration.

    The simulated pendulum starts at rest at ``spec.sim.theta0_rad``.
    ``on_sample(n, t_s, theta_rad)`` is called after each step (a live
    estimator, for example).

    Parameters
    ----------
    spec : RunSpec
    out : str or Path, optional
        The record's CSV; None: no file is kept (``RunOutcome.data``).
    force : bool
        Overwrite an existing record.
    on_sample : callable, optional

    Returns
    -------
    RunOutcome
        ``result.final`` is None (no classification).
    """
    if out is None:
        return _in_memory(record_decay, spec, "decay", on_sample=on_sample)
    backend = make_backend(spec.backend, spec.params, spec.sim, spec.rig)
    path = Path(out)
    rec = RunRecord(path, spec.metadata("decay"), force=force)
    cfg = spec.loop_config(zero_drive=True)
    with _no_empty_record(rec):
        result = run_loop(backend, spec.params, cfg, record=rec, on_sample=on_sample)
    rd = read_record(path)
    th = rd["theta_rad"]
    release = release_time(rd["t_s"], th, backend.resolution_rad)
    start = float(th[0]) if th.size and np.isfinite(th[0]) else None
    # where the pendulum really started: a serial device cannot be set to theta0
    update_sidecar(path, {"release_s": release, "theta_start_rad": start})
    return RunOutcome(spec, result, str(path), release, theta_start_rad=start)
