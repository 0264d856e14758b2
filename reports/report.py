"""The comparison report: theory, simulation and experiment side by side.

`make_report` is the job behind ``interreality report``. It settles the
parameters (a calibration's, or the paper's), computes the theory
(`stability.compute_tongue`), the simulated tongue, response curves and the
paper's two time series (`rig`), reads or runs the experiment (records and
stores made on a serial device or the emulator; with no inputs, the
emulated experiment of `reports.emulated`), calibrates decays (`ident`),
and writes report.html (self-contained), report.pdf, report.json and every
figure as PNG and SVG into one folder. Each number of the report is the
output of the function behind one ``interreality`` command, and the report
names that command.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ident import RecordingError, calibrate
from rig import (
    RunSpec,
    SweepResult,
    SweepSpec,
    grid_edges,
    read_record,
    response_curve,
    run_experiment,
    sweep,
    sweep_summary,
)
from stability import (
    PAPER,
    FolderOutputs,
    ForeignOutputError,
    LoopParameters,
    ResultDisplay,
    TongueRequest,
    atomic_write_json,
    compute_tongue,
    critical_wbar,
    default_output_path,
    foreign_files,
    grid_axis,
    read_calibration,
    sampled_boundaries,
    sha256_file,
    software_version,
    utc_now,
    written_by_us,
)

from ._common import json_ready
from .emulated import EmulatedRig, EmulatorProcess, emulated_tongue, run_emulated_experiment
from .inputs import InputError, ReportInput, load_input, parameter_mismatch

__all__ = [
    "ReportRequest",
    "ReportResult",
    "ReportGrids",
    "FULL",
    "QUICK",
    "make_report",
    "FIG2_POINTS",
    "RESPONSE_ABAR",
]

#: The paper's Fig. 2 points: (wbar, abar) of the mixed and the dual example.
FIG2_POINTS = ((0.98, 0.19), (0.72, 0.22))
#: The paper's Fig. 4 response line.
RESPONSE_ABAR = 0.364
#: Fewest wbar points of an experimental store whose edges enter the table.
MIN_EDGE_POINTS = 5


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
)


def _lin(g) -> np.ndarray:
    return grid_axis(float(g[0]), float(g[1]), int(g[2]))


def _gtext(g) -> str:
    return f"{g[0]:g}:{g[1]:g}:{int(g[2])}"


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
    """The report folder, its existing outputs set aside (`stability.FolderOutputs`).

    Only a report of interreality is replaced (its report.json says so), each
    output on its own; the folder's other files are never touched, and an
    input inside an output that would be replaced is refused.
    """
    out = Path(req.out) if req.out else default_output_path("report", "report", "")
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
        bad = foreign_files(out / n) if (out / n).is_dir() else []
        if bad:
            raise ForeignOutputError(
                f"--out {out}: {bad[0]} was not written by interreality and --force would "
                f"replace {out / n}; nothing is touched"
            )
    outputs.begin()
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "data").mkdir(exist_ok=True)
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
    notes: list[str] = []

    # -- inputs, all read and checked before anything is computed -------------
    cal = None
    if req.calibration:
        try:
            cal = read_calibration(req.calibration)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    rig_file = None
    if req.rig:
        from rig import read_rig

        try:
            rig_file = read_rig(req.rig)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    exps = [load_input(p, "--experiment") for p in req.experiments]
    given_sweep = load_input(req.sweep, "--sweep") if req.sweep else None
    if given_sweep is not None and given_sweep.kind != "store":
        raise InputError(f"--sweep {req.sweep}: expected a sweep store, found a run record")
    decays = list(req.decays)
    for e in list(exps):
        if e.kind == "decay":
            decays.append(e.path)
            exps.remove(e)
            notes.append(f"{Path(e.path).name}: a decay record, used for the calibration")
    for d in req.decays:
        if not Path(d).exists():
            raise InputError(f"--decay {d}: no such file")
    out, outputs = _prepare_out(req)
    step = _Steps(6 if emulate else 4 + int(bool(decays)), log)
    step("inputs read" if req.has_inputs else "no inputs: the whole pipeline, emulated experiment")

    # -- the emulator starts now, in its own process, while the theory is computed
    emulator = None
    try:
        if emulate:
            (out / "experiment").mkdir(parents=True, exist_ok=True)
            emulator = EmulatorProcess(
                replace(req.emulated, speed=req.emulated.speed or grids.emulator_speed),
                out / "experiment" / "rig.toml",
            )
        result = _report(
            req,
            grids,
            out,
            step,
            command,
            notes,
            cal,
            exps,
            given_sweep,
            decays,
            emulator,
            t0,
            log,
            rig_file=rig_file,
        )
    except BaseException:
        outputs.rollback()  # the old report comes back whole; the failed one goes to .failed/
        raise
    finally:
        if emulator is not None:
            emulator.stop()
    outputs.commit()
    return result


def _report(
    req,
    grids,
    out,
    step,
    command,
    notes,
    cal,
    exps,
    given_sweep,
    decays,
    emulator,
    t0,
    log,
    rig_file=None,
):
    """The body of `make_report` once the inputs are read."""
    emulate = emulator is not None
    failed: list[dict] = []  # sections that could not be made: reason and recompute command
    decay_cal = None if emulate else _calibrate_decays(decays, out, step)

    # -- the parameters ------------------------------------------------------------
    if cal is not None:
        prm = {"beta": cal.beta, "f_r": cal.f_r, "sigma_beta": cal.beta_sigma}
        prm["sigma_fr"] = cal.f_r_sigma
        src = dict.fromkeys(prm, f"calibration {cal.path}")
        cal_flag = f"--calibration {cal.path}"
    elif decay_cal is not None:
        prm = {"beta": decay_cal.beta, "f_r": decay_cal.f_r, "sigma_beta": decay_cal.beta_sigma}
        prm["sigma_fr"] = decay_cal.f_r_sigma
        src = dict.fromkeys(prm, "calibration of the decays")
        cal_flag = f"--calibration {out / 'data' / 'calibration.json'}"
    else:
        prm = {"beta": PAPER.beta_per_s, "f_r": PAPER.f_r_hz}
        prm.update(sigma_beta=PAPER.sigma_beta_per_s, sigma_fr=PAPER.sigma_f_hz)
        src = dict.fromkeys(prm, "paper")
        cal_flag = None
    prm.update(dt=PAPER.dt_s, duration=PAPER.duration_s, phi0=PAPER.phi0_rad)
    src.update(dt="paper", duration="paper", phi0="paper")
    phys_flags = cal_flag or f"--beta {prm['beta']!r} --fr {prm['f_r']!r}"
    band_flags = (
        "" if cal_flag else (f" --sigma-beta {prm['sigma_beta']!r} --sigma-fr {prm['sigma_fr']!r}")
    )

    a_r = req.emulated.a_r if emulate else _common_a_r(exps, prm, notes)

    set_aside = []
    used_exps: list[ReportInput] = []
    sweep_input = None
    if given_sweep is not None:
        mism = parameter_mismatch(given_sweep, prm)
        if given_sweep.role == "experiment":
            if mism:
                set_aside.append({"path": given_sweep.path, "why": "made with " + "; ".join(mism)})
            else:
                used_exps.append(given_sweep)
                notes.append(
                    f"--sweep {given_sweep.path}: {given_sweep.label}; shown as experiment"
                )
        elif mism:
            set_aside.append(
                {
                    "path": given_sweep.path,
                    "why": "made with " + "; ".join(mism) + "; the simulated sweep was recomputed",
                }
            )
        else:
            sweep_input = given_sweep
            notes += given_sweep.notes

    # -- theory and simulation, while the emulator starts up in its own process (a
    #    worker process beside the real-time experiment was tried: it delayed the
    #    loop's replies by 15-45 ms even with the loop at SCHED_FIFO)
    sim = _theory_and_simulation(prm, grids, a_r, out, src, phys_flags, band_flags, sweep_input)
    step("theory and simulation computed")
    tongue = None
    if emulate:
        # the emulated tongue needs no emulator: it runs while the emulator starts
        tongue = _section(
            failed,
            "emulated tongue (sim backend)",
            command,
            log,
            lambda: emulated_tongue(
                emulator.emulated,
                LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s),
                out / "experiment",
                wbar=grids.experiment_tongue_wbar,
                abar=grids.experiment_tongue_abar,
                duration_s=grids.experiment_duration_s,
                phi0_rad=PAPER.phi0_rad,
            ),
        )

    # -- the emulated experiment, through the emulator started at the beginning
    emulated = None
    if emulate:
        nominal = LoopParameters(
            beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s
        )
        emulated = _section(
            failed,
            "emulated experiment (serial backend)",
            command,
            log,
            lambda: run_emulated_experiment(
                emulator.emulated,
                nominal,
                out / "experiment",
                points=FIG2_POINTS[::-1],  # the dual point first: no wait for rest after it
                response_abar=RESPONSE_ABAR,
                response_wbar=grids.experiment_response_wbar,
                decay_s=grids.decay_s,
                duration_s=PAPER.duration_s,
                phi0_rad=PAPER.phi0_rad,
                campaign_duration_s=grids.experiment_duration_s,
                log=(lambda m: log(f"      {m}")) if log else None,
                emulator=emulator,
            ),
        )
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
        decay_cal = _calibrate_decays(decays, out, step)

    theory, sim_sweep, curve = sim["theory"], sim["sim_sweep"], sim["curve"]
    sim_runs, commands = sim["sim_runs"], sim["commands"]
    if tongue is not None:
        exps.append(
            replace(
                load_input(tongue.path, "--experiment"),
                label="emulated experiment (sim backend, same realism)",
            )
        )
        commands["experiment tongue"] = tongue.command
    theory_d = theory.to_dict()

    # -- inputs against the parameters -------------------------------------------
    for e in exps:
        mism = parameter_mismatch(e, prm)
        if e.role != "experiment":
            set_aside.append(
                {"path": e.path, "why": f"{e.label}: not an experiment (pass it with --sweep)"}
            )
        elif mism:
            set_aside.append({"path": e.path, "why": "made with " + "; ".join(mism)})
        else:
            used_exps.append(e)
            notes += e.notes
    # -- experiment ------------------------------------------------------------------------
    exp_sets = _experiment_sets(used_exps)
    if tongue is not None:
        _refine_tongue_edges(failed, command, log, exp_sets, tongue, emulator, grids, commands)
    if emulated is not None:
        commands.update({f"experiment {k}": v for k, v in emulated.commands.items()})
    if decay_cal is not None:
        commands["calibration"] = "interreality calibrate " + " ".join(decays) + " --json"

    # -- the theory at the calibrated pendulum and the rig's delay ------------------------
    delay = _rig_delay(emulator, exp_sets, cal, rig_file, req.rig)
    theory_cal, edge_gaps = _calibrated_theory(
        prm, decay_cal if decay_cal is not None else cal, delay, theory_d, exp_sets
    )
    limits = _section(
        failed,
        "where the linear theory stops applying (Coulomb onset)",
        command,
        log,
        lambda: _linear_limits(emulator, decay_cal if decay_cal is not None else cal, commands),
    )
    # -- the comparison table ----------------------------------------------------------
    table = _critical_table(theory_d, sim_sweep["boundaries"], exp_sets, prm)
    _add_calibrated_columns(table, prm, decay_cal if decay_cal is not None else cal, delay)
    step("comparison table")

    content = {
        "schema": "interreality.report",
        "schema_version": 1,
        "title": "Arnold tongue of the mixed-reality pendulum: theory, simulation, experiment",
        "parameters": {**prm, "a_r": a_r, "sources": src},
        "calibration": None if decay_cal is None else decay_cal.to_dict(),
        "calibration_file": None
        if cal is None
        else {
            "path": cal.path,
            "sha256": cal.sha256,
            "beta": cal.beta,
            "beta_sigma": cal.beta_sigma,
            "f_r": cal.f_r,
            "f_r_sigma": cal.f_r_sigma,
            "damping_model": cal.damping_model,
        },
        "theory": theory_d,
        "theory_calibrated": theory_cal,
        "edge_gaps": edge_gaps,
        "linear_theory_limits": limits,
        "simulation": {
            "sweep": sim_sweep,
            "response": curve.to_dict(),
            "runs": [o.to_dict() for o in sim_runs],
        },
        "experiment": {
            "emulated": None
            if emulated is None
            else {
                "truth": emulator.emulated.to_dict(),
                "nominal": {"beta": PAPER.beta_per_s, "f_r": PAPER.f_r_hz},
                "note": "the experiment is a serial device emulator on a pseudo-terminal at "
                "an accelerated clock, and a sim backend with the same realism options; "
                "not a real pendulum",
            },
            "inputs": [_describe(e) for e in used_exps],
            "edges": [
                {
                    "label": s["label"],
                    "path": s["path"],
                    "boundaries": s["edges"],
                    "refined": s.get("refined"),
                }
                for s in exp_sets["stores"]
                if s["edges"]
            ],
            "response": exp_sets["response"],
            "runs": [r["summary"] for r in exp_sets["runs"]],
        },
        "table": table,
        "failed": failed,
        "set_aside": set_aside,
        "notes": notes,
        "missing": _missing(req, emulate, used_exps, decay_cal, cal, exp_sets),
        "provenance": {
            "software": "interreality",
            "version": software_version(),
            "command": command,
            "date": utc_now(),
            "inputs": [
                {"path": str(p), "sha256": sha256_file(p) if Path(p).is_file() else None}
                for p in _input_paths(req)
            ],
            "commands": commands,
        },
    }

    # -- figures and the documents --------------------------------------------------------
    from .compose import write_documents

    figures = write_documents(
        out,
        content,
        theory=theory,
        curve=curve,
        sim_runs=[read_record(o.record) for o in sim_runs],
        exp_sets=exp_sets,
        calibration=decay_cal,
    )
    step("figures, report.html, report.pdf, report.json written")
    elapsed = round(time.perf_counter() - t0, 3)
    content["provenance"]["elapsed_s"] = elapsed
    data = out / "report.json"
    atomic_write_json(data, json_ready(content))
    return ReportResult(out / "report.html", out / "report.pdf", data, figures, elapsed, content)


def _theory_and_simulation(prm, grids, a_r, out, src, phys_flags, band_flags, sweep_input) -> dict:
    """Theory, simulated sweep, response curves and Fig. 2 runs at the report's parameters.

    They depend on the parameters only, never on the experiment.

    Returns
    -------
    dict
        theory (TongueResult), sim_sweep, curve, sim_runs, commands, seconds.
    """
    t0 = time.perf_counter()
    workers = os.cpu_count() or 1
    # -- theory ------------------------------------------------------------------------
    treq = TongueRequest(
        beta=prm["beta"],
        f_r=prm["f_r"],
        dt=prm["dt"],
        abar=_lin(grids.theory_abar),
        sigma_beta=prm["sigma_beta"],
        sigma_f=prm["sigma_fr"],
    )
    theory = compute_tongue(treq, derive_=True)
    commands = {
        "theory": f"interreality tongue {phys_flags} --dt {prm['dt']:g} --abar "
        f"{_gtext(grids.theory_abar)}{band_flags} --derive --json"
    }

    # -- simulation ----------------------------------------------------------------------
    base = LoopParameters(
        wbar=1.0, a_v=0.0, a_r=0.0, beta_v_per_s=prm["beta"], f_r_hz=prm["f_r"], dt_s=prm["dt"]
    )
    ar_flag = "" if a_r is None else f" --ar {a_r!r}"
    sources = {"beta": src["beta"], "f_r": src["f_r"], "dt": "paper", "a_r": "experiment"}
    if sweep_input is not None:
        ds = sweep_input.data
        sspec = _spec_of_store(ds, base)
        sres = SweepResult(ds, sweep_input.path, 0)
        sim_sweep = sweep_summary(sspec, sres, refine=True)
        commands["simulation"] = (
            f"interreality sweep --wbar {_axis_text(ds['wbar'].values)} --abar "
            f"{_axis_text(ds['abar'].values)} {phys_flags}"
            + ("" if sspec.a_r is None else f" --ar {sspec.a_r!r}")
            + f" --duration {sspec.duration_s:g} --phi0 {sspec.phi0_rad:g}"
            f" --resume --out {sweep_input.path} --refine --json"
        )
    else:
        sspec = SweepSpec(
            _lin(grids.sweep_wbar),
            _lin(grids.sweep_abar),
            base,
            a_r,
            prm["duration"],
            prm["phi0"],
            sources=sources,
        )
        store = out / "data" / "sweep.zarr"
        sres = sweep(sspec, store, force=True, workers=workers)
        sim_sweep = sweep_summary(sspec, sres, refine=True)
        commands["simulation"] = (
            f"interreality sweep --wbar {_gtext(grids.sweep_wbar)} --abar "
            f"{_gtext(grids.sweep_abar)} {phys_flags}{ar_flag} --refine --json"
        )
    sim_sweep["label"] = "simulation (batch engine)"

    rspec = SweepSpec(
        _lin(grids.response_wbar),
        np.array([RESPONSE_ABAR]),
        base,
        a_r,
        prm["duration"],
        prm["phi0"],
        sources=sources,
    )
    curve = response_curve(rspec, "both", 1e-3)
    commands["response"] = (
        f"interreality response --abar {RESPONSE_ABAR:g} --wbar {_gtext(grids.response_wbar)} "
        f"{phys_flags}{ar_flag} --json"
    )
    sim_runs = []
    for w, a in FIG2_POINTS:
        path = out / "data" / f"run-w{w:g}-a{a:g}.csv"
        o = run_experiment(
            RunSpec(
                LoopParameters.from_abar(
                    w, a, a_r=a_r, beta_v_per_s=prm["beta"], f_r_hz=prm["f_r"], dt_s=prm["dt"]
                ),
                prm["duration"],
                prm["phi0"],
                sources=sources,
            ),
            path,
            force=True,
        )
        sim_runs.append(o)
        commands[f"simulation run w{w:g} a{a:g}"] = (
            f"interreality run --wbar {w:g} --abar {a:g} {phys_flags}{ar_flag} --json"
        )

    return {
        "theory": theory,
        "sim_sweep": sim_sweep,
        "curve": curve,
        "sim_runs": sim_runs,
        "commands": commands,
        "seconds": time.perf_counter() - t0,
    }


# -- helpers ------------------------------------------------------------------------------


def _section(failed: list, name: str, recompute: str, log, make):
    """``make()``, or None with the failure noted in ``failed`` (the report goes on without it).

    A device fault, a timeout or a solver that fails ends only this section:
    the report says it failed, why, and the command that recomputes it. A
    full disk and Ctrl-C still end the whole report.
    """
    import errno

    try:
        return make()
    except (KeyboardInterrupt, MemoryError):
        raise
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise
        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    except Exception as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        if type(exc).__name__ != "RigFault":
            reason = f"{type(exc).__name__}: {reason}"
    failed.append({"section": name, "reason": reason, "recompute": recompute})
    return None


def _calibrate_decays(decays, out, step):
    """Calibrate the decays (ident.calibrate); write data/calibration.json."""
    if not decays:
        return None
    try:
        decay_cal = calibrate(decays)
    except (RecordingError, ValueError) as exc:
        raise InputError(f"--decay: {' '.join(str(exc).split())}") from None
    cal_file = out / "data" / "calibration.json"
    atomic_write_json(cal_file, decay_cal.to_dict())
    step("decays calibrated")
    return decay_cal


def _common_a_r(exps, prm, notes):
    """The fixed a_r shared by the usable experiments (None: a_v = a_r = abar)."""
    usable = [e for e in exps if e.role == "experiment" and not parameter_mismatch(e, prm)]
    a_rs = {round(e.a_r, 12) for e in usable if e.a_r is not None}
    if len(a_rs) > 1:
        notes.append(
            "the experiments use different fixed a_r ("
            + ", ".join(f"{v:.4g}" for v in sorted(a_rs))
            + "); the simulation splits a_v = a_r = abar"
        )
    return next(iter(a_rs)) if len(a_rs) == 1 else None


def _axis_text(v) -> str:
    v = np.asarray(v, float)
    if v.size == 1:
        return f"{v[0]!r}"
    return f"{v[0]!r}:{v[-1]!r}:{v.size}"


def _spec_of_store(ds, base: LoopParameters) -> SweepSpec:
    """The SweepSpec a stored sweep was made with (for refining its edges)."""
    a = ds.attrs
    ar = a.get("a_r_fixed", "none")
    return SweepSpec(
        np.asarray(ds["wbar"].values, float),
        np.asarray(ds["abar"].values, float),
        base.replace(delay_steps=int(a.get("delay_steps", 0))),
        None if ar in ("none", None) else float(ar),
        float(a.get("duration", PAPER.duration_s)),
        float(a.get("phi0", PAPER.phi0_rad)),
        sources=json.loads(a.get("sources", "{}")),
    )


def _describe(e: ReportInput) -> dict:
    return {
        "path": e.path,
        "kind": e.kind,
        "label": e.label,
        "parameters": e.parameters,
        "a_r": e.a_r,
        "notes": e.notes,
    }


def _experiment_sets(exps) -> dict:
    """Experimental edges (stores), response points (stores with abar 0.364), runs."""
    stores, runs, response = [], [], []
    for e in exps:
        if e.kind == "store":
            ds = e.data
            # edges only from a sweep over wbar; a few points on a line are response points
            edges = grid_edges(ds) if ds.sizes["wbar"] >= MIN_EDGE_POINTS else []
            stores.append({"label": e.label, "path": e.path, "edges": edges, "data": ds})
            ab = ds["abar"].values
            k = np.nonzero(np.isclose(ab, RESPONSE_ABAR, atol=1e-9))[0]
            if k.size:
                i = int(k[0])
                st = ds["state"].values[i]
                done = ds["done"].values[i].astype(bool)
                names = {0: "dual", 1: "mixed", 2: "undetermined", 3: "runaway"}
                response.append(
                    {
                        "label": e.label,
                        "path": e.path,
                        "wbar": [float(w) for w in ds["wbar"].values[done]],
                        "grid": [float(w) for w in ds["wbar"].values],
                        "X": [_f(x) for x in ds["X"].values[i][done]],
                        "state": [names.get(int(s)) for s in st[done]],
                    }
                )
        elif e.kind == "run":
            md = e.data.metadata
            p = md.get("parameters", {})
            fs = md.get("final_state") or {}
            runs.append(
                {
                    "label": e.label,
                    "path": e.path,
                    "data": e.data,
                    "summary": {
                        "path": e.path,
                        "label": e.label,
                        "wbar": p.get("wbar"),
                        "abar": p.get("abar"),
                        "a_v": p.get("a_v"),
                        "a_r": p.get("a_r"),
                        "state": fs.get("state"),
                        "X": fs.get("X_rad"),
                        "freq_hz": fs.get("freq_hz"),
                        "phase_rad": fs.get("phase_rad"),
                        "timing": md.get("timing"),
                    },
                }
            )
    return {"stores": stores, "runs": runs, "response": response}


def _f(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _theory_edges(abars, prm) -> dict:
    """abar -> (continuous low, high, sampled low, high) at the report's parameters."""
    if len(abars) == 0:
        return {}
    a = np.asarray(sorted(abars), float)
    cont = critical_wbar(a, prm["beta"], prm["f_r"])
    samp = sampled_boundaries(a, prm["beta"], prm["f_r"], prm["dt"])
    return {
        round(float(x), 9): (
            _f(cont.wbar_low[k]),
            _f(cont.wbar_high[k]),
            _f(samp.wbar_low[k]),
            _f(samp.wbar_high[k]),
        )
        for k, x in enumerate(a)
    }


def _refine_tongue_edges(failed, command, log, exp_sets, tongue, emulator, grids, commands):
    """The emulated tongue's edges refined by tracing (`reports.experiment_edges`), in place."""
    from .experiment_edges import apply_refined_edges, refine_emulated_edges

    store = next((s for s in exp_sets["stores"] if str(s["path"]) == str(tongue.path)), None)
    if store is None:
        return
    nominal = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
    ref = _section(
        failed,
        "refined experimental edges (sim backend, same realism)",
        command,
        log,
        lambda: refine_emulated_edges(
            emulator.emulated,
            nominal,
            store["data"],
            tol=grids.experiment_edge_tol,
            duration_s=grids.experiment_duration_s,
            phi0_rad=PAPER.phi0_rad,
            rig_file=Path(tongue.path).with_name("rig.toml"),
        ),
    )
    if ref is not None:
        apply_refined_edges(exp_sets, tongue.path, ref)
        commands["experiment edges"] = ref.command
        if log:
            log(f"      experimental edges traced to {ref.tolerance:g} ({ref.runs} runs)")


def _linear_limits(emulator, calib, commands) -> dict:
    """``linear_theory_limits`` of report.json: where the linear sampled theory stops.

    The Coulomb onset by simulation (`rig.coulomb_onset`) at the response line, with
    the emulated pendulum's Coulomb friction (or a calibration's, when it has one),
    and what the measurement (encoder, noise) does to the experiment's edges.
    """
    from rig import coulomb_onset

    notes = [
        "The tongue of the theory is the linear instability of the rest state (the "
        "sampled loop's multipliers). It is the onset the experiment sees where the real "
        "pendulum's damping is viscous at small amplitude (linear and quadratic damping: "
        "the quadratic term vanishes at the onset) and the oscillation is measured well "
        "above the encoder's counts and the noise; the edges are then supercritical or "
        "subcritical as l1 says (tongue --criticality)."
    ]
    cc, a_r, who = 0.0, RESPONSE_ABAR, None
    if emulator is not None:
        cc, a_r, who = emulator.emulated.coulomb_rad_per_s2, emulator.emulated.a_r, "emulated"
    elif calib is not None:
        from .calibrated import linear_damping

        dm = linear_damping(calib)
        cc, who = dm.damping.coulomb_rad_per_s2, "calibrated"
    out = {"notes": notes, "coulomb_onset": None}
    if cc > 0:
        base = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
        r = coulomb_onset(base, RESPONSE_ABAR, a_r=a_r, coulomb_rad_per_s2=cc)
        out["coulomb_onset"] = {**r.to_dict(), "summary": r.summary(), "friction_of": who}
        commands["coulomb onset"] = (
            "python -c 'from rig import coulomb_onset; from stability import LoopParameters; "
            f"print(coulomb_onset(LoopParameters(), {RESPONSE_ABAR!r}, a_r={a_r!r}, "
            f"coulomb_rad_per_s2={cc!r}).to_dict())'"
        )
        notes.append(
            "With Coulomb (dry) friction the equivalent viscous damping of a swing grows "
            "without bound as its amplitude goes to zero (2 c_c / (pi omega_0 A)): the rest "
            "state sticks, and the linear theory does not describe a pendulum started at "
            "rest or given a kick below the threshold shown here; above it the onset is the "
            "linear theory's."
        )
    else:
        notes.append("No Coulomb friction in the calibration: no kick threshold to show.")
    return out


def _rig_delay(emulator, exp_sets, cal, rig=None, rig_path=None):
    """The delay of the calibrated theory (`reports.calibrated.rig_delay`)."""
    from .calibrated import rig_delay

    runs = [(r["path"], r["data"].metadata) for r in exp_sets["runs"]]
    return rig_delay(
        emulated=None if emulator is None else emulator.emulated,
        rig=rig,
        rig_path=rig_path,
        runs=runs,
        calib=cal,
    )


def _calibrated_theory(prm, calib, delay, theory_d, exp_sets):
    """``theory_calibrated`` and ``edge_gaps`` (`reports.calibrated.calibrated_theory`)."""
    from .calibrated import calibrated_theory

    abar = np.array([r["abar"] for r in theory_d["boundaries"]], float)
    exp_rows = [r for st in exp_sets["stores"] for r in st["edges"]]
    return calibrated_theory(prm, calib, delay, abar, exp_rows)


def _add_calibrated_columns(table, prm, calib, delay) -> None:
    """Per table row: ``calibrated_low/high`` (the sampled theory at the calibrated
    pendulum and the rig's delay, on the experiment's axis) and
    ``experiment_minus_calibrated_low/high``; None without a calibration."""
    if not table:
        return
    from .calibrated import calibrated_edges

    a = np.array([r["abar"] for r in table], float)
    if calib is None:
        lo = hi = np.full(a.size, np.nan)
    else:
        s, _, scale = calibrated_edges(a, prm, calib, delay.steps)
        lo, hi = s.wbar_low * scale, s.wbar_high * scale
    for k, row in enumerate(table):
        for side, v in (("low", lo[k]), ("high", hi[k])):
            c = _f(v) if np.isfinite(v) else None
            row[f"calibrated_{side}"] = c
            row[f"experiment_minus_calibrated_{side}"] = _diff(row[f"experiment_{side}"], c)


def _critical_table(theory_d, sim_rows, exp_sets, prm) -> list[dict]:
    """wbar_c per abar: continuous, sampled, simulation, experiment, and differences.

    The theory's columns are the theory's own rows where its grid has the abar
    (a computation here for the others).
    """
    sim = {round(r["abar"], 9): r for r in sim_rows}
    exp = {}
    for s in exp_sets["stores"]:
        for r in s["edges"]:
            exp.setdefault(round(r["abar"], 9), (r, s["label"]))
    abars = sorted({*sim, *exp})
    abars = [a for a in abars if a > 0]
    if not abars:
        return []
    known = {}
    for c, b in zip(theory_d["continuous"], theory_d["boundaries"], strict=True):
        known[round(b["abar"], 9)] = (c["wbar_low"], c["wbar_high"], b["wbar_low"], b["wbar_high"])
    known.update(_theory_edges([a for a in abars if a not in known], prm))
    rows = []
    for ab in abars:
        row = {"abar": ab}
        for k, side in enumerate(("low", "high")):
            c = known[ab][k]
            s = known[ab][2 + k]
            m = sim.get(ab, {}).get(f"wbar_{side}")
            e = exp.get(ab, ({}, None))[0].get(f"wbar_{side}")
            row.update(
                {
                    f"continuous_{side}": c,
                    f"sampled_{side}": s,
                    f"simulation_{side}": m,
                    f"experiment_{side}": e,
                    f"sampled_minus_continuous_{side}": _diff(s, c),
                    f"simulation_minus_sampled_{side}": _diff(m, s),
                    f"experiment_minus_sampled_{side}": _diff(e, s),
                    f"experiment_minus_simulation_{side}": _diff(e, m),
                }
            )
        row["experiment_source"] = exp.get(ab, ({}, None))[1]
        row["simulation_edge"] = sim.get(ab, {}).get("edge")
        rows.append(row)
    return rows


def _diff(a, b):
    return None if a is None or b is None else float(a - b)


def _missing(req, emulate, exps, decay_cal, cal, exp_sets) -> list[str]:
    out = []
    if not exps:
        out.append(
            "no experiment: pass run records or sweep stores made on the rig with --experiment"
        )
    else:
        if not exp_sets["stores"] or not any(s["edges"] for s in exp_sets["stores"]):
            out.append("no experimental sweep over wbar: no experimental edges in the table")
        if not exp_sets["response"]:
            out.append(f"no experimental response curve at abar = {RESPONSE_ABAR:g}")
        have = {
            (round(r["summary"]["wbar"] or -1, 9), round(r["summary"]["abar"] or -1, 9))
            for r in exp_sets["runs"]
        }
        for w, a in FIG2_POINTS:
            if (round(w, 9), round(a, 9)) not in have:
                out.append(f"no experimental run at (wbar, abar) = ({w:g}, {a:g}) for Fig. 2")
    if decay_cal is None:
        out.append(
            "no decay: the calibration fit and its residuals need --decay FILE"
            + ("" if cal is None else " (the calibration file's numbers are shown)")
        )
    return out


def _input_paths(req) -> list:
    ps = []
    if req.calibration:
        ps.append(req.calibration)
    if req.rig:
        ps.append(req.rig)
    ps += list(req.decays) + list(req.experiments)
    if req.sweep:
        ps.append(req.sweep)
    return ps
