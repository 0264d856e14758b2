"""interreality identify: f_r, beta and the latency from where coupled runs lock.

Thin layer over `ident.fit_tongue`: reads sweep stores or campaign folders
with rig's readers (`rig.open_sweep`; the growth rate's standard error of
each run from its record in ``<store>.runs/`` when there is one), passes
plain arrays to ident and writes a calibration file (the schema of
`stability.read_calibration`, with ``source`` "tongue", ``a_r_scale`` and
``delay_steps``) to calibrations/ unless --out is given.
"""

from __future__ import annotations

import sys
from pathlib import Path

from stability import default_output_path, provenance, write_calibration

from .._common import UsageError, check_output, dump_json

HELP = "identify f_r, beta and the delay from coupled runs (the tongue's edges)"

DESCRIPTION = """\
The real pendulum's natural frequency f_r [Hz], damping beta [1/s] and
actuator delay [loop steps] from where coupled runs lock: the final states of
the runs of sweep stores or campaign folders, on the nominal axes they were
run on, against the sampled-data edges of the loop (a probit likelihood in
the distance to the edge; undetermined runs by the sign of their growth
rate), with standard uncertainties from the likelihood's curvature. Writes a
calibration file (source "tongue") under calibrations/ unless --out is
given; --calibration of the other commands reads it."""

EXAMPLES = """\
examples:
  interreality identify --campaign sweeps/band.zarr
  interreality identify --campaign a.zarr --campaign b.zarr --delay-max 3 --out cal.json --json
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--campaign",
        action="append",
        required=True,
        metavar="PATH",
        help="sweep store or campaign folder (Zarr or NetCDF); may be repeated (required)",
    )
    p.add_argument(
        "--delay-max", default="2", help="largest actuator delay tried [loop steps] (default 2)"
    )
    p.add_argument(
        "--fit-ar-scale", action="store_true", help="estimate the lever's a_r over its nominal"
    )
    p.add_argument("--out", metavar="FILE", help="calibration file (default calibrations/...)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def read_runs(paths) -> dict:
    """The coupled runs of sweep stores as plain arrays (the input of `ident.TongueData`).

    Raises
    ------
    UsageError
        A path that is not a sweep store, or stores made with other nominal
        parameters.
    """
    import numpy as np

    from rig import ClassifierConfig, classify_series, open_sweep, read_record

    names = {0: "dual", 1: "mixed", 2: "undetermined", 3: "runaway"}
    cols = {k: [] for k in ("wbar", "abar", "state", "g", "se")}
    nominal = None
    a_r = set()
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise UsageError(f"--campaign: {p}: not found; expected a sweep store or campaign")
        try:
            ds = open_sweep(path)
            par = (float(ds.attrs["beta"]), float(ds.attrs["f_r"]), float(ds.attrs["dt"]))
            st = np.asarray(ds["state"].values)
        except (OSError, ValueError, KeyError) as exc:
            raise UsageError(
                f"--campaign: {p}: expected a sweep store or campaign folder ({exc})"
            ) from exc
        if nominal is not None and par != nominal:
            raise UsageError(
                f"--campaign: {p}: made with beta, f_r, dt = {par}, the others with {nominal};"
                " expected campaigns with the same nominal parameters"
            )
        nominal = par
        a_r.update(float(x) for x in np.unique(ds["a_r"].values))
        runs = path.with_name(path.name + ".runs")
        cfg = ClassifierConfig.for_loop(par[2], par[1])
        for i, a in enumerate(ds["abar"].values):
            for j, w in enumerate(ds["wbar"].values):
                if st[i, j] < 0:
                    continue
                g = float(ds["growth_per_s"].values[i, j])
                se = float("nan")
                rec = runs / f"a{i:03d}-w{j:03d}.csv"
                if names[int(st[i, j])] == "undetermined" and rec.exists():
                    r = read_record(rec)
                    f = classify_series(r.theta_rad, r.phi_rad, cfg)
                    if f.growth_se_per_s is not None:
                        g, se = f.growth_per_s, f.growth_se_per_s
                cols["wbar"].append(float(w))
                cols["abar"].append(float(a))
                cols["state"].append(names[int(st[i, j])])
                cols["g"].append(g)
                cols["se"].append(se)
    return {
        **cols,
        "beta": nominal[0],
        "f_r": nominal[1],
        "dt": nominal[2],
        "a_r": a_r.pop() if len(a_r) == 1 else None,
    }


def run(args) -> int:
    """Read, fit, write, print."""
    from ident import TongueData, fit_tongue

    try:
        dmax = int(args.delay_max)
    except ValueError:
        dmax = -1
    if not 0 <= dmax <= 20:
        raise UsageError(f"--delay-max: expected a whole number in 0..20, found {args.delay_max!r}")
    out = (
        check_output(args.out, args.force, "--out")
        if args.out
        else default_output_path("calibrations", "calibration", ".json")
    )
    r = read_runs(args.campaign)
    a_v = None
    try:
        data = TongueData(
            r["wbar"],
            r["abar"],
            r["state"],
            r["g"],
            r["se"],
            r["beta"],
            r["f_r"],
            r["dt"],
            a_v,
            r["a_r"],
        )
        fit = fit_tongue(data, delay_max=dmax, fit_a_r_scale=args.fit_ar_scale)
    except ValueError as exc:
        raise UsageError(f"--campaign: {exc}") from exc
    meta = provenance(
        {
            "delay_max": dmax,
            "fit_a_r_scale": bool(args.fit_ar_scale),
            "campaigns": [str(c) for c in args.campaign],  # folders: named, not hashed
        },
        {},
        {},
    )
    d = {
        "source": "tongue",
        **fit.to_dict(),
        "damping_model": "linear",
        "sources": {"campaigns": list(args.campaign)},
        "runs_made": 0,
        "decay_calibration": None,
        "agreement_sigmas": None,
        "metadata": meta,
    }
    if d["f_r_sigma"] is None or d["beta_sigma"] is None:
        print(
            "interreality: warning: the likelihood has no curvature at its maximum; "
            "the sigmas are undefined (more runs near the edges)",
            file=sys.stderr,
        )
    d = write_calibration(out, d)
    d["out"] = str(out)
    if args.json:
        dump_json(d)
    else:
        print(
            f"f_r = {fit.f_r:.5f} +- {fit.f_r_sigma:.5f} Hz, beta = {fit.beta:.4f} +- "
            f"{fit.beta_sigma:.4f} 1/s, delay {fit.delay_steps} steps, "
            f"{fit.runs_used} runs ({fit.runs_excluded} left out); written to {out}"
        )
    return 0
