"""How result objects show themselves: a short repr, ``summary()`` and HTML for Jupyter.

Every result object of the toolkit (a tongue, a run, a sweep, a response
curve, a calibration, a report) mixes in `ResultDisplay`: ``repr(result)`` is
one line of its key facts, ``result.summary()`` is the text of the facts
its command prints (like lmfit's ``fit_report()``), and a notebook shows
that text through ``_repr_html_``. Figures belong to the top floor:
``reports.plot(result)``.
"""

from __future__ import annotations

import html

__all__ = ["ResultDisplay", "tongue_text"]


class ResultDisplay:
    """Mixin of the result objects: ``__repr__``, ``summary()``, ``_repr_html_``.

    A class using it defines ``summary()`` (a few lines of text) and
    ``_facts()`` (one short line), and is a dataclass declared with
    ``repr=False`` so that this repr is the one used.
    """

    def summary(self) -> str:  # pragma: no cover - every result defines it
        """The facts of the result, as its command prints them."""
        raise NotImplementedError

    def _facts(self) -> str:
        return self.summary().splitlines()[0]

    def __repr__(self) -> str:
        return f"<{type(self).__name__}: {self._facts()}>"

    def _repr_html_(self) -> str:
        name = html.escape(type(self).__name__)
        body = html.escape(self.summary())
        return f'<div><strong>{name}</strong><pre style="margin:0.3em 0">{body}</pre></div>'


def _fmt(x):
    return "   -   " if x is None else f"{x:7.4f}"


def tongue_text(out: dict) -> str:
    """The human summary of a tongue from its JSON object (`TongueResult.to_dict`)."""
    lines = []
    kind = "continuous" if out["dt"] == 0 else f"sampled, dt = {out['dt']:g} s"
    if out["delay_steps"]:
        kind += f", delay {out['delay_steps']} steps"
    lines.append(f"Arnold tongue ({kind}); beta = {out['beta']:g} 1/s, f_r = {out['f_r']:g} Hz")
    dm = out.get("damping")
    if dm is not None and dm["model"] != "linear":
        lines.append(f"damping: {dm['model']} ({dm['source']}): uses {dm['used']}")
    t = out["tip"]
    lines.append(f"tip: wbar = {_fmt(t['wbar'])}, abar = {_fmt(t['abar'])}")
    rows = out["boundaries"]
    sig = bool(rows) and "wbar_low_sigma" in rows[0]
    crit = bool(rows) and "l1_low" in rows[0]
    if crit:
        sp = out["split"]
        lines.append(
            "split: "
            + ("a_v = a_r = abar" if sp["rule"] == "equal" else f"{sp['rule']} = {sp['value']:g}")
            + "; l1 [1/rad^2] < 0: soft onset (supercritical), > 0: hard (subcritical); "
            "amp [rad/sqrt(dwbar)]"
        )
    lines.append(
        "  abar  wbar_low wbar_high"
        + ("   sigma_lo sigma_hi" if sig else "")
        + ("   l1_low  l1_high  amp_low amp_high" if crit else "")
        + "  note"
    )
    for r in rows:
        line = f"{r['abar']:6.3f}  {_fmt(r['wbar_low'])}  {_fmt(r['wbar_high'])}"
        if sig:
            line += f"  {_fmt(r.get('wbar_low_sigma'))} {_fmt(r.get('wbar_high_sigma'))}"
        if crit:
            line += "  " + " ".join(
                _fmt(r.get(k)) for k in ("l1_low", "l1_high", "amp_low", "amp_high")
            )
        note = r["edge"] or ""
        if sig and r["edge"] is None and not r.get("sigma_linear_valid", True):
            bands = [r.get("wbar_low_band"), r.get("wbar_high_band")]
            if all(bands):
                note = "linear sigma not valid; Monte-Carlo 16-84 %: " + ", ".join(
                    f"[{b[0]:.4f}, {b[1]:.4f}]" for b in bands
                )
            else:
                note = "sigma: linear propagation not valid here"
        lines.append(line + f"  {note}")
    if "bautin" in out:
        pts = ", ".join(f"{b['edge']} edge at abar = {b['abar']:.4f}" for b in out["bautin"])
        lines.append("Bautin points (l1 changes sign): " + (pts or "none in the rows asked"))
    if "derivation" in out:
        d = out["derivation"]
        lines += [
            "",
            "characteristic polynomial: " + d["polynomial"],
            "critical abar^2 (equal damping): " + d["critical_abar2_equal_damping"],
            "wbar_c low:  " + d["critical_wbar_low"],
            "wbar_c high: " + d["critical_wbar_high"],
            "tip: wbar = " + d["tip_wbar"] + ", abar = " + d["tip_abar"],
            "frequency on the boundary: " + d["boundary_omega_equal_damping"],
            "errata:",
        ]
        for e in d["errata"]:
            lines.append(f"  - {e['where']}: printed {e['printed']}; derived {e['derived']}")
    return "\n".join(lines) + "\n"
