"""The inputs of ``interreality identify``: coupled runs and a decay calibration to compare with.

`read_runs` reads sweep stores, campaign folders and adaptive campaigns with
rig's readers (`rig.open_sweep`, `rig.read_adaptive`; the growth rate's
standard error of each run from its record in ``<store>.runs/`` when there
is one) into plain arrays for ident; `decay_comparison` puts the tongue's
estimate beside a decay calibration's, in sigmas.
"""

from __future__ import annotations

from pathlib import Path

from ._common import UsageError

__all__ = ["backend_quantum", "decay_comparison", "read_runs", "tongue_data"]


def _adaptive_runs(path: Path) -> dict:
    """The runs of an adaptive campaign's folder, as `read_runs` gives them."""
    from rig import read_adaptive

    try:
        j = read_adaptive(path)
    except ValueError as exc:
        raise UsageError(f"--campaign: {exc}") from exc
    c = j.campaign
    runs = [r for r in j.runs if r.state is not None]

    def num(v):
        return float("nan") if v is None else float(v)

    return {
        "wbar": [r.wbar for r in runs],
        "abar": [r.abar for r in runs],
        "state": [r.state for r in runs],
        "g": [num(r.growth_per_s) for r in runs],
        "se": [num(r.growth_se_per_s) for r in runs],
        "X": [num(r.X_rad) for r in runs],
        "nominal": (float(c["beta"]), float(c["f_r"]), float(c["dt"])),
        "a_r": {float(c["a_r"])},
        "quantum": {_record_quantum(r.record) for r in runs},
        "noise": {_record_noise(r.record) for r in runs},
    }


def _record_noise(record) -> float | None:
    """The measurement noise [rad] of one sim run from its record's sidecar (None otherwise)."""
    import json

    try:
        meta = json.loads(Path(record).with_suffix(".json").read_text())
    except (OSError, ValueError):
        return None
    if meta.get("backend") != "sim":
        return None
    n = (meta.get("backend_options") or {}).get("noise_rad")
    return float(n) if isinstance(n, (int, float)) and n > 0 else None


def backend_quantum(kind: str, sim=None, rig=None) -> float | None:
    """`ident.TongueData.quantum_rad` of runs on a backend: one encoder count, undithered.

    A serial device's encoder (the rig file's counts; a still pendulum reads
    one steady count), the sim backend's ``counts_per_rev`` when its noise
    is below half a count (`ident.undithered_quantum`), else None.
    """
    from ident import undithered_quantum

    if kind == "serial":
        from rig import RigDescription

        return undithered_quantum((rig or RigDescription()).counts_per_rev)
    if sim is None:
        return None
    return undithered_quantum(sim.counts_per_rev, sim.noise_rad)


def _record_quantum(record) -> float | None:
    """The quantum of one run from its record's sidecar (its backend, rig and realism)."""
    import json

    from ident import undithered_quantum

    try:
        meta = json.loads(Path(record).with_suffix(".json").read_text())
    except (OSError, ValueError):
        return None
    if meta.get("backend") == "serial":
        return undithered_quantum((meta.get("rig") or {}).get("counts_per_rev"))
    o = meta.get("backend_options") or {}
    return undithered_quantum(o.get("counts_per_rev"), o.get("noise_rad", 0.0))


def _store_runs(path: Path) -> dict:
    """The runs of a sweep store or campaign folder, as `read_runs` gives them."""
    import numpy as np

    from rig import ClassifierConfig, classify_series, open_sweep, read_record

    names = {0: "dual", 1: "mixed", 2: "undetermined", 3: "runaway"}
    cols = {k: [] for k in ("wbar", "abar", "state", "g", "se", "X")}
    try:
        ds = open_sweep(path)
        par = (float(ds.attrs["beta"]), float(ds.attrs["f_r"]), float(ds.attrs["dt"]))
        st = np.asarray(ds["state"].values)
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(
            f"--campaign: {path}: expected a sweep store or campaign folder ({exc})"
        ) from exc
    runs = path.with_name(path.name + ".runs")
    cfg = ClassifierConfig.for_loop(par[2], par[1])
    # each array read once: `.values` of a store's variable reads it from disk every time
    G, X = np.asarray(ds["growth_per_s"].values), np.asarray(ds["X"].values)
    for i, a in enumerate(ds["abar"].values):
        for j, w in enumerate(ds["wbar"].values):
            if st[i, j] < 0:
                continue
            g = float(G[i, j])
            se = float("nan")
            rec = runs / f"a{i:03d}-w{j:03d}.csv"
            if names[int(st[i, j])] in ("undetermined", "mixed") and rec.exists():
                r = read_record(rec)
                f = classify_series(r["theta_rad"], r["phi_rad"], cfg)
                if f.growth_se_per_s is not None:
                    g, se = f.growth_per_s, f.growth_se_per_s
            cols["wbar"].append(float(w))
            cols["abar"].append(float(a))
            cols["state"].append(names[int(st[i, j])])
            cols["g"].append(g)
            cols["se"].append(se)
            cols["X"].append(float(X[i, j]))
    cols["nominal"] = par
    cols["a_r"] = {float(x) for x in np.unique(ds["a_r"].values)}
    cols["quantum"] = {_store_quantum(ds.attrs)}
    cols["noise"] = {_store_noise(ds.attrs)}
    return cols


def _store_noise(attrs) -> float | None:
    """The measurement noise [rad] of a sim campaign's runs from its store's realism, or None."""
    import json

    if attrs.get("backend", "sim") != "sim" or not attrs.get("realism"):
        return None
    try:
        n = json.loads(attrs["realism"]).get("noise_rad")
    except (TypeError, ValueError, AttributeError):
        return None
    return float(n) if isinstance(n, (int, float)) and n > 0 else None


def _store_quantum(attrs) -> float | None:
    """The quantum of a sim campaign's runs from its store's realism (None otherwise)."""
    import json

    from ident import undithered_quantum

    if attrs.get("backend", "sim") != "sim" or not attrs.get("realism"):
        return None
    try:
        o = json.loads(attrs["realism"])
    except (TypeError, ValueError):
        return None
    return undithered_quantum(o.get("counts_per_rev"), o.get("noise_rad", 0.0))


def read_runs(paths) -> dict:
    """The coupled runs of sweep stores, campaigns and adaptive campaigns as plain arrays.

    The input of `ident.TongueData`: wbar, abar, state, g, se, X (lists),
    beta, f_r, dt (the nominal parameters, the same in every input), a_r
    (the lever's, or None when the inputs differ), quantum (the coarsest
    undithered encoder step of the runs, `backend_quantum`, or None) and
    noise (the largest measurement noise of sim runs [rad], or None).

    Raises
    ------
    UsageError
        A path that is none of these, or inputs made with other nominal
        parameters.
    """
    from rig import is_adaptive_campaign

    cols = {k: [] for k in ("wbar", "abar", "state", "g", "se", "X")}
    nominal = None
    a_r = set()
    quanta = set()
    noises = set()
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise UsageError(f"--campaign: {p}: not found; expected a sweep store or campaign")
        r = _adaptive_runs(path) if is_adaptive_campaign(path) else _store_runs(path)
        if nominal is not None and r["nominal"] != nominal:
            raise UsageError(
                f"--campaign: {p}: made with beta, f_r, dt = {r['nominal']}, the others with "
                f"{nominal}; expected campaigns with the same nominal parameters"
            )
        nominal = r["nominal"]
        a_r |= r["a_r"]
        quanta |= r["quantum"]
        noises |= r["noise"]
        for k in cols:
            cols[k] += r[k]
    return {
        **cols,
        "beta": nominal[0],
        "f_r": nominal[1],
        "dt": nominal[2],
        "a_r": a_r.pop() if len(a_r) == 1 else None,
        # the coarsest undithered encoder step among the runs (None: none quantised)
        "quantum": max((q for q in quanta if q is not None), default=None),
        # the largest measurement noise of the sim runs (None: unknown or none)
        "noise": max((n for n in noises if n is not None), default=None),
    }


def tongue_data(r: dict):
    """`ident.TongueData` of the arrays of `read_runs` (a bad input is a UsageError)."""
    from ident import TongueData

    try:
        return TongueData(
            r["wbar"],
            r["abar"],
            r["state"],
            r["g"],
            r["se"],
            r["beta"],
            r["f_r"],
            r["dt"],
            None,
            r["a_r"],
            X_rad=r["X"],
            quantum_rad=r.get("quantum"),
            noise_rad=r.get("noise"),
        )
    except ValueError as exc:
        raise UsageError(f"--campaign: {exc}") from exc


def decay_comparison(path, fit) -> tuple[dict, dict]:
    """decay_calibration and agreement_sigmas: each estimate with its sigma, compared in sigmas."""
    import math

    from stability import read_calibration

    try:
        c = read_calibration(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--decay-calibration: {exc}") from exc
    if c.source != "decay":
        raise UsageError(
            f"--decay-calibration: {path}: its source is {c.source!r}; expected a decay "
            "calibration (interreality calibrate)"
        )

    def z(a, sa, b, sb):
        s = math.hypot(sa, sb)
        if not (math.isfinite(s) and s > 0 and math.isfinite(a - b)):
            return None
        return (a - b) / s

    dec = {
        "path": str(path),
        "sha256": c.sha256,
        "f_r": c.f_r,
        "f_r_sigma": c.f_r_sigma,
        "beta": c.beta,
        "beta_sigma": c.beta_sigma,
        "damping_model": c.damping_model,
    }
    agree = {
        "f_r": z(fit.f_r, fit.f_r_sigma, c.f_r, c.f_r_sigma),
        "beta": z(fit.beta, fit.beta_sigma, c.beta, c.beta_sigma),
        "definition": "(tongue - decay) / sqrt(sigma_tongue^2 + sigma_decay^2)",
    }
    return dec, agree
