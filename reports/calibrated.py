"""The theory at the calibrated pendulum and the rig's delay: the report's central comparison.

The experiment's virtual pendulum runs at the nominal beta and sets omega_v =
wbar 2 pi f_r(nominal); its real pendulum has its own damping and f_r, and
the rig delays the drive. `calibrated_theory` gives the sampled-data tongue
(`stability.sampled_boundaries`) at the calibrated real pendulum and the
rig's delay, on the experiment's wbar axis, and the gaps between the
experiment's edges and the nominal and the calibrated theory.

Which damping the linear theory uses (`linear_damping`, the toolkit's one
damping object `stability.DampingUse` of `stability.linear_theory_damping`):
the linear part beta of the calibration's model, the small-amplitude limit of
its equivalent linear damping (`stability.equivalent_linear_beta`) that a
linear analysis of the rest state sees: quadratic drag vanishes at the
onset; Coulomb friction has no linearisation (the rest state sticks:
``linear_theory_applies`` false, shown by simulation in
`linear_theory_limits`); the equivalent linear beta at the calibration's
amplitude is stated beside it.

Which delay (`rig_delay`): the emulator's actuator delay for the emulated
experiment, else the latency check-rig measured (``[bringup] delay_steps``
of a rig file, or of the rig in the experiment's records), else the delay a
tongue calibration identified, else none (said so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stability import (
    AMPLITUDE_OF_INTEREST_RAD,
    critical_wbar,
    linear_theory_damping,
    sampled_boundaries,
)

__all__ = [
    "RigDelay",
    "linear_damping",
    "rig_delay",
    "calibrated_theory",
    "calibrated_edges",
    "finest_edges",
    "linear_theory_limits",
]


def linear_damping(calib):
    """What the calibrated linear theory uses of a calibration's damping model.

    `stability.linear_theory_damping` on the calibration's `DampingModel`
    (`reports.stages.damping_model`): the linear part beta, the quadratic
    and Coulomb terms named as not applicable to a linear analysis of the
    rest state, the equivalent linear beta (`stability.equivalent_linear_beta`)
    at the calibration's amplitude beside it, and ``linear_theory_applies``
    false with Coulomb friction. One damping object for the whole toolkit
    (`stability.DampingUse`).

    Parameters
    ----------
    calib : stability.Calibration or ident.CalibrationResult

    Returns
    -------
    stability.DampingUse
    """
    from .stages import damping_model

    eq = getattr(calib, "equivalent_linear_damping", None) or getattr(calib, "equivalent", None)
    amp = (eq or {}).get("amplitude_rad") or AMPLITUDE_OF_INTEREST_RAD
    return linear_theory_damping(damping_model(calib), "calibration", float(calib.f_r), amp)


@dataclass(frozen=True)
class RigDelay:
    """The rig's delay the calibrated theory uses.

    Attributes
    ----------
    steps : int
        Output delay [loop steps].
    source : str
        Where it came from ("emulator", "check-rig", "calibration" or "none").
    detail : str
        The file or the setting.
    """

    steps: int
    source: str
    detail: str

    def to_dict(self) -> dict:
        """{"steps", "source", "detail"}."""
        return {"steps": self.steps, "source": self.source, "detail": self.detail}


def _bringup_delay(rig_dict) -> int | None:
    if not isinstance(rig_dict, dict):
        return None
    d = (rig_dict.get("bringup") or {}).get("delay_steps")
    if isinstance(d, bool) or not isinstance(d, (int, float)) or d < 0 or d != int(d):
        return None
    return int(d)


def rig_delay(*, emulated=None, rig=None, rig_path=None, runs=(), calib=None) -> RigDelay:
    """The rig's delay for the calibrated theory, by precedence.

    Parameters
    ----------
    emulated : reports.emulated.EmulatedRig, optional
        The emulated experiment's rig: its actuator delay.
    rig : rig.RigDescription, optional
        A rig file (``--rig``): the latency check-rig measured (``bringup``).
    rig_path : str, optional
        Its path (for the detail).
    runs : sequence of (path, metadata dict)
        Experimental run records: the rig stored in their metadata.
    calib : optional
        A calibration with ``delay_steps`` (identified from a tongue).

    Returns
    -------
    RigDelay
    """
    if emulated is not None:
        return RigDelay(
            int(emulated.actuator_delay_steps), "emulator", "the emulator's actuator delay"
        )
    if rig is not None:
        d = _bringup_delay({"bringup": dict(getattr(rig, "bringup", {}) or {})})
        if d is not None:
            return RigDelay(d, "check-rig", f"rig file {rig_path or ''}".strip())
    for path, md in runs:
        d = _bringup_delay((md or {}).get("rig"))
        if d is not None:
            return RigDelay(d, "check-rig", f"the rig in the record {path}")
    d = getattr(calib, "delay_steps", None)
    if isinstance(d, int) and d >= 0:
        return RigDelay(d, "calibration", "identified from the tongue")
    return RigDelay(0, "none", "no latency measured (check-rig writes it into the rig file)")


def calibrated_edges(abar, prm: dict, calib, delay_steps: int, damping=None):
    """The sampled and continuous edges at the calibrated pendulum, on the experiment's axis.

    The loop's spectrum depends on omega_v and omega_r, so the calibrated
    edges found at f_r(cal) as wbar_cal = omega_v / omega_r(cal) are given on
    the experiment's axis: wbar = wbar_cal f_r(cal) / f_r(nominal).

    Parameters
    ----------
    abar : array_like, shape (m,)
    prm : dict
        The report's nominal parameters: "beta" (the virtual pendulum's) [1/s],
        "f_r" [Hz], "dt" [s].
    calib
        The calibration (beta, f_r, damping).
    delay_steps : int
    damping : stability.DampingUse, optional
        Default `linear_damping(calib)`: the theory's beta_r is its linear part.

    Returns
    -------
    (TongueBoundary, TongueBoundary, float)
        Sampled and continuous edges (on the calibrated axis) and the axis
        scale f_r(cal) / f_r(nominal).
    """
    damping = damping or linear_damping(calib)
    a = np.atleast_1d(np.asarray(abar, float))
    f_cal = float(calib.f_r)
    br = damping.damping.beta_per_s
    s = sampled_boundaries(a, prm["beta"], f_cal, prm["dt"], delay_steps=delay_steps, beta_r=br)
    c = critical_wbar(a, prm["beta"], f_cal, beta_r=br)
    return s, c, f_cal / prm["f_r"]


def finest_edges(stores) -> tuple[list, str, int]:
    """The experimental edges the gaps are taken over: the finest the report has.

    A grid's edge is a midpoint, uncertain by half the grid's step (0.05 for
    the main job's serial response campaign, as large as the gaps compared);
    a refined edge by half its final bracket. When any store's edges were
    refined (``"refined"`` in its entry, `reports.experiment_edges`), the
    gaps are over the refined edges only and the other stores' grid edges
    are left out (and counted); else over the grid edges.

    Parameters
    ----------
    stores : list of dict
        ``exp_sets["stores"]`` entries (``edges``, optional ``refined``).

    Returns
    -------
    (list of dict, str, int)
        The edge rows, "refined" or "grid", and how many grid edges (each
        finite wbar_low or wbar_high) were left out.
    """
    refined = [st for st in stores if st.get("refined")]
    if not refined:
        return [r for st in stores for r in st["edges"]], "grid", 0
    left = sum(
        (r.get("wbar_low") is not None) + (r.get("wbar_high") is not None)
        for st in stores
        if not st.get("refined")
        for r in st["edges"]
    )
    return [r for st in refined for r in st["edges"]], "refined", int(left)


def _f(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _rows(b, scale) -> list[dict]:
    return [
        {
            "abar": float(x),
            "wbar_low": _f(b.wbar_low[k] * scale),
            "wbar_high": _f(b.wbar_high[k] * scale),
            "edge": b.edge[k],
        }
        for k, x in enumerate(b.abar)
    ]


def _gap(d) -> dict:
    if not d:
        return {"max": None, "median": None, "n": 0}
    return {"max": float(max(d)), "median": float(np.median(d)), "n": len(d)}


def calibrated_theory(prm: dict, calib, delay: RigDelay, abar, exp_rows) -> tuple:
    """``theory_calibrated`` and ``edge_gaps`` of report.json.

    Parameters
    ----------
    prm : dict
        Nominal "beta", "f_r", "dt".
    calib
        The calibration, or None.
    delay : RigDelay
    abar : array_like
        Rows of the report's theory.
    exp_rows : list of dict
        The experiment's edges (abar, wbar_low, wbar_high; refined where the
        report could refine them).

    Returns
    -------
    (dict or None, dict)
        ``theory_calibrated`` (the object of ``theory``'s boundaries, at the
        calibrated pendulum and the rig's delay, with its damping and delay
        and where they came from; None without a calibration) and
        ``edge_gaps``: {"experiment_vs_nominal", "experiment_vs_calibrated"}:
        {"max", "median", "n"} of |experiment - theory| [wbar] over the
        experiment's edges that both theories have.
    """
    gaps = {"experiment_vs_nominal": _gap([]), "experiment_vs_calibrated": _gap([])}
    if calib is None:
        return None, gaps
    damping = linear_damping(calib)
    s, c, scale = calibrated_edges(abar, prm, calib, delay.steps, damping)
    theory_cal = {
        "beta": prm["beta"],
        "beta_r": damping.damping.beta_per_s,
        "f_r": float(calib.f_r),
        "f_r_nominal": prm["f_r"],
        "dt": prm["dt"],
        "delay_steps": int(delay.steps),
        "delay": delay.to_dict(),
        "damping_model": getattr(calib, "damping_model", None),
        # what this linear theory uses of the calibration's damping model
        "damping": damping.to_dict(),
        "wbar_axis": "experiment: omega_v / (2 pi f_r nominal)",
        "boundaries": _rows(s, scale),
        "continuous": _rows(c, scale),
    }
    if exp_rows:
        a = np.array(sorted({float(r["abar"]) for r in exp_rows}), float)
        nom = sampled_boundaries(a, prm["beta"], prm["f_r"], prm["dt"])
        cal, _, _ = calibrated_edges(a, prm, calib, delay.steps, damping)
        idx = {round(float(x), 9): k for k, x in enumerate(a)}
        dn, dc = [], []
        for r in exp_rows:
            k = idx[round(float(r["abar"]), 9)]
            for side in ("wbar_low", "wbar_high"):
                e = r.get(side)
                tn = getattr(nom, side)[k]
                tc = getattr(cal, side)[k] * scale
                if e is None or not (np.isfinite(tn) and np.isfinite(tc)):
                    continue
                dn.append(abs(e - tn))
                dc.append(abs(e - tc))
        gaps = {"experiment_vs_nominal": _gap(dn), "experiment_vs_calibrated": _gap(dc)}
    return theory_cal, gaps


def linear_theory_limits(emulator, calib, commands) -> dict:
    """``linear_theory_limits`` of report.json: where the linear sampled theory stops.

    The Coulomb onset by simulation (`rig.coulomb_onset`) at the response line, with
    the emulated pendulum's Coulomb friction (or a calibration's, when it has one),
    and what the measurement (encoder, noise) does to the experiment's edges.
    """
    from rig import coulomb_onset
    from stability import PAPER, LoopParameters

    from .stages import RESPONSE_ABAR

    notes = [
        "The tongue of the theory is the linear instability of the rest state (the "
        "sampled loop's multipliers). It is the onset the experiment sees where the real "
        "pendulum's damping is viscous at small amplitude (linear and quadratic damping: "
        "the quadratic term vanishes at the onset) and the oscillation is measured well "
        "above the encoder's counts and the noise; the edges are then supercritical or "
        "subcritical as l1 says (tongue --criticality)."
    ]
    cc, a_r, who = 0.0, RESPONSE_ABAR, None
    if emulator is not None:
        cc, a_r, who = emulator.emulated.coulomb_rad_per_s2, emulator.emulated.a_r, "emulated"
    elif calib is not None:
        dm = linear_damping(calib)
        cc, who = dm.damping.coulomb_rad_per_s2, "calibrated"
    out = {"notes": notes, "coulomb_onset": None}
    if cc > 0:
        base = LoopParameters(beta_v_per_s=PAPER.beta_per_s, f_r_hz=PAPER.f_r_hz, dt_s=PAPER.dt_s)
        r = coulomb_onset(base, RESPONSE_ABAR, a_r=a_r, coulomb_rad_per_s2=cc)
        out["coulomb_onset"] = {**r.to_dict(), "summary": r.summary(), "friction_of": who}
        commands["coulomb onset"] = (
            "python -c 'from rig import coulomb_onset; from stability import LoopParameters; "
            f"print(coulomb_onset(LoopParameters(), {RESPONSE_ABAR!r}, a_r={a_r!r}, "
            f"coulomb_rad_per_s2={cc!r}).to_dict())'"
        )
        notes.append(
            "With Coulomb (dry) friction the equivalent viscous damping of a swing grows "
            "without bound as its amplitude goes to zero (2 c_c / (pi omega_0 A)): the rest "
            "state sticks, and the linear theory does not describe a pendulum started at "
            "rest or given a kick below the threshold shown here; above it the onset is the "
            "linear theory's."
        )
    else:
        notes.append("No Coulomb friction in the calibration: no kick threshold to show.")
    return out
