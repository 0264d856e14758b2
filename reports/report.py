"""The comparison report: theory, simulation and experiment side by side.

`make_report` is the job behind ``interreality report``, a pipeline of
typed stages: the inputs are read and checked (`ReportInputs`); the
parameters settled into one frozen `reports.stages.ReportParameters` (a
calibration's, or the paper's); the theory and the simulation computed at
them (`reports.stages.Simulation`: `stability.compute_tongue`, the
simulated tongue, response curves and the paper's two time series of
`rig`); the experiment read or run (records and stores made on a serial
device or the emulator; with no inputs, the emulated experiment of
`reports.emulated`: `reports.stages.Emulation`), its inputs sorted
against the parameters (`reports.experiment_sets`); decays calibrated
(`ident`); the comparison table made (`reports.table.Comparison`); and the
content, report.json, drawn by one function per section
(`reports.sections`) and per figure (`reports.report_figures`) into
report.html (self-contained), report.pdf and every figure as PNG and SVG
in one folder. Each number of the report is the output of the function
behind one ``interreality`` command, and the report names that command.

Size: the pipeline in one place: the request and result, the grids, the
staging of the outputs and the stages in the order they run (each stage's
work is in the modules named above), so that the order can be read at once.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from rig import read_record
from stability import (
    PAPER,
    FolderOutputs,
    ForeignOutputError,
    ResultDisplay,
    atomic_write_json,
    default_output_path,
    foreign_files,
    written_by_us,
)

from ._background import Background
from ._common import json_ready
from .beside import beside_the_experiment, identification_beside
from .calibrated import linear_theory_limits, rig_delay
from .content import ReportStages, report_content
from .emulated import EmulatedRig, EmulatorProcess
from .experiment_edges import apply_refined_edges
from .experiment_sets import (
    common_a_r,
    experiment_sets,
    sort_experiments,
    sort_given_sweep,
)
from .identification import report_identification
from .identification_campaign import ADAPTIVE_FULL, ADAPTIVE_QUICK, AdaptivePlan
from .inputs import InputError, ReportInputs, load_input, read_inputs
from .stages import (
    FIG2_POINTS,
    RESPONSE_ABAR,
    calibrate_decays,
    emulation,
    report_parameters,
    section,
    theory_and_simulation,
)
from .table import compare

__all__ = [
    "ReportRequest",
    "ReportResult",
    "ReportGrids",
    "ReportInputs",
    "FULL",
    "QUICK",
    "make_report",
    "FIG2_POINTS",
    "RESPONSE_ABAR",
]


@dataclass(frozen=True)
class ReportGrids:
    """Grids of the report, each (start, stop, count) as ``START:STOP:COUNT``.

    Attributes
    ----------
    theory_abar : tuple
        Couplings of the theory's edges.
    sweep_wbar, sweep_abar : tuple
        Grid of the simulated sweep.
    response_wbar : tuple
        Simulated response line at abar = 0.364.
    experiment_response_wbar : tuple
        Emulated response campaign (serial backend).
    experiment_tongue_wbar, experiment_tongue_abar : tuple
        Emulated tongue (sim backend with realism options).
    decay_s : float
        Length of the emulated decay [s].
    experiment_duration_s : float
        Length of each run of the emulated campaigns [s] (the paper's 45 s;
        shorter in a quick look, since the emulator's clock sets the pace;
        the Fig. 2 runs always last 45 s).
    emulator_speed : float
        Clock scale of the emulator (device seconds per host second).
    experiment_edge_tol : float
        Final bracket width [wbar] of the emulated tongue's edges, refined
        by tracing (`reports.experiment_edges`).
    identification : reports.identification_campaign.AdaptivePlan
        Budget and target of the adaptive identification campaign (sim
        backend, the emulated pendulum's realism).
    """

    theory_abar: tuple = (0.0, 0.4, 41)
    sweep_wbar: tuple = (0.5, 1.7, 241)
    sweep_abar: tuple = (0.0, 0.4, 41)
    response_wbar: tuple = (0.5, 1.7, 121)
    experiment_response_wbar: tuple = (0.5, 1.7, 13)
    experiment_tongue_wbar: tuple = (0.5, 1.7, 25)
    experiment_tongue_abar: tuple = (0.1, 0.4, 7)
    decay_s: float = 30.0
    experiment_duration_s: float = PAPER.duration_s
    emulator_speed: float = 16.0
    experiment_edge_tol: float = 2e-3
    identification: AdaptivePlan = ADAPTIVE_FULL


FULL = ReportGrids()
QUICK = ReportGrids(
    theory_abar=(0.0, 0.4, 21),
    sweep_wbar=(0.5, 1.7, 49),
    sweep_abar=(0.0, 0.4, 11),
    response_wbar=(0.5, 1.7, 41),
    experiment_response_wbar=(0.7, 1.3, 2),
    experiment_tongue_wbar=(0.6, 1.4, 9),
    experiment_tongue_abar=(0.2, 0.4, 2),
    decay_s=8.0,
    experiment_duration_s=30.0,
    emulator_speed=24.0,
    experiment_edge_tol=5e-3,
    identification=ADAPTIVE_QUICK,
)


@dataclass(frozen=True)
class ReportRequest:
    """What to report on.

    Attributes
    ----------
    calibration : str or None
        Calibration file (its beta, f_r and uncertainties become the report's).
    decays : tuple of str
        Free-decay recordings to calibrate and show (their calibration is the
        report's when no calibration file is given).
    experiments : tuple of str
        Run records and sweep stores made on a serial device or the emulator.
    sweep : str or None
        A simulated sweep store to use instead of computing one.
    rig : str or None
        Rig file of the experiment (its check-rig latency is the calibrated
        theory's delay).
    out : str or None
        Folder of the report (default report/<time>-report).
    force : bool
        Overwrite an existing report folder's files.
    quick : bool
        Coarser grids (`QUICK`).
    emulate : bool or None
        Run the emulated experiment; None: when no input is given.
    emulated : EmulatedRig
        The emulated rig and its pendulum's truth (its speed, when None, is
        the grids' `ReportGrids.emulator_speed`).
    command : str or None
        The command line to record (default: this process's).
    """

    calibration: str | None = None
    decays: tuple = ()
    experiments: tuple = ()
    sweep: str | None = None
    rig: str | None = None
    out: str | None = None
    force: bool = False
    quick: bool = False
    emulate: bool | None = None
    emulated: EmulatedRig = field(default_factory=EmulatedRig)
    command: str | None = None

    @property
    def has_inputs(self) -> bool:
        """True when any input file is given."""
        return bool(self.calibration or self.decays or self.experiments or self.sweep)


@dataclass(frozen=True, repr=False)
class ReportResult(ResultDisplay):
    """A written report.

    Attributes
    ----------
    html, pdf, data : Path
        report.html, report.pdf, report.json.
    figures : list of Path
        Every figure file (PNG and SVG).
    elapsed_s : float
        Wall time [s].
    content : dict
        report.json's content.
    """

    html: Path
    pdf: Path
    data: Path
    figures: list
    elapsed_s: float
    content: dict

    def summary(self) -> str:
        """The facts ``interreality report`` prints: where it is, what is missing."""
        c = self.content
        lines = [
            f"report: {self.html}",
            f"pdf: {self.pdf}",
            f"data: {self.data}",
            f"figures: {len(self.figures)} files in {self.html.parent / 'figures'}",
        ]
        lines += [f"missing: {m}" for m in c.get("missing", [])]
        lines += [f"set aside: {s['path']}: {s['why']}" for s in c.get("set_aside", [])]
        lines.append(f"{self.elapsed_s} s")
        return "\n".join(lines) + "\n"

    def _facts(self) -> str:
        return f"{self.html}, {len(self.figures)} figures, {self.elapsed_s} s"

    def to_dict(self) -> dict:
        """The JSON object of ``interreality report --json``."""
        return {
            "report": str(self.html),
            "pdf": str(self.pdf),
            "data": str(self.data),
            "figures": [str(p) for p in self.figures],
            "elapsed_s": self.elapsed_s,
            "failed": list(self.content.get("failed", [])),
        }


_OUTPUTS = ("report.html", "report.pdf", "report.json", "figures", "data", "experiment")


def _prepare_out(req: ReportRequest) -> tuple[Path, FolderOutputs]:
    """The report folder and the staging folder its new outputs are written to.

    Only a report of interreality is replaced (its report.json says so), each
    output on its own and only once the new report is complete
    (`stability.FolderOutputs`: written beside the old outputs, then swapped
    in); the folder's other files are never touched, and an input inside an
    output that would be replaced is refused.
    """
    out = Path(req.out) if req.out else default_output_path("report", "report", "")
    if out.is_symlink() and req.force:
        raise ForeignOutputError(
            f"--out {out}: a symbolic link; --force replaces only a report folder "
            "interreality wrote, so it is left as it is"
        )
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; expected a folder for the report")
    outputs = FolderOutputs(out, _OUTPUTS)
    taken = outputs.existing()
    if taken and not req.force:
        raise FileExistsError(
            f"--out {out}: holds a report ({', '.join(taken)}); pass --force to replace it"
        )
    if taken and not written_by_us(out / "report.json"):
        raise ForeignOutputError(
            f"--out {out}: holds {', '.join(taken)} but no report.json of interreality; "
            "--force replaces only a report interreality wrote, so it is left as it is"
        )
    for flag, p in _flagged_inputs(req):
        for n in taken:
            if _inside(p, out / n):
                raise InputError(
                    f"{flag} {p}: lies inside {out / n}, which --force replaces; move it "
                    "out of the report folder or choose another --out"
                )
    for n in taken:  # report.html and report.pdf are ours with report.json; folders walked
        bad = foreign_files(out / n) if (out / n).is_dir() or (out / n).is_symlink() else []
        if bad:
            raise ForeignOutputError(
                f"--out {out}: {bad[0]} was not written by interreality and --force would "
                f"replace {out / n}; nothing is touched"
            )
    stage = outputs.begin()
    (stage / "figures").mkdir()
    (stage / "data").mkdir()
    return out, outputs


def _flagged_inputs(req) -> list:
    ps = [("--calibration", req.calibration)] if req.calibration else []
    ps += [("--rig", req.rig)] if req.rig else []
    ps += [("--decay", d) for d in req.decays] + [("--experiment", e) for e in req.experiments]
    if req.sweep:
        ps.append(("--sweep", req.sweep))
    return ps


def _inside(path, folder) -> bool:
    try:
        Path(os.path.realpath(path)).relative_to(os.path.realpath(folder))
    except ValueError:
        return False
    return True


class _Steps:
    """Progress: one line on stderr per step, ``[k/n] what``."""

    def __init__(self, total: int, log):
        self.k, self.total, self.log = 0, total, log
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        self.k += 1
        if self.log is not None:
            t = time.perf_counter() - self.t0
            self.log(f"[{min(self.k, self.total)}/{self.total}] {message} ({t:.1f} s)")


@dataclass(frozen=True)
class _Job:
    """What every stage of one report shares: the request, grids, folder, progress, log
    (``out``: the staging folder of ``outputs``, swapped in once the report is complete)."""

    req: ReportRequest
    grids: ReportGrids
    out: Path
    step: _Steps
    command: str
    log: object
    t0: float
    outputs: FolderOutputs


def make_report(req: ReportRequest, log=None) -> ReportResult:
    """Compute, compare and write the report.

    Parameters
    ----------
    req : ReportRequest
    log : callable, optional
        ``log(message)`` for progress (the command line prints to stderr).

    Returns
    -------
    ReportResult

    Raises
    ------
    reports.inputs.InputError
        An input that cannot be used (missing, corrupt, an empty sweep).
    FileExistsError
        The report folder holds a report and ``force`` is not set.
    """
    t0 = time.perf_counter()
    grids = QUICK if req.quick else FULL
    emulate = (not req.has_inputs) if req.emulate is None else req.emulate
    command = req.command or " ".join(["interreality", *sys.argv[1:]])
    inputs = read_inputs(req)  # all read and checked before anything is computed
    _, outputs = _prepare_out(req)
    out = outputs.stage  # written here, swapped into the report folder once complete
    step = _Steps(6 if emulate else 4 + int(bool(inputs.decays)), log)
    step("inputs read" if req.has_inputs else "no inputs: the whole pipeline, emulated experiment")
    job = _Job(req, grids, out, step, command, log, t0, outputs)

    # -- the emulator starts now, in its own process, while the theory is computed
    emulator = None
    try:
        if emulate:
            (out / "experiment").mkdir(parents=True, exist_ok=True)
            emulator = EmulatorProcess(
                replace(req.emulated, speed=req.emulated.speed or grids.emulator_speed),
                out / "experiment" / "rig.toml",
            )
        result = _report(job, inputs, emulator)
    except BaseException as exc:
        outputs.discard(exc)  # the old report was never moved: it is whole
        raise
    finally:
        if emulator is not None:
            emulator.stop()
    outputs.commit()
    return result


def _report(job: _Job, inputs: ReportInputs, emulator) -> ReportResult:
    """The stages of `make_report` once the inputs are read, in their order (written into
    the staging folder ``job.out``, the paths recorded made to name the report folder)."""
    req, out, step = job.req, job.out, job.step
    emulate = emulator is not None
    notes = list(inputs.notes)
    exps, cal = list(inputs.experiments), inputs.calibration
    decay_cal = None if emulate else calibrate_decays(list(inputs.decays), out, step)
    final = job.outputs.folder

    prm = report_parameters(cal, decay_cal, final)
    a_r = req.emulated.a_r if emulate else common_a_r(exps, prm.to_dict(), notes)
    given = sort_given_sweep(inputs.sweep, prm.to_dict())
    notes += given.notes

    # -- with an emulated experiment: the theory, the simulation, the emulated tongue and
    #    what needs no serial record (its refined edges, the Coulomb onset) in a child
    #    process at a lower priority (`reports._background`), while this one runs the
    #    real-time experiment through the emulator started at the beginning (the host
    #    mostly waits on the device then)
    #    the adaptive identification campaign (sim backend) in a second child of its own
    beside = ident = None
    if emulate:
        beside = Background(
            beside_the_experiment, prm, job.grids, a_r, out, given.sweep_input, emulator, job
        )
        ident = Background(identification_beside, emulator, job.grids, out, job)
    try:
        return _stages(job, inputs, emulator, prm, a_r, given, notes, decay_cal, (beside, ident))
    finally:
        for bg in (beside, ident):
            if bg is not None:
                bg.cancel()  # only if its result was never taken (the report ended early)


def _stages(job, inputs, emulator, prm, a_r, given, notes, decay_cal, children):
    """`_report`'s stages after the parameters (``children``: the `Background` jobs of
    `reports.beside.beside_the_experiment` and `reports.beside.identification_beside`,
    with an emulated experiment, else Nones)."""
    beside, ident = children
    req, out, step = job.req, job.out, job.step
    outputs, final = job.outputs, job.outputs.folder
    emulate = emulator is not None
    exps, decays, cal = list(inputs.experiments), list(inputs.decays), inputs.calibration
    failed: list[dict] = []  # sections that could not be made: reason and recompute command
    if not emulate:
        # -- theory and simulation (the emulator, when there is one, starts meanwhile)
        sim = theory_and_simulation(prm, job.grids, a_r, out, given.sweep_input)
        step("theory and simulation computed")
        commands = dict(sim.commands)

    # -- the emulated experiment, through the emulator started at the beginning
    emulated = None
    if emulate:
        em = emulation(emulator, job.grids, out, failed, job.command, job.log, tongue=None)
        emulated = em.experiment
        if emulated is not None:
            decays.append(emulated.decay)
            serial_label = (
                f"emulated experiment (serial backend, emulator x{emulated.clock_speed:g})"
            )
            for p in (*emulated.runs, emulated.response):
                exps.append(replace(load_input(p, "--experiment"), label=serial_label))
            notes.extend(emulated.slowdowns)
            step("emulated experiment recorded")
        else:
            step("emulated experiment failed")
        bs = beside.result()
        if job.log and bs.elapsed_s is not None:
            job.log(f"      beside the experiment: {bs.elapsed_s:.1f} s of computation")
        sim = bs.simulation
        step("theory and simulation computed")
        commands = dict(sim.commands)
        failed[:0] = [f for f in bs.failed if f["section"] == "emulated tongue (sim backend)"]
        failed += [f for f in bs.failed if f["section"] != "emulated tongue (sim backend)"]
        em = replace(em, tongue=bs.tongue)
        decay_cal = calibrate_decays(decays, out, step)
        if em.tongue is not None:
            exps.append(
                replace(
                    load_input(em.tongue.path, "--experiment"),
                    label="emulated experiment (sim backend, same realism)",
                )
            )
            commands["experiment tongue"] = em.tongue.command
    theory_d = sim.theory.to_dict()

    # -- the experiment: inputs against the parameters ------------------------------------
    sorted_ = sort_experiments(exps, prm.to_dict())
    used_exps = given.used + sorted_.used
    set_aside = given.set_aside + sorted_.set_aside
    notes += sorted_.notes
    exp_sets = experiment_sets(used_exps)
    if emulate and em.tongue is not None and bs.refined is not None:
        if apply_refined_edges(exp_sets, em.tongue.path, bs.refined):
            commands["experiment edges"] = bs.refined.command
            if job.log:
                job.log(
                    f"      experimental edges traced to {bs.refined.tolerance:g} "
                    f"({bs.refined.runs} runs)"
                )
    if emulated is not None:
        commands.update({f"experiment {k}": v for k, v in emulated.commands.items()})
    if decay_cal is not None:
        commands["calibration"] = "interreality calibrate " + " ".join(decays) + " --json"

    # -- the comparison table, with the theory at the calibrated pendulum and the rig's delay
    calib = decay_cal if decay_cal is not None else cal
    delay = rig_delay(
        emulated=emulator.emulated if emulate else None,
        rig=inputs.rig,
        rig_path=req.rig,
        runs=[(r["path"], r["data"].metadata) for r in exp_sets["runs"]],
        calib=cal,
    )
    comparison = compare(prm, calib, delay, theory_d, sim.sweep["boundaries"], exp_sets)
    if emulate:
        limits = bs.limits
        commands.update(bs.commands)
    else:
        limits = section(
            failed,
            "where the linear theory stops applying (Coulomb onset)",
            job.command,
            job.log,
            lambda: linear_theory_limits(emulator, calib, commands),
        )
    step("comparison table")
    campaign = None
    if emulate:
        campaign, ident_failed = ident.result()
        failed += ident_failed
    identification = section(
        failed,
        "identification from the tongue",
        job.command,
        job.log,
        lambda: report_identification(
            exp_sets,
            decay_cal,
            emulator,
            req.quick,
            commands,
            job.log,
            campaign=campaign,
        ),
    )

    stages = ReportStages(
        parameters=prm,
        a_r=a_r,
        calibration_file=cal,
        calibration=decay_cal,
        simulation=sim,
        theory=theory_d,
        emulator_truth=None if emulated is None else emulator.emulated.to_dict(),
        experiments=used_exps,
        set_aside=set_aside,
        exp_sets=exp_sets,
        comparison=comparison,
        failed=failed,
        notes=notes,
        commands=commands,
        linear_theory_limits=limits,
        identification=identification,
    )
    content = outputs.relocate(report_content(stages, req, job.command))

    # -- figures and the documents --------------------------------------------------------
    from .compose import write_documents

    figures = write_documents(
        out,
        content,
        theory=sim.theory,
        curve=sim.curve,
        sim_runs=[read_record(o.record) for o in sim.runs],
        exp_sets=exp_sets,
        calibration=decay_cal,
        base=final,
    )
    step("figures, report.html, report.pdf, report.json written")
    elapsed = round(time.perf_counter() - job.t0, 3)
    content = outputs.relocate(content)
    content["provenance"]["elapsed_s"] = elapsed
    outputs.relocate_files()  # calibration.json, the records' sidecars, the stores' attributes
    atomic_write_json(out / "report.json", json_ready(content))
    html, pdf, data = (final / f"report.{x}" for x in ("html", "pdf", "json"))
    return ReportResult(html, pdf, data, outputs.relocate(list(figures)), elapsed, content)
