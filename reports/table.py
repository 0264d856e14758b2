"""The report's comparison: wbar_c per abar from theory, simulation and experiment.

`compare` is the stage: `critical_table` gathers per abar the continuous
and sampled theory's edges, the simulated (refined) and the experimental
edges and their differences; `calibrated_theory` computes the sampled
theory at the calibrated pendulum and the rig's delay, on the experiment's
wbar axis, with the gaps of the experimental edges to the nominal and the
calibrated theory; `add_calibrated_columns` adds it to the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stability import (
    TongueBoundary,
    boundary_of,
)

__all__ = ["Comparison", "compare", "critical_table", "calibrated_theory"]


@dataclass(frozen=True)
class Comparison:
    """The comparison stage's results.

    Attributes
    ----------
    table : list of dict
        `critical_table` rows with the calibrated columns.
    theory_calibrated : dict or None
        `calibrated_theory` (None without a calibration).
    edge_gaps : dict
        {"experiment_vs_nominal", "experiment_vs_calibrated"}: {"max", "median", "n"}.
    """

    table: list
    theory_calibrated: dict | None
    edge_gaps: dict


def compare(prm, calib, delay, theory_d: dict, sim_rows, exp_sets) -> Comparison:
    """The table and the calibrated theory of a report.

    Parameters
    ----------
    prm : reports.stages.ReportParameters
    calib : calibration or None
        The decays' calibration, else the calibration file's (its beta, f_r).
    delay : reports.calibrated.RigDelay or int
        The rig's delay (and where it came from) or a number of loop steps.
    theory_d : dict
        The theory's JSON (`stability.TongueResult.to_dict`).
    sim_rows : list of dict
        The simulated edges (`rig.sweep_summary`'s ``boundaries``).
    exp_sets : dict
        `reports.experiment_sets.experiment_sets` of the used experiments.
    """
    theory_cal, gaps = calibrated_theory(prm, calib, delay, theory_d, exp_sets)
    table = critical_table(theory_d, sim_rows, exp_sets, prm)
    add_calibrated_columns(table, prm, calib, delay)
    return Comparison(table, theory_cal, gaps)


def _f(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _theory_edges(abars, prm) -> tuple[TongueBoundary, TongueBoundary]:
    """The continuous and the sampled boundary at the report's parameters, rows ``abars``."""
    a = np.asarray(sorted(abars), float)
    return boundary_of(a, prm.model.replace(dt_s=0.0)), boundary_of(a, prm.model)


def _abar_union(*groups) -> list[float]:
    """The abar of several row sets, each once (values within 1e-9 of another are one)."""
    out: list[float] = []
    for a in sorted(float(x) for g in groups for x in g):
        if not out or not np.isclose(a, out[-1], rtol=1e-9, atol=1e-12):
            out.append(a)
    return out


def _delay(delay):
    """A `reports.calibrated.RigDelay` from one, or from a whole number of steps."""
    from .calibrated import RigDelay

    if isinstance(delay, RigDelay):
        return delay
    return RigDelay(int(delay), "given", "a delay given in steps")


def calibrated_theory(prm, calib, delay, theory_d, exp_sets):
    """The sampled theory at the calibrated pendulum and the rig's delay, and the edge gaps.

    `reports.calibrated.calibrated_theory` over the theory's rows and the
    experimental edges of ``exp_sets`` (refined where the report refined
    them): the virtual pendulum at the nominal beta, the real one at the
    calibration's f_r and linear damping (`reports.calibrated.linear_damping`),
    the rig's delay; wbar on the experiment's axis.

    Returns
    -------
    (dict or None, dict)
        ``theory_calibrated`` (None without a calibration) and ``edge_gaps``:
        {"experiment_vs_nominal", "experiment_vs_calibrated"}: {"max", "median", "n",
        "edges", "grid_edges_left_out"} of |experiment - theory| over the experiment's
        finest edges (`reports.calibrated.finest_edges`: the refined ones when the
        report refined any, "edges": "refined", the grid edges of the other stores
        then left out and counted; else the grid's, "edges": "grid").
    """
    from .calibrated import calibrated_theory as theory_at
    from .calibrated import finest_edges

    abar = np.array([r["abar"] for r in theory_d["boundaries"]], float)
    exp_rows, kind, left_out = finest_edges(exp_sets["stores"])
    theory_cal, gaps = theory_at(prm.to_dict(), calib, _delay(delay), abar, exp_rows)
    for g in gaps.values():
        g["edges"] = kind
        g["grid_edges_left_out"] = left_out
    return theory_cal, gaps


def add_calibrated_columns(table, prm, calib, delay) -> None:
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
        s, _, scale = calibrated_edges(a, prm.to_dict(), calib, _delay(delay).steps)
        lo, hi = s.wbar_low * scale, s.wbar_high * scale
    for k, row in enumerate(table):
        for side, v in (("low", lo[k]), ("high", hi[k])):
            c = _f(v) if np.isfinite(v) else None
            row[f"calibrated_{side}"] = c
            row[f"experiment_minus_calibrated_{side}"] = _diff(row[f"experiment_{side}"], c)


def critical_table(theory_d, sim_rows, exp_sets, prm) -> list[dict]:
    """wbar_c per abar: continuous, sampled, simulation, experiment, and differences.

    The theory's columns are the theory's own rows where its grid has the abar
    (a computation here for the others).
    """
    sim = TongueBoundary.from_rows(sim_rows)
    stores = [(TongueBoundary.from_rows(st["edges"]), st["label"]) for st in exp_sets["stores"]]
    abars = [a for a in _abar_union(sim.abar, *(b.abar for b, _ in stores)) if a > 0]
    if not abars:
        return []
    # the theory's own rows where its grid has the abar, a computation for the others
    theory = (
        TongueBoundary.from_rows(theory_d["continuous"]),
        TongueBoundary.from_rows(theory_d["boundaries"]),
    )
    missing = [a for a in abars if theory[1].index(a) is None]
    extra = _theory_edges(missing, prm) if missing else None

    def theory_at(ab):
        for cont, samp in (theory,) if extra is None else (theory, extra):
            k = samp.index(ab)
            if k is not None:
                return (
                    _f(cont.wbar_low[k]),
                    _f(cont.wbar_high[k]),
                    _f(samp.wbar_low[k]),
                    _f(samp.wbar_high[k]),
                )
        raise AssertionError(ab)  # every abar is in one of the two

    def at(b, ab, side):
        k = b.index(ab)
        return None if k is None else _f(getattr(b, f"wbar_{side}")[k])

    def experiment_of(ab):  # the first store with a row at abar
        return next(((b, label) for b, label in stores if b.index(ab) is not None), (None, None))

    rows = []
    for ab in abars:
        row = {"abar": ab}
        known = theory_at(ab)
        store, label = experiment_of(ab)
        for k, side in enumerate(("low", "high")):
            c = known[k]
            s = known[2 + k]
            m = at(sim, ab, side)
            e = None if store is None else at(store, ab, side)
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
        row["experiment_source"] = label
        k = sim.index(ab)
        row["simulation_edge"] = None if k is None else sim.edge[k]
        rows.append(row)
    return rows


def _diff(a, b):
    return None if a is None or b is None else float(a - b)
