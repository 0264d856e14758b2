"""The Zarr store of a sweep: its layout, its writer's rules and its reader, in one place.

`store_layout` lays out a sweep's dataset (numpy arrays, `SweepArrays`;
`empty_dataset`: the same as an xarray.Dataset); `prepare_store` creates the
store (whole, beside its place, then renamed in: `create_store`) or reopens
it to resume (`open_for_resume`, same parameters and grid); `put_points`
and `flush_points` write finished points, results before ``done``, since
resume trusts ``done``; `open_sweep` reads a store (or a NetCDF file) back.
Where a sweep writes and what ``--force`` may replace are `store_target` and
`partial_store_path`. A store is written by zarr directly, in the layout
xarray reads (`create_store`), so that a sweep imports no xarray. The
writer thread that writes whole chunks while the next tiles are computed
is `rig._store_writer`.

Dataset: coordinates wbar, abar; variables X [rad], state (int8, flag_values
0..3 with flag_meanings "dual mixed undetermined runaway", -1 not computed),
growth_per_s [1/s], freq_hz [Hz], phase_rad [rad], a_v(abar), a_r(abar),
done (int8); attributes: every parameter with its source, the software
version, the command.
"""

from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from stability import provenance
from stability.outputs import (
    ForeignOutputError,
    check_replace,
    is_our_store,
    no_space,
    remove_ours,
)
from stability.states import FLAG_MEANINGS, FLAG_VALUES

from ._store_writer import chunk_rows, defer_dask_import, run_private

if TYPE_CHECKING:
    import xarray as xr

    from .grid import SweepSpec

__all__ = [
    "BYTES_PER_POINT",
    "SweepArrays",
    "store_layout",
    "open_sweep",
    "partial_store_path",
    "store_target",
    "create_store",
    "open_for_resume",
]


def _xarray():
    """xarray, imported on first use (a sweep's command writes its store without it)."""
    import xarray

    defer_dask_import()  # numpy-backed datasets without importing dask.array (start-up)
    return xarray


#: Planned memory of one grid point of a sweep [bytes]: X, growth, freq, phase (float64),
#: state, done (int8), and the batch engine's working copy.
BYTES_PER_POINT = 48


#: the result variables of a sweep, written before ``done``
RESULTS = ("X", "state", "growth_per_s", "freq_hz", "phase_rad")

#: the coordinates (dimensions) of a sweep's dataset
COORDS = ("wbar", "abar")


class Variable(NamedTuple):
    """One variable of `SweepArrays`: its dimensions, its array, its attributes."""

    dims: tuple
    values: np.ndarray
    attrs: dict


class SweepArrays:
    """A sweep's dataset as numpy arrays, in the store's layout, without xarray.

    What a sweep fills and writes: ``arrays[name].values`` is the array of a
    variable or coordinate, as on an `xarray.Dataset`; `to_dataset` gives
    the `xarray.Dataset` over the same arrays (no copy), and `of` the
    arrays of a dataset. Building a dataset costs the import of xarray and
    pandas (0.4-0.5 s of CPU), which the sweep command does not need.

    Parameters
    ----------
    variables : dict of str to Variable
        Coordinates (`COORDS`) and variables, in the dataset's order.
    attrs : dict
        The dataset's attributes.
    """

    def __init__(self, variables: dict, attrs: dict):
        self.variables = dict(variables)
        self.attrs = dict(attrs)

    def __getitem__(self, name: str) -> Variable:
        return self.variables[name]

    def __contains__(self, name: str) -> bool:
        return name in self.variables

    @property
    def sizes(self) -> dict:
        """Length of each dimension."""
        return {n: self.variables[n].values.size for n in COORDS}

    @classmethod
    def of(cls, ds) -> SweepArrays:
        """The arrays of an `xarray.Dataset` (or `SweepArrays`): its variables' own arrays."""
        if isinstance(ds, SweepArrays):
            return ds
        names = [*COORDS, *(n for n in ds.variables if n not in COORDS)]
        return cls(
            {n: Variable(tuple(ds[n].dims), ds[n].values, dict(ds[n].attrs)) for n in names},
            ds.attrs,
        )

    def to_dataset(self) -> xr.Dataset:
        """The `xarray.Dataset` of these arrays (sharing them; its attributes copied)."""
        xr = _xarray()
        data = {
            n: (v.dims, v.values, dict(v.attrs))
            for n, v in self.variables.items()
            if n not in COORDS
        }
        coords = {n: (n, self.variables[n].values, dict(self.variables[n].attrs)) for n in COORDS}
        return xr.Dataset(data, coords=coords, attrs=dict(self.attrs))


def store_layout(spec: SweepSpec) -> SweepArrays:
    """The dataset of ``spec`` with nothing computed, as `SweepArrays` (the store's layout).

    NaN results, state -1, done 0, the couplings a_v and a_r per abar row,
    the coordinates, and the attributes: every parameter with its source
    (`stability.provenance`), then the sweep's own (`SweepSpec.attrs`).
    """
    m, n = spec.abar.size, spec.wbar.size
    nan = np.full((m, n), np.nan)
    a = np.asarray(spec.abar, float)
    if spec.a_r is None:
        av = ar = a
    else:
        ar = np.full(m, float(spec.a_r))
        av = a * a / float(spec.a_r)
    grid = ("abar", "wbar")
    v = {
        "wbar": Variable(
            ("wbar",),
            np.asarray(spec.wbar, float),
            {"units": "1", "long_name": "frequency ratio omega_v / omega_r"},
        ),
        "abar": Variable(
            ("abar",), a, {"units": "1", "long_name": "coupling strength sqrt(a_v a_r)"}
        ),
        "X": Variable(
            grid,
            nan.copy(),
            {"units": "rad", "long_name": "amplitude X: max |theta| for t >= 25 s"},
        ),
        "state": Variable(
            grid,
            np.full((m, n), -1, np.int8),
            {
                "long_name": "final state of the coupled pendula",
                "units": "1",
                "flag_values": FLAG_VALUES,
                "flag_meanings": FLAG_MEANINGS,
                "comment": "-1: not computed",
            },
        ),
        "growth_per_s": Variable(
            grid,
            nan.copy(),
            {"units": "1/s", "long_name": "growth rate of the envelope of theta"},
        ),
        "freq_hz": Variable(
            grid, nan.copy(), {"units": "Hz", "long_name": "frequency of the locked motion"}
        ),
        "phase_rad": Variable(
            grid,
            nan.copy(),
            {"units": "rad", "long_name": "phase of theta - phi in the locked motion"},
        ),
        "done": Variable(
            grid,
            np.zeros((m, n), np.int8),
            {"units": "1", "long_name": "point computed (1) or not yet (0)"},
        ),
        "a_v": Variable(
            ("abar",), av, {"units": "1", "long_name": "coupling a_v of the virtual pendulum"}
        ),
        "a_r": Variable(
            ("abar",), ar, {"units": "1", "long_name": "coupling a_r of the real pendulum"}
        ),
    }
    meta = provenance(spec.attrs(), spec.sources or {})
    attrs = {
        k: (json.dumps(x) if isinstance(x, (dict, list)) else x)
        for k, x in meta.items()
        if x is not None
    }
    attrs.update(spec.attrs())
    return SweepArrays(v, attrs)


def empty_dataset(spec: SweepSpec) -> xr.Dataset:
    """The dataset of ``spec`` with nothing computed (`store_layout` as an xarray.Dataset)."""
    return store_layout(spec).to_dataset()


def open_sweep(path) -> xr.Dataset:
    """Open a sweep (Zarr store, or NetCDF file ending in .nc) with xarray.

    Raises
    ------
    ValueError
        No ``state`` variable, or a state code that is none of `FLAG_VALUES`
        nor -1 (not computed) in ``state`` or ``state_settled``.
    """
    xr = _xarray()
    if str(path).endswith(".nc"):
        ds = xr.open_dataset(path, engine="scipy")
    else:
        try:
            ds = xr.open_zarr(path, consolidated=True)
        except (KeyError, FileNotFoundError, ValueError):  # without consolidated metadata
            ds = xr.open_zarr(path, consolidated=False)
    if "state" not in ds:
        raise ValueError(f"{path}: no state variable; expected a sweep store of interreality")
    codes = ", ".join(f"{v} {m}" for v, m in zip(FLAG_VALUES, FLAG_MEANINGS.split(), strict=True))
    for name in ("state", "state_settled"):
        bad = np.setdiff1d(np.unique(ds[name].values), (-1, *FLAG_VALUES)) if name in ds else []
        if len(bad):
            raise ValueError(
                f"{path}: {name} holds {int(bad[0])}, not a state code (-1 not computed, {codes})"
            )
    return ds


def prepare_store(spec: SweepSpec, ds, path: Path, resume: bool, force: bool):
    """Create the Zarr store for ``ds``, or reopen it to resume (same parameters and grid).

    ``ds``: `SweepArrays` (`store_layout`) or an xarray.Dataset of that layout.
    Returns what to fill: ``ds`` itself, or the stored dataset when resuming.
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
    create_store(ds, path, {v: {"chunks": chunks} for v in (*RESULTS, "done")})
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


def create_store(ds, path: Path, encoding: dict) -> None:
    """Write the empty store whole beside ``path``, then rename it into place.

    A store is never seen with its coordinates or attributes missing: a
    failure (a full disk) removes the half-written copy.

    Parameters
    ----------
    ds : SweepArrays or xarray.Dataset
        What the store holds (`store_layout`, or a dataset of that layout).
    path : Path
    encoding : dict
        ``{name: {"chunks": (rows, columns)}}`` of the variables chunked
        otherwise than whole (a chunk at its fill value is never written).
    """
    import secrets
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        _write_zarr(SweepArrays.of(ds), tmp, encoding)
        if path.exists():  # an empty folder given with --force, or ours
            remove_ours(path)
        os.rename(tmp, path)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        full = is_enospc(exc)
        if full:
            raise no_space(path, exc) from exc
        raise


#: every array's compressor (what zarr gives a format 2 array by default, named here)
COMPRESSOR = {"id": "blosc", "cname": "lz4", "clevel": 5, "shuffle": 1}


def _write_zarr(data: SweepArrays, path: Path, encoding: dict) -> None:
    """The store of ``data`` written through zarr, in the layout xarray reads and writes.

    Zarr format 2 with consolidated metadata (xarray.open_zarr reads it
    without a warning; format 3 has no consolidated metadata in its
    specification yet); each array's dimensions in its ``_ARRAY_DIMENSIONS``
    attribute, floats with the fill value NaN (xarray's ``_FillValue``),
    integers with none (read as they are); attributes as JSON (numpy values
    as lists and numbers). An array or chunk still at its fill value (NaN
    results, done 0) is not written: zarr gives an unwritten chunk its fill
    value, so the store reads back the same with 37 files instead of 87 on
    a 200 x 200 grid. The chunk writes that follow change data only, never
    the metadata. This is the store ``xarray.Dataset.to_zarr(..., zarr_format=2,
    consolidated=True)`` writes of the same dataset (tests/test_sweep.py
    compares them), without importing xarray, pandas and dask (0.5 s of a
    sweep command's start). The arrays are made together through zarr's
    asynchronous API on a loop of the store's own (`rig._store_writer.run_private`).
    """
    import numcodecs
    import zarr.api.asynchronous as za

    comp = numcodecs.get_codec(dict(COMPRESSOR))

    async def write():
        group = await za.open_group(
            store=str(path), mode="w-", zarr_format=2, attributes=_json(data.attrs)
        )

        async def one(name, var):
            v = np.asarray(var.values)
            floating = v.dtype.kind == "f"
            arr = await group.create_array(
                name,
                shape=v.shape,
                dtype=v.dtype,
                chunks=tuple(encoding.get(name, {}).get("chunks", v.shape)),
                fill_value=np.nan if floating else None,
                compressors=comp,
                attributes={**_json(var.attrs), "_ARRAY_DIMENSIONS": list(var.dims)},
                config={"write_empty_chunks": False},
            )
            if not (np.isnan(v).all() if floating else not v.any()):
                await arr.setitem(Ellipsis, v)

        await asyncio.gather(*(one(n, var) for n, var in data.variables.items()))
        await za.consolidate_metadata(str(path), zarr_format=2)

    run_private(write)


def _json(attrs: dict) -> dict:
    """Attributes as JSON values: numpy arrays as lists, numpy scalars as numbers (as xarray)."""
    out = {}
    for k, v in attrs.items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        elif isinstance(v, tuple):
            v = list(v)
        out[k] = v
    return out


def open_for_resume(path) -> xr.Dataset:
    """Open a store to resume it, loaded; a store that cannot be read is refused as damaged.

    Raises
    ------
    ValueError
        "resume: PATH is damaged (...)": missing coordinates, variables or
        attributes, or chunks that cannot be read (a full disk, a copy cut).
    """
    need = ("wbar", "abar", *RESULTS, "done")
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


def is_enospc(exc) -> bool:
    """Is ``exc``, or an exception it was raised from, a full disk (ENOSPC)?"""
    import errno

    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def put_points(ds, path, i, js, *values, write: bool = True) -> None:
    """Put finished points (row i, columns js) in the dataset and, if any, the store.

    The results are written first, then ``done``: resume trusts ``done``.
    With ``write=False`` only the dataset is updated (`flush_points` writes later).
    """
    for name, v in zip(RESULTS, values, strict=True):
        ds[name].values[i, js] = v
    ds["done"].values[i, js] = 1
    if write:
        flush_points(ds, path, i, js)


def flush_points(ds, path, i, js) -> None:
    """Write row i, columns js (a slice) of the dataset into the store, results then done."""
    if path is not None:
        region = {"abar": slice(i, i + 1), "wbar": js}
        _write_region(ds, list(RESULTS), region, path)
        _write_region(ds, ["done"], region, path)


def _write_region(ds, names, region, path) -> None:
    """Write the variables ``names`` of ``ds`` in ``region`` into the store (data only)."""
    sub = ds[names].isel(region).drop_vars(["a_v", "a_r", "wbar", "abar"], errors="ignore")
    sub.attrs = {}
    for v in sub.data_vars:
        sub[v].attrs = {}
        sub[v].encoding = {}
    try:
        sub.to_zarr(path, region=region, consolidated=False)
    except Exception as exc:
        if is_enospc(exc):
            raise no_space(path, exc) from exc
        raise
