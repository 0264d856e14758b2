"""Grid sweeps of the simulated tongue, written tile by tile to a Zarr store.

`sweep` runs the batch engine (`rig.batch`) over a (abar, wbar) grid in
tiles; finished tiles are written into the Zarr store by a writer thread
while the next ones are computed, whole chunks at a time, results before
``done`` (`rig._store_writer`), so an interruption, even SIGKILL, loses at
most the tiles in flight or waiting for their chunk, and ``resume=True``
computes only what is not done. The store opens with ``xarray.open_zarr``.

Dataset: coordinates wbar, abar; variables X [rad], state (int8, flag_values
0..3 with flag_meanings "dual mixed undetermined runaway", -1 not computed),
growth_per_s [1/s], freq_hz [Hz], phase_rad [rad], a_v(abar), a_r(abar),
done (int8); attributes: every parameter with its source, the software
version, the command.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from stability import PAPER, STEP_VERSION, LoopParameters, ResultDisplay, provenance
from stability.outputs import (
    ForeignOutputError,
    check_replace,
    is_our_store,
    no_space,
    remove_ours,
    swap_in,
    written_beside,
)

from ._store_writer import StoreWriter, chunk_rows, defer_dask_import
from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig, SettleRule
from .run import n_steps_for

__all__ = [
    "SweepSpec",
    "SweepResult",
    "sweep",
    "grid_edges",
    "open_sweep",
    "compute_tiles",
    "ResponseCurve",
    "response_curve",
    "refine_edges",
    "campaign",
    "wait_for_rest",
    "sweep_summary",
    "partial_store_path",
    "store_target",
    "create_store",
    "open_for_resume",
    "settle_sweep",
]

defer_dask_import()  # numpy-backed datasets without importing dask.array (start-up)

FLAG_MEANINGS = " ".join(sorted(STATE_CODES, key=STATE_CODES.get))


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

    def attrs(self) -> dict:
        """The parameters as dataset attributes (JSON-able)."""
        b = self.base
        return {
            "beta": b.beta_v_per_s,
            "f_r": b.f_r_hz,
            "dt": b.dt_s,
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


@dataclass(frozen=True, repr=False)
class SweepResult(ResultDisplay):
    """A finished (or resumed) sweep.

    Attributes
    ----------
    dataset : xarray.Dataset
    path : str or None
    computed : int
        Points computed by this call.
    """

    dataset: xr.Dataset
    path: str | None
    computed: int

    def summary(self) -> str:
        """The facts of the sweep: grid, states counted, the edges of the mixed region."""
        ds = self.dataset
        w, a = ds["wbar"].values, ds["abar"].values
        st = ds["state"].values
        lines = [
            f"sweep of {w.size} wbar x {a.size} abar = {w.size * a.size} points "
            f"(wbar {w.min():g} .. {w.max():g}, abar {a.min():g} .. {a.max():g}), "
            f"{self.computed} computed by this call",
        ]
        counts = ", ".join(
            f"{name} {int((st == code).sum())}"
            for name, code in STATE_CODES.items()
            if int((st == code).sum())
        )
        lines.append(f"states: {counts or 'none yet'}")
        mixed = STATE_CODES["mixed"]
        for i, ab in enumerate(a):
            ws = w[st[i] == mixed]
            if ws.size:
                lines.append(f"  abar {ab:.3f}: mixed for wbar {ws.min():.4f} .. {ws.max():.4f}")
        lines.append(f"store: {self.path or '-'}")
        return "\n".join(lines) + "\n"


def _empty(spec: SweepSpec) -> xr.Dataset:
    m, n = spec.abar.size, spec.wbar.size
    nan = np.full((m, n), np.nan)
    a = np.asarray(spec.abar, float)
    if spec.a_r is None:
        av = ar = a
    else:
        ar = np.full(m, float(spec.a_r))
        av = a * a / float(spec.a_r)
    ds = xr.Dataset(
        {
            "X": (
                ("abar", "wbar"),
                nan.copy(),
                {"units": "rad", "long_name": "amplitude X: max |theta| for t >= 25 s"},
            ),
            "state": (
                ("abar", "wbar"),
                np.full((m, n), -1, np.int8),
                {
                    "long_name": "final state of the coupled pendula",
                    "units": "1",
                    "flag_values": [0, 1, 2, 3],
                    "flag_meanings": FLAG_MEANINGS,
                    "comment": "-1: not computed",
                },
            ),
            "growth_per_s": (
                ("abar", "wbar"),
                nan.copy(),
                {"units": "1/s", "long_name": "growth rate of the envelope of theta"},
            ),
            "freq_hz": (
                ("abar", "wbar"),
                nan.copy(),
                {"units": "Hz", "long_name": "frequency of the locked motion"},
            ),
            "phase_rad": (
                ("abar", "wbar"),
                nan.copy(),
                {"units": "rad", "long_name": "phase of theta - phi in the locked motion"},
            ),
            "done": (
                ("abar", "wbar"),
                np.zeros((m, n), np.int8),
                {"units": "1", "long_name": "point computed (1) or not yet (0)"},
            ),
            "a_v": (
                ("abar",),
                av,
                {"units": "1", "long_name": "coupling a_v of the virtual pendulum"},
            ),
            "a_r": (
                ("abar",),
                ar,
                {"units": "1", "long_name": "coupling a_r of the real pendulum"},
            ),
        },
        coords={
            "wbar": (
                "wbar",
                np.asarray(spec.wbar, float),
                {"units": "1", "long_name": "frequency ratio omega_v / omega_r"},
            ),
            "abar": ("abar", a, {"units": "1", "long_name": "coupling strength sqrt(a_v a_r)"}),
        },
    )
    meta = provenance(spec.attrs(), spec.sources or {})
    ds.attrs.update(
        {
            k: (json.dumps(v) if isinstance(v, (dict, list)) else v)
            for k, v in meta.items()
            if v is not None
        }
    )
    ds.attrs.update(spec.attrs())
    return ds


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


#: Points computed together in this process (several short rows at once).
GROUP_POINTS = 4096


def _groups(tiles, points: int) -> list:
    """Consecutive tiles gathered until a group holds ``points`` points (0: one tile each)."""
    groups, group, size = [], [], 0
    for t in tiles:
        group.append(t)
        size += t[2] - t[1]
        if size >= points:
            groups.append(group)
            group, size = [], 0
    if group:
        groups.append(group)
    return groups


class _Local:
    """Tiles in this process, one group after the other, each on ``threads`` numba threads."""

    group_points = GROUP_POINTS

    def __init__(self, threads: int = 1):
        import numba

        self.threads = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
        self._old = numba.get_num_threads()
        numba.set_num_threads(self.threads)

    def map(self, fn, jobs):
        for job in jobs:
            yield fn(*job, self.threads > 1)

    def close(self):
        import numba

        numba.set_num_threads(self._old)


class _Processes:
    """Tiles on local worker processes (concurrent.futures), one tile a job."""

    group_points = 0

    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from ._store_writer import spawned_with_env

        # spawned workers start as ``python -c``: PYTHONSAFEPATH=1 keeps the current folder
        # off their sys.path; given to the workers only, this process's environment unchanged
        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
        spawned_with_env(self.pool, workers, {"PYTHONSAFEPATH": "1"})

    def map(self, fn, jobs):
        from concurrent.futures import as_completed

        futs = [self.pool.submit(fn, *job) for job in jobs]
        try:
            for f in as_completed(futs):
                yield f.result()
        finally:
            for f in futs:
                f.cancel()

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    """Tiles on an existing Dask distributed cluster, one tile a job."""

    group_points = 0

    def __init__(self, address: str):
        from distributed import Client

        try:
            self.client = Client(address, timeout=10)
        except OSError as exc:
            raise ConnectionError(f"scheduler: cannot reach {address} ({exc})") from exc

    def map(self, fn, jobs):
        from distributed import as_completed

        futs = [self.client.submit(fn, *job, pure=False) for job in jobs]
        for f in as_completed(futs):
            yield f.result()

    def close(self):
        self.client.close()


def open_sweep(path) -> xr.Dataset:
    """Open a sweep (Zarr store, or NetCDF file ending in .nc) with xarray."""
    if str(path).endswith(".nc"):
        return xr.open_dataset(path, engine="scipy")
    try:
        return xr.open_zarr(path, consolidated=True)
    except (KeyError, FileNotFoundError, ValueError):  # a store without consolidated metadata
        return xr.open_zarr(path, consolidated=False)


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
        ``out`` exists and neither resume nor force.
    ValueError
        ``resume`` against a store made with other parameters or grid.
    """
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
    ds = _empty(spec) if path is None else _prepare_store(spec, _empty(spec), path, resume, force)
    total = spec.abar.size * spec.wbar.size
    computed = 0
    done_pts = int(ds["done"].values.sum())
    tiles = [(i, js.start, js.stop) for i, js in _tiles(spec) if not ds["done"].values[i, js].all()]
    if scheduler is not None:
        ex = _Dask(scheduler)
    elif processes and workers > 1 and len(tiles) > 1:
        ex = _Processes(workers)
    else:
        ex = _Local(workers)
    jobs = [(spec, g) for g in _groups(tiles, ex.group_points)]
    # the store is written by a thread of its own, whole chunks at a time, while
    # the next tiles are computed (rig._store_writer)
    writer = None
    if path is not None:
        writer = StoreWriter(
            ds, path, _RESULTS, translate=lambda e: no_space(path, e) if _enospc(e) else e
        )
    try:
        for results in ex.map(compute_tiles, jobs):
            for i, j0, j1, *values in results:
                if writer is None:
                    _store(ds, None, i, slice(j0, j1), *values, write=False)
                else:
                    writer.put(i, j0, j1, values)
                computed += j1 - j0
                done_pts += j1 - j0
                if progress is not None:
                    progress(done_pts, total)
    finally:
        try:
            ex.close()
        finally:
            if writer is not None:
                writer.close()
    if final_nc is not None:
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


_RESULTS = ("X", "state", "growth_per_s", "freq_hz", "phase_rad")


def _prepare_store(
    spec: SweepSpec, ds: xr.Dataset, path: Path, resume: bool, force: bool
) -> xr.Dataset:
    """Create the Zarr store for ``ds``, or reopen it to resume (same parameters and grid).

    Returns the dataset to fill: ``ds`` itself, or the stored one when resuming.
    """
    if path.exists() and resume:
        old = open_for_resume(path)
        for k, v in spec.attrs().items():
            if str(old.attrs.get(k)) != str(v):
                raise ValueError(
                    f"resume: {path} was made with {k} = {old.attrs.get(k)!r}, not {v!r}"
                )
        if (
            old.sizes["wbar"] != spec.wbar.size
            or old.sizes["abar"] != spec.abar.size
            or not np.allclose(old["wbar"], spec.wbar)
            or not np.allclose(old["abar"], spec.abar)
        ):
            raise ValueError(f"resume: {path} holds another grid")
        return old
    chunks = (chunk_rows(spec.wbar.size, spec.tile), min(spec.wbar.size, spec.tile))
    enc = {v: {"chunks": chunks} for v in (*_RESULTS, "done")}
    create_store(ds, path, enc)
    return ds


# -- how a store is opened, replaced and checked (the rules of safe outputs) ----------------


def partial_store_path(path) -> Path:
    """Where a sweep that replaces ``path`` (--force) builds its store: ``PATH.partial.zarr``.

    The old store stays whole until the new one is complete and renamed
    over it; a sweep killed before that leaves this store beside the old
    one, and ``--resume`` continues it. (A NetCDF output is always built
    here, then written whole.)
    """
    p = Path(path)
    if not p.name:  # ".", ".."
        p = Path(os.path.abspath(p))
    return p.with_name(p.name + ".partial.zarr")


def store_target(path, resume: bool, force: bool) -> Path:
    """The store a sweep (or campaign) writes: ``path`` itself or its partial replacement.

    - ``resume``: the partial replacement if one is there, else ``path``;
    - ``path`` exists and ``force``: only a store (or NetCDF file) this
      toolkit wrote is replaced; it is left whole and the new one goes to
      `partial_store_path` (an earlier partial one, ours, is started afresh);
    - ``path`` exists otherwise: `FileExistsError`.

    Raises
    ------
    FileExistsError, stability.ForeignOutputError
    """
    p = Path(path)
    part = partial_store_path(p)
    if resume:
        return part if part.exists() else p
    if not (p.exists() or p.is_symlink()):
        return p
    if not force:
        raise FileExistsError(f"--out {p}: exists; pass --force to replace it or --resume")
    check_replace(p, True, "--out")
    if p.suffix != ".nc" and not is_our_store(p):  # ours, but a record or a report
        raise ForeignOutputError(
            f"--out {p}: not a sweep store; --force replaces a sweep store with a sweep store"
        )
    if part.exists() or part.is_symlink():
        remove_ours(part)
        runs = part.with_name(part.name + ".runs")
        if runs.is_dir() and not runs.is_symlink():
            import shutil

            shutil.rmtree(runs)
    return part


def create_store(ds: xr.Dataset, path: Path, encoding: dict) -> None:
    """Write the empty store whole beside ``path``, then rename it into place.

    A store is never seen with its coordinates or attributes missing: a
    failure (a full disk) removes the half-written copy.
    """
    import secrets
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        # Zarr format 2 with consolidated metadata: xarray.open_zarr reads it without a
        # warning (format 3 has no consolidated metadata in its specification yet); the
        # region writes that follow change data only, never the metadata
        ds.to_zarr(tmp, mode="w-", encoding=encoding, consolidated=True, zarr_format=2)
        if path.exists():  # an empty folder given with --force, or ours
            remove_ours(path)
        os.rename(tmp, path)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        full = _enospc(exc)
        if full:
            raise no_space(path, exc) from exc
        raise


def open_for_resume(path) -> xr.Dataset:
    """Open a store to resume it, loaded; a store that cannot be read is refused as damaged.

    Raises
    ------
    ValueError
        "resume: PATH is damaged (...)": missing coordinates, variables or
        attributes, or chunks that cannot be read (a full disk, a copy cut).
    """
    need = ("wbar", "abar", *_RESULTS, "done")
    try:
        ds = open_sweep(path)
        missing = [k for k in need if k not in ds.variables]
        if missing:
            raise ValueError(f"{', '.join(missing)} missing")
        if ds.attrs.get("software") != "interreality":
            raise ValueError("no interreality attributes")
        return ds.load()
    except Exception as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ValueError(
            f"resume: {path} is damaged ({reason}); it cannot be resumed: pass --force to "
            "compute it afresh"
        ) from exc


def _enospc(exc) -> bool:
    import errno

    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _store(ds, path, i, js, *values, write: bool = True) -> None:
    """Put finished points (row i, columns js) in the dataset and, if any, the store.

    The results are written first, then ``done``: resume trusts ``done``.
    With ``write=False`` only the dataset is updated (`_flush` writes later).
    """
    for name, v in zip(_RESULTS, values, strict=True):
        ds[name].values[i, js] = v
    ds["done"].values[i, js] = 1
    if write:
        _flush(ds, path, i, js)


def _flush(ds, path, i, js) -> None:
    """Write row i, columns js (a slice) of the dataset into the store, results then done."""
    if path is not None:
        region = {"abar": slice(i, i + 1), "wbar": js}
        _write_region(ds, list(_RESULTS), region, path)
        _write_region(ds, ["done"], region, path)


def _write_region(ds, names, region, path) -> None:
    sub = ds[names].isel(region).drop_vars(["a_v", "a_r", "wbar", "abar"], errors="ignore")
    sub.attrs = {}
    for v in sub.data_vars:
        sub[v].attrs = {}
        sub[v].encoding = {}
    try:
        sub.to_zarr(path, region=region, consolidated=False)
    except Exception as exc:
        if _enospc(exc):
            raise no_space(path, exc) from exc
        raise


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
            "flag_values": [0, 1, 2, 3],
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
        "boundaries": grid_edges(view),
    }


def grid_edges(ds: xr.Dataset) -> list[dict]:
    """Edges of the simulated tongue per abar: midpoints of the mixed run's ends.

    Returns
    -------
    list of dict
        abar, wbar_low, wbar_high, edge (None, "below_tip" when no point is
        mixed, "beyond_range" when the mixed run touches the grid's end).
    """
    w = ds["wbar"].values
    rows = []
    for i, a in enumerate(ds["abar"].values):
        st = ds["state"].values[i]
        mixed = np.nonzero(st == STATE_CODES["mixed"])[0]
        if mixed.size == 0:
            rows.append(
                {"abar": float(a), "wbar_low": None, "wbar_high": None, "edge": "below_tip"}
            )
            continue
        lo, hi = mixed[0], mixed[-1]
        reason = None
        wl = wh = None
        if lo == 0:
            reason = "beyond_range"
        else:
            wl = float(0.5 * (w[lo - 1] + w[lo]))
        if hi == w.size - 1:
            reason = "beyond_range"
        else:
            wh = float(0.5 * (w[hi] + w[hi + 1]))
        rows.append({"abar": float(a), "wbar_low": wl, "wbar_high": wh, "edge": reason})
    return rows


@dataclass(frozen=True, repr=False)
class ResponseCurve(ResultDisplay):
    """X(wbar) at fixed abar, swept up and down with continuation.

    Attributes
    ----------
    abar : float
    up, down : dict
        {"wbar": [...], "X": [...], "state": [...]} (state names, None if undefined).
    hysteresis : list of float
        wbar where both sweeps settled and ended in different states, or in
        mixed states whose amplitudes differ by more than 5 % (with a settle
        rule); without one, wbar where the 45 s runs end in different states.
    kick_rad : float
        Floor to which a state at rest is kicked before the next point [rad].
    settle : SettleRule or None
        The rule each point was run to (None: the paper's fixed duration).
    hysteresis_note : str
        One line on what was found ("no hysteresis found (onset
        supercritical, l1 < 0)" when that is the finding).
    l1 : dict or None
        {"low", "high"}: first Lyapunov coefficients of the sampled loop at
        the two edges of this abar [1/rad^2] (`stability.tongue_criticality`).
    """

    abar: float
    up: dict
    down: dict
    hysteresis: list
    kick_rad: float
    settle: SettleRule | None = None
    hysteresis_note: str = ""
    l1: dict | None = None

    def summary(self) -> str:
        """The facts ``interreality response`` prints: where each sweep is mixed, hysteresis."""
        lines = [f"response curve at abar = {self.abar:g}"]
        for k, line in (("up", self.up), ("down", self.down)):
            if line is None:
                continue
            mixed = [w for w, s in zip(line["wbar"], line["state"], strict=True) if s == "mixed"]
            span = f"{mixed[0]:.3f} .. {mixed[-1]:.3f}" if mixed else "none"
            lines.append(f"{k}: mixed for wbar in {span}")
        lines.append(self.hysteresis_note or f"hysteresis at wbar: {self.hysteresis or 'none'}")
        return "\n".join(lines) + "\n"

    def _facts(self) -> str:
        n = len((self.up or self.down)["wbar"])
        dirs = "+".join(k for k in ("up", "down") if getattr(self, k) is not None)
        return f"abar = {self.abar:g}, {n} wbar ({dirs}), hysteresis at {len(self.hysteresis)}"

    def to_dict(self) -> dict:
        """The JSON object of ``interreality response --json``."""
        return {
            "abar": self.abar,
            "up": self.up,
            "down": self.down,
            "hysteresis": self.hysteresis,
            "hysteresis_note": self.hysteresis_note,
            "l1": self.l1,
            "settled_runs": self.settle is not None,
            "max_duration_s": None if self.settle is None else self.settle.max_duration_s,
            "kick_rad": self.kick_rad,
        }


_NAMES = {v: k for k, v in STATE_CODES.items()}


def _sweep_line(spec: SweepSpec, order, kick: float, tick=None):
    from stability.step import STATE_PHI, STATE_TH

    n_steps = n_steps_for(spec.duration_s, spec.base.dt_s)
    cfg = ClassifierConfig.for_loop(spec.base.dt_s, spec.base.f_r_hz)
    state = None
    xs, sts = {}, {}
    for j in order:
        r = run_points(
            spec.base,
            [spec.wbar[j]],
            [spec.abar[0]],
            spec.a_r,
            n_steps=n_steps,
            phi0_rad=spec.phi0_rad,
            classifier=cfg,
            states=state,
        )
        xs[j] = None if not np.isfinite(r.X[0]) else float(r.X[0])
        sts[j] = _NAMES.get(int(r.state[0]))
        state = r.final_states.copy()
        x = state[0]
        from stability import initial_state

        if sts[j] == "runaway" or not np.all(np.isfinite(x)):
            # over the top: a spinning state is no branch to follow; start afresh
            state[0] = initial_state(spec.phi0_rad, spec.base.delay_steps)
        elif max(abs(x[STATE_TH]), abs(x[STATE_PHI])) < kick:
            # at rest: kick the virtual pendulum to the floor, from rest
            state[0] = initial_state(kick, spec.base.delay_steps)
        if tick is not None:
            tick()
    idx = sorted(order)
    return {
        "wbar": [float(spec.wbar[j]) for j in idx],
        "X": [xs[j] for j in idx],
        "state": [sts[j] for j in idx],
    }


#: the settle rule of response curves unless one is given
DEFAULT_SETTLE = SettleRule()


def _sweep_line_settled(spec: SweepSpec, order, kick: float, rule: SettleRule, tick=None):
    from stability import initial_state
    from stability.step import STATE_PHI, STATE_TH

    from .settle import run_settled

    state = None
    pts = {}
    for j in order:
        r = run_settled(
            spec.base,
            float(spec.wbar[j]),
            float(spec.abar[0]),
            spec.a_r,
            state=state,
            phi0_rad=spec.phi0_rad,
            duration_s=spec.duration_s,
            rule=rule,
        )
        pts[j] = r
        x = r.final_state.copy()
        if r.state == "runaway" or not np.all(np.isfinite(x)):
            x = initial_state(spec.phi0_rad, spec.base.delay_steps)
        elif max(abs(x[STATE_TH]), abs(x[STATE_PHI])) < kick:
            x = initial_state(kick, spec.base.delay_steps)
        state = x
        if tick is not None:
            tick()
    idx = sorted(order)
    return {
        "wbar": [float(spec.wbar[j]) for j in idx],
        "X": [pts[j].X_rad for j in idx],
        "state": [pts[j].state for j in idx],
        "state_first": [pts[j].state_first for j in idx],
        "settled": [pts[j].settled for j in idx],
        "duration_s": [pts[j].duration_s for j in idx],
        "amplitude": [pts[j].amplitude_rad for j in idx],
        "_final": [pts[j].final_state for j in idx],
    }


def _confirm(spec: SweepSpec, up, down, rule: SettleRule) -> None:
    """Where the settled amplitudes of the two directions differ by more than 5 %,
    run both on from where they ended with a ten times stricter rule, so that two
    approaches to one attractor (from above and from below, each within the rule's
    1 %) are not taken for two attractors."""
    from dataclasses import replace

    from .settle import run_settled

    strict = replace(rule, rel_change=rule.rel_change / 10)
    for i, w in enumerate(up["wbar"]):
        if up["state"][i] != "mixed" or down["state"][i] != "mixed":
            continue
        xa, xb = up["amplitude"][i], down["amplitude"][i]
        if xa is None or xb is None or abs(xa - xb) <= 0.05 * max(xa, xb):
            continue
        for line in (up, down):
            r = run_settled(
                spec.base,
                float(w),
                float(spec.abar[0]),
                spec.a_r,
                state=line["_final"][i],
                duration_s=spec.duration_s,
                rule=strict,
            )
            line["state"][i] = r.state
            line["settled"][i] = r.settled
            line["amplitude"][i] = r.amplitude_rad
            line["duration_s"][i] = round(line["duration_s"][i] + r.duration_s, 9)


def _l1_at_edges(spec: SweepSpec) -> dict | None:
    from stability.criticality import CouplingSplit, tongue_criticality

    b = spec.base
    try:
        c = tongue_criticality(
            [float(spec.abar[0])],
            b.beta_v_per_s,
            b.f_r_hz,
            b.dt_s,
            split=CouplingSplit(a_r=spec.a_r) if spec.a_r else CouplingSplit(),
            delay_steps=b.delay_steps,
            velocity=b.velocity,
            beta_r=b.beta_r_per_s,
        )
    except (ValueError, np.linalg.LinAlgError):
        return None

    def num(x):
        return float(x) if np.isfinite(x) else None

    return {
        "low": num(c.low.l1[0]),
        "high": num(c.high.l1[0]),
        "wbar_low": num(c.boundary.wbar_low[0]),
        "wbar_high": num(c.boundary.wbar_high[0]),
    }


def _hysteresis(up, down, settled: bool) -> list:
    out = []
    for i, w in enumerate(up["wbar"]):
        a, b = up["state"][i], down["state"][i]
        if not settled:
            if a != b:
                out.append(w)
            continue
        if not (up["settled"][i] and down["settled"][i]):
            continue
        if a != b:
            out.append(w)
        elif a == "mixed":
            xa, xb = up["amplitude"][i], down["amplitude"][i]
            if xa is not None and xb is not None and abs(xa - xb) > 0.05 * max(xa, xb):
                out.append(w)
    return out


def _hysteresis_note(hyst, up, down, l1, near=0.05) -> str:
    if not (up and down):
        return "one direction only: hysteresis not assessed"
    unsettled = [
        w
        for w, a, b in zip(up["wbar"], up.get("settled", []), down.get("settled", []), strict=False)
        if not (a and b)
    ]
    soft = l1 is not None and all(v is not None and v < 0 for v in (l1["low"], l1["high"]))
    edges = [] if l1 is None else [e for e in (l1["wbar_low"], l1["wbar_high"]) if e is not None]
    at_edges = [w for w in hyst if any(abs(w - e) <= near for e in edges)]
    inside = [w for w in hyst if w not in at_edges]
    parts = []
    if not hyst:
        parts.append(
            "no hysteresis found (onset supercritical, l1 < 0)" if soft else "no hysteresis found"
        )
    else:
        if not at_edges:
            parts.append(
                "no hysteresis at the edges (onset supercritical, l1 < 0)"
                if soft
                else "no hysteresis at the edges"
            )
        else:
            parts.append(
                "hysteresis at the edges, wbar = " + ", ".join(f"{w:.3f}" for w in at_edges)
            )
        if inside:
            parts.append(
                f"coexisting locked states inside the tongue (both directions settled), "
                f"wbar = {min(inside):.3f} .. {max(inside):.3f} ({len(inside)} points)"
            )
    if unsettled:
        parts.append(f"{len(unsettled)} points did not settle within the cap")
    return "; ".join(parts)


def response_curve(
    spec: SweepSpec,
    direction: str = "both",
    kick_rad: float = 1e-3,
    settle: SettleRule | None = DEFAULT_SETTLE,
    *,
    progress=None,
) -> ResponseCurve:
    """Response curve X(wbar) at the single abar of ``spec`` (the paper's Fig. 4).

    Each point starts from the previous point's final loop state; a state that
    has come to rest is first kicked to ``kick_rad`` (virtual pendulum at
    rest there), so that a locked branch can be followed and hysteresis seen.

    Parameters
    ----------
    spec : SweepSpec
        With one abar.
    direction : {"up", "down", "both"}
    kick_rad : float
    settle : SettleRule or None
        Run each point until it has settled (`rig.classify.SettleRule`,
        default); X keeps the paper's definition over the first
        ``spec.duration_s``. None: every point runs ``spec.duration_s``.
    progress : callable, optional
        ``progress(done, total)`` after each point [runs].

    Returns
    -------
    ResponseCurve
    """
    if spec.abar.size != 1:
        raise ValueError(f"abar: expected one value for a response curve, found {spec.abar.size}")
    if direction not in ("up", "down", "both"):
        raise ValueError(f"direction: expected up, down or both, found {direction!r}")
    n = spec.wbar.size
    total = n * (2 if direction == "both" else 1)
    done = [0]

    def tick():
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    def line(order):
        if settle is None:
            return _sweep_line(spec, order, kick_rad, tick)
        return _sweep_line_settled(spec, order, kick_rad, settle, tick)

    up = line(range(n)) if direction in ("up", "both") else None
    down = line(range(n - 1, -1, -1)) if direction in ("down", "both") else None
    if settle is not None and up and down:
        _confirm(spec, up, down, settle)
    for d in (up, down):
        if d is not None:
            d.pop("_final", None)
    hyst = _hysteresis(up, down, settle is not None) if up and down else []
    l1 = _l1_at_edges(spec)
    note = _hysteresis_note(hyst, up, down, l1)
    return ResponseCurve(float(spec.abar[0]), up, down, hyst, kick_rad, settle, note, l1)


def _mixed_at(spec: SweepSpec, w: float, a: float, counter: dict) -> bool:
    """Is (w, a) mixed? Undetermined runs are lengthened (x2, up to x4) first."""
    cfg = ClassifierConfig.for_loop(spec.base.dt_s, spec.base.f_r_hz)
    for factor in (1, 2, 4):
        n = n_steps_for(spec.duration_s * factor, spec.base.dt_s)
        r = run_points(
            spec.base, [w], [a], spec.a_r, n_steps=n, phi0_rad=spec.phi0_rad, classifier=cfg
        )
        st = int(r.state[0])
        if st != STATE_CODES["undetermined"]:
            return st == STATE_CODES["mixed"]
        if factor < 4:
            counter["lengthened"] += 1
    return False


def refine_edges(spec: SweepSpec, ds: xr.Dataset, tol: float = 0.002) -> dict:
    """Bisect each edge on wbar to ``tol``, lengthening undetermined runs.

    Per abar row: an inside seed (a mixed point, or else the undetermined
    point of largest X that a lengthened run finds mixed), and on each side
    the nearest grid point at rest (dual) as the outside bracket; then
    bisection, each midpoint classified with `_mixed_at` (runs still
    undetermined are lengthened to 2 and 4 times the duration).

    Returns
    -------
    dict
        {"boundaries": rows as `grid_edges` (refined), "tolerance": tol,
        "lengthened_runs": how many runs were lengthened}.
    """
    rows = grid_edges(ds)
    w = ds["wbar"].values
    counter = {"lengthened": 0}
    for i, row in enumerate(rows):
        st = ds["state"].values[i]
        a = float(ds["abar"].values[i])
        mixed = np.nonzero(st == STATE_CODES["mixed"])[0]
        seeds = list(mixed)
        if not seeds:
            und = np.nonzero(st == STATE_CODES["undetermined"])[0]
            if und.size:
                k = int(und[np.nanargmax(ds["X"].values[i][und])])
                if _mixed_at(spec, float(w[k]), a, counter):
                    seeds = [k]
        if not seeds:
            continue
        row["edge"] = None
        for key, k_in, side in (("wbar_low", seeds[0], -1), ("wbar_high", seeds[-1], +1)):
            # the nearest point outward that is not locked (lengthened if undetermined)
            k_out = None
            j = k_in + side
            while 0 <= j < w.size:
                if st[j] in (STATE_CODES["dual"], STATE_CODES["runaway"]) or (
                    st[j] == STATE_CODES["undetermined"]
                    and not _mixed_at(spec, float(w[j]), a, counter)
                ):
                    k_out = j
                    break
                k_in = j
                j += side
            if k_out is None:
                row[key] = None
                row["edge"] = "beyond_range"
                continue
            inside = float(w[k_in])
            outside = float(w[k_out])
            while abs(inside - outside) > tol:
                mid = 0.5 * (inside + outside)
                if _mixed_at(spec, mid, a, counter):
                    inside = mid
                else:
                    outside = mid
            row[key] = 0.5 * (inside + outside)
    return {"boundaries": rows, "tolerance": tol, "lengthened_runs": counter["lengthened"]}


def wait_for_rest(
    port: str,
    rig,
    dt_s: float,
    still_counts: int = 1,
    window_s: float = 1.0,
    timeout_s: float = 120.0,
) -> float:
    """Sample a serial device at zero drive until its encoder is still.

    Parameters
    ----------
    port : str
        Serial device.
    rig : RigDescription
    dt_s : float
        Sample period [s].
    still_counts : int
        Largest spread of the encoder over the window [counts].
    window_s : float
        How long the encoder must stay within ``still_counts`` [s, device time].
    timeout_s : float
        Give up after this much device time [s].

    Returns
    -------
    float
        Device time waited [s].

    Raises
    ------
    TimeoutError
        The pendulum did not come to rest within ``timeout_s``.
    """
    import gc

    from .serial_backend import SerialBackend

    be = SerialBackend(port, rig)
    gc_was = gc.isenabled()
    gc.disable()  # a collector pause would starve the device's watchdog
    try:
        be.open(dt_s=dt_s)
        n = max(3, int(round(window_s / dt_s)))
        counts = []
        k = 0
        while k * dt_s < timeout_s:
            counts.append(round(be.read_angle() / rig.resolution_rad))
            be.write_drive(0.0)
            k += 1
            if len(counts) >= n and max(counts[-n:]) - min(counts[-n:]) <= still_counts:
                return k * dt_s
        raise TimeoutError(f"the pendulum did not come to rest within {timeout_s:g} s")
    finally:
        be.close()
        if gc_was:
            gc.enable()


def campaign(
    spec: SweepSpec,
    backend: str,
    rig,
    out,
    *,
    sim=None,
    resume: bool = False,
    force: bool = False,
    progress=None,
    log=None,
    drive_limit_rad: float | None = None,
    max_overruns: int = 5,
) -> SweepResult:
    """An experimental sweep: one run of the rig per grid point, every record kept.

    On a serial device (``backend="serial:PORT"``) each run is a real-time
    run, and before it the loop waits until the pendulum is at rest (the
    encoder still to one count over a second). With ``backend="sim"`` the
    runs are fast runs of the sim backend with the realism options ``sim``
    (quantisation, noise, actuator delay, friction, a true beta and f_r): an
    emulated experiment, labelled so in the store's attributes. a_r is fixed
    by the lever (``spec.a_r``, or the rig file's), a_v = abar^2 / a_r per
    point, and the drive is clamped at the rig's limit. Every run's record is
    kept in ``<out>.runs/``; the store has the format of `sweep` (resumable
    point by point on a device, row by row on the sim backend, whose runs
    take milliseconds), so reports treat simulated and experimental sweeps
    alike.

    Parameters
    ----------
    spec : SweepSpec
    backend : str
        "serial:PORT" or "sim".
    rig : RigDescription
    out : str or Path
        Zarr store.
    sim : SimOptions, optional
        Realism options of the sim backend (ignored on a serial device).
    resume, force : bool
        As for `sweep`.
    progress : callable, optional
        ``progress(done_points, total_points)`` after each run.
    log : callable, optional
        ``log(message)`` for the estimated duration.
    drive_limit_rad : float, optional
        Clamp of |drive| [rad] (default: the rig's limit; a serial device is
        never driven past the rig's limit either way).
    max_overruns : int
        Consecutive late replies tolerated in each run on a serial device
        (`rig.LoopConfig`); a run that exceeds it stops the campaign as a fault.

    Returns
    -------
    SweepResult
    """
    from dataclasses import asdict
    from dataclasses import replace as _replace

    from .backends import SimOptions, parse_backend
    from .run import RunSpec, run_experiment
    from .serial_backend import SerialBackend

    kind, port = parse_backend(backend)
    serial = kind == "serial"
    sim = SimOptions() if sim is None else sim
    a_r = spec.a_r if spec.a_r is not None else rig.coupling_a_r()[0]
    spec = _replace(spec, a_r=a_r, tile=1)
    final = Path(out)
    path = store_target(final, resume, force)
    runs = path.with_name(path.name + ".runs")
    ds = _empty(spec)
    ds.attrs["backend"] = backend
    if not serial:
        ds.attrs["realism"] = json.dumps(asdict(sim))
    limit = rig.drive_limit_rad if drive_limit_rad is None else float(drive_limit_rad)
    ds.attrs["drive_limit"] = limit
    ds = _prepare_store(spec, ds, path, resume, force)
    runs.mkdir(parents=True, exist_ok=True)
    clock = None
    if serial:
        probe = SerialBackend(port, rig)
        clock = probe.connect()["clock"] / 1000.0
        probe.close()
    todo = [
        (i, j)
        for i in range(spec.abar.size)
        for j in range(spec.wbar.size)
        if not ds["done"].values[i, j]
    ]
    if log is not None and serial:
        est = len(todo) * (spec.duration_s + 15.0) / clock
        log(
            f"campaign of {len(todo)} runs of {spec.duration_s:g} s on {port} (clock x{clock:g}):"
            f" about {est / 60:.1f} min"
        )
    computed = 0
    codes = STATE_CODES
    row = []  # sim backend: points of the current row, written to the store together

    def flush_row():
        if row:
            _flush(ds, path, row[0][0], slice(min(j for _, j in row), max(j for _, j in row) + 1))
            row.clear()

    for i, j in todo:
        if row and row[0][0] != i:
            flush_row()
        if serial:
            wait_for_rest(port, rig, spec.base.dt_s)
        a = float(spec.abar[i])
        params = spec.base.replace(wbar=float(spec.wbar[j]), a_v=a * a / a_r, a_r=a_r)
        o = run_experiment(
            RunSpec(
                params,
                spec.duration_s,
                spec.phi0_rad,
                backend=backend,
                sim=sim if not serial else SimOptions(),
                drive_limit_rad=limit,
                max_overruns=max_overruns,
                rig=rig,
                sources=spec.sources or {},
            ),
            runs / f"a{i:03d}-w{j:03d}.csv",
            force=True,
        )
        f = o.result.final

        def num(v):
            return np.nan if v is None else v

        _store(
            ds,
            path,
            i,
            slice(j, j + 1),
            num(f.X_rad),
            -1 if f.state is None else codes[f.state],
            num(f.growth_per_s),
            num(f.freq_hz),
            num(f.phase_rad),
            write=serial,  # a real-time run is written at once; fast runs a row at a time
        )
        if not serial:
            row.append((i, j))
        computed += 1
        if progress is not None:
            progress(int(ds["done"].values.sum()), ds["done"].size)
    flush_row()
    if path != final:
        swap_in(path, final)
        swap_in(runs, final.with_name(final.name + ".runs"))
    return SweepResult(ds, str(final), computed)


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
        points, computed, mixed, boundaries, refine, a_r, out.
    """
    ds = result.dataset
    d = {
        "points": int(spec.wbar.size * spec.abar.size),
        "computed": result.computed,
        "mixed": int((ds["state"].values == STATE_CODES["mixed"]).sum()),
        "boundaries": grid_edges(ds),
        "refine": None,
        "a_r": spec.a_r,
        "out": result.path,
    }
    if refine:
        ref = refine_edges(spec, ds)
        d["boundaries"] = ref["boundaries"]
        d["refine"] = {"tolerance": ref["tolerance"], "lengthened_runs": ref["lengthened_runs"]}
    return d
