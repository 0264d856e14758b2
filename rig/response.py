"""Response curves: X(wbar) at fixed abar, swept up and down with continuation (Fig. 4).

`response_curve` runs the points of one abar in order, each from the
previous point's final loop state (kicked when at rest), in both
directions, each point run until settled by default (`rig.settle`); where
the directions disagree it looks again with a stricter rule, and it names
the hysteresis found beside the first Lyapunov coefficients at the edges
(`stability.tongue_criticality`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from stability import ResultDisplay

from .batch import STATE_CODES, run_points
from .classify import ClassifierConfig, SettleRule
from .run import n_steps_for

if TYPE_CHECKING:
    from .grid import SweepSpec

__all__ = ["ResponseCurve", "response_curve"]


@dataclass(frozen=True, repr=False)
class ResponseCurve(ResultDisplay):
    """X(wbar) at fixed abar, swept up and down with continuation.

    Attributes
    ----------
    abar : float
    up, down : dict
        {"wbar": [...], "X": [...], "state": [...]} (state names, None if undefined).
    hysteresis : list of float
        wbar where both sweeps settled and ended in different states, or in
        mixed states whose amplitudes differ by more than 5 % (empty without
        a settle rule: runs not run until settled are no evidence of it).
    kick_rad : float
        Floor to which a state at rest is kicked before the next point [rad].
    settle : SettleRule or None
        The rule each point was run to (None: the paper's fixed duration).
    hysteresis_note : str
        One line on what was found ("no hysteresis found (onset
        supercritical, l1 < 0)" when that is the finding).
    l1 : dict or None
        {"low", "high"}: first Lyapunov coefficients of the sampled loop at
        the two edges of this abar [1/rad^2] (`stability.tongue_criticality`).
    unsettled_differences : list of float
        wbar where the two sweeps end in different states but not both
        settled (every difference without a settle rule): not evidence of
        hysteresis.
    """

    abar: float
    up: dict
    down: dict
    hysteresis: list
    kick_rad: float
    settle: SettleRule | None = None
    hysteresis_note: str = ""
    l1: dict | None = None
    unsettled_differences: list = ()

    def summary(self) -> str:
        """The facts ``interreality response`` prints: where each sweep is mixed, hysteresis."""
        lines = [f"response curve at abar = {self.abar:g}"]
        for k, line in (("up", self.up), ("down", self.down)):
            if line is None:
                continue
            mixed = [w for w, s in zip(line["wbar"], line["state"], strict=True) if s == "mixed"]
            span = f"{mixed[0]:.3f} .. {mixed[-1]:.3f}" if mixed else "none"
            lines.append(f"{k}: mixed for wbar in {span}")
        lines.append(self.hysteresis_note or f"hysteresis at wbar: {self.hysteresis or 'none'}")
        return "\n".join(lines) + "\n"

    def _facts(self) -> str:
        n = len((self.up or self.down)["wbar"])
        dirs = "+".join(k for k in ("up", "down") if getattr(self, k) is not None)
        return f"abar = {self.abar:g}, {n} wbar ({dirs}), hysteresis at {len(self.hysteresis)}"

    def to_dict(self) -> dict:
        """The JSON object of ``interreality response --json``."""
        return {
            "abar": self.abar,
            "up": self.up,
            "down": self.down,
            "hysteresis": self.hysteresis,
            "hysteresis_note": self.hysteresis_note,
            "l1": self.l1,
            "settled_runs": self.settle is not None,
            "max_duration_s": None if self.settle is None else self.settle.max_duration_s,
            "kick_rad": self.kick_rad,
            "unsettled_differences": list(self.unsettled_differences),
        }


_NAMES = {v: k for k, v in STATE_CODES.items()}


def _sweep_line(spec: SweepSpec, order, kick: float, tick=None):
    from stability.step import STATE_PHI, STATE_TH

    n_steps = n_steps_for(spec.duration_s, spec.base.dt_s)
    cfg = ClassifierConfig.for_loop(spec.base.dt_s, spec.base.f_r_hz)
    state = None
    xs, sts = {}, {}
    for j in order:
        r = run_points(
            spec.base,
            [spec.wbar[j]],
            [spec.abar[0]],
            spec.a_r,
            n_steps=n_steps,
            phi0_rad=spec.phi0_rad,
            classifier=cfg,
            states=state,
        )
        xs[j] = None if not np.isfinite(r.X[0]) else float(r.X[0])
        sts[j] = _NAMES.get(int(r.state[0]))
        state = r.final_states.copy()
        x = state[0]
        from stability import initial_state

        if sts[j] == "runaway" or not np.all(np.isfinite(x)):
            # over the top: a spinning state is no branch to follow; start afresh
            state[0] = initial_state(spec.phi0_rad, spec.base.delay_steps)
        elif max(abs(x[STATE_TH]), abs(x[STATE_PHI])) < kick:
            # at rest: kick the virtual pendulum to the floor, from rest
            state[0] = initial_state(kick, spec.base.delay_steps)
        if tick is not None:
            tick()
    idx = sorted(order)
    return {
        "wbar": [float(spec.wbar[j]) for j in idx],
        "X": [xs[j] for j in idx],
        "state": [sts[j] for j in idx],
    }


#: the settle rule of response curves unless one is given
DEFAULT_SETTLE = SettleRule()


def _sweep_line_settled(spec: SweepSpec, order, kick: float, rule: SettleRule, tick=None):
    from stability import initial_state
    from stability.step import STATE_PHI, STATE_TH

    from .settle import run_settled

    state = None
    pts = {}
    for j in order:
        r = run_settled(
            spec.base,
            float(spec.wbar[j]),
            float(spec.abar[0]),
            spec.a_r,
            state=state,
            phi0_rad=spec.phi0_rad,
            duration_s=spec.duration_s,
            rule=rule,
        )
        pts[j] = r
        x = r.final_state.copy()
        if r.state == "runaway" or not np.all(np.isfinite(x)):
            x = initial_state(spec.phi0_rad, spec.base.delay_steps)
        elif max(abs(x[STATE_TH]), abs(x[STATE_PHI])) < kick:
            x = initial_state(kick, spec.base.delay_steps)
        state = x
        if tick is not None:
            tick()
    idx = sorted(order)
    return {
        "wbar": [float(spec.wbar[j]) for j in idx],
        "X": [pts[j].X_rad for j in idx],
        "state": [pts[j].state for j in idx],
        "state_first": [pts[j].state_first for j in idx],
        "settled": [pts[j].settled for j in idx],
        "duration_s": [pts[j].duration_s for j in idx],
        "amplitude": [pts[j].amplitude_rad for j in idx],
        "_final": [pts[j].final_state for j in idx],
    }


def _confirm(spec: SweepSpec, up, down, rule: SettleRule) -> None:
    """Where the settled amplitudes of the two directions differ by more than 5 %,
    run both on from where they ended with a ten times stricter rule, so that two
    approaches to one attractor (from above and from below, each within the rule's
    1 %) are not taken for two attractors."""
    from dataclasses import replace

    from .settle import run_settled

    strict = replace(rule, rel_change=rule.rel_change / 10)
    for i, w in enumerate(up["wbar"]):
        if up["state"][i] != "mixed" or down["state"][i] != "mixed":
            continue
        xa, xb = up["amplitude"][i], down["amplitude"][i]
        if xa is None or xb is None or abs(xa - xb) <= 0.05 * max(xa, xb):
            continue
        for line in (up, down):
            r = run_settled(
                spec.base,
                float(w),
                float(spec.abar[0]),
                spec.a_r,
                state=line["_final"][i],
                duration_s=spec.duration_s,
                rule=strict,
            )
            line["state"][i] = r.state
            line["settled"][i] = r.settled
            line["amplitude"][i] = r.amplitude_rad
            line["duration_s"][i] = round(line["duration_s"][i] + r.duration_s, 9)


def _l1_at_edges(spec: SweepSpec) -> dict | None:
    from stability import CouplingSplit, tongue_criticality

    b = spec.base
    try:
        c = tongue_criticality(
            [float(spec.abar[0])],
            b.beta_v_per_s,
            b.f_r_hz,
            b.dt_s,
            split=CouplingSplit(a_r=spec.a_r) if spec.a_r else CouplingSplit(),
            delay_steps=b.delay_steps,
            velocity=b.velocity,
            beta_r=b.beta_r_per_s,
        )
    except (ValueError, np.linalg.LinAlgError):
        return None

    def num(x):
        return float(x) if np.isfinite(x) else None

    return {
        "low": num(c.low.l1[0]),
        "high": num(c.high.l1[0]),
        "wbar_low": num(c.boundary.wbar_low[0]),
        "wbar_high": num(c.boundary.wbar_high[0]),
    }


def _hysteresis(up, down, settled: bool) -> tuple[list, list]:
    """(hysteresis, unsettled differences): wbar of the two kinds of disagreement."""
    out, open_ = [], []
    for i, w in enumerate(up["wbar"]):
        a, b = up["state"][i], down["state"][i]
        if not (settled and up["settled"][i] and down["settled"][i]):
            if a != b:
                open_.append(w)
            continue
        if a != b:
            out.append(w)
        elif a == "mixed":
            xa, xb = up["amplitude"][i], down["amplitude"][i]
            if xa is not None and xb is not None and abs(xa - xb) > 0.05 * max(xa, xb):
                out.append(w)
    return out, open_


def _hysteresis_note(hyst, up, down, l1, settled: bool, differ=(), near=0.05) -> str:
    if not (up and down):
        return "one direction only: hysteresis not assessed"
    if not settled:
        note = "hysteresis not assessed: the runs were not run until settled (--no-settle)"
        if differ:
            note += (
                f"; the two directions end differently at {len(differ)} points, wbar = "
                f"{min(differ):.3f} .. {max(differ):.3f} (no evidence of hysteresis: settled "
                "runs, without --no-settle, decide it)"
            )
        return note
    both = zip(up["wbar"], up["settled"], down["settled"], strict=True)
    unsettled = [w for w, a, b in both if not (a and b)]
    soft = l1 is not None and all(v is not None and v < 0 for v in (l1["low"], l1["high"]))
    edges = [] if l1 is None else [e for e in (l1["wbar_low"], l1["wbar_high"]) if e is not None]
    at_edges = [w for w in hyst if any(abs(w - e) <= near for e in edges)]
    inside = [w for w in hyst if w not in at_edges]
    parts = []
    if not hyst:
        parts.append(
            "no hysteresis found (onset supercritical, l1 < 0)" if soft else "no hysteresis found"
        )
    else:
        if not at_edges:
            parts.append(
                "no hysteresis at the edges (onset supercritical, l1 < 0)"
                if soft
                else "no hysteresis at the edges"
            )
        else:
            parts.append(
                "hysteresis at the edges, wbar = " + ", ".join(f"{w:.3f}" for w in at_edges)
            )
        if inside:
            parts.append(
                f"coexisting locked states inside the tongue (both directions settled), "
                f"wbar = {min(inside):.3f} .. {max(inside):.3f} ({len(inside)} points)"
            )
    if unsettled:
        parts.append(f"{len(unsettled)} points did not settle within the cap")
    return "; ".join(parts)


def response_curve(
    spec: SweepSpec,
    direction: str = "both",
    kick_rad: float = 1e-3,
    settle: SettleRule | None = DEFAULT_SETTLE,
    *,
    progress=None,
) -> ResponseCurve:
    """Response curve X(wbar) at the single abar of ``spec`` (the paper's Fig. 4).

    Each point starts from the previous point's final loop state; a state that
    has come to rest is first kicked to ``kick_rad`` (virtual pendulum at
    rest there), so that a locked branch can be followed and hysteresis seen.

    Parameters
    ----------
    spec : SweepSpec
        With one abar.
    direction : {"up", "down", "both"}
    kick_rad : float
    settle : SettleRule or None
        Run each point until it has settled (`rig.classify.SettleRule`,
        default); X keeps the paper's definition over the first
        ``spec.duration_s``. None: every point runs ``spec.duration_s``.
    progress : callable, optional
        ``progress(done, total)`` after each point [runs].

    Returns
    -------
    ResponseCurve
    """
    if spec.abar.size != 1:
        raise ValueError(f"abar: expected one value for a response curve, found {spec.abar.size}")
    if direction not in ("up", "down", "both"):
        raise ValueError(f"direction: expected up, down or both, found {direction!r}")
    if not abs(kick_rad) < math.pi:  # NaN included
        raise ValueError(f"kick: expected an angle [rad] of magnitude below pi, found {kick_rad!r}")
    n = spec.wbar.size
    total = n * (2 if direction == "both" else 1)
    done = [0]

    def tick():
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    def line(order):
        if settle is None:
            return _sweep_line(spec, order, kick_rad, tick)
        return _sweep_line_settled(spec, order, kick_rad, settle, tick)

    up = line(range(n)) if direction in ("up", "both") else None
    down = line(range(n - 1, -1, -1)) if direction in ("down", "both") else None
    if settle is not None and up and down:
        _confirm(spec, up, down, settle)
    for d in (up, down):
        if d is not None:
            d.pop("_final", None)
    hyst, differ = _hysteresis(up, down, settle is not None) if up and down else ([], [])
    l1 = _l1_at_edges(spec)
    note = _hysteresis_note(hyst, up, down, l1, settle is not None, differ)
    return ResponseCurve(
        float(spec.abar[0]), up, down, hyst, kick_rad, settle, note, l1, tuple(differ)
    )
