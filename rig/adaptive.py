"""Adaptive campaigns: each run's point chosen, from the runs so far, by a chooser.

A campaign of this kind runs one coupled run at a time on a backend (the sim
backend with its realism options, or a serial device), and before each run
asks a *chooser* passed in by the caller for the next (wbar, abar): the rig
knows nothing of how the point is chosen (the identification that chooses it
lives in ident/, and reports/ wires the two together). It stops when the
chooser says its targets are met, or when the budget of runs is spent.

Folder layout (``out``)::

    out/journal.jsonl          the journal (format below)
    out/runs/run-0000.csv      each run's record (`rig.record`), with its sidecar .json

Journal format (defined here once, beside its reader `read_adaptive`): one
JSON object a line, appended and flushed (and fsynced) line by line, so that
a kill leaves every finished line readable; a last line without its newline
is ignored. The events::

    {"event": "start", "schema": JOURNAL_SCHEMA, "schema_version": 1, "campaign": {...}}
    {"event": "choice", "index": k, "wbar": w, "abar": a, "a_v": ..., "a_r": ...,
     "record": "runs/run-000k.csv", "update": {...}}
    {"event": "run", "index": k, "state": ..., "X_rad": ..., "growth_per_s": ...,
     "growth_se_per_s": ...}
    {"event": "stop", "reason": "targets" | "budget", "runs": n, "update": {...}}

- start, the first line: the campaign's identity (`AdaptiveSpec.identity`:
  backend, nominal parameters, duration, phi0, a_r, the sim backend's
  realism). A resumed campaign must have the same identity.
- choice, written before run k starts: the point the chooser chose and what
  its update after run k - 1 found (the chooser's own facts, e.g. the
  current estimate and its sigmas).
- run, written after run k's record closed: a copy of its final state, for
  readers of the journal alone. The record is the authority (its sidecar's
  ``final_state``): the runs are the records.
- stop: the campaign ended; ``update`` is the chooser's update after the
  last run.

Size: the journal's format, its writer, its reader and the loop that keeps
it are one contract (defined once, beside its reader), kept in one module.

Resuming (after SIGKILL as after Ctrl-C): the journal's choices are replayed;
a choice whose record is complete is a finished run (its final state read
from the record's sidecar), a choice without a complete record is run again
at the same point (the chooser is not asked again), and then the campaign
goes on.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from stability import LoopParameters
from stability.states import STATES

from .backends import SimOptions, parse_backend

__all__ = [
    "JOURNAL_SCHEMA",
    "JOURNAL_SCHEMA_VERSION",
    "AdaptiveChoice",
    "AdaptiveJournal",
    "AdaptiveResult",
    "AdaptiveRun",
    "AdaptiveSpec",
    "adaptive_campaign",
    "is_adaptive_campaign",
    "read_adaptive",
]

JOURNAL_SCHEMA = "interreality.adaptive-campaign"
JOURNAL_SCHEMA_VERSION = 1
JOURNAL_NAME = "journal.jsonl"
#: largest budget accepted (a run a minute on hardware: a week of runs)
MAX_BUDGET = 10000


@dataclass(frozen=True)
class AdaptiveRun:
    """One finished run of an adaptive campaign.

    Attributes
    ----------
    index : int
        Its place in the campaign (0, 1, ...).
    wbar, abar : float
        Nominal frequency ratio and coupling sqrt(a_v a_r) it ran at.
    a_v, a_r : float
        The split of abar (a_r the lever's, fixed).
    state : str or None
        Final state ("dual", "mixed", "undetermined", "runaway"; None: too short).
    X_rad, growth_per_s, growth_se_per_s : float or None
        The paper's X [rad], the envelope growth rate and its SE [1/s].
    record : str
        Its record's CSV.
    """

    index: int
    wbar: float
    abar: float
    a_v: float
    a_r: float
    state: str | None
    X_rad: float | None
    growth_per_s: float | None
    growth_se_per_s: float | None
    record: str

    def to_dict(self) -> dict:
        """Plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class AdaptiveChoice:
    """What a chooser returns: the next point, or that its targets are met.

    Attributes
    ----------
    wbar, abar : float or None
        The next run's nominal point (None with ``stop``).
    update : dict
        The chooser's facts after its update (JSON-serialisable; journaled).
    stop : bool
        The chooser's targets are met: end the campaign.
    """

    wbar: float | None
    abar: float | None
    update: dict = field(default_factory=dict)
    stop: bool = False


@dataclass(frozen=True)
class AdaptiveSpec:
    """An adaptive campaign: where and how each run is made.

    Parameters
    ----------
    base : LoopParameters
        Nominal parameters of the virtual pendulum (beta, f_r, dt); wbar,
        a_v, a_r are set per run.
    backend : str
        "sim" or "serial:PORT".
    budget : int
        Largest number of runs (1..MAX_BUDGET).
    duration_s : float
        Length of each run [s].
    phi0_rad : float
        Initial virtual angle [rad].
    a_r : float
        The lever's nominal a_r (fixed); a_v = abar^2 / a_r per run.
    sim : SimOptions, optional
        The sim backend's realism (its seed, if any, becomes seed + index
        for run index, so that runs differ and a rerun repeats).
    drive_limit_rad : float, optional
        Clamp of |drive| [rad].
    max_overruns : int
        Consecutive late replies tolerated per run on a serial device.
    """

    base: LoopParameters
    backend: str
    budget: int
    duration_s: float = 45.0
    phi0_rad: float = 0.3
    a_r: float = 1.0
    sim: SimOptions | None = None
    drive_limit_rad: float | None = None
    max_overruns: int = 5

    def __post_init__(self):
        parse_backend(self.backend)
        b = self.budget
        if isinstance(b, bool) or int(b) != b or not 1 <= b <= MAX_BUDGET:
            raise ValueError(f"budget: expected a whole number in 1..{MAX_BUDGET}, found {b!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration: expected a number > 0, found {self.duration_s!r}")
        if not (math.isfinite(self.a_r) and self.a_r > 0):
            raise ValueError(f"a_r: expected a number > 0, found {self.a_r!r}")

    def identity(self) -> dict:
        """What a resumed campaign must share with the journal's (all but the budget)."""
        p = self.base
        return {
            "backend": self.backend,
            "beta": p.beta_v_per_s,
            "f_r": p.f_r_hz,
            "dt": p.dt_s,
            "duration": self.duration_s,
            "phi0": self.phi0_rad,
            "a_r": self.a_r,
            "drive_limit": self.drive_limit_rad,
            "realism": None if self.sim is None else asdict(self.sim),
        }


@dataclass(frozen=True)
class AdaptiveJournal:
    """An adaptive campaign read back (`read_adaptive`).

    Attributes
    ----------
    campaign : dict
        The start line's identity.
    choices : list of dict
        The choice lines, in order.
    runs : tuple of AdaptiveRun
        The finished runs (complete records), in order.
    stop : dict or None
        The last stop line, if the campaign ended.
    notes : tuple of str
        What the reader noticed (a cut last line dropped).
    """

    campaign: dict
    choices: list
    runs: tuple
    stop: dict | None
    notes: tuple = ()


@dataclass(frozen=True)
class AdaptiveResult:
    """An adaptive campaign's outcome.

    Attributes
    ----------
    path : str
        The campaign folder.
    runs : tuple of AdaptiveRun
        All its finished runs (those of earlier sessions included).
    runs_made : int
        Runs made by this call (0 for a finished campaign resumed).
    stopped : str
        "targets" (the chooser's) or "budget".
    last_update : dict
        The chooser's update after the last run.
    """

    path: str
    runs: tuple
    runs_made: int
    stopped: str
    last_update: dict

    def to_dict(self) -> dict:
        """Plain dict."""
        return {
            "path": self.path,
            "runs": [r.to_dict() for r in self.runs],
            "runs_made": self.runs_made,
            "stopped": self.stopped,
            "last_update": self.last_update,
        }


def is_adaptive_campaign(path) -> bool:
    """True when ``path`` is an adaptive campaign's folder (its journal's first line)."""
    j = Path(path) / JOURNAL_NAME
    try:
        with j.open("rb") as f:
            head = json.loads(f.readline() or b"null")
    except (OSError, ValueError):
        return False
    return isinstance(head, dict) and head.get("schema") == JOURNAL_SCHEMA


def _lines(path: Path):
    data = path.read_bytes()
    notes = []
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        notes.append(f"{path}: its last line was cut ({len(data) - cut} bytes); dropped")
        data = data[:cut]
    out = []
    for k, line in enumerate(data.splitlines()):
        try:
            obj = json.loads(line)
        except ValueError as exc:
            raise ValueError(f"{path}: line {k + 1} is not JSON ({exc})") from None
        if not isinstance(obj, dict) or "event" not in obj:
            raise ValueError(f"{path}: line {k + 1}: expected an object with an event")
        out.append(obj)
    return out, notes


def _num(x):
    """None for None and non-finite values, else a float (JSON has no NaN)."""
    return None if x is None or not math.isfinite(x) else float(x)


def _finished(folder: Path, choice: dict) -> AdaptiveRun | None:
    """The run of a choice when its record is complete, else None."""
    csv_p = folder / choice["record"]
    side = csv_p.with_suffix(".json")
    try:
        meta = json.loads(side.read_text())
    except (OSError, ValueError):
        return None
    if not (isinstance(meta, dict) and meta.get("complete") and meta.get("closed")):
        return None
    f = meta.get("final_state") or {}
    if f.get("state") not in (None, *STATES):
        raise ValueError(f"{side}: state {f.get('state')!r}; expected one of {', '.join(STATES)}")
    return AdaptiveRun(
        index=int(choice["index"]),
        wbar=float(choice["wbar"]),
        abar=float(choice["abar"]),
        a_v=float(choice["a_v"]),
        a_r=float(choice["a_r"]),
        state=f.get("state"),
        X_rad=f.get("X_rad"),
        growth_per_s=f.get("growth_per_s"),
        growth_se_per_s=f.get("growth_se_per_s"),
        record=str(csv_p),
    )


def read_adaptive(path) -> AdaptiveJournal:
    """Read an adaptive campaign's folder: its journal and its complete records.

    Parameters
    ----------
    path : str or Path
        The campaign folder (holding ``journal.jsonl``).

    Returns
    -------
    AdaptiveJournal
        Runs are the choices whose records are complete, up to the first
        that is not (a run killed; resuming reruns it).

    Raises
    ------
    ValueError
        Not an adaptive campaign (no journal, another schema, a line that
        is not JSON, choices out of order).
    """
    folder = Path(path)
    j = folder / JOURNAL_NAME
    if not j.is_file():
        raise ValueError(f"{folder}: no {JOURNAL_NAME}; expected an adaptive campaign's folder")
    lines, notes = _lines(j)
    if not lines or lines[0].get("schema") != JOURNAL_SCHEMA or lines[0]["event"] != "start":
        raise ValueError(f"{j}: expected a journal of schema {JOURNAL_SCHEMA} (a start line)")
    if int(lines[0].get("schema_version", 0)) > JOURNAL_SCHEMA_VERSION:
        raise ValueError(
            f"{j}: schema_version {lines[0].get('schema_version')}; this version reads "
            f"<= {JOURNAL_SCHEMA_VERSION}"
        )
    choices = [x for x in lines if x["event"] == "choice"]
    for k, c in enumerate(choices):
        if int(c.get("index", -1)) != k:
            raise ValueError(f"{j}: choice {k} has index {c.get('index')!r}; expected {k}")
    runs = []
    for c in choices:
        r = _finished(folder, c)
        if r is None:
            break
        runs.append(r)
    stops = [x for x in lines if x["event"] == "stop"]
    return AdaptiveJournal(
        lines[0].get("campaign", {}),
        choices,
        tuple(runs),
        stops[-1] if stops else None,
        tuple(notes),
    )


class _Journal:
    """Append-only writer of journal lines (each flushed and fsynced)."""

    def __init__(self, path: Path):
        self.path = path
        self._f = path.open("ab")

    def write(self, obj: dict) -> None:
        self._f.write((json.dumps(obj, allow_nan=False) + "\n").encode())
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def adaptive_campaign(
    spec: AdaptiveSpec,
    chooser,
    out,
    *,
    rig=None,
    resume: bool = False,
    force: bool = False,
    log=None,
) -> AdaptiveResult:
    """Run an adaptive campaign: ask, run, repeat, until the targets or the budget.

    Parameters
    ----------
    spec : AdaptiveSpec
    chooser : callable
        ``chooser(runs, remaining) -> AdaptiveChoice``: ``runs`` the tuple of
        finished `AdaptiveRun`, ``remaining`` the runs left in the budget
        (0: only update, the campaign ends whatever the choice). Called
        before every run and once after the last.
    out : str or Path
        The campaign folder (created).
    rig : RigDescription, optional
        The serial device's description (default: the built-in rig).
    resume : bool
        Go on with the campaign in ``out`` (same identity; a larger budget
        continues one that ended on its budget).
    force : bool
        Replace a campaign folder this toolkit wrote.
    log : callable, optional
        ``log(message)`` after each run.

    Returns
    -------
    AdaptiveResult

    Raises
    ------
    FileExistsError
        ``out`` exists and neither resume nor force is given, or it is not
        an adaptive campaign's folder.
    ValueError
        Resume of a campaign with another identity, or a chooser's point
        that is not a finite wbar > 0 and abar >= 0.
    """
    import shutil

    from .description import RigDescription
    from .run import RunSpec, run_experiment

    folder = Path(out)
    rig = RigDescription() if rig is None else rig
    kind, port = parse_backend(spec.backend)
    serial = kind == "serial"
    ident = spec.identity()
    journal_path = folder / JOURNAL_NAME
    if folder.exists() and not resume:
        if not force:
            raise FileExistsError(f"{folder}: exists; expected --force to replace it or --resume")
        if not is_adaptive_campaign(folder):
            raise FileExistsError(
                f"{folder}: not an adaptive campaign; --force replaces only those"
            )
        shutil.rmtree(folder)
    runs: list = []
    choices: list = []
    if resume and folder.exists():
        prev = read_adaptive(folder)
        if prev.campaign != json.loads(json.dumps(ident)):
            diff = sorted(
                k for k in set(ident) | set(prev.campaign) if prev.campaign.get(k) != ident.get(k)
            )
            raise ValueError(
                f"{folder}: its campaign differs in {', '.join(diff)}; expected the same "
                "backend, parameters and realism to resume"
            )
        runs = list(prev.runs)
        choices = prev.choices
        if prev.notes:  # a cut last line: rewrite the journal without it
            text = journal_path.read_bytes()
            journal_path.write_bytes(text[: text.rfind(b"\n") + 1])
    else:
        (folder / "runs").mkdir(parents=True, exist_ok=False)
        j = _Journal(journal_path)
        j.write(
            {
                "event": "start",
                "schema": JOURNAL_SCHEMA,
                "schema_version": JOURNAL_SCHEMA_VERSION,
                "campaign": ident,
            }
        )
        j.close()
    (folder / "runs").mkdir(exist_ok=True)
    journal = _Journal(journal_path)
    made = 0
    stopped, update = "budget", {}
    try:
        while True:
            k = len(runs)
            if k < len(choices):  # chosen before a kill, not finished: run it again
                c = choices[k]
                w, a = float(c["wbar"]), float(c["abar"])
            else:
                remaining = spec.budget - k
                choice = chooser(tuple(runs), max(remaining, 0))
                update = dict(choice.update)
                if remaining <= 0 or choice.stop:
                    stopped = "targets" if choice.stop else "budget"
                    journal.write({"event": "stop", "reason": stopped, "runs": k, "update": update})
                    break
                w, a = choice.wbar, choice.abar
                if not (
                    w is not None
                    and a is not None
                    and math.isfinite(w)
                    and w > 0
                    and math.isfinite(a)
                    and a >= 0
                ):
                    raise ValueError(
                        f"chooser: expected a point with wbar > 0 and abar >= 0, found "
                        f"({w!r}, {a!r})"
                    )
                c = {
                    "event": "choice",
                    "index": k,
                    "wbar": float(w),
                    "abar": float(a),
                    "a_v": float(a) ** 2 / spec.a_r,
                    "a_r": spec.a_r,
                    "record": f"runs/run-{k:04d}.csv",
                    "update": update,
                }
                journal.write(c)
                choices.append(c)
            if serial:
                from . import wait_for_rest

                wait_for_rest(port, rig, spec.base.dt_s)
            params = spec.base.replace(wbar=w, a_v=a * a / spec.a_r, a_r=spec.a_r)
            sim = spec.sim or SimOptions()
            if sim.seed is not None:
                from dataclasses import replace

                sim = replace(sim, seed=int(sim.seed) + k)
            o = run_experiment(
                RunSpec(
                    params,
                    spec.duration_s,
                    spec.phi0_rad,
                    backend=spec.backend,
                    sim=SimOptions() if serial else sim,
                    drive_limit_rad=spec.drive_limit_rad,
                    max_overruns=spec.max_overruns,
                    rig=rig,
                ),
                folder / c["record"],
                force=True,
            )
            f = o.result.final
            run = AdaptiveRun(
                k,
                w,
                a,
                a * a / spec.a_r,
                spec.a_r,
                None if f is None else f.state,
                None if f is None else _num(f.X_rad),
                None if f is None else _num(f.growth_per_s),
                None if f is None else _num(f.growth_se_per_s),
                str(folder / c["record"]),
            )
            journal.write(
                {
                    "event": "run",
                    "index": k,
                    "state": run.state,
                    "X_rad": run.X_rad,
                    "growth_per_s": run.growth_per_s,
                    "growth_se_per_s": run.growth_se_per_s,
                }
            )
            runs.append(run)
            made += 1
            if log is not None:
                log(f"run {k + 1}/{spec.budget} at wbar {w:.4f}, abar {a:.4f}: {run.state}")
    finally:
        journal.close()
    return AdaptiveResult(str(folder), tuple(runs), made, stopped, update)
