"""The main job's computation beside its real-time experiment.

`beside_the_experiment` is what the report computes while the emulated
experiment runs in real time (`reports.report` runs it in a forked child,
`reports._background.Background`): everything that needs no record of the
serial experiment, i.e. the theory and simulation, the emulated tongue on the
sim backend, its edges refined by tracing, the Coulomb onset with the
emulated pendulum's friction and the adaptive identification campaign on the
sim backend with the same realism (`reports.identification_campaign`). Its
result, `Beside`, pickles.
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

__all__ = ["Beside", "beside_the_experiment"]


@dataclass(frozen=True)
class Beside:
    """What `beside_the_experiment` computed (it pickles: it comes back from a child)."""

    simulation: object
    tongue: object
    refined: object
    limits: object
    commands: dict
    failed: list
    identification: object = None
    elapsed_s: float | None = None


def beside_the_experiment(prm, grids, a_r, out, sweep_input, emulator, job) -> Beside:
    """The report's computation that needs no record of the serial experiment.

    The theory and simulation (`theory_and_simulation`), the emulated tongue on
    the sim backend, its edges refined by tracing, the Coulomb onset with the
    emulated pendulum's friction and the adaptive identification campaign
    (`emulated_identification`, into experiment/identification/, with
    ``grids.identification``'s budget and target); failures as sections, in
    ``failed``.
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
    experiment = out / "experiment"
    identification = section(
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
    elapsed = round(time.perf_counter() - t0, 3)
    return Beside(sim, tongue, refined, limits, commands, failed, identification, elapsed)
