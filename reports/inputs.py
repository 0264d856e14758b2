"""The report's inputs, recognised from their metadata and checked against each other.

`read_inputs` reads every input of a report request before anything is
computed (`ReportInputs`).

A run record (CSV with its JSON sidecar) or a sweep store (Zarr folder, or
NetCDF file) says in its metadata which backend made it: a serial device
(hardware, or the emulator on a pseudo-terminal) or the sim backend, with or
without realism options. `load_input` reads one and says what it is;
`parameter_mismatch` compares its physics with the report's, so that inputs
from another parameter set are set aside and said so, never mixed in.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig import STATE_CODES, SimOptions, open_sweep, read_record
from stability import read_calibration

__all__ = [
    "ReportInput",
    "InputError",
    "load_input",
    "parameter_mismatch",
    "CHECKED_PARAMETERS",
    "ReportInputs",
    "read_inputs",
]

#: Parameters that must agree between an input and the report (relative 1e-9).
CHECKED_PARAMETERS = ("beta", "f_r", "dt")

_STATE_NAMES = {v: k for k, v in STATE_CODES.items()}


class InputError(ValueError):
    """An input that cannot be used at all (missing, corrupt, empty): exit status 2."""


@dataclass
class ReportInput:
    """One input file, recognised.

    Attributes
    ----------
    path : str
    flag : str
        The flag it was given with (--experiment, --sweep, --decay).
    kind : {"run", "decay", "store"}
    role : {"experiment", "simulation"}
        An experiment when made on a serial device (hardware or the emulator)
        or on the sim backend with realism options; a simulation otherwise.
    label : str
        How the report names its source.
    parameters : dict
        beta, f_r, dt, duration, phi0 (as the input states them).
    data : rig.RecordData or xarray.Dataset
    notes : list of str
        What the report should say about it (partly done, ...).
    """

    path: str
    flag: str
    kind: str
    role: str
    label: str
    parameters: dict
    data: object
    notes: list = field(default_factory=list)

    @property
    def a_r(self) -> float | None:
        """The fixed a_r of the input (None when a_r = a_v = abar)."""
        if self.kind == "store":
            ar = np.asarray(self.data["a_r"].values, float)
            ab = np.asarray(self.data["abar"].values, float)
            if ar.size and np.allclose(ar, ar[0]) and not np.allclose(ar, ab):
                return float(ar[0])
            return None
        p = self.data.metadata.get("parameters", {})
        if p.get("a_r") is None or math.isclose(p.get("a_r", 0), p.get("abar", -1)):
            return None
        return float(p["a_r"])


def _label(backend: str, port: str | None, realism: bool) -> tuple[str, str]:
    if backend == "serial":
        if port and port.startswith("/dev/pts/"):
            return "experiment", f"experiment (emulator on {port})"
        return "experiment", f"experiment ({port or 'serial device'})"
    if realism:
        return "experiment", "emulated experiment (sim backend with realism options)"
    return "simulation", "simulation (sim backend)"


def _realism_on(options: dict | None) -> bool:
    if not options:
        return False
    default = SimOptions().__dict__
    return any(
        options.get(k) not in (None, default[k]) for k in default if k not in ("seed", "theta0_rad")
    )


def load_input(path, flag: str) -> ReportInput:
    """Read one input and recognise it from its metadata.

    Parameters
    ----------
    path : str or Path
        A run record (.csv, or its .json sidecar), a sweep store (a Zarr
        folder, or a .nc file).
    flag : str
        The flag it came with, for messages.

    Returns
    -------
    ReportInput

    Raises
    ------
    InputError
        Missing, unreadable, not a record or store, or a store with no
        computed point.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{flag} {p}: no such file or folder")
    if p.suffix == ".json" and p.with_suffix(".csv").exists():
        p = p.with_suffix(".csv")
    if p.is_dir() or p.suffix == ".nc":
        return _load_store(p, flag)
    if p.suffix.lower() != ".csv":
        raise InputError(
            f"{flag} {p}: expected a run record (.csv with its .json sidecar) or a sweep "
            "store (.zarr folder or .nc file)"
        )
    try:
        d = read_record(p)
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{flag} {p}: cannot be read as a run record ({_one(exc)})") from None
    meta = d.metadata
    if not meta:
        raise InputError(
            f"{flag} {p}: the record's sidecar {p.with_suffix('.json').name} is missing; "
            "expected a record written by interreality run or record-decay"
        )
    if d.n_rows == 0:
        raise InputError(f"{flag} {p}: the record holds no samples")
    prm = meta.get("parameters", {})
    backend = meta.get("backend", "sim")
    role, label = _label(backend, meta.get("port"), _realism_on(meta.get("backend_options")))
    kind = meta.get("kind", "run")
    if kind not in ("run", "decay"):
        raise InputError(f"{flag} {p}: expected a run or decay record, found kind {kind!r}")
    notes = list(d.notes)
    if meta.get("complete") is False or meta.get("stopped") not in (None, "completed"):
        why = meta.get("message") or meta.get("stopped") or "no closing summary"
        notes.append(f"{p.name}: the run did not finish ({why}); its samples are shown as recorded")
    return ReportInput(
        str(p),
        flag,
        kind,
        role,
        label,
        {k: prm.get(k) for k in ("beta", "f_r", "dt", "duration", "phi0")},
        d,
        notes,
    )


def _load_store(p: Path, flag: str) -> ReportInput:
    try:
        ds = open_sweep(p)
        ds = ds.load()
        done = np.asarray(ds["done"].values)
        state = ds["state"].values
    except Exception as exc:  # zarr, netCDF and KeyError alike: not a sweep store
        raise InputError(f"{flag} {p}: cannot be read as a sweep store ({_one(exc)})") from None
    n_done = int(done.sum())
    if n_done == 0:
        raise InputError(
            f"{flag} {p}: the sweep holds no computed points (0 of {done.size}); "
            f"finish it with: interreality sweep --resume --out {p} (and its grid)"
        )
    a = ds.attrs
    backend_attr = str(a.get("backend", "sim"))
    backend, _, port = backend_attr.partition(":")
    realism = "realism" in a and _realism_on(json.loads(a["realism"]))
    role, label = _label(backend, port or None, realism)
    notes = []
    if n_done < done.size:
        notes.append(
            f"{p.name}: {n_done} of {done.size} points computed; edges are drawn from "
            f"those only (finish it with interreality sweep --resume --out {p})"
        )
    if (state[done.astype(bool)] < 0).any():
        notes.append(f"{p.name}: some points are done but unclassified")
    return ReportInput(
        str(p),
        flag,
        "store",
        role,
        label,
        {k: a.get(k) for k in ("beta", "f_r", "dt", "duration", "phi0")},
        ds,
        notes,
    )


def parameter_mismatch(inp: ReportInput, parameters: dict) -> list[str]:
    """Statements of how ``inp``'s physics differs from the report's (empty: none).

    Parameters
    ----------
    inp : ReportInput
    parameters : dict
        The report's beta [1/s], f_r [Hz], dt [s].

    Returns
    -------
    list of str
    """
    out = []
    units = {"beta": "1/s", "f_r": "Hz", "dt": "s"}
    for k in CHECKED_PARAMETERS:
        v = inp.parameters.get(k)
        ref = parameters[k]
        if v is None:
            out.append(f"{k} not stated")
            continue
        if not math.isclose(float(v), float(ref), rel_tol=1e-9, abs_tol=1e-15):
            out.append(f"{k} = {float(v):.6g} {units[k]} (the report's: {float(ref):.6g})")
    return out


def _one(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


@dataclass(frozen=True)
class ReportInputs:
    """A report's inputs, read and checked before anything is computed.

    Attributes
    ----------
    calibration : stability.Calibration or None
        The ``--calibration`` file.
    experiments : list of ReportInput
        The ``--experiment`` inputs that are not decays.
    sweep : ReportInput or None
        The ``--sweep`` store.
    decays : list of str
        The decay recordings (``--decay``, and decay records given as experiments).
    notes : list of str
        What reading them found (a decay given as an experiment).
    rig : rig.RigDescription or None
        The ``--rig`` file (its check-rig latency is the calibrated theory's delay).
    """

    calibration: object | None
    experiments: list
    sweep: ReportInput | None
    decays: list
    notes: list = field(default_factory=list)
    rig: object | None = None


def read_inputs(req) -> ReportInputs:
    """Read and check every input of ``req`` (a `reports.report.ReportRequest`).

    Raises
    ------
    reports.inputs.InputError
        An input that cannot be used (missing, corrupt, a run record given as ``--sweep``).
    """
    cal = None
    if req.calibration:
        try:
            cal = read_calibration(req.calibration)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    rig = None
    if getattr(req, "rig", None):
        from rig import read_rig

        try:
            rig = read_rig(req.rig)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    exps = [load_input(p, "--experiment") for p in req.experiments]
    given_sweep = load_input(req.sweep, "--sweep") if req.sweep else None
    if given_sweep is not None and given_sweep.kind != "store":
        raise InputError(f"--sweep {req.sweep}: expected a sweep store, found a run record")
    decays = list(req.decays)
    notes = []
    for e in list(exps):
        if e.kind == "decay":
            decays.append(e.path)
            exps.remove(e)
            notes.append(f"{Path(e.path).name}: a decay record, used for the calibration")
    for d in req.decays:
        if not Path(d).exists():
            raise InputError(f"--decay {d}: no such file")
    return ReportInputs(cal, exps, given_sweep, decays, notes, rig)
