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

from stability import CALIBRATION_SCHEMA, default_output_path, provenance, write_calibration

from .._common import UsageError, check_output, dump_json, parse_grid, parse_number
from .._params import add_realism_flags, realism_given, rig_of, sim_options, whole
from ..tongue_inputs import backend_quantum, decay_comparison, read_runs, tongue_data

HELP = "identify f_r, beta and the delay from coupled runs (the tongue's edges)"

DESCRIPTION = """\
The real pendulum's natural frequency f_r [Hz], damping beta [1/s] and
actuator delay [loop steps] from where coupled runs lock: the final states of
the runs of sweep stores or campaign folders, on the nominal axes they were
run on, against the sampled-data edges of the loop (a probit likelihood in
the distance to the edge; undetermined runs by the sign of their growth
rate), with standard uncertainties from the likelihood's curvature. Writes a
calibration file (source "tongue") under calibrations/ unless --out is
given; --calibration of the other commands reads it. --response adds the
estimate from a response curve (interreality response --out), compared in
sigmas; --plot draws the runs, the fitted edges and the likelihood contours."""

EXAMPLES = """\
examples:
  interreality identify --campaign sweeps/band.zarr --response r.json --plot id.png
  interreality identify --adaptive --budget 40 --target-sigma-fr 0.003 --true-fr 1.6 --seed 1
  interreality identify --adaptive --budget 30 --backend serial:/dev/ttyACM0 --rig rig.toml
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "--campaign",
        action="append",
        metavar="PATH",
        help="sweep store, campaign folder or adaptive campaign (Zarr, NetCDF or a folder with "
        "journal.jsonl); may be repeated (required unless --adaptive)",
    )
    p.add_argument(
        "--delay-max", default="2", help="largest actuator delay tried [loop steps] (default 2)"
    )
    p.add_argument(
        "--fit-ar-scale", action="store_true", help="estimate the lever's a_r over its nominal"
    )
    p.add_argument(
        "--evidence",
        choices=("labels", "growth"),
        help="what mixed runs count for: their label, or their growth rate against the rest "
        "state's (runs started near rest) (default: growth with --adaptive or adaptive "
        "campaigns only, else labels)",
    )
    p.add_argument(
        "--decay-calibration",
        metavar="FILE",
        help="a decay calibration (interreality calibrate) to compare with, in sigmas "
        "(default: none)",
    )
    g = p.add_argument_group("adaptive campaign (each next run chosen by the design)")
    g.add_argument(
        "--adaptive",
        action="store_true",
        help="run an adaptive campaign: each run at the point that most reduces the "
        "uncertainty of f_r and beta (D-optimal), until the targets or the budget",
    )
    g.add_argument(
        "--budget", help="largest number of runs of the campaign [runs] (required with --adaptive)"
    )
    g.add_argument(
        "--backend",
        default="sim",
        help="sim (simulated, with the realism flags) or serial:PORT (default sim)",
    )
    g.add_argument(
        "--rig", metavar="FILE", help="rig description: the lever's a_r and limits (default: none)"
    )
    g.add_argument(
        "--target-sigma-fr", help="stop when sigma(f_r) is at most this [Hz] (default: none)"
    )
    g.add_argument(
        "--target-sigma-beta", help="stop when sigma(beta) is at most this [1/s] (default: none)"
    )
    g.add_argument(
        "--bracket",
        help="bisect until every edge is bracketed to this before the fit chooses the runs "
        "[wbar] (default: the design's, 1: the fit chooses once every edge is bracketed at "
        "all; 0.03 costs fewer fits)",
    )
    g.add_argument(
        "--delay-margin",
        help="stop only when the chosen delay's ln L leads every other delay's by this "
        "(default 3: a likelihood ratio of 20; 0: no condition on the delay)",
    )
    g.add_argument(
        "--abar",
        default="0.25:0.4:2",
        help="the rows of the campaign [dimensionless], START:STOP:COUNT or one number "
        "(default 0.25:0.4:2)",
    )
    g.add_argument(
        "--ar",
        help="the lever's nominal a_r, a_v = abar^2 / a_r [dimensionless] (default: the rig "
        "file's, else the built-in rig's)",
    )
    g.add_argument("--beta", help="the virtual pendulum's damping [1/s] (default 0.45)")
    g.add_argument("--fr", help="the nominal natural frequency [Hz] (default 1.57)")
    g.add_argument("--dt", help="loop period [s] (default 0.035)")
    g.add_argument("--duration", help="length of each run [s] (default 45)")
    g.add_argument(
        "--phi0",
        default="0.03",
        help="initial virtual angle [rad] (default 0.03: near rest, so that a run's growth "
        "rate is the rest state's)",
    )
    g.add_argument(
        "--seed", help="seed of the sim backend's noise, run k seeded seed + k (default: none)"
    )
    g.add_argument(
        "--max-overruns",
        help="consecutive late replies tolerated per run on a serial device (default 5)",
    )
    g.add_argument(
        "--campaign-out",
        metavar="DIR",
        help="the adaptive campaign's folder (default: campaigns/<time>-adaptive)",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help="go on with --campaign-out's campaign (default: a new one)",
    )
    add_realism_flags(p)
    p.add_argument(
        "--response",
        metavar="PATH",
        help="a response curve (interreality response --out): f_r and beta from it too, "
        "beside the tongue's estimate and compared in sigmas; alone, the estimate "
        "(default: none)",
    )
    p.add_argument(
        "--plot",
        metavar="FILE",
        help="the runs on the phase diagram with the design's choices and the fitted edges, "
        "and the likelihood contours in (f_r, beta), PNG, SVG or PDF (default: none)",
    )
    p.add_argument("--out", metavar="FILE", help="calibration file (default calibrations/...)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _positive_flag(args, name):
    v = getattr(args, name.replace("-", "_"))
    if v is None:
        return None
    x = parse_number(name, v)
    if not x > 0:
        raise UsageError(f"--{name}: expected a number > 0, found {v!r}")
    return x


def _adaptive(args, dmax, evidence, prior):
    """Run the adaptive campaign; (rig.AdaptiveResult, its folder)."""
    import math

    import numpy as np

    from ident import TongueDesign
    from rig import (
        AdaptiveSpec,
        RigDescription,
        adaptive_campaign,
        late_reply_limit,
        parse_backend,
    )
    from stability import PAPER, LoopParameters, default_output_path

    from .._progress import log as logger
    from ..identification_campaign import design_chooser

    log = logger.info

    if args.budget is None:
        raise UsageError("--budget: expected a whole number of runs >= 1 with --adaptive")
    budget = whole("budget", args.budget, 1)
    try:
        kind, _port = parse_backend(args.backend)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from exc
    if kind == "serial" and realism_given(args):
        raise UsageError(
            "--backend: realism flags describe the sim backend's pendulum; found them with "
            "a serial device"
        )
    rig = rig_of(args)
    beta = _positive_flag(args, "beta") or PAPER.beta_per_s
    f_r = _positive_flag(args, "fr") or PAPER.f_r_hz
    dt = _positive_flag(args, "dt") or PAPER.dt_s
    duration = _positive_flag(args, "duration") or PAPER.duration_s
    phi0 = parse_number("phi0", args.phi0)
    if not (math.isfinite(phi0) and 0 < abs(phi0) < math.pi):
        raise UsageError(f"--phi0: expected 0 < |phi0| < pi, found {args.phi0!r}")
    rows = parse_grid("abar", args.abar)
    if rows.size > 20 or not np.all(rows > 0):
        raise UsageError(f"--abar: expected 1 to 20 rows > 0, found {args.abar!r}")
    a_r = _positive_flag(args, "ar")
    if a_r is None:
        a_r = (rig or RigDescription()).coupling_a_r()[0]
    seed = None if args.seed is None else whole("seed", args.seed)
    sim, limit = sim_options(args, seed) if kind == "sim" else (None, None)
    overruns = 5 if args.max_overruns is None else whole("max-overruns", args.max_overruns)
    t_fr, t_beta = (
        _positive_flag(args, "target-sigma-fr"),
        _positive_flag(args, "target-sigma-beta"),
    )
    bracket = _positive_flag(args, "bracket")
    design_options = {} if bracket is None else {"bracket": bracket}
    if args.delay_margin is not None:
        m = parse_number("delay-margin", args.delay_margin)
        if not (math.isfinite(m) and m >= 0):
            raise UsageError(f"--delay-margin: expected a number >= 0, found {args.delay_margin!r}")
        design_options["delay_margin"] = m
    folder = (
        Path(args.campaign_out)
        if args.campaign_out
        else default_output_path("campaigns", "adaptive", "")
    )
    if args.resume and not args.campaign_out:
        raise UsageError("--resume: expected --campaign-out DIR, the campaign to go on with")
    try:
        spec = AdaptiveSpec(
            LoopParameters(beta_v_per_s=beta, f_r_hz=f_r, dt_s=dt),
            args.backend,
            budget,
            duration,
            phi0,
            a_r,
            sim,
            limit,
            overruns,
        )
        design = TongueDesign(
            beta,
            f_r,
            dt,
            rows=rows,
            delay_max=dmax,
            target_sigma_fr=t_fr,
            target_sigma_beta=t_beta,
            evidence=evidence,
            quantum_rad=max(
                (q for q in (backend_quantum(kind, sim, rig), (prior or {}).get("quantum")) if q),
                default=None,
            ),
            # the sim backend's measurement noise: the noise zone of the design's fits, as of
            # the final fit on the records
            noise_rad=(sim.noise_rad or None) if sim is not None else None,
            phi0_rad=phi0,
            a_r=a_r,
            **design_options,
        )
    except ValueError as exc:
        msg = str(exc)
        raise UsageError(
            f"--abar: {msg.removeprefix('rows: ')}" if msg.startswith("rows:") else f"--{msg}"
        ) from exc
    if prior is not None and (prior["beta"], prior["f_r"], prior["dt"]) != (beta, f_r, dt):
        raise UsageError(
            f"--campaign: made with beta, f_r, dt = {(prior['beta'], prior['f_r'], prior['dt'])}"
            f", the adaptive campaign with {(beta, f_r, dt)}; expected the same nominal "
            "parameters"
        )
    if kind == "serial" and args.max_overruns is None:
        log(
            f"hint: an emulator at an accelerated clock K needs --max-overruns "
            f"{late_reply_limit(16)} for K = 16"
        )

    chooser = design_chooser(design, prior, log)

    try:
        res = adaptive_campaign(
            spec, chooser, folder, rig=rig, resume=args.resume, force=args.force, log=log
        )
    except FileExistsError as exc:
        raise UsageError(f"--campaign-out: {exc}") from exc
    except ValueError as exc:
        raise UsageError(f"--campaign-out: {exc}") from exc
    return res, folder, design


def run(args) -> int:
    """Read (or run the adaptive campaign), fit, write, print."""
    from ..identification_campaign import campaign_fit

    try:
        dmax = int(args.delay_max)
    except ValueError:
        dmax = -1
    if not 0 <= dmax <= 20:
        raise UsageError(f"--delay-max: expected a whole number in 0..20, found {args.delay_max!r}")
    if not args.adaptive and not args.campaign and not args.response:
        raise UsageError(
            "--campaign: expected at least one (or --adaptive to make the runs, or --response)"
        )
    if not args.adaptive:
        for flag in (
            "budget",
            "target_sigma_fr",
            "target_sigma_beta",
            "campaign_out",
            "bracket",
            "delay_margin",
        ):
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag.replace('_', '-')}: applies with --adaptive only")
        if realism_given(args) or args.resume:
            raise UsageError("realism flags and --resume: apply with --adaptive only")
    from rig import is_adaptive_campaign

    # an adaptive campaign's runs start near rest: their growth rates are the evidence
    near_rest = args.adaptive or (
        bool(args.campaign) and all(is_adaptive_campaign(c) for c in args.campaign)
    )
    evidence = args.evidence or ("growth" if near_rest else "labels")
    out = (
        check_output(args.out, args.force, "--out", kind=CALIBRATION_SCHEMA)
        if args.out
        else default_output_path("calibrations", "calibration", ".json")
    )
    plot = _plot_path(args)
    resp = None
    if args.response:
        from ..response_inputs import read_response_data

        resp = read_response_data(args.response)
    if not args.adaptive and not args.campaign:
        from ..response_inputs import identify_from_response

        return identify_from_response(args, resp, dmax, out)
    prior = read_runs(args.campaign) if args.campaign else None
    if resp is not None and prior is not None:
        rf = resp[0]
        if (rf.beta, rf.f_r, rf.dt) != (prior["beta"], prior["f_r"], prior["dt"]):
            raise UsageError(
                f"--response: {rf.path}: made with beta, f_r, dt = {(rf.beta, rf.f_r, rf.dt)}, "
                f"the runs with {(prior['beta'], prior['f_r'], prior['dt'])}; expected the same "
                "nominal parameters"
            )
    runs_made, folder, stopped, last, unbracketed = 0, None, None, None, None
    sources = list(args.campaign or [])
    if args.adaptive:
        res, folder, design = _adaptive(args, dmax, evidence, prior)
        last = design.last_fit
        runs_made, stopped = res.runs_made, res.stopped
        unbracketed = list(res.last_update.get("unbracketed") or [])
        if unbracketed:
            print(
                "interreality: warning: the budget ended with edges no pair of settled runs "
                "brackets (abar, side): "
                + ", ".join(f"({a:g}, {e})" for a, e in unbracketed)
                + "; the estimate rests on the other edges",
                file=sys.stderr,
            )
        r = read_runs(sources + [str(folder)])
    else:
        r = prior
    data = tongue_data(r)
    try:
        fit = campaign_fit(data, last, dmax, evidence, fit_a_r_scale=args.fit_ar_scale)
    except ValueError as exc:
        raise UsageError(f"--campaign: {exc}") from exc
    dec, agree = (None, None)
    if args.decay_calibration:
        dec, agree = decay_comparison(args.decay_calibration, fit)
    r_d, r_agree = None, None
    if resp is not None:
        from ..response_inputs import response_estimate

        r_d, r_agree = response_estimate(*resp, fit)
    meta = provenance(
        {
            "delay_max": dmax,
            "fit_a_r_scale": bool(args.fit_ar_scale),
            "evidence": evidence,
            "campaigns": sources,  # folders: named, not hashed
            "adaptive": None if folder is None else str(folder),
        },
        {},
        {"response": args.response} if args.response else {},
    )
    d = {
        "source": "tongue",
        **fit.to_dict(),
        "damping_model": "linear",
        "sources": {"campaigns": sources, "adaptive": None if folder is None else str(folder)},
        "runs_made": runs_made,
        "stopped": stopped,
        "unbracketed": unbracketed,
        "decay_calibration": dec,
        "agreement_sigmas": agree,
        "response": r_d,
        "response_agreement_sigmas": r_agree,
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
    d["plot"] = None
    if plot is not None:
        d["plot"] = _draw(plot, data, fit, sources + ([str(folder)] if folder else []), d, meta)
    if args.json:
        dump_json(d)
    else:
        from ..response_inputs import say_response

        say_response(r_d, r_agree)
        extra = "" if folder is None else f"; {runs_made} runs made in {folder} ({stopped})"
        print(
            f"f_r = {fit.f_r:.5f} +- {fit.f_r_sigma:.5f} Hz, beta = {fit.beta:.4f} +- "
            f"{fit.beta_sigma:.4f} 1/s, delay {fit.delay_steps} steps, "
            f"{fit.runs_used} runs ({fit.runs_excluded} left out){extra}; written to {out}"
        )
        if agree is not None:
            print(
                f"against the decay calibration: f_r {agree['f_r']} sigma, "
                f"beta {agree['beta']} sigma"
            )
        if plot is not None:
            print(f"figure: {plot}")
    return 0


def _plot_path(args):
    """--plot, checked before any work (a file this toolkit wrote, or --force)."""
    if not args.plot:
        return None
    if not (args.campaign or args.adaptive):
        raise UsageError(
            "--plot: expected runs to draw (--campaign or --adaptive); a response curve alone "
            "has no phase diagram"
        )
    p = check_output(args.plot, args.force, "--plot")
    if p.suffix.lower() not in (".png", ".svg", ".pdf"):  # reports.figures.FIGURE_FORMATS
        raise UsageError(
            f"--plot: expected a file ending in .png, .svg or .pdf, found {args.plot!r}"
        )
    return p


def _draw(plot, data, fit, paths, d, meta) -> dict:
    """Draw the identification figure; the JSON of what it draws, with its path."""
    from ..identification import adaptive_choices, draw_identification, identification_summary

    s = identification_summary(data, fit, choices=adaptive_choices(paths))
    others = [("decay calibration", d["decay_calibration"]), ("response curve", d["response"])]
    draw_identification(plot, data, fit, s, others=others, metadata=meta)
    return {"path": str(plot), **s.to_dict()}
