"""Experimental sweeps (campaigns): one run of the rig per grid point, every record kept.

`campaign` runs the points of a `rig.grid.SweepSpec` one at a time through
`rig.run_experiment` (a real-time run on a serial device, waiting for rest
before each: `rig.rest`; or a fast run of the sim backend with realism
options) and writes each point's final state into a store of the sweep's
format (`rig.store`), so that reports treat simulated and experimental
sweeps alike. (The module is not named ``campaign``: that name is the
function's, a public name of the package.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stability.replacing import swap_in

from .batch import STATE_CODES
from .grid import SweepResult, SweepSpec
from .locking import output_lock
from .rest import wait_for_rest
from .store import empty_dataset, flush_points, prepare_store, put_points, store_target

__all__ = ["campaign"]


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
    with output_lock(out):  # one sweep or campaign at a time writes a store (rig.locking)
        args = (sim, resume, force, progress, log, drive_limit_rad, max_overruns)
        return _campaign(spec, backend, rig, out, *args)


def _campaign(
    spec, backend, rig, out, sim, resume, force, progress, log, drive_limit_rad, max_overruns
):
    """`campaign` into ``out``, which this process holds (`rig.locking`)."""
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
    ds = empty_dataset(spec)
    ds.attrs["backend"] = backend
    if not serial:
        ds.attrs["realism"] = json.dumps(asdict(sim))
    limit = rig.drive_limit_rad if drive_limit_rad is None else float(drive_limit_rad)
    ds.attrs["drive_limit"] = limit
    ds = prepare_store(spec, ds, path, resume, force)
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
            flush_points(
                ds, path, row[0][0], slice(min(j for _, j in row), max(j for _, j in row) + 1)
            )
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

        put_points(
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
