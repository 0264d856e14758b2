"""interreality sweep --trace: the simulated edges of the --abar rows, without a grid.

The trace mode of `reports.commands.sweep` (its flags are the sweep's), over
`rig.trace_edges`: each edge bracketed from the sampled-data theory and
bisected with coupled runs; with realism flags, on the emulated pendulum.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from stability import ModelParameters

from .._common import UsageError, check_output, dump_json, parse_grid, parse_number
from .._params import (
    fixed_split,
    loop_parameters,
    realism_given,
    rig_coupling,
    rig_of,
    sim_options,
    wbar_range,
    whole,
)
from .sweep import _damping, _write_rows

__all__ = ["run_trace"]

_NOT_WITH_TRACE = {
    "wbar": "give the search range with --wbar-min and --wbar-max",
    "refine": "--trace bisects the edges itself",
    "resume": "--trace stores no grid to resume",
    "processes": "--trace runs on numba threads (--workers)",
    "scheduler": "--trace runs on numba threads (--workers)",
    "plot": "--trace draws no state map",
    "max_overruns": "--trace runs the sim backend",
}


def run_trace(args, t0: float) -> int:
    """sweep --trace: the simulated edges of the --abar rows (`rig.trace_edges`)."""
    for name, why in _NOT_WITH_TRACE.items():
        if getattr(args, name, None) not in (None, False):
            raise UsageError(f"--{name.replace('_', '-')}: not used with --trace; {why}")
    if not args.backend == "sim":
        raise UsageError(
            "--trace: traces on the sim backend (with realism flags: an emulated pendulum); "
            f"found --backend {args.backend}"
        )
    # with realism, the emulated pendulum of a campaign (`rig.campaign`): a_r from
    # --ar or the rig file (the example rig's without one), the drive clamped at
    # --drive-limit or the rig's limit
    sim, limit, rig = None, None, None
    if realism_given(args) or args.rig is not None or args.drive_limit is not None:
        from rig import RigDescription

        seed = None if args.seed is None else whole("seed", args.seed)
        sim, limit = sim_options(args, seed)
        rig = rig_of(args) or RigDescription()
        if limit is None:
            limit = rig.drive_limit_rad
    params, extra, sources = loop_parameters(args, coupling=False)
    a = parse_grid("abar", args.abar)
    if (a < 0).any():
        raise UsageError(f"--abar: expected values >= 0, found {args.abar!r}")
    if a.size > 10000:
        raise UsageError(f"--abar: expected at most 10000 rows for --trace, found {a.size}")
    ar = fixed_split(args, ("ar",)).get("a_r")
    if ar is None and rig is not None:
        ar = rig_coupling(args, rig) if args.rig is not None else rig.coupling_a_r()[0]
    wmin, wmax = wbar_range(args)
    tol = 2e-3 if args.tol is None else parse_number("tol", args.tol)
    if not 1e-6 <= tol < wmax - wmin:
        raise UsageError(
            f"--tol: expected a number from 1e-6 to below the range's width {wmax - wmin:g}, "
            f"found {args.tol!r}"
        )
    out = None
    if args.out:
        out = check_output(args.out, args.force, "--out")
        if out.suffix.lower() != ".json":
            raise UsageError(
                f"--out: with --trace, expected a file ending in .json, found {str(out)!r}"
            )
    import os

    import numba

    from rig import TraceRequest, trace_edges
    from stability import atomic_write_json, provenance

    workers = (os.cpu_count() or 1) if args.workers is None else whole("workers", args.workers, 1)
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(workers, numba.config.NUMBA_NUM_THREADS)))
    try:
        res = trace_edges(
            TraceRequest(
                tuple(a),
                params,
                ar,
                wmin,
                wmax,
                tol,
                extra["duration_s"],
                parse_number("phi0", args.phi0),
                sim=sim,
                drive_limit_rad=limit,
            )
        )
    finally:
        numba.set_num_threads(old)
    d = res.to_dict()
    d["a_r"] = ar
    d["realism"] = None if sim is None else dataclasses.asdict(sim)
    d["drive_limit"] = limit
    d["damping"] = _damping(args, params, sources["damping"], sim)
    d["out"] = None if out is None else str(out)
    d["elapsed_s"] = round(time.perf_counter() - t0, 3)
    if out is not None:
        meta = provenance(ModelParameters.of(params).to_dict(), sources)
        atomic_write_json(out, {**d, "metadata": meta})
    if args.json:
        dump_json(d)
    else:
        sys.stdout.write(
            f"{len(d['boundaries'])} rows traced to {tol:g} with {d['runs']} runs; "
            f"{d['elapsed_s']} s\n"
        )
        _write_rows(d["boundaries"])
    return 0
