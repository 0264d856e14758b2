"""The theory at the calibrated pendulum and the rig's delay: the report's central comparison.

The experiment's virtual pendulum runs at the nominal beta and sets omega_v =
wbar 2 pi f_r(nominal); its real pendulum has its own damping and f_r, and
the rig delays the drive. `calibrated_theory` gives the sampled-data tongue
(`stability.sampled_boundaries`) at the calibrated real pendulum and the
rig's delay, on the experiment's wbar axis, and the gaps between the
experiment's edges and the nominal and the calibrated theory.

Which damping the linear theory uses (`linear_damping`): the calibration's
beta when its model is linear; for a nonlinear model the equivalent linear
damping of `stability.equivalent_linear_beta` (the real-data calibration's
definition, at the calibration's amplitude): its small-amplitude limit,
the linear part, when that is finite (quadratic drag vanishes at the
onset, where the tongue's linear analysis lives), and its value at the
stated amplitude when the limit diverges (Coulomb friction: the rest state
sticks, and no linear analysis of it holds at small amplitude; the value
at the amplitude of the swings is the best linear stand-in, and the output
says so).

Which delay (`rig_delay`): the emulator's actuator delay for the emulated
experiment, else the latency check-rig measured (``[bringup] delay_steps``
of a rig file, or of the rig in the experiment's records), else the delay a
tongue calibration identified, else none (said so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stability import (
    AMPLITUDE_OF_INTEREST_RAD,
    DampingModel,
    critical_wbar,
    equivalent_linear_beta,
    sampled_boundaries,
)

__all__ = [
    "LinearDamping",
    "RigDelay",
    "linear_damping",
    "rig_delay",
    "calibrated_theory",
    "calibrated_edges",
    "finest_edges",
    "linear_theory_limits",
]


@dataclass(frozen=True)
class LinearDamping:
    """The damping of a calibration, and the part of it a linear theory uses.

    Attributes
    ----------
    model : str
        The calibration's damping model ("linear", "quadratic", "coulomb").
    damping : DampingModel
        Its coefficients: beta [1/s], c_q [1/rad], c_c [rad/s^2].
    beta_per_s : float
        The linear beta the theory uses [1/s].
    used : str
        "linear" (the calibration's beta), "equivalent_small_amplitude" (the
        small-amplitude limit of the equivalent linear damping: the linear
        part) or "equivalent_at_amplitude" (the equivalent linear damping at
        ``amplitude_rad``: Coulomb friction).
    amplitude_rad : float or None
        Amplitude of the equivalent damping [rad] (None for a linear model).
    linear_theory_applies : bool
        False with Coulomb friction (a stuck rest state).
    note : str
    """

    model: str
    damping: DampingModel
    beta_per_s: float
    used: str
    amplitude_rad: float | None
    linear_theory_applies: bool
    note: str

    def to_dict(self, source: str = "calibration") -> dict:
        """The damping object of the JSON (issue 15's fields, ``used`` what the theory used)."""
        return {
            "model": self.model,
            "beta_per_s": self.damping.beta_per_s,
            "quadratic_per_rad": self.damping.quadratic_per_rad,
            "coulomb_rad_per_s2": self.damping.coulomb_rad_per_s2,
            "source": source,
            "used": self.used,
            "linear_beta_per_s": self.beta_per_s,
            "amplitude_rad": self.amplitude_rad,
            "linear_theory_applies": self.linear_theory_applies,
            "note": self.note,
        }


def _coefficients(calib) -> tuple[DampingModel, str, float]:
    """(DampingModel, model name, amplitude of its equivalent damping [rad]) of a calibration.

    ``calib``: a `stability.Calibration` (file) or an `ident` CalibrationResult.
    """
    model = str(getattr(calib, "damping_model", "linear") or "linear")
    dm = getattr(calib, "damping", None)
    eq = getattr(calib, "equivalent_linear_damping", None)
    if eq is None:
        eq = getattr(calib, "equivalent", None)
    if not isinstance(dm, DampingModel):
        c = {}
        if hasattr(calib, "to_dict"):
            c = calib.to_dict().get("damping_coefficients") or {}
        dm = DampingModel(
            float(calib.beta),
            float(c.get("quadratic_per_rad") or 0.0),
            float(c.get("coulomb_rad_per_s2") or 0.0),
        )
    amp = (eq or {}).get("amplitude_rad") or AMPLITUDE_OF_INTEREST_RAD
    return dm, model, float(amp)


def linear_damping(calib) -> LinearDamping:
    """The linear beta a calibration offers the theory (see the module's docstring).

    Parameters
    ----------
    calib : stability.Calibration or ident.CalibrationResult

    Returns
    -------
    LinearDamping
    """
    dm, model, amp = _coefficients(calib)
    if model == "linear" or dm.is_linear:
        return LinearDamping(
            model, dm, float(calib.beta), "linear", None, True, "the calibration's linear beta"
        )
    eq = equivalent_linear_beta(dm, amp, 2.0 * math.pi * float(calib.f_r))
    if eq.small_amplitude_limit_per_s is not None:
        return LinearDamping(
            model,
            dm,
            float(eq.small_amplitude_limit_per_s),
            "equivalent_small_amplitude",
            amp,
            True,
            "the small-amplitude limit of the equivalent linear damping (its linear part): "
            "quadratic drag vanishes at the onset",
        )
    return LinearDamping(
        model,
        dm,
        float(eq.beta_per_s),
        "equivalent_at_amplitude",
        amp,
        False,
        f"the equivalent linear damping at {amp:g} rad: with Coulomb friction the rest "
        "state sticks and the linear theory does not hold at small amplitude",
    )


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


def calibrated_edges(
    abar, prm: dict, calib, delay_steps: int, damping: LinearDamping | None = None
):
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
    damping : LinearDamping, optional
        Default `linear_damping(calib)`.

    Returns
    -------
    (TongueBoundary, TongueBoundary, float)
        Sampled and continuous edges (on the calibrated axis) and the axis
        scale f_r(cal) / f_r(nominal).
    """
    damping = damping or linear_damping(calib)
    a = np.atleast_1d(np.asarray(abar, float))
    f_cal = float(calib.f_r)
    br = damping.beta_per_s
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
        "beta_r": damping.beta_per_s,
        "f_r": float(calib.f_r),
        "f_r_nominal": prm["f_r"],
        "dt": prm["dt"],
        "delay_steps": int(delay.steps),
        "delay": delay.to_dict(),
        "damping_model": damping.model,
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
