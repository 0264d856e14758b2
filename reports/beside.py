"""The main job's computation beside its real-time experiment.

`beside_the_experiment` is what the report computes while the emulated
experiment runs in real time (`reports.report` runs it in a forked child,
`reports._background.Background`): everything that needs no record of the
serial experiment, i.e. the theory and simulation, the emulated tongue on the
sim backend, its edges refined by tracing and the Coulomb onset with the
emulated pendulum's friction. Its result, `Beside`, pickles.
`identification_beside` is the adaptive identification campaign on the sim
backend with the same realism (`reports.identification_campaign`), which the
report runs in a second child beside the first.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from stability import PAPER, LoopParameters

from .calibrated import linear_theory_limits
from .experiment_edges import refine_emulated_edges
from .identification_campaign import emulated_identification
from .inputs import load_input
from .stages import emulated_tongue_section, section, theory_and_simulation

__all__ = ["Beside", "beside_the_experiment", "identification_beside"]


@dataclass(frozen=True)
class Beside:
    """What `beside_the_experiment` computed (it pickles: it comes back from a child)."""

    simulation: object
    tongue: object
    refined: object
    limits: object
    commands: dict
    failed: list
    elapsed_s: float | None = None


def beside_the_experiment(prm, grids, a_r, out, sweep_input, emulator, job) -> Beside:
    """The report's computation that needs no record of the serial experiment.

    The theory and simulation (`theory_and_simulation`), the emulated tongue on
    the sim backend, its edges refined by tracing and the Coulomb onset with
    the emulated pendulum's friction; failures as sections, in ``failed``.
    """
    t0 = time.perf_counter()
    failed: list[dict] = []
    sim = theory_and_simulation(prm, grids, a_r, out, sweep_input)
    tongue = emulated_tongue_section(emulator.emulated, grids, out, failed, job.command)
    nominal = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
    refined = None
    if tongue is not None:
        refined = section(
            failed,
            "refined experimental edges (sim backend, same realism)",
            job.command,
            None,
            lambda: refine_emulated_edges(
                emulator.emulated,
                nominal,
                load_input(tongue.path, "--experiment").data,
                tol=grids.experiment_edge_tol,
                duration_s=grids.experiment_duration_s,
                phi0_rad=PAPER.phi0_rad,
                rig_file=Path(tongue.path).with_name("rig.toml"),
            ),
        )
    commands: dict = {}
    limits = section(
        failed,
        "where the linear theory stops applying (Coulomb onset)",
        job.command,
        None,
        lambda: linear_theory_limits(emulator, None, commands),
    )
    elapsed = round(time.perf_counter() - t0, 3)
    return Beside(sim, tongue, refined, limits, commands, failed, elapsed)


def identification_beside(emulator, grids, out, job) -> tuple:
    """The adaptive identification campaign of the main job, as a section.

    `emulated_identification` into experiment/identification/ with
    ``grids.identification``'s budget and target, on the sim backend with the
    emulated pendulum's realism: it needs neither the serial experiment's
    records nor `beside_the_experiment`'s results, so the report runs it in a
    child of its own beside both (a second core while the host waits on the
    device). Returns (`reports.identification_campaign.EmulatedIdentification`
    or None, the failed sections).
    """
    failed: list[dict] = []
    experiment = out / "experiment"
    nominal = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
    made = section(
        failed,
        "identification from the tongue",
        job.command,
        None,
        lambda: emulated_identification(
            emulator.emulated,
            nominal,
            experiment / "identification",
            grids.identification,
            rig_file=experiment / "rig.toml",
        ),
    )
    return made, failed
