"""The report's experiment: its inputs sorted against the parameters, and what they show.

`sort_given_sweep` and `sort_experiments` keep the inputs made with the
report's physics and set the others aside with the reason (`Sorted`);
`common_a_r` is the fixed a_r they share; `experiment_sets` reads the used
inputs into the experiment's edges (sweep stores), response points (stores
with the response line) and runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rig import grid_edges

from .inputs import ReportInput, parameter_mismatch
from .stages import RESPONSE_ABAR

__all__ = [
    "Sorted",
    "sort_given_sweep",
    "sort_experiments",
    "common_a_r",
    "experiment_sets",
    "describe",
    "MIN_EDGE_POINTS",
]

#: Fewest wbar points of an experimental store whose edges enter the table.
MIN_EDGE_POINTS = 5


@dataclass(frozen=True)
class Sorted:
    """Inputs sorted against the report's parameters.

    Attributes
    ----------
    used : list of ReportInput
        Experiments made with the report's physics.
    set_aside : list of dict
        {"path", "why"} of the others.
    notes : list of str
        What the used inputs say of themselves, and how they were used.
    sweep_input : ReportInput or None
        A given simulated sweep to use instead of computing one.
    """

    used: list = field(default_factory=list)
    set_aside: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    sweep_input: ReportInput | None = None


def sort_given_sweep(given: ReportInput | None, prm: dict) -> Sorted:
    """The ``--sweep`` store: an experiment, the simulation to use, or set aside."""
    if given is None:
        return Sorted()
    mism = parameter_mismatch(given, prm)
    if given.role == "experiment":
        if mism:
            return Sorted(set_aside=[{"path": given.path, "why": "made with " + "; ".join(mism)}])
        return Sorted(
            used=[given], notes=[f"--sweep {given.path}: {given.label}; shown as experiment"]
        )
    if mism:
        why = "made with " + "; ".join(mism) + "; the simulated sweep was recomputed"
        return Sorted(set_aside=[{"path": given.path, "why": why}])
    return Sorted(notes=list(given.notes), sweep_input=given)


def sort_experiments(exps, prm: dict) -> Sorted:
    """The experiments made with the report's beta, f_r and dt; the others set aside."""
    s = Sorted()
    for e in exps:
        mism = parameter_mismatch(e, prm)
        if e.role != "experiment":
            s.set_aside.append(
                {"path": e.path, "why": f"{e.label}: not an experiment (pass it with --sweep)"}
            )
        elif mism:
            s.set_aside.append({"path": e.path, "why": "made with " + "; ".join(mism)})
        else:
            s.used.append(e)
            s.notes.extend(e.notes)
    return s


def common_a_r(exps, prm: dict, notes: list) -> float | None:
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


def describe(e: ReportInput) -> dict:
    """An input as report.json lists it."""
    return {
        "path": e.path,
        "kind": e.kind,
        "label": e.label,
        "parameters": e.parameters,
        "a_r": e.a_r,
        "notes": e.notes,
    }


def _f(x):
    return None if x is None or not np.isfinite(x) else float(x)


def experiment_sets(exps) -> dict:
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
