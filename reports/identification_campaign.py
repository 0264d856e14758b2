"""Adaptive identification campaigns: the design as a chooser, and the main job's campaign.

`design_chooser` wires an `ident.TongueDesign` to `rig.adaptive_campaign`
(ident and rig do not import each other; reports joins them): it is the
chooser of ``identify --adaptive`` and of the report. `emulated_identification`
is the main job's campaign: the emulated pendulum (`reports.emulated.EmulatedRig`,
the same realism as the report's emulated tongue) identified on the sim
backend by an adaptive campaign of `ADAPTIVE_FULL` or, in a quick look,
`ADAPTIVE_QUICK` (a looser target, a smaller budget), then fitted once more
over every delay, and the figure's edges and likelihood grid computed
(`reports.identification.identification_summary`). It needs no record of the
serial experiment, so the report runs it beside it (`reports.beside`); its
result pickles.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "ADAPTIVE_FULL",
    "ADAPTIVE_QUICK",
    "AdaptivePlan",
    "EmulatedIdentification",
    "design_chooser",
    "emulated_identification",
]


def design_chooser(design, prior=None, log=None):
    """The chooser of `rig.adaptive_campaign` that asks ``design`` for each next run.

    Parameters
    ----------
    design : ident.TongueDesign
    prior : dict, optional
        Runs made before the campaign (`reports.tongue_inputs.read_runs`):
        the design sees them with the campaign's own.
    log : callable, optional
        ``log(message)`` with the estimate after each update that has one.

    Returns
    -------
    callable
        ``chooser(runs, remaining) -> rig.AdaptiveChoice``; the journal's
        update is `ident.DesignStep.to_dict`.
    """
    from rig import AdaptiveChoice

    def num(v):
        return float("nan") if v is None else float(v)

    def chooser(runs, remaining):
        done = [r for r in runs if r.state is not None]
        cols = {
            k: list(prior[k]) if prior else [] for k in ("wbar", "abar", "state", "g", "se", "X")
        }
        for r in done:
            cols["wbar"].append(r.wbar)
            cols["abar"].append(r.abar)
            cols["state"].append(r.state)
            cols["g"].append(num(r.growth_per_s))
            cols["se"].append(num(r.growth_se_per_s))
            cols["X"].append(num(r.X_rad))
        st = design.step(
            cols["wbar"], cols["abar"], cols["state"], cols["g"], cols["se"], remaining, cols["X"]
        )
        d = st.to_dict()
        if log is not None and d["f_r"] is not None:
            s = d["f_r_sigma"] if d["f_r_sigma"] is not None else float("nan")
            log(
                f"after {len(runs)} runs ({d['phase']}): f_r {d['f_r']:.5f} +- {s:.5f} Hz, "
                f"beta {d['beta']:.4f} 1/s, delay {d['delay_steps']} ({st.elapsed_s:.2f} s)"
            )
        return AdaptiveChoice(st.wbar, st.abar, d, st.stop)

    return chooser


@dataclass(frozen=True)
class AdaptivePlan:
    """The report's adaptive identification campaign: its budget and target.

    Attributes
    ----------
    budget : int
        Largest number of runs.
    target_sigma_fr_relative : float
        Stop when sigma(f_r) / f_r_nominal is at most this (and the delay is
        decided, `ident.TongueDesign`).
    delay_max : int
        Delays 0..delay_max [loop steps] tried.
    rows : tuple of float
        The couplings abar of the runs (two rows above the tip), evenly
        spaced: the command names them ``--abar START:STOP:COUNT``.
    duration_s : float
        Length of each run [s] (the paper's 45 s: a sim run costs milliseconds).
    phi0_rad : float
        Initial virtual angle [rad]: near rest, so that a run's growth rate is
        the rest state's (evidence "growth", as ``identify --adaptive``).
    n_grid : int
        Points per axis of the figure's likelihood grid (`ident.likelihood_grid`).
    """

    budget: int = 40
    target_sigma_fr_relative: float = 0.002
    delay_max: int = 2
    rows: tuple = (0.25, 0.4)
    duration_s: float = 45.0
    phi0_rad: float = 0.03
    n_grid: int = 21


#: The main job's campaign: the issue's target, sigma(f_r) / f_r < 0.2 %.
ADAPTIVE_FULL = AdaptivePlan()
#: ``report --quick``: a target of 0.5 % and a budget of 20 runs (each update of the
#: design costs 0.3-1 s of CPU: 20 runs are 6-7 s of it, 28 runs to the main job's target
#: 8-9 s, which on two cores would lengthen the quick look), a 15 x 15 likelihood grid.
ADAPTIVE_QUICK = AdaptivePlan(budget=20, target_sigma_fr_relative=0.005, n_grid=15)


@dataclass(frozen=True)
class EmulatedIdentification:
    """The main job's adaptive campaign and its fit (it pickles: made in a child).

    Attributes
    ----------
    path : str
        The campaign's folder (journal.jsonl, runs/).
    plan : AdaptivePlan
    target_sigma_fr : float
        The target in Hz (``plan.target_sigma_fr_relative`` times the nominal f_r).
    runs_made : int
    stopped : str
        "targets" or "budget" (`rig.AdaptiveResult.stopped`).
    data : ident.TongueData
        The campaign's runs read back from its folder.
    fit : ident.TongueFit
        The final fit over every delay, from the design's last fit.
    summary : reports.identification.IdentificationSummary
        The figure's edges and likelihood grid (its choices from the journal).
    command : str
        The ``identify --adaptive`` command that makes the same campaign.
    elapsed_s, cpu_s : float
        Wall and CPU time of the campaign, the fit and the summary [s].
    """

    path: str
    plan: AdaptivePlan
    target_sigma_fr: float
    runs_made: int
    stopped: str
    data: object
    fit: object
    summary: object
    command: str
    elapsed_s: float
    cpu_s: float


def _command(emulated, plan, target, a_r, limit, rig_file) -> str:
    o = emulated.sim_options()
    return (
        f"interreality identify --adaptive --budget {plan.budget} --target-sigma-fr {target!r} "
        f"--delay-max {plan.delay_max} --abar {plan.rows[0]:g}:{plan.rows[-1]:g}:"
        f"{len(plan.rows)} --duration {plan.duration_s:g} --phi0 {plan.phi0_rad:g} "
        f"--rig {rig_file} --ar {a_r!r} --drive-limit {limit!r} "
        f"--counts-per-rev {o.counts_per_rev} --noise {o.noise_rad!r} "
        f"--actuator-delay {o.actuator_delay_steps} --quadratic {o.quadratic_per_rad!r} "
        f"--coulomb {o.coulomb_rad_per_s2!r} --true-beta {o.true_beta_per_s!r} "
        f"--true-fr {o.true_f_r_hz!r} --seed {o.seed} --plot identification.png --json"
    )


def emulated_identification(emulated, base, folder, plan: AdaptivePlan, rig_file=None):
    """The emulated pendulum identified by an adaptive campaign on the sim backend.

    Parameters
    ----------
    emulated : reports.emulated.EmulatedRig
        The pendulum's truth and rig (its `sim_options`, the lever's a_r and
        the drive limit, as the report's emulated tongue).
    base : stability.LoopParameters
        The nominal parameters the runs are set up with (beta, f_r, dt).
    folder : str or Path
        The campaign's folder (replaced when it is a campaign of ours).
    plan : AdaptivePlan
    rig_file : str or Path, optional
        The emulated rig's file, named in the command (default
        ``folder``'s sibling rig.toml).

    Returns
    -------
    EmulatedIdentification
    """
    from ident import TongueDesign, fit_tongue
    from rig import AdaptiveSpec, adaptive_campaign

    from .identification import adaptive_choices, identification_summary
    from .tongue_inputs import backend_quantum, read_runs, tongue_data

    t, c = time.perf_counter(), time.process_time()
    folder = Path(folder)
    rig = emulated.rig
    a_r, limit = float(rig.a_r), float(rig.drive_limit_rad)
    sim = emulated.sim_options()
    target = plan.target_sigma_fr_relative * base.f_r_hz
    spec = AdaptiveSpec(base, "sim", plan.budget, plan.duration_s, plan.phi0_rad, a_r, sim, limit)
    design = TongueDesign(
        base.beta_v_per_s,
        base.f_r_hz,
        base.dt_s,
        rows=plan.rows,
        delay_max=plan.delay_max,
        target_sigma_fr=target,
        evidence="growth",
        quantum_rad=backend_quantum("sim", sim, rig),
        noise_rad=sim.noise_rad or None,
    )
    res = adaptive_campaign(spec, design_chooser(design), folder, rig=rig, force=True)
    # the runs as any reader of the folder sees them (`identify --campaign FOLDER`)
    data = tongue_data(read_runs([str(folder)]))
    last = design.last_fit
    fit = fit_tongue(
        data,
        delay_max=plan.delay_max,
        evidence="growth",
        start=None if last is None else last.u_by_delay,
    )
    summary = identification_summary(
        data, fit, choices=adaptive_choices([folder]), n_grid=plan.n_grid
    )
    rig_file = folder.with_name("rig.toml") if rig_file is None else rig_file
    return EmulatedIdentification(
        str(folder),
        plan,
        target,
        res.runs_made,
        res.stopped,
        data,
        fit,
        summary,
        _command(emulated, plan, target, a_r, limit, rig_file),
        round(time.perf_counter() - t, 3),
        round(time.process_time() - c, 3),
    )
