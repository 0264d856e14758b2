"""Grid sweeps of the simulated tongue, written tile by tile to a Zarr store.

`sweep` runs the batch engine (`rig.batch`) over a (abar, wbar) grid in
tiles, on an executor (`rig.executors`: numba threads in this process,
local processes or Dask); finished tiles are written into the Zarr store
(`rig.store`, its layout and rules) by a writer thread while the next ones
are computed, whole chunks at a time, results before ``done``
(`rig._store_writer`), so an interruption, even SIGKILL, loses at most the
tiles in flight or waiting for their chunk, and ``resume=True`` computes
only what is not done. `settle_sweep` runs a finished sweep's points on
until settled; `sweep_summary` is the JSON of ``interreality sweep``. The
edges are `rig.edges`, response curves `rig.response`, experimental sweeps
`rig.campaigns`.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stability import PAPER, STEP_VERSION, LoopParameters, ModelParameters, ResultDisplay
from stability.outputs import no_space, written_beside
from stability.params import grid_axes
from stability.replacing import swap_in
from stability.states import FLAG_VALUES

from ._store_writer import StoreMaker, StoreWriter
from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig, SettleRule
from .edges import grid_edges, refine_edges, state_counts, with_undetermined
from .executors import DaskExecutor, LocalExecutor, ProcessExecutor, group_tiles
from .locking import output_lock
from .run import n_steps_for
from .store import (
    BYTES_PER_POINT,
    FLAG_MEANINGS,
    RESULTS,
    SweepArrays,
    is_enospc,
    partial_store_path,
    prepare_store,
    put_points,
    store_layout,
    store_target,
)

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "SweepSpec",
    "SweepResult",
    "sweep",
    "compute_tiles",
    "sweep_summary",
    "settle_sweep",
]


@dataclass(frozen=True)
class SweepSpec:
    """A grid sweep.

    Parameters
    ----------
    wbar, abar : ndarray
        Grid axes.
    base : LoopParameters
        beta, f_r, dt (and damping, delay) for every point.
    a_r : float or None
        Fixed a_r (a_v = abar^2 / a_r); None: a_v = a_r = abar.
    duration_s, phi0_rad : float
    tile : int
        Points per tile (along wbar, one abar row at a time, at most).
    sources : dict
        Where the parameters came from.
    """

    wbar: np.ndarray
    abar: np.ndarray
    base: LoopParameters
    a_r: float | None = None
    duration_s: float = PAPER.duration_s
    phi0_rad: float = PAPER.phi0_rad
    tile: int = 2000
    sources: dict | None = None

    def __post_init__(self):
        # checked before the grid is allocated
        w, a = grid_axes(self.wbar, self.abar, BYTES_PER_POINT)
        object.__setattr__(self, "wbar", w)
        object.__setattr__(self, "abar", a)

    def attrs(self) -> dict:
        """The parameters as dataset attributes (JSON-able)."""
        b = self.base
        return {
            **ModelParameters.of(b).to_dict(),  # beta, f_r, dt, delay_steps, velocity, beta_r
            "duration": self.duration_s,
            "phi0": self.phi0_rad,
            "a_r_fixed": "none" if self.a_r is None else self.a_r,
            "delay_steps": b.delay_steps,
            "velocity": b.velocity,
            "damping_r": json.dumps(
                {
                    "beta_per_s": b.damping_r.beta_per_s,
                    "quadratic_per_rad": b.damping_r.quadratic_per_rad,
                    "coulomb_rad_per_s2": b.damping_r.coulomb_rad_per_s2,
                }
            ),
            "step_version": STEP_VERSION,
            "sources": json.dumps(self.sources or {}),
        }


class SweepResult(ResultDisplay):
    """A finished (or resumed) sweep.

    Parameters
    ----------
    dataset : xarray.Dataset or rig.store.SweepArrays
        The grid's variables; arrays are made into a dataset when it is first
        asked for (importing xarray, which a sweep itself does not need).
    path : str or None
    computed : int

    Attributes
    ----------
    dataset : xarray.Dataset
    arrays : rig.store.SweepArrays
        The same variables as numpy arrays (no xarray).
    path : str or None
    computed : int
        Points computed by this call.
    """

    __slots__ = ("_data", "path", "computed")

    def __init__(self, dataset, path: str | None, computed: int):
        object.__setattr__(self, "_data", dataset)
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "computed", int(computed))

    def __setattr__(self, name, value):  # frozen, as every result object
        raise AttributeError(f"SweepResult is frozen: cannot set {name}")

    @property
    def dataset(self) -> xr.Dataset:
        """The grid as an xarray.Dataset (made once from the arrays, sharing them)."""
        if isinstance(self._data, SweepArrays):
            object.__setattr__(self, "_data", self._data.to_dataset())
        return self._data

    @property
    def arrays(self) -> SweepArrays:
        """The grid's variables and attributes as numpy arrays (`rig.store.SweepArrays`)."""
        return SweepArrays.of(self._data)

    def summary(self) -> str:
        """The facts of the sweep: grid, states counted, the edges of the mixed region."""
        ds = self.arrays
        w, a = ds["wbar"].values, ds["abar"].values
        st = ds["state"].values
        lines = [
            f"sweep of {w.size} wbar x {a.size} abar = {w.size * a.size} points "
            f"(wbar {w.min():g} .. {w.max():g}, abar {a.min():g} .. {a.max():g}), "
            f"{self.computed} computed by this call",
        ]
        counts = ", ".join(f"{name} {n}" for name, n in state_counts(st).items() if n)
        lines.append(f"states: {counts or 'none yet'}")
        mixed = STATE_CODES["mixed"]
        for i, ab in enumerate(a):
            ws = w[st[i] == mixed]
            if ws.size:
                lines.append(f"  abar {ab:.3f}: mixed for wbar {ws.min():.4f} .. {ws.max():.4f}")
        lines.append(f"store: {self.path or '-'}")
        return "\n".join(lines) + "\n"


def _tiles(spec: SweepSpec):
    n = spec.wbar.size
    step = max(1, min(n, spec.tile))
    for i in range(spec.abar.size):
        for j0 in range(0, n, step):
            yield i, slice(j0, min(n, j0 + step))


def compute_tiles(spec: SweepSpec, tiles, parallel: bool = False) -> list:
    """Tiles ((i, j0, j1) each: abar row i, wbar columns j0:j1) in one call of the batch engine.

    A top-level function of picklable arguments, so that worker processes and
    Dask workers run it as it is. Points are independent, so grouping tiles
    changes no bit; one call for many short rows spares the threads a start
    and a wait per row.

    Returns
    -------
    list of tuple
        (i, j0, j1, X, state, growth_per_s, freq_hz, phase_rad) per tile.
    """
    n_steps = n_steps_for(spec.duration_s, spec.base.dt_s)
    cfg = ClassifierConfig.for_loop(spec.base.dt_s, spec.base.f_r_hz)
    w = np.concatenate([spec.wbar[j0:j1] for _, j0, j1 in tiles])
    a = np.concatenate([np.full(j1 - j0, spec.abar[i]) for i, j0, j1 in tiles])
    r = run_points(
        spec.base,
        w,
        a,
        spec.a_r,
        n_steps=n_steps,
        phi0_rad=spec.phi0_rad,
        classifier=cfg,
        parallel=parallel,
    )
    out, k = [], 0
    for i, j0, j1 in tiles:
        sl = slice(k, k + j1 - j0)
        out.append(
            (i, j0, j1, r.X[sl], r.state[sl], r.growth_per_s[sl], r.freq_hz[sl], r.phase_rad[sl])
        )
        k += j1 - j0
    return out


def sweep(
    spec: SweepSpec,
    out=None,
    *,
    resume: bool = False,
    force: bool = False,
    progress=None,
    workers: int = 1,
    scheduler: str | None = None,
    processes: bool = False,
) -> SweepResult:
    """Run a grid sweep, writing each finished tile to ``out`` (a Zarr store).

    Parameters
    ----------
    spec : SweepSpec
    out : str or Path, optional
        Zarr store directory; None keeps the result in memory only.
    resume : bool
        Continue an existing store made with the same parameters.
    force : bool
        Overwrite an existing store.
    progress : callable, optional
        ``progress(done_points, total_points)`` after each tile.
    workers : int
        Local cores to use: numba threads in this process (the faster way on
        one machine: no start-up, compiled code loaded once), or worker
        processes with ``processes=True``.
    scheduler : str, optional
        Address of a Dask distributed scheduler to run the tiles on.
    processes : bool
        Use ``workers`` local processes instead of threads.

    Returns
    -------
    SweepResult

    Raises
    ------
    FileExistsError
        ``out`` exists and neither resume nor force; `rig.OutputBusyError`:
        another sweep is writing ``out``.
    ValueError
        ``resume`` against a store made with other parameters or grid.
    """
    held = contextlib.nullcontext() if out is None else output_lock(out)
    with held:  # one sweep at a time writes a store (rig.locking)
        return _sweep(spec, out, resume, force, progress, workers, scheduler, processes)


def _sweep(spec, out, resume, force, progress, workers, scheduler, processes):
    """`sweep` of ``spec`` into ``out``, which this process holds (`rig.locking`)."""
    final = None if out is None else Path(out)
    final_nc = None
    if final is not None and final.suffix == ".nc":
        # NetCDF is written whole at the end; the tiles go to a Zarr store beside it
        final_nc = final
        if not partial_store_path(final).exists() and resume and final_nc.exists():
            raise ValueError(f"resume: {final_nc} is already complete")
    path = None if final is None else store_target(final, resume, force)
    if final_nc is not None:
        path = partial_store_path(final_nc)
    maker = None
    new_store = path is not None and not (resume and path.exists())
    if new_store:
        ds = None  # a new store, made on a thread of its own (below)
        done_pts = 0
        tiles = [(i, js.start, js.stop) for i, js in _tiles(spec)]
    else:
        ds = (
            store_layout(spec)
            if path is None
            else prepare_store(spec, store_layout(spec), path, resume, force)
        )
        done_pts = int(ds["done"].values.sum())
        tiles = [
            (i, js.start, js.stop) for i, js in _tiles(spec) if not ds["done"].values[i, js].all()
        ]
    total = spec.abar.size * spec.wbar.size
    computed = 0
    if scheduler is not None:
        ex = DaskExecutor(scheduler)
    elif processes and workers > 1 and len(tiles) > 1:
        ex = ProcessExecutor(workers)
    else:
        ex = LocalExecutor(workers)
    jobs = [(spec, g) for g in group_tiles(tiles, ex.group_points)]
    if new_store:
        # made at once on a thread of its own (zarr imported, the empty store written)
        # while the first tiles load and compute; their results wait for it
        maker = StoreMaker(_new_store, spec, path, resume, force)
    # the store is written by a thread of its own, whole chunks at a time, while
    # the next tiles are computed (rig._store_writer)
    writer = None
    waiting: list = []  # results computed before the store was made

    def start_writer(made):
        w = StoreWriter(
            made, path, RESULTS, translate=lambda e: no_space(path, e) if is_enospc(e) else e
        )
        for item in waiting:
            w.put(*item)
        waiting.clear()
        return w

    if path is not None and not new_store:
        writer = start_writer(ds)
    try:
        for results in ex.map(compute_tiles, jobs):
            if maker is not None and writer is None and maker.ready():
                ds = maker.result()  # raises what making the store met
                writer = start_writer(ds)
            for i, j0, j1, *values in results:
                if writer is not None:
                    writer.put(i, j0, j1, values)
                elif new_store:
                    waiting.append((i, j0, j1, values))
                else:
                    put_points(ds, None, i, slice(j0, j1), *values, write=False)
                computed += j1 - j0
                done_pts += j1 - j0
                if progress is not None:
                    progress(done_pts, total)
    finally:
        try:
            ex.close()
        finally:
            if new_store and writer is None:
                # every result computed goes into the store, however the loop ended
                # (Ctrl-C included); what making the store met is raised here
                ds = maker.result()
                writer = start_writer(ds)
            if writer is not None:
                writer.close()
    if final_nc is not None:
        ds = SweepArrays.of(ds).to_dataset()
        nc = ds.copy()
        nc.attrs = {
            k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in ds.attrs.items()
        }
        with written_beside(final_nc) as tmp:
            nc.to_netcdf(tmp, engine="scipy")
        import shutil

        shutil.rmtree(path)
        return SweepResult(ds, str(final_nc), computed)
    if path is not None and path != final:
        swap_in(path, final)
    return SweepResult(ds, None if path is None else str(final), computed)


def _new_store(spec: SweepSpec, path: Path, resume: bool, force: bool) -> SweepArrays:
    """The empty store of ``spec`` made at ``path`` (on the store maker's thread)."""
    return prepare_store(spec, store_layout(spec), path, resume, force)


def settle_sweep(
    spec: SweepSpec, ds: xr.Dataset, rule: SettleRule | None = None, *, parallel: bool = False
) -> dict:
    """Run every point of a sweep until settled and add the settled results to ``ds``.

    The points run as lanes of the batch engine (`rig.settle.run_settled_points`):
    the first ``spec.duration_s`` are the grid's own runs, bit for bit (X is
    checked equal), then the points the rule does not call settled go on in
    segments up to the cap. Adds to ``ds`` (in place) ``state_settled``
    (flag values as ``state``; 2 at the cap), ``settled`` (int8),
    ``duration_s`` [s] and ``amplitude`` [rad, max |theta| over ten periods
    after settling].

    Returns
    -------
    dict
        ``max_duration_s``, ``run_on`` (points run beyond the first duration),
        ``undetermined_at_cap`` and ``boundaries`` (`grid_edges` of the settled
        states).
    """
    from .settle import run_settled_points

    rule = rule or SettleRule()
    m, n = spec.abar.size, spec.wbar.size
    w = np.tile(np.asarray(spec.wbar, float), m)
    a = np.repeat(np.asarray(spec.abar, float), n)
    r = run_settled_points(
        spec.base,
        w,
        a,
        spec.a_r,
        phi0_rad=spec.phi0_rad,
        duration_s=spec.duration_s,
        rule=rule,
        parallel=parallel,
    )
    x_grid = ds["X"].values.reshape(-1)
    same = np.array_equal(np.isnan(x_grid), np.isnan(r.X_rad)) and np.array_equal(
        x_grid[~np.isnan(x_grid)], r.X_rad[~np.isnan(r.X_rad)]
    )
    if not same:
        raise RuntimeError("settle: the settled runs' first duration differs from the grid's")
    dims = ("abar", "wbar")
    ds["state_settled"] = (
        dims,
        r.state.reshape(m, n),
        {
            "long_name": "final state of the run continued until settled",
            "units": "1",
            "flag_values": FLAG_VALUES,
            "flag_meanings": FLAG_MEANINGS,
            "comment": "run until settled (rig.classify.SettleRule); 2: the cap was reached",
        },
    )
    ds["settled"] = (
        dims,
        r.settled.reshape(m, n).astype(np.int8),
        {"units": "1", "long_name": "settled (1) or stopped at the cap (0)"},
    )
    ds["duration_s"] = (
        dims,
        r.duration_s.reshape(m, n),
        {"units": "s", "long_name": "model time the run took to settle"},
    )
    ds["amplitude"] = (
        dims,
        r.amplitude_rad.reshape(m, n),
        {"units": "rad", "long_name": "max |theta| over ten periods after settling"},
    )
    view = ds[["state_settled"]].rename({"state_settled": "state"})
    return {
        "max_duration_s": rule.max_duration_s,
        "run_on": int(np.sum(r.duration_s > spec.duration_s + 20 / spec.base.f_r_hz)),
        "undetermined_at_cap": int(np.sum(~r.settled)),
        "boundaries": with_undetermined(grid_edges(view), r.state.reshape(m, n)),
    }


def sweep_summary(spec: SweepSpec, result: SweepResult, refine: bool = False) -> dict:
    """The JSON object of ``interreality sweep --json`` (without elapsed_s and plot).

    Parameters
    ----------
    spec : SweepSpec
    result : SweepResult
    refine : bool
        Bisect the edges (`refine_edges`) instead of the grid's midpoints.

    Returns
    -------
    dict
        points, computed, mixed, boundaries (each row with ``undetermined``,
        `with_undetermined`), refine, a_r, out, states (`state_counts`).
    """
    ds = result.arrays
    state = ds["state"].values
    d = {
        "points": int(spec.wbar.size * spec.abar.size),
        "computed": result.computed,
        "mixed": int((state == STATE_CODES["mixed"]).sum()),
        "boundaries": grid_edges(ds),
        "refine": None,
        "a_r": spec.a_r,
        "out": result.path,
        "states": state_counts(state),
    }
    if refine:
        ref = refine_edges(spec, ds)
        d["boundaries"] = ref["boundaries"]
        d["refine"] = {"tolerance": ref["tolerance"], "lengthened_runs": ref["lengthened_runs"]}
    with_undetermined(d["boundaries"], state)
    return d


#: names that moved to the modules of their job, still importable from here
_MOVED = {
    "ResponseCurve": "response",
    "response_curve": "response",
    "campaign": "campaigns",
    "wait_for_rest": "rest",
    "open_sweep": "store",
    "create_store": "store",
    "open_for_resume": "store",
}


def __getattr__(name):
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f"{__package__}.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
