"""interreality sweep: the simulated Arnold tongue over a (wbar, abar) grid.

The command over `rig.sweep`: tiles of the batch engine written to a Zarr
store as they finish (--resume continues it), on local worker processes or
a Dask cluster (--scheduler). Output under sweeps/ unless --out is given.
With ``--backend serial:PORT``, or with realism flags or ``--drive-limit``
on the sim backend (an emulated experiment), the grid runs as a campaign
(`rig.campaign`): one recorded run per point, a_r fixed by the rig, the drive
clamped at ``--drive-limit`` (default: the rig's limit).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from stability import ModelParameters, check_memory, default_output_path

from .._common import (
    UsageError,
    check_output,
    dump_json,
    grid_count,
    parse_grid,
    parse_number,
)
from .._params import (
    add_output_flags,
    add_physics_flags,
    add_realism_flags,
    add_rig_ar_flag,
    fixed_split,
    loop_parameters,
    realism_given,
    rig_coupling,
    rig_of,
    sim_options,
    whole,
)
from .._progress import log, progress_bar
from .run import check_backend

if TYPE_CHECKING:
    from rig import SweepSpec

#: Most local workers a sweep starts (threads or processes).
MAX_WORKERS = 1024

HELP = "simulated tongue over a grid (Zarr store, resumable), or a campaign on a device"

DESCRIPTION = """\
The simulated Arnold tongue: one coupled run per point of a (wbar, abar)
grid, each classified (rest, mixed, runaway), written to a Zarr store tile by
tile as the tiles finish, so that an interrupted sweep continues with
--resume. Runs on the local cores or a Dask cluster (--scheduler). With
--backend serial:PORT, or with realism flags on the sim backend (an
emulated experiment), the grid runs as a campaign: one recorded run per
point, a_r fixed by the rig. With --trace, the edges of the --abar rows are
found directly, without a grid (with realism flags, of the emulated
pendulum: each point run until it has settled); with --settle, every point also runs until
it has settled. Output under sweeps/ unless --out is given."""

EXAMPLES = """\
examples:
  interreality sweep --wbar 0.5:1.5:41 --abar 0:0.4:21 --plot tongue.png
  interreality sweep --wbar 0.5:1.5:81 --abar 0:0.4:41 --refine --out big.zarr
  interreality sweep --wbar 0.8:1.2:5 --abar 0.2:0.3:3 --backend serial:/dev/ttyACM0 --rig rig.toml
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--wbar",
        help="frequency ratios [dimensionless], START:STOP:COUNT inclusive or one number "
        "(required unless --trace)",
    )
    p.add_argument(
        "--abar",
        required=True,
        help="coupling strengths [dimensionless], START:STOP:COUNT inclusive or one number "
        "(with --trace: the rows)",
    )
    p.add_argument(
        "--ar",
        help="fixed a_r, a_v = abar^2 / a_r [dimensionless] (default: a_v = a_r = abar; "
        "a campaign: the rig file's a_r)",
    )
    add_physics_flags(p, coupling=False)
    p.add_argument("--phi0", default="0.3", help="initial virtual angle [rad]")
    p.add_argument(
        "--backend",
        default="sim",
        help="sim (simulated), or serial:PORT for a campaign on a device",
    )
    add_realism_flags(p)
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig description: a campaign's a_r and limits (default: none)",
    )
    add_rig_ar_flag(p)
    p.add_argument(
        "--out",
        metavar="PATH",
        help="Zarr store (default: sweeps/<time>-sweep.zarr)",
    )
    p.add_argument(
        "--max-overruns",
        help="consecutive late replies tolerated in each run on a serial device [runs] "
        "(default: 5)",
    )
    p.add_argument("--resume", action="store_true", help="finish an interrupted store")
    p.add_argument(
        "--refine",
        action="store_true",
        help="bisect each edge on wbar to 0.002 (undetermined runs lengthened)",
    )
    p.add_argument(
        "--trace",
        action="store_true",
        help="find the edges of the --abar rows directly (bracketed from the sampled theory, "
        "widened until they hold, bisected), no grid; with realism flags or --rig, on the "
        "emulated pendulum with settled runs",
    )
    p.add_argument(
        "--wbar-min",
        help="with --trace: lower end of the search range [dimensionless] (default: 0.3)",
    )
    p.add_argument(
        "--wbar-max",
        help="with --trace: upper end of the search range [dimensionless] (default: 3)",
    )
    p.add_argument(
        "--tol",
        help="with --trace: width of the final brackets in wbar [dimensionless] (default: 2e-3)",
    )
    p.add_argument(
        "--settle",
        action="store_true",
        help="also run every point until settled (state_settled, settled, duration_s, amplitude)",
    )
    p.add_argument(
        "--max-duration",
        default="600",
        help="with --settle: cap on each point's model time [s]",
    )
    p.add_argument("--workers", help="local cores to use, a whole number >= 1 (default: all cores)")
    p.add_argument(
        "--processes",
        action="store_true",
        help="run the workers as processes instead of threads",
    )
    p.add_argument(
        "--scheduler",
        help="address of a Dask distributed scheduler, HOST:PORT (default: none, local cores)",
    )
    add_output_flags(
        p,
        None,
        "state map with the three boundaries, PNG, SVG or PDF (default: none)",
        force="overwrite an existing store",
    )


def spec_from_args(args) -> SweepSpec:
    """The SweepSpec of the flags (shared with `response`)."""
    from rig import SweepSpec

    params, extra, sources = loop_parameters(args, coupling=False)
    points = grid_count("wbar", args.wbar) * grid_count("abar", args.abar)
    # the dataset is held in memory as well as written: 5 float64 results, state and done
    from rig.store import BYTES_PER_POINT

    check_memory("--wbar/--abar", points * BYTES_PER_POINT, f"a grid of {points} points")
    w = parse_grid("wbar", args.wbar)
    a = parse_grid("abar", args.abar)
    if (w <= 0).any():
        raise UsageError(f"--wbar: expected values > 0, found {args.wbar!r}")
    if (a < 0).any():
        raise UsageError(f"--abar: expected values >= 0, found {args.abar!r}")
    ar = fixed_split(args, ("ar",)).get("a_r")
    sources["a_r"] = "flag" if ar is not None else "abar"
    check_backend(args.backend)
    return SweepSpec(
        w, a, params, ar, extra["duration_s"], parse_number("phi0", args.phi0), sources=sources
    )


def _drive_limit(args) -> float | None:
    """--drive-limit [rad], checked (> 0), or None."""
    if args.drive_limit is None:
        return None
    v = parse_number("drive-limit", args.drive_limit)
    if v <= 0:
        raise UsageError(f"--drive-limit: expected a number > 0, found {args.drive_limit!r}")
    return v


def _max_overruns(args) -> int:
    """--max-overruns: only a campaign on a serial device has a real-time loop to limit."""
    if args.max_overruns is None:
        return 5
    n = whole("max-overruns", args.max_overruns)
    if not args.backend.startswith("serial:"):
        raise UsageError(
            "--max-overruns: applies to a campaign on a serial device (--backend serial:PORT); "
            "a simulated sweep has no real-time loop"
        )
    return n


def _realism(args, spec):
    """SimOptions when a realism flag is given (a campaign on the sim backend), else None.

    The simulated pendulum's friction is the one of ``spec.base.damping_r``
    (--quadratic, --coulomb or a calibration's terms).
    """
    if not realism_given(args):
        return None
    if args.backend.startswith("serial:"):
        raise UsageError(
            "--backend: realism flags describe the sim backend's pendulum; "
            "found them with a serial device"
        )
    seed = None if args.seed is None else whole("seed", args.seed)
    return sim_options(args, seed, damping=spec.base.damping_r)[0]


def _damping(args, base, source: str, realism) -> dict:
    """The sweep's ``damping`` object: what the simulated pendulum used of the model.

    ``base``: the sweep's LoopParameters; ``source``: where its damping came from.
    """
    from rig import SimOptions, sim_damping
    from stability import simulated_damping

    if args.backend.startswith("serial:"):
        return simulated_damping(base.damping_r, source, simulated=False).to_dict()
    model = sim_damping(base, realism or SimOptions())
    return simulated_damping(model, source).to_dict()


#: flags that have no meaning for --trace (their argparse names and what to say)
def run(args) -> int:
    """Parse, sweep (or trace), write, print."""
    t0 = time.perf_counter()
    if args.trace:
        if args.settle:
            raise UsageError("--settle: not with --trace (the traced runs are lengthened instead)")
        from ._sweep_trace import run_trace

        return run_trace(args, t0)
    for name in ("wbar_min", "wbar_max", "tol"):
        if getattr(args, name) is not None:
            raise UsageError(f"--{name.replace('_', '-')}: only used with --trace")
    if args.wbar is None:
        raise UsageError("--wbar: required (START:STOP:COUNT), unless --trace is given")
    spec = spec_from_args(args)
    realism = _realism(args, spec)
    limit = _drive_limit(args)
    max_overruns = _max_overruns(args)
    rule = _settle_rule(args, spec) if args.settle else None
    if rule is not None and (
        args.backend.startswith("serial:") or realism is not None or limit is not None
    ):
        raise UsageError(
            "--settle: expected a sim sweep without realism flags or --drive-limit "
            "(a campaign's runs are recorded at their --duration)"
        )
    import os

    workers = (os.cpu_count() or 1) if args.workers is None else whole("workers", args.workers, 1)
    if workers > MAX_WORKERS:  # each local worker is a thread or a process of its own
        raise UsageError(f"--workers: expected at most {MAX_WORKERS}, found {args.workers!r}")
    if args.out:
        out = Path(args.out)
        if out.exists() and not (args.force or args.resume):
            raise UsageError(f"--out: {out} exists; pass --force to overwrite or --resume")
    else:
        out = default_output_path("sweeps", "sweep", ".zarr")
    plot = check_output(args.plot, args.force, "--plot") if args.plot else None
    bar = progress_bar(args, spec.wbar.size * spec.abar.size, "pt", "sweep")

    def progress(done, total):
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        if args.backend.startswith("serial:") or realism is not None or limit is not None:
            # the batch engine does not clamp: a drive limit makes the sweep a campaign
            # of recorded runs on the sim backend, whose loop clamps
            from rig import RigDescription, campaign

            rig = rig_of(args) or RigDescription()
            if spec.a_r is None and args.rig is not None:
                spec = dataclasses.replace(spec, a_r=rig_coupling(args, rig))
            res = campaign(
                spec,
                args.backend,
                rig,
                out,
                sim=realism,
                resume=args.resume,
                force=args.force,
                progress=progress,
                log=log.warning,
                drive_limit_rad=limit,
                max_overruns=max_overruns,
            )
        else:
            from rig import sweep

            res = sweep(
                spec,
                out,
                resume=args.resume,
                force=args.force,
                progress=progress,
                workers=workers,
                scheduler=args.scheduler,
                processes=args.processes,
            )
    except ConnectionError as exc:
        raise UsageError(f"--{exc}") from exc
    except ValueError as exc:
        msg = str(exc)
        raise UsageError(msg if msg.startswith("--") else f"--{msg}") from exc
    finally:
        if bar is not None:
            bar.close()
    from rig import sweep_summary

    d = sweep_summary(spec, res, refine=args.refine)
    d["damping"] = _damping(args, spec.base, spec.sources.get("damping", "default"), realism)
    if args.settle:
        d["settle"] = _settle(spec, res, rule, workers)
    d["elapsed_s"] = round(time.perf_counter() - t0, 3)
    if plot is not None:
        from stability import boundary_of

        from ..figures import plot_sweep

        model = ModelParameters.of(spec.base)
        rows = spec.abar[spec.abar > 0] if (spec.abar > 0).any() else spec.abar
        plot_sweep(
            res.dataset,  # an xarray.Dataset (made here: the sweep itself needs no xarray)
            plot,
            continuous=boundary_of(spec.abar, model.replace(dt_s=0.0)),
            sampled=boundary_of(rows, model),
            edges=d["boundaries"],  # exactly the edges of the JSON (refined with --refine)
        )
    d["plot"] = None if plot is None else str(plot)
    if args.json:
        dump_json(d)
    else:
        und = d["states"]["undetermined"]
        sys.stdout.write(
            f"{d['points']} points ({d['computed']} computed now), {d['mixed']} "
            f"mixed, {und} undetermined; store: {d['out']}; {d['elapsed_s']} s\n"
        )
        _write_rows(d["boundaries"], counts=d["refine"] is None)
        st = d.get("settle")
        if st is not None:
            sys.stdout.write(
                f"settled (each point run on until settled, at most {st['max_duration_s']:g} s): "
                f"{st['run_on']} run on, {st['undetermined_at_cap']} undetermined at the cap\n"
            )
            _write_rows(st["boundaries"], counts=True)
        elif und and d["refine"] is None:
            sys.stdout.write(
                f"  undetermined: {und} runs too close to an edge to come to rest or lock in "
                f"{spec.duration_s:g} s; a row's edges may lie further out, up to its nearest "
                "point at rest (--refine or --settle decides them)\n"
            )
    return 0


def exit_without_teardown(args) -> bool:
    """May the process end without tearing the interpreter down once `run` returned?

    Yes for a simulated sweep or trace (its store or JSON file is whole and
    closed when `run` returns; `reports.cli` then saves the 0.2-0.4 s of CPU
    that freeing the compiled engine's objects costs); no for a campaign on a
    device or the emulator, which ends as Python ends.
    """
    return args.backend == "sim" and not realism_given(args) and args.drive_limit is None


#: numpy's BLAS on one thread for the same jobs (`reports.cli`): none has a call for two
one_blas_thread = exit_without_teardown


def _write_rows(rows, counts: bool = False) -> None:
    """The summary's edges, one abar row a line; ``counts``: with each row's undetermined
    points (a grid's edges, not bisected)."""
    for r in rows:
        lo = "-" if r["wbar_low"] is None else f"{r['wbar_low']:.4f}"
        hi = "-" if r["wbar_high"] is None else f"{r['wbar_high']:.4f}"
        note = r["edge"] or ""
        if r.get("undetermined") and (counts or note == "undetermined"):
            n = r["undetermined"]
            what = "points" if note == "undetermined" else "undetermined"
            note = f"{note} ({n} {what})".lstrip()
        sys.stdout.write(f"  abar {r['abar']:.3f}: {lo} .. {hi} {note}\n")


def _settle_rule(args, spec):
    from rig import SettleRule

    from .._common import parse_number

    cap = parse_number("max-duration", args.max_duration)
    if not (cap >= spec.duration_s) or cap / spec.base.dt_s > 1e8:
        raise UsageError(
            f"--max-duration: expected seconds >= --duration ({spec.duration_s:g}) and at most "
            f"1e8 loop steps, found {args.max_duration!r}"
        )
    return SettleRule(max_duration_s=cap)


def _settle(spec, res, rule, workers) -> dict:
    """--settle: every point run until settled; the variables added to the store."""
    from rig import settle_sweep

    info = settle_sweep(spec, res.dataset, rule, parallel=workers > 1)
    if res.path is not None and not str(res.path).endswith(".nc"):
        names = ["state_settled", "settled", "duration_s", "amplitude"]
        # consolidated again: the store's metadata lists the new variables too
        res.dataset[names].to_zarr(res.path, mode="a", consolidated=True)
    return info
