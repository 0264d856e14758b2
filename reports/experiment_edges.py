"""The emulated experiment's edges, refined by bisection as the simulated ones are.

The emulated tongue (`reports.emulated.emulated_tongue`) is a grid campaign:
its edges, read off the grid (`rig.grid_edges`), are only as fine as the
grid's step (0.05 in wbar in the main job, 0.1 in a quick look), which is
as large as the gaps between the theories the report compares.
`refine_emulated_edges` finds them by tracing (`rig.trace_edges` with the
emulated pendulum's realism options, the command ``sweep --trace`` with
realism flags): brackets from the nominal sampled theory, widened until
they hold, bisected with runs on the sim backend that go on until they have
settled. The grid's own edges are kept beside them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig import TraceRequest, grid_edges, trace_edges
from stability import LoopParameters

__all__ = ["RefinedEdges", "refine_emulated_edges", "apply_refined_edges", "refine_tongue_edges"]


@dataclass(frozen=True)
class RefinedEdges:
    """The experiment's edges by tracing.

    Attributes
    ----------
    boundaries : list of dict
        abar, wbar_low, wbar_high, edge (as a sweep's ``boundaries``).
    grid : list of dict
        The grid's edges (`rig.grid_edges`), for comparison.
    tolerance : float
        Final bracket width [wbar] (the edge is within half of it of the
        settled runs' edge).
    runs : int
        Runs of the paper's duration used (a continued run counts once more).
    elapsed_s : float
        Wall time [s].
    command : str
        The ``interreality`` command that redoes it.
    """

    boundaries: list
    grid: list
    tolerance: float
    runs: int
    elapsed_s: float
    command: str

    def to_dict(self) -> dict:
        """JSON fields of the refinement."""
        return {
            "method": "trace: brackets from the nominal sampled theory, widened until they "
            "hold, bisected with settled runs of the sim backend (same realism)",
            "tolerance": self.tolerance,
            "runs": self.runs,
            "elapsed_s": self.elapsed_s,
            "grid_boundaries": self.grid,
            "command": self.command,
        }


def refine_emulated_edges(
    emulated,
    base: LoopParameters,
    dataset,
    *,
    tol: float,
    duration_s: float,
    phi0_rad: float,
    rig_file=None,
) -> RefinedEdges:
    """The emulated tongue's edges traced to ``tol`` on the same emulated pendulum.

    Parameters
    ----------
    emulated : reports.emulated.EmulatedRig
        The pendulum (its `sim_options`) and its rig (a_r, drive limit).
    base : LoopParameters
        Nominal beta, f_r, dt of the loop (the brackets' theory).
    dataset : xarray.Dataset
        The emulated tongue's store: its abar rows and wbar range.
    tol : float
        Final bracket width [wbar].
    duration_s, phi0_rad : float
        Length of each run before it is continued [s]; initial virtual angle [rad].
    rig_file : str or Path, optional
        The rig file, for the command.

    Returns
    -------
    RefinedEdges
    """
    w = np.asarray(dataset["wbar"].values, float)
    a = tuple(float(x) for x in np.asarray(dataset["abar"].values, float))
    rig = emulated.rig
    o = emulated.sim_options()
    req = TraceRequest(
        a,
        base,
        a_r=rig.a_r,
        wbar_min=float(w.min()),
        wbar_max=float(w.max()),
        tol=float(tol),
        duration_s=float(duration_s),
        phi0_rad=float(phi0_rad),
        sim=o,
        drive_limit_rad=rig.drive_limit_rad,
    )
    res = trace_edges(req)
    rows = f"{a[0]:g}:{a[-1]:g}:{len(a)}" if len(a) > 1 else f"{a[0]:g}"
    cmd = (
        "interreality sweep --trace"
        + ("" if rig_file is None else f" --rig {rig_file}")
        + f" --ar {rig.a_r!r} --abar {rows} --wbar-min {w.min():g} --wbar-max {w.max():g}"
        f" --tol {tol:g} --duration {duration_s:g} --beta {base.beta_v_per_s!r}"
        f" --fr {base.f_r_hz!r} --counts-per-rev {o.counts_per_rev} --noise {o.noise_rad!r}"
        f" --actuator-delay {o.actuator_delay_steps} --quadratic {o.quadratic_per_rad!r}"
        f" --coulomb {o.coulomb_rad_per_s2!r} --true-beta {o.true_beta_per_s!r}"
        f" --true-fr {o.true_f_r_hz!r} --drive-limit {rig.drive_limit_rad!r} --seed {o.seed}"
        " --json"
    )
    return RefinedEdges(
        res.boundaries, grid_edges(dataset), float(tol), res.runs, res.elapsed_s, cmd
    )


def apply_refined_edges(exp_sets: dict, path: str, refined: RefinedEdges) -> bool:
    """Put the refined edges in place of the grid's for the store at ``path``.

    The store's entry of ``exp_sets["stores"]`` gets ``edges`` = the refined
    rows and ``refined`` = `RefinedEdges.to_dict`; True when a store matched.
    """
    hit = False
    for s in exp_sets["stores"]:
        if str(s["path"]) == str(path):
            s["edges"] = list(refined.boundaries)
            s["refined"] = refined.to_dict()
            hit = True
    return hit


def refine_tongue_edges(failed, command, log, exp_sets, tongue, emulator, grids, commands):
    """The emulated tongue's edges refined by tracing (`refine_emulated_edges`), in place.

    A report stage: the store of the emulated tongue in ``exp_sets`` gets its
    refined edges (`apply_refined_edges`), ``commands`` the command that
    redoes them; a failure is a failed section (`reports.stages.section`).
    """
    from stability import PAPER

    from .stages import section

    store = next((s for s in exp_sets["stores"] if str(s["path"]) == str(tongue.path)), None)
    if store is None:
        return
    nominal = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
    ref = section(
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
