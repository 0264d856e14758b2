"""Adaptive identification campaigns: the design as a chooser, and the main job's campaign.

`design_chooser` wires an `ident.TongueDesign` to `rig.adaptive_campaign`
(ident and rig do not import each other; reports joins them): it is the
chooser of ``identify --adaptive`` and of the report, and `campaign_fit` the
final fit of both. `emulated_identification`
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
    "campaign_fit",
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


def campaign_fit(data, last, delay_max: int, evidence: str, *, fit_a_r_scale: bool = False):
    """The final fit of the runs (``identify`` and the report's campaign alike).

    Every delay 0..delay_max optimised again (`ident.fit_tongue`), from the
    design's last fit ``last`` when there is one and its likelihood is this
    one's: the design's runs carry no noise zone, so with the runs' noise
    known (``data.noise_rad``) the fit starts from its own grid, which a
    resumed campaign repeats.

    Returns
    -------
    ident.TongueFit
    """
    from ident import fit_tongue

    start = None if last is None or fit_a_r_scale or data.noise_rad else last.u_by_delay
    return fit_tongue(
        data,
        delay_max=delay_max,
        fit_a_r_scale=fit_a_r_scale,
        evidence=evidence,
        start=start,
    )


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
    bracket : float or None
        `ident.TongueDesign`'s ``bracket`` [wbar]: bisect until every edge is
        bracketed to this before the fit chooses (None: the design's default,
        the fit choosing once every edge is bracketed at all).
    """

    budget: int = 40
    target_sigma_fr_relative: float = 0.002
    delay_max: int = 2
    rows: tuple = (0.25, 0.4)
    duration_s: float = 45.0
    phi0_rad: float = 0.03
    n_grid: int = 21
    bracket: float | None = None


#: The main job's campaign: the issue's target, sigma(f_r) / f_r < 0.2 %, the design as it
#: is (28 runs, 8-10 s of CPU beside a 58 s experiment).
ADAPTIVE_FULL = AdaptivePlan()
#: ``report --quick``: a target of 0.5 %, a budget of 30 runs, and every edge bisected to
#: 0.03 in wbar before the fit chooses (the design's fits from the sixth run on cost 0.3-1 s
#: of CPU each, 6-9 s for 20-28 runs, more than a quick look's 10 s experiment leaves on
#: two cores; bisected first, 1.5-1.9 s), a 15 x 15 likelihood grid.
ADAPTIVE_QUICK = AdaptivePlan(budget=30, target_sigma_fr_relative=0.005, n_grid=15, bracket=0.03)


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
        f"--true-fr {o.true_f_r_hz!r} --seed {o.seed}"
        + ("" if plan.bracket is None else f" --bracket {plan.bracket!r}")
        + " --plot identification.png --json"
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
    from ident import TongueDesign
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
        phi0_rad=plan.phi0_rad,
        a_r=a_r,
        **({} if plan.bracket is None else {"bracket": plan.bracket}),
    )
    res = adaptive_campaign(spec, design_chooser(design), folder, rig=rig, force=True)
    # the runs as any reader of the folder sees them (`identify --campaign FOLDER`)
    data = tongue_data(read_runs([str(folder)]))
    fit = campaign_fit(data, design.last_fit, plan.delay_max, "growth")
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
