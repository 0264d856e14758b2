"""Sections of the report's dynamics: the calibrated comparison and the linear theory's limits.

`calibrated_gap_text` is the summary's sentence on the two gaps (the
experiment against the nominal sampled theory and against the theory at the
calibrated pendulum and the rig's delay, `reports.calibrated`), saying
whether the experimental edges were refined and which damping and delay
were used; `linear_limits` is the section "Where the linear theory stops
applying" (report.json's ``linear_theory_limits``: the Coulomb onset by
simulation, `rig.coulomb_onset`). Numbers in the text are the content's.
"""

from __future__ import annotations

__all__ = ["calibrated_gap_text", "linear_limits"]


def _g(x, fmt=".4f"):
    return "-" if x is None else format(x, fmt)


def calibrated_gap_text(c: dict) -> str | None:
    """The summary's sentence on the two gaps: experiment against the nominal theory and
    against the theory at the calibrated pendulum and the rig's delay (None without them)."""
    gaps = c.get("edge_gaps") or {}
    gn, gc = gaps.get("experiment_vs_nominal", {}), gaps.get("experiment_vs_calibrated", {})
    if not (gn.get("n") and gc.get("n")):
        return None
    tc = c["theory_calibrated"]
    dm = tc.get("damping") or {}
    dl = tc.get("delay") or {}
    stores = [e for e in c.get("experiment", {}).get("edges", []) if e.get("boundaries")]
    refined = [e["refined"]["tolerance"] for e in stores if e.get("refined")]
    left = gc.get("grid_edges_left_out") or 0
    if refined:
        how = f"experimental edges refined by tracing to {max(refined):g} in wbar"
        if left:
            how += (
                f"; {left} grid edge(s) of other stores left out, their grid step being as "
                "coarse as the gaps"
            )
    else:
        how = "experimental edges read off the grid, not refined"
    used = dm.get("used") or "the calibration's beta"
    src = {"emulator": "the emulator's", "check-rig": "measured by check-rig", "none": "none"}
    return (
        f"Experiment against the nominal sampled theory: edges within {gn['max']:.4f} "
        f"(median {gn['median']:.4f}); against the theory at the calibrated pendulum "
        f"(beta_r = {tc['beta_r']:.4g} 1/s: {used}; f_r = {tc['f_r']:.5g} Hz) and the rig's "
        f"delay ({tc['delay_steps']} steps, {src.get(dl.get('source'), dl.get('source', ''))})"
        f": within {gc['max']:.4f} (median {gc['median']:.4f}), over {gc['n']} edges ({how})."
    )


def linear_limits(c: dict) -> dict | None:
    """The section "Where the linear theory stops applying" (None without its content).

    From report.json's ``linear_theory_limits``: the onset with Coulomb
    friction by simulation (`rig.coulomb_onset`): settled states from a tiny
    and a large kick across the linear tongue, and the smallest kick that
    locks; and what the encoder and the noise do to the experiment's edges.
    """
    lim = c.get("linear_theory_limits")
    if not lim:
        return None
    b = [("p", p) for p in lim.get("notes", [])]
    co = lim.get("coulomb_onset")
    if co:
        b.append(("p", co["summary"]))
        rows = [
            [
                f"{w:.4f}",
                co["without_coulomb"]["small"][k],
                co["with_coulomb"]["small"][k],
                co["with_coulomb"]["large"][k],
                _g(co["threshold_rad"][k], ".2g"),
            ]
            for k, w in enumerate(co["wbar"])
        ]
        b.append(
            (
                "table",
                [
                    "wbar",
                    f"kick {co['kick_small_rad']:g} rad, no friction",
                    f"kick {co['kick_small_rad']:g} rad, Coulomb",
                    f"kick {co['kick_large_rad']:g} rad, Coulomb",
                    "smallest kick that locks [rad]",
                ],
                rows,
            )
        )
        b.append(
            (
                "p",
                f"Settled runs (the settle rule) at abar = {co['abar']:g}, a_r = "
                f"{co['a_r']:g}, inside the linear sampled tongue ({co['linear_low']:.4f} .. "
                f"{co['linear_high']:.4f}); Coulomb friction {co['coulomb_rad_per_s2']:g} "
                "rad/s^2 on the real pendulum. Recomputed by Provenance 'coulomb onset'.",
            )
        )
    return {"title": "Where the linear theory stops applying", "blocks": b}
