"""The report's sections: one function per section, in the order of `SECTIONS`.

Each section function takes the report's content (report.json, as
`reports.report.make_report` assembles it) and returns ``{"title",
"blocks"}`` (or None where it has nothing to show); `build_sections` calls
them in order and adds to each the records and stores its numbers come from
(`section_files`). A new section is a new function added to `SECTIONS`.
Block kinds: ("p", text), ("table", header list, rows of str), ("pre",
text), ("fig", name, caption), ("list", items), ("files", [(what, path),
...]); `reports.compose.render_html` and `reports.pdf.render_pdf` draw them.
Numbers in the text are those of the content, never written here.

Size: eleven section functions, most of their lines the report's prose and its
tables' headers; they stay side by side, in the order of the documents.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .dynamics_sections import calibrated_gap_text, linear_limits
from .identification import campaign_text

__all__ = ["SECTIONS", "build_sections", "section_files", "simulated_edges"]


def _g(x, fmt=".4f"):
    return "-" if x is None else format(x, fmt)


def simulated_edges(c: dict) -> str:
    """How the simulated edges of the content ``c`` were found, from its sweep's ``refine``.

    "bisected to TOL" for a refined sweep (`rig.refine_edges`, whose runs
    near an edge are lengthened), else "midpoints between the grid points".
    """
    ref = c["simulation"]["sweep"].get("refine")
    if ref:
        return f"bisected to {ref['tolerance']:g}"
    return "midpoints between the grid points"


def summary(c: dict) -> dict:
    """The opening facts: failures, the tip, the edges' agreement, hysteresis, calibration."""
    prm = c["parameters"]
    th, sim, ex = c["theory"], c["simulation"], c["experiment"]
    b = []
    for f in c.get("failed", []):
        b.append(
            (
                "p",
                f"FAILED SECTION: {f['section']}: {f['reason']}. It is missing from this "
                f"report; recompute it with: {f['recompute']}",
            )
        )
    if ex["emulated"] is not None:
        b.append(("p", "EMULATED EXPERIMENT: " + ex["emulated"]["note"] + "."))
    tip, ctip = th["tip"], th["continuous_tip"]
    b.append(
        (
            "p",
            f"Tip of the tongue: continuous theory wbar = {_g(ctip['wbar'])}, abar = "
            f"{_g(ctip['abar'])}; sampled at dt = {th['dt']:g} s: wbar = {_g(tip['wbar'])}, "
            f"abar = {_g(tip['abar'])}.",
        )
    )
    for who in ("simulation", "experiment"):
        diffs = [
            abs(r[f"{who}_minus_sampled_{side}"])
            for r in c["table"]
            for side in ("low", "high")
            if r[f"{who}_minus_sampled_{side}"] is not None
        ]
        if diffs:
            b.append(
                (
                    "p",
                    f"{who.capitalize()} against the sampled theory: edges within "
                    f"{max(diffs):.4f} in wbar (median {np.median(diffs):.4f}) over "
                    f"{len(diffs)} edges of the table.",
                )
            )
    gap = calibrated_gap_text(c)
    if gap:
        b.append(("p", gap))
    co = (c.get("linear_theory_limits") or {}).get("coulomb_onset")
    if co:
        b.append(("p", co["summary"]))
    resp = sim["response"]
    hy = resp["hysteresis"]
    b.append(
        (
            "p",
            f"Simulated response at abar = {resp['abar']:g}: "
            + (
                resp["hysteresis_note"]
                if resp.get("hysteresis_note")
                else (
                    "hysteresis at wbar = " + ", ".join(f"{w:.3f}" for w in hy)
                    if hy
                    else "no hysteresis (up and down sweeps end in the same states)"
                )
            )
            + ".",
        )
    )
    if c["calibration"] is not None:
        cal = c["calibration"]
        line = (
            f"Calibration of the decay: beta = {cal['beta']:.4f} +- {cal['beta_sigma']:.2g} 1/s, "
            f"f_r = {cal['f_r']:.5f} +- {cal['f_r_sigma']:.2g} Hz ({cal['damping_model']} damping)"
        )
        if ex["emulated"] is not None:
            t = ex["emulated"]["truth"]
            line += (
                f"; the emulated pendulum's truth: beta = {t['true_beta_per_s']:g} 1/s "
                "(linear part), "
                f"f_r = {t['true_f_r_hz']:g} Hz; nominal: {prm['beta']:g} 1/s, {prm['f_r']:g} Hz"
            )
        b.append(("p", line + "."))
    if c["missing"]:
        b.append(("p", "Missing: " + "; ".join(c["missing"]) + "."))
    if c["set_aside"]:
        b.append(("p", f"{len(c['set_aside'])} input(s) set aside: see Inputs."))
    return {"title": "Summary", "blocks": b}


def parameters(c: dict) -> dict:
    """The parameters, their uncertainties and sources; the emulated pendulum's truth."""
    prm, ex = c["parameters"], c["experiment"]
    src = prm["sources"]
    rows = [
        ["beta", f"{prm['beta']:.6g}", f"{prm['sigma_beta']:.3g}", "1/s", src["beta"]],
        ["f_r", f"{prm['f_r']:.6g}", f"{prm['sigma_fr']:.3g}", "Hz", src["f_r"]],
        ["dt", f"{prm['dt']:g}", "-", "s", src["dt"]],
        ["duration", f"{prm['duration']:g}", "-", "s", src["duration"]],
        ["phi0", f"{prm['phi0']:g}", "-", "rad", src["phi0"]],
        [
            "a_r",
            "= abar (a_v = a_r)" if prm["a_r"] is None else f"{prm['a_r']:.4g} (a_v = abar^2/a_r)",
            "-",
            "-",
            "experiment's lever" if prm["a_r"] is not None else "CLI rule",
        ],
    ]
    b = [
        ("table", ["parameter", "value", "sigma", "unit", "source"], rows),
        (
            "p",
            "beta is the damping of both pendula in the theory and the simulation (the "
            "virtual pendulum's and the nominal real one's); abar = sqrt(a_v a_r).",
        ),
    ]
    if c["calibration_file"] is not None:
        cf = c["calibration_file"]
        b.append(("p", f"Calibration file {cf['path']} (SHA-256 {cf['sha256'][:16]}...)."))
    if ex["emulated"] is not None:
        t = ex["emulated"]["truth"]
        b.append(
            (
                "table",
                ["emulated pendulum (truth)", "value"],
                [
                    ["beta (linear damping)", f"{t['true_beta_per_s']:g} 1/s"],
                    ["f_r", f"{t['true_f_r_hz']:g} Hz"],
                    ["quadratic damping", f"{t['quadratic_per_rad']:g} 1/rad"],
                    ["Coulomb friction", f"{t['coulomb_rad_per_s2']:g} rad/s^2"],
                    [
                        "encoder",
                        f"{t['rig']['counts_per_rev']} counts/rev, noise {t['noise_rad']:g} rad",
                    ],
                    ["actuator delay", f"{t['actuator_delay_steps']} sample(s)"],
                    ["a_r (lever)", f"{t['rig']['a_r']:.4g}"],
                    ["clock", f"x{t['speed']:g} real time"],
                ],
            )
        )
    return {"title": "Parameters and their sources", "blocks": b}


def derivation(c: dict) -> dict:
    """The linear theory's derivation in brief: the polynomial, the edges, the errata."""
    th = c["theory"]
    d = th.get("derivation") or {}
    b = [
        (
            "p",
            "Linearising eqs. (1) and (3) about rest (eqs. 5, 6) and eliminating the "
            "coupling gives a fourth-order characteristic polynomial in s; the rest state "
            "loses stability (the tongue's edge) where its Hurwitz determinant Delta_3 "
            "vanishes. The sampled-data boundary is where the spectral radius of the "
            "Jacobian of the rig's very loop step reaches 1.",
        ),
        ("pre", "P(s) = " + d.get("polynomial_equal_damping", "")),
        ("pre", "abar_c^2(wbar) = " + d.get("critical_abar2_equal_damping", "")),
        ("pre", "wbar_c,low  = " + d.get("critical_wbar_low", "")),
        ("pre", "wbar_c,high = " + d.get("critical_wbar_high", "")),
        ("pre", f"tip: wbar = {d.get('tip_wbar', '')},  abar = {d.get('tip_abar', '')}"),
        ("pre", "frequency on the boundary: " + d.get("boundary_omega_equal_damping", "")),
        (
            "table",
            ["errata: where", "printed", "derived"],
            [[e["where"], e["printed"], e["derived"]] for e in d.get("errata", [])],
        ),
    ]
    return {"title": "Derivation in brief", "blocks": b}


def phase_diagram(c: dict) -> dict:
    """The phase diagram (the paper's Fig. 3)."""
    return {
        "title": "Phase diagram",
        "blocks": [("fig", "phase_diagram", None)],
    }


def critical_table(c: dict) -> dict:
    """wbar_c per abar: theory, simulation, experiment and their differences."""
    rows = []
    for r in c["table"]:
        for side in ("low", "high"):
            rows.append(
                [
                    f"{r['abar']:.3f}",
                    side,
                    _g(r[f"continuous_{side}"]),
                    _g(r[f"sampled_{side}"]),
                    _g(r[f"simulation_{side}"]),
                    _g(r[f"experiment_{side}"]),
                    _g(r[f"sampled_minus_continuous_{side}"], "+.4f"),
                    _g(r[f"simulation_minus_sampled_{side}"], "+.4f"),
                    _g(r[f"experiment_minus_sampled_{side}"], "+.4f"),
                    _g(r.get(f"calibrated_{side}")),
                    _g(r.get(f"experiment_minus_calibrated_{side}"), "+.4f"),
                ]
            )
    b = [
        (
            "p",
            f"Critical wbar_c per abar. Simulation: edges {simulated_edges(c)}"
            + (" (runs near an edge lengthened)" if c["simulation"]["sweep"].get("refine") else "")
            + "; experiment: midpoints between the grid points of the "
            "experimental sweep(s). Calibrated: the sampled theory at the calibrated "
            "pendulum and the rig's delay, on the experiment's wbar axis. '-': no edge "
            "(below the tip, runs undetermined, outside the range, or no calibration).",
        ),
        (
            "table",
            [
                "abar",
                "edge",
                "continuous",
                "sampled",
                "simulation",
                "experiment",
                "sampled-cont.",
                "sim.-sampled",
                "exp.-sampled",
                "calibrated",
                "exp.-calib.",
            ],
            rows,
        ),
    ]
    return {"title": "Critical frequency ratio per coupling", "blocks": b}


def response(c: dict) -> dict:
    """The response curves (the paper's Fig. 4): where each sweep is mixed."""
    ex, resp = c["experiment"], c["simulation"]["response"]
    b = [("fig", "response", None)]
    for r in ex["response"]:
        mixed = [w for w, s in zip(r["wbar"], r["state"], strict=True) if s == "mixed"]
        b.append(
            (
                "p",
                f"{r['label']}: mixed for wbar in "
                + (f"{min(mixed):.3f} .. {max(mixed):.3f}" if mixed else "none")
                + f" ({len(r['wbar'])} runs).",
            )
        )
    for k in ("up", "down"):
        dd = resp[k]
        mixed = [w for w, s in zip(dd["wbar"], dd["state"], strict=True) if s == "mixed"]
        b.append(
            (
                "p",
                f"simulation, sweep {k}: mixed for wbar in "
                + (f"{min(mixed):.3f} .. {max(mixed):.3f}" if mixed else "none")
                + ".",
            )
        )
    return {"title": f"Response curves at abar = {resp['abar']:g}", "blocks": b}


def time_series(c: dict) -> dict:
    """The time series at the paper's Fig. 2 points: a table of their final states."""
    sim, ex = c["simulation"], c["experiment"]
    rows = []
    for r in sim["runs"]:
        rows.append(
            [
                "simulation",
                f"{r['wbar']:g}",
                f"{r['abar']:g}",
                f"{r['a_v']:.4g}",
                f"{r['a_r']:.4g}",
                str(r["state"]),
                _g(r["X"]),
                _g(r["freq_hz"]),
                _g(r["phase_rad"], ".3f"),
            ]
        )
    for r in ex["runs"]:
        rows.append(
            [
                r["label"],
                f"{r['wbar']:g}",
                f"{r['abar']:g}",
                _g(r["a_v"], ".4g"),
                _g(r["a_r"], ".4g"),
                str(r["state"]),
                _g(r["X"]),
                _g(r["freq_hz"]),
                _g(r["phase_rad"], ".3f"),
            ]
        )
    b = [
        ("fig", "time_series", None),
        (
            "table",
            [
                "source",
                "wbar",
                "abar",
                "a_v",
                "a_r",
                "state",
                "X [rad]",
                "freq [Hz]",
                "phase [rad]",
            ],
            rows,
        ),
    ]
    return {"title": "Time series (Fig. 2 points)", "blocks": b}


def calibration(c: dict) -> dict | None:
    """The calibration: the decays' fit per file, or the calibration file's numbers."""
    if c["calibration"] is not None:
        cal = c["calibration"]
        rows = [
            [
                Path(f["source"]).name,
                f["damping_model"],
                f"{f['beta']:.5g} +- {f['beta_sigma']:.2g}",
                f"{f['f_r']:.6g} +- {f['f_r_sigma']:.2g}",
                f"{f['residual_rms_rad']:.3g}",
                str(f["samples"]),
            ]
            for f in cal["per_file"]
        ]
        b = [
            ("fig", "calibration", None),
            (
                "table",
                ["file", "damping", "beta [1/s]", "f_r [Hz]", "residual rms [rad]", "samples"],
                rows,
            ),
            (
                "p",
                f"Combined: beta = {cal['beta']:.5g} +- {cal['beta_sigma']:.2g} 1/s, f_r = "
                f"{cal['f_r']:.6g} +- {cal['f_r_sigma']:.2g} Hz; damping model "
                f"{cal['damping_model']} (chosen by BIC).",
            ),
        ]
        for w in cal.get("warnings") or []:
            b.append(("p", "warning: " + w))
        return {"title": "Calibration", "blocks": b}
    elif c["calibration_file"] is not None:
        cf = c["calibration_file"]
        return {
            "title": "Calibration",
            "blocks": [
                (
                    "p",
                    f"From {cf['path']}: beta = {cf['beta']:.5g} +- {cf['beta_sigma']:.2g} "
                    f"1/s, f_r = {cf['f_r']:.6g} +- {cf['f_r_sigma']:.2g} Hz "
                    f"({cf['damping_model']} damping). No decay was given, so no fit or "
                    "residuals are shown (pass --decay FILE).",
                )
            ],
        }
    return None


def identification(c: dict) -> dict | None:
    """Identification from the tongue: the estimate beside the decay calibration, in sigmas."""
    d = c.get("identification")
    if not d:
        return None
    title = "Identification from the tongue"
    if "estimate" not in d:
        return {
            "title": title,
            "blocks": [("p", f"Not made: {d['skipped']}. Made by: {d['command']}")],
        }
    e, dec, ag, tr = d["estimate"], d["decay_calibration"], d["agreement_sigmas"], d["truth"]
    ts = d["truth_sigmas"]

    def pm(v, s, fmt):
        return "-" if v is None else f"{v:{fmt}} +- {_g(s, '.2g')}"

    rows = [
        [
            name,
            pm(e[k], e[f"{k}_sigma"], fmt),
            "-" if dec is None else pm(dec[k], dec[f"{k}_sigma"], fmt),
            "-" if ag is None else _g(ag[k], "+.2f"),
            "-" if tr is None else f"{tr[k]:{fmt}}",
            "-" if ts is None else _g(ts[k], "+.2f"),
        ]
        for name, k, fmt in (("f_r [Hz]", "f_r", ".5f"), ("beta [1/s]", "beta", ".4f"))
    ]
    if tr is not None and tr.get("beta_equivalent_linear") is not None:
        # beta's truth with friction beyond linear: its equivalent linear value at the
        # amplitude the fit states beta at (what growth rates near rest measure)
        rows.append(
            [
                f"beta, truth's equivalent linear at {tr['beta_amplitude_rad']:.3g} rad [1/s]",
                pm(e["beta"], e["beta_sigma"], ".4f"),
                "-",
                "-",
                f"{tr['beta_equivalent_linear']:.4f}",
                _g(ts.get("beta_equivalent_linear"), "+.2f"),
            ]
        )
    rows.append(
        [
            "delay [loop steps]",
            str(e["delay_steps"]),
            "-",
            "-",
            "-" if tr is None else str(tr.get("delay_steps")),
            "-" if ts is None else ("right" if ts["delay_right"] else "wrong"),
        ]
    )
    lnl = ", ".join(f"{k}: {_g(v, '.2f')}" for k, v in e["log_likelihood_by_delay"].items())
    n_ch = len(d["choices"])
    b = [
        ("fig", "identification", None),
        (
            "table",
            ["", "tongue", "decay calibration", "tongue - decay [sigma]", "truth", "z"],
            rows,
        ),
        (
            "p",
            f"From where {e['runs_used']} coupled runs lock ({e['runs_excluded']} left out: "
            f"undetermined without a growth rate), on the nominal axes they were run on "
            f"(ident.fit_tongue, evidence {e['evidence']}, Laplace covariance); edge width "
            f"{_g(e['edge_width'])} in wbar; ln L by delay: {lnl}. "
            + (
                campaign_text(d)
                if d.get("campaign")
                else f"The adaptive design chose {n_ch} of the runs (numbered in order)."
                if n_ch
                else "The runs are a grid campaign: no adaptive design chose them."
            )
            + " Agreement in sigmas: (tongue - decay) / sqrt(sigma_tongue^2 + "
            "sigma_decay^2); z: (tongue - truth) / sigma_tongue.",
        ),
    ]
    return {"title": title, "blocks": b}


def inputs(c: dict) -> dict:
    """What was used, set aside, noted and missing of the inputs."""
    ex = c["experiment"]
    b = []
    if ex["inputs"]:
        b.append(
            (
                "table",
                ["input", "kind", "recognised as", "beta", "f_r", "dt"],
                [
                    [
                        i["path"],
                        i["kind"],
                        i["label"],
                        _g(i["parameters"].get("beta"), ".6g"),
                        _g(i["parameters"].get("f_r"), ".6g"),
                        _g(i["parameters"].get("dt"), "g"),
                    ]
                    for i in ex["inputs"]
                ],
            )
        )
    if c["set_aside"]:
        b.append(("p", "Set aside (not mixed into the comparison):"))
        b.append(("list", [f"{s['path']}: {s['why']}" for s in c["set_aside"]]))
    if c["notes"]:
        b.append(("list", c["notes"]))
    if c["missing"]:
        b.append(("p", "Missing:"))
        b.append(("list", c["missing"]))
    if not b:
        b.append(("p", "Every input was used."))
    return {"title": "Inputs", "blocks": b}


def provenance(c: dict) -> dict:
    """The software, the command, the inputs' SHA-256 and each section's command."""
    pv = c["provenance"]
    b = [
        (
            "table",
            ["", ""],
            [
                ["software", f"{pv['software']} {pv['version']}"],
                ["command", pv["command"]],
                ["date (UTC)", pv["date"]],
            ],
        )
    ]
    if pv["inputs"]:
        b.append(
            (
                "table",
                ["input", "SHA-256"],
                [[i["path"], i["sha256"] or "(folder)"] for i in pv["inputs"]],
            )
        )
    b.append(("p", "Each section recomputed by:"))
    b.append(("table", ["section", "command"], [[k, v] for k, v in pv["commands"].items()]))
    return {"title": "Provenance", "blocks": b}


#: The sections, in the order of the documents.
SECTIONS = (
    summary,
    parameters,
    derivation,
    phase_diagram,
    critical_table,
    response,
    time_series,
    calibration,
    identification,
    linear_limits,
    inputs,
    provenance,
)


def build_sections(content: dict) -> list[dict]:
    """The report's sections: {"title", "blocks": [(kind, ...)]}, one per entry of `SECTIONS`.

    Block kinds: ("p", text), ("table", header list, rows of str), ("pre", text),
    ("fig", name, caption), ("list", items), ("files", [(what, path), ...]): the
    records and stores a section's numbers and figures come from (`section_files`).
    """
    files = section_files(content)
    out = []
    for make in SECTIONS:
        sec = make(content)
        if sec is None:
            continue
        used = files.get(make.__name__)
        if used:
            sec["blocks"].append(("files", used))
        out.append(sec)
    return out


def section_files(content: dict) -> dict:
    """Section (the name of its function in `SECTIONS`) -> [(what, path)] of the files it used.

    Sections whose numbers are computed and not stored (the theory, the simulated
    response curves) name the Provenance entry that recomputes them instead
    (path None).
    """
    c = content
    sim, ex = c["simulation"], c["experiment"]
    cal = c.get("calibration") or {}
    sweep = [("simulated sweep (Zarr store)", sim["sweep"].get("out"))]
    stores = [(f"{e['label']} (Zarr store)", e["path"]) for e in ex.get("edges", [])]
    exp_runs = [(f"{r['label']}, run record", r["path"]) for r in ex.get("runs", [])]
    sim_runs = [("simulated run record", r.get("record")) for r in sim.get("runs", [])]
    decays = [("decay recording", i["path"]) for i in cal.get("inputs", [])]
    cal_file = c.get("calibration_file")
    calib = [("calibration file", cal_file["path"])] if cal_file else []
    theory = [("linear theory: computed, recomputed by Provenance 'theory'", None)]
    resp = [("simulated response: computed, recomputed by Provenance 'response'", None)]
    resp += [(f"{r['label']} (Zarr store)", r["path"]) for r in ex.get("response", [])]
    out = {
        "parameters": calib + decays,
        "phase_diagram": theory + sweep + stores + exp_runs,
        "critical_table": theory + sweep + stores,
        "response": resp,
        "time_series": sim_runs + exp_runs,
        "calibration": decays + calib,
        "identification": [
            (
                "adaptive campaign (its journal.jsonl and run records)"
                if (c.get("identification") or {}).get("campaign")
                else "coupled runs (sweep store or campaign)",
                p,
            )
            for p in (c.get("identification") or {}).get("sources", [])
        ],
    }
    return {k: [(w, p) for w, p in v if p is not None or w.endswith("'")] for k, v in out.items()}
