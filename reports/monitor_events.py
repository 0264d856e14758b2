"""The live view's events: what a growing record, sweep or campaign says, as server-sent events.

`RecordStream` follows a run record (`rig.RecordFollower`, `rig.StreamClassifier`)
and turns its new rows and its state so far into ``record``, ``rows`` and
``status`` events; `StoreStream` turns a sweep store's finished points into
``grid`` events, with the theory's edges at its parameters (``theory``) and,
for a campaign, the run under way; `finished` says why a stream ends. Each
event is one JSON object (`event`); the server is `reports.monitor`.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .monitor import MonitorTarget

__all__: list[str] = []


def clean(x):
    """Lists of floats with None for NaN (JSON has no NaN)."""
    a = np.asarray(x, float)
    return [None if not math.isfinite(v) else float(v) for v in a.tolist()]


def event(name: str, data: dict) -> bytes:
    return f"event: {name}\ndata: {json.dumps(data, allow_nan=False)}\n\n".encode()


class RecordStream:
    """Events of one growing record: rows, running state and the end."""

    def __init__(self, path: Path):
        from rig import RecordFollower

        self.follower = RecordFollower(path)
        self.path = Path(path)
        self.classifier = None
        self.lateness: list = []
        self.t_last = None
        self.announced = False

    def _classifier(self, meta):
        from rig import ClassifierConfig, StreamClassifier

        prm = meta.get("parameters", {})
        dt, f_r = prm.get("dt"), prm.get("f_r")
        if not dt or not f_r:
            return None
        # the state so far: the run's classifier, with its window from the start
        cfg = replace(ClassifierConfig.for_loop(float(dt), float(f_r)), t_from_s=0.0)
        return StreamClassifier(cfg)

    def events(self):
        """Events since the last call (a list of bytes)."""
        f = self.follower
        chunk = f.poll()
        out = []
        if not self.announced and f.metadata:
            self.announced = True
            out.append(event("record", {"path": str(self.path), "metadata": f.metadata}))
            self.classifier = self._classifier(f.metadata)
        n = len(chunk.get("t_s", ())) if chunk else 0
        if n:
            if self.classifier is None and f.metadata:
                self.classifier = self._classifier(f.metadata)
            th, ph = chunk["theta_rad"], chunk["phi_rad"]
            if self.classifier is not None:
                for a, b in zip(th, ph, strict=True):
                    self.classifier.update(a, 0.0 if not math.isfinite(b) else b)
            late = chunk.get("lateness_s")
            if late is not None:
                self.lateness += [v for v in late.tolist() if math.isfinite(v)]
            self.t_last = float(chunk["t_s"][-1])
            out.append(
                event(
                    "rows",
                    {
                        "t_s": clean(chunk["t_s"]),
                        "theta_rad": clean(th),
                        "phi_rad": clean(ph),
                        "drive_rad": clean(chunk.get("drive_rad", np.full(n, np.nan))),
                        "lateness_s": clean(late if late is not None else np.full(n, np.nan)),
                    },
                )
            )
        if n or f.closed:
            out.append(event("status", self.status()))
        return out

    def status(self) -> dict:
        f = self.follower
        st = {"rows": f.rows, "t_s": self.t_last, "closed": f.closed}
        if self.classifier is not None:
            r = self.classifier.result()
            st.update(
                state=r.state,
                growth_per_s=num(r.growth_per_s),
                growth_se_per_s=num(getattr(r, "growth_se_per_s", None)),
                amplitude_rad=num(getattr(r, "amplitude_rad", None)),
            )
        if self.lateness:
            st["lateness_p99_s"] = float(np.percentile(self.lateness, 99))
        if f.closed:
            st["stopped"] = f.metadata.get("stopped")
            st["final_state"] = f.metadata.get("final_state")
            st["timing"] = f.metadata.get("timing")
        return st


def num(v):
    return None if v is None or not math.isfinite(v) else float(v)


class StoreStream:
    """Events of a sweep or campaign store: the grid's states as they fill."""

    def __init__(self, target: MonitorTarget, theory_cache):
        self.target = target
        self.last = None
        self.theory_cache = theory_cache
        self.theory_sent = False
        self.run = None  # the campaign's run under way
        self.done_all = False

    def _read(self):
        import zarr

        g = zarr.open_group(str(self.target.path), mode="r")
        state = np.asarray(g["state"][...])
        done = np.asarray(g["done"][...]).astype(bool)
        w = np.asarray(g["wbar"][...], float)
        a = np.asarray(g["abar"][...], float)
        return w, a, state, done, dict(g.attrs)

    def events(self):
        out = []
        try:
            w, a, state, done, attrs = self._read()
        except (KeyError, OSError, ValueError):
            return out  # not written yet, or being replaced: next poll
        if not self.theory_sent:
            th = self.theory_cache(attrs, w, a)
            if th is not None:
                out.append(event("theory", th))
                self.theory_sent = True
        key = (state.tobytes(), done.tobytes())
        if key != self.last:
            self.last = key
            out.append(
                event(
                    "grid",
                    {
                        "wbar": clean(w),
                        "abar": clean(a),
                        "state": [[int(v) for v in row] for row in np.atleast_2d(state)],
                        "done": int(done.sum()),
                        "points": int(done.size),
                    },
                )
            )
        if self.target.runs is not None:
            out += self._campaign_run()
        self.done_all = bool(done.all())
        return out

    def _campaign_run(self):
        recs = sorted(self.target.runs.glob("*.csv"), key=lambda p: p.stat().st_mtime)
        if recs and (self.run is None or recs[-1] != self.run.path):
            self.run = RecordStream(recs[-1])
        return [] if self.run is None else self.run.events()


def theory_event(attrs, w, a) -> dict | None:
    """The theory's edges at a store's parameters, as curves through the tip."""
    from stability import TongueRequest, compute_tongue

    from .figures import theory_curves

    try:
        beta, f_r, dt = float(attrs["beta"]), float(attrs["f_r"]), float(attrs["dt"])
    except (KeyError, TypeError, ValueError):
        return None
    amax = float(np.max(a)) if np.size(a) and np.max(a) > 0 else 0.4
    req = TongueRequest(
        beta=beta,
        f_r=f_r,
        dt=dt,
        delay_steps=int(attrs.get("delay_steps", 0)),
        abar=np.linspace(0.0, amax, 9),
    )
    res = compute_tongue(req)
    c = theory_curves(res, n_continuous=80, n_sampled=24)
    return {
        "continuous": {"wbar": clean(c.continuous_wbar), "abar": clean(c.continuous_abar)},
        "sampled": None
        if c.sampled_wbar is None
        else {"wbar": clean(c.sampled_wbar), "abar": clean(c.sampled_abar)},
        "label": f"linear theory at beta = {beta:g} 1/s, f_r = {f_r:g} Hz, dt = {dt * 1e3:g} ms",
    }


def finished(stream) -> str | None:
    if isinstance(stream, RecordStream):
        if stream.follower.closed:
            return "the record is closed: " + str(stream.follower.metadata.get("stopped"))
        return None
    if stream.done_all and (stream.run is None or stream.run.follower.closed):
        return "every point of the grid is done"
    return None
