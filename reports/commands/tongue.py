"""interreality tongue: the theoretical Arnold tongue (continuous and sampled).

The command over `stability.compute_tongue`. Defaults: the paper's beta
(0.45 1/s) and f_r (1.57 Hz), dt = 0 (continuous theory), abar = 0:0.4:41.
"""

from __future__ import annotations

import csv
import sys
import time
from typing import TYPE_CHECKING

from stability import PAPER, provenance, tongue_text

from .._common import (
    UsageError,
    check_output,
    dump_json,
    grid_count,
    parse_grid,
    parse_number,
)
from .._params import (
    add_calibration_flags,
    add_output_flags,
    add_uncertainty_flags,
    calibration_of,
    damping_of,
    fixed_split,
    nonnegative,
    pick,
    positive,
    uncertainty_of,
    wbar_range,
    whole,
)

if TYPE_CHECKING:
    from stability import TongueRequest

HELP = "theoretical Arnold tongue: closed form, sampled-data loop, uncertainty band"

DESCRIPTION = """\
The theoretical Arnold tongue: for each abar, the band of wbar in which the
coupled pendula lock into a mixed state (the paper's eq. (6) and Fig. 3), in
closed form and, with --dt, for the sampled loop with its delay; with the
standard uncertainties of beta and f_r (a calibration gives them), the band
of the edges. The paper's beta and f_r unless told otherwise."""

EXAMPLES = """\
examples:
  interreality tongue
  interreality tongue --dt 0.035 --abar 0:0.4:9 --plot tongue.png
  interreality tongue --calibration calibrations/cal.json --json
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    add_calibration_flags(
        p,
        "calibration file (beta, f_r and their standard uncertainties) written by "
        "interreality calibrate (default: none)",
    )
    p.add_argument("--dt", help="loop period [s]; 0 gives the continuous theory only (default: 0)")
    p.add_argument(
        "--delay-steps",
        help="output delay of the loop [whole steps] (default: the --calibration's "
        "delay_steps when it has one, else 0)",
    )
    p.add_argument(
        "--velocity",
        default="state",
        choices=("state", "difference"),
        help="velocity of the simulated real pendulum in the sampled loop: its state, or "
        "the difference of the last two angles",
    )
    p.add_argument(
        "--abar",
        default="0:0.4:41",
        help="coupling strengths [dimensionless], START:STOP:COUNT inclusive or one number",
    )
    p.add_argument(
        "--wbar-min", default="0.3", help="lowest wbar searched for an edge [dimensionless]"
    )
    p.add_argument(
        "--wbar-max", default="3", help="highest wbar searched for an edge [dimensionless]"
    )
    add_uncertainty_flags(p)
    p.add_argument(
        "--seed", default="0", help="seed of the Monte-Carlo check of the band, a whole number"
    )
    p.add_argument(
        "--ar",
        help="fixed a_r, a_v = abar^2 / a_r [dimensionless] (default: a_v = a_r = abar)",
    )
    p.add_argument(
        "--av",
        help="fixed a_v, a_r = abar^2 / a_v [dimensionless] (default: a_v = a_r = abar)",
    )
    p.add_argument(
        "--criticality",
        action="store_true",
        help="first Lyapunov coefficient l1 and amplitude coefficient along both edges",
    )
    p.add_argument("--derive", action="store_true", help="include the symbolic derivation")
    p.add_argument("--latex", action="store_true", help="derivation in LaTeX (implies --derive)")
    p.add_argument(
        "--csv", metavar="FILE", help="write the edges as CSV, one row per abar (default: none)"
    )
    add_output_flags(p, None, "write the tongue as PNG, SVG or PDF (default: none)")


def _request(args) -> tuple[TongueRequest, dict]:
    """The TongueRequest of the flags: one ModelParameters and one ParameterUncertainty."""
    from stability import AMPLITUDE_OF_INTEREST_RAD, ModelParameters, TongueRequest

    sources = {}
    cal = calibration_of(args)
    beta = pick(args, "beta", "beta", PAPER.beta_per_s, sources, nonnegative, cal and cal.beta)
    f_r = pick(args, "fr", "f_r", PAPER.f_r_hz, sources, positive, cal and cal.f_r)
    dt = pick(args, "dt", "dt", 0.0, sources, nonnegative)
    cal_delay = None if cal is None else getattr(cal, "delay_steps", None)
    if args.delay_steps is None and cal_delay is not None:
        sources["delay_steps"] = "calibration"  # said only then: the JSON contract's sources
        delay = cal_delay  # identified from the tongue
    else:
        delay = whole("delay-steps", "0" if args.delay_steps is None else args.delay_steps)
        if delay and dt == 0:  # the continuous theory has no loop and so no delay
            raise UsageError(
                f"--delay-steps {args.delay_steps}: a delay is one of the sampled loop's; "
                "expected --dt > 0 with it (e.g. --dt 0.035), or no --delay-steps"
            )
    seed = parse_number("seed", args.seed)
    if seed != int(seed):
        raise UsageError(f"--seed: expected a whole number, found {args.seed!r}")
    band = args.sigma_beta is not None or args.sigma_fr is not None
    _check_tongue_memory(grid_count("abar", args.abar), 0, False, band)  # before the axis
    abar = parse_grid("abar", args.abar)
    if (abar < 0).any():
        raise UsageError(f"--abar: expected values >= 0, found {args.abar!r}")
    uncertainty = uncertainty_of(args, cal, sources)
    split = fixed_split(args)
    wmin, wmax = wbar_range(args)
    _check_tongue_memory(abar.size, int(delay), dt > 0, uncertainty.given)
    damping, damping_source = damping_of(args, beta, cal)  # its source: in its JSON object
    eq = None if cal is None else cal.equivalent_linear_damping
    try:
        model = ModelParameters(beta, f_r, dt, int(delay), args.velocity, damping)
        req = TongueRequest.of(
            model,
            uncertainty,
            damping_source,
            abar=abar,
            wbar_min=wmin,
            wbar_max=wmax,
            seed=int(seed),
            criticality=bool(getattr(args, "criticality", False)),
            damping_amplitude_rad=(eq or {}).get("amplitude_rad") or AMPLITUDE_OF_INTEREST_RAD,
            **split,
        )
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc
    return req, sources


#: Planned memory per abar row [bytes]: edges, reasons and the JSON rows of both tongues.
BYTES_PER_ROW = 4096

#: Monte-Carlo samples of the band per abar row (`stability.uncertainty_band`) and the
#: float64 arrays each sample holds there.
BAND_SAMPLES, BAND_ARRAYS = 4000, 12


def _check_tongue_memory(rows: int, delay: int, sampled: bool, band: bool) -> None:
    """Refuse an --abar grid or --delay-steps whose planned memory exceeds the limit."""
    from stability import check_memory

    per_row = BYTES_PER_ROW + (BAND_SAMPLES * BAND_ARRAYS * 8 if band else 0)
    check_memory("--abar", rows * per_row, f"a tongue of {rows} abar rows")
    if sampled:
        from stability.step import checked_state_size  # numba: only for the sampled theory

        checked_state_size(delay, flag="--delay-steps", jacobian=True)


def run(args) -> int:
    """Compute, write the requested files, print the summary or the JSON."""
    t0 = time.perf_counter()
    req, sources = _request(args)
    csv_path = check_output(args.csv, args.force, "--csv") if args.csv else None
    plot_path = check_output(args.plot, args.force, "--plot") if args.plot else None
    if plot_path is not None and plot_path.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise UsageError(
            f"--plot: expected a file ending in .png, .svg or .pdf, found {str(plot_path)!r}"
        )
    from stability import compute_tongue

    result = compute_tongue(req, derive_=args.derive, latex=args.latex)
    out = result.to_dict()
    out["sources"] = sources
    meta = provenance(
        {
            k: out[k]
            for k in ("beta", "f_r", "dt", "delay_steps", "velocity", "wbar_min", "wbar_max")
        },
        sources,
        {"calibration": args.calibration} if args.calibration else None,
    )
    if csv_path is not None:
        _write_csv(csv_path, out, meta)
    if plot_path is not None:
        from ..figures import plot_tongue

        plot_tongue(result, plot_path, metadata=meta)
    out["csv"] = str(csv_path) if csv_path else None
    out["plot"] = str(plot_path) if plot_path else None
    out["elapsed_s"] = round(time.perf_counter() - t0, 4)
    if args.json:
        dump_json(out)
    else:
        _summary(out, sys.stdout)
    return 0


def _write_csv(path, out, meta) -> None:
    import io
    import json

    from stability import atomic_write_text

    cont = {r["abar"]: r for r in out["continuous"]}
    with io.StringIO(newline="") as f:
        f.write("# " + json.dumps(meta, allow_nan=False) + "\n")
        fields = [
            "abar",
            "wbar_low",
            "wbar_high",
            "edge",
            "wbar_low_continuous",
            "wbar_high_continuous",
            "edge_continuous",
        ]
        sig = "wbar_low_sigma" in out["boundaries"][0]
        if sig:
            fields += ["wbar_low_sigma", "wbar_high_sigma", "sigma_linear_valid"]
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in out["boundaries"]:
            c = cont[r["abar"]]
            row = {k: r.get(k) for k in fields if k in r}
            row.update(
                wbar_low_continuous=c["wbar_low"],
                wbar_high_continuous=c["wbar_high"],
                edge_continuous=c["edge"],
            )
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
        atomic_write_text(path, f.getvalue())


def _summary(out, f) -> None:
    f.write(tongue_text(out))
    for k in ("csv", "plot"):
        if out.get(k):
            f.write(f"{k}: {out[k]}\n")
