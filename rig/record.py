"""Run records: an append-only CSV of samples and a JSON sidecar of metadata.

The CSV has one header line and one line per loop step, each written and
flushed to the operating system as the step ends, so a run killed even with
SIGKILL leaves every finished sample readable. Floats are written with
``repr`` (shortest round-trip form): reading a record back gives the very
bits the loop computed. It opens without custom code::

    pandas.read_csv("run.csv")
    xarray.Dataset.from_dataframe(pandas.read_csv("run.csv", index_col="n"))

The sidecar ``run.json`` (same stem) is written before the first sample with
the metadata, ``"complete": false`` and ``"closed": false``, and replaced
atomically at the end, after the CSV is synced, with the summary (final
state, timing, how the run stopped) and ``"closed": true``. `rig.follow`
reads a record while it grows.

Columns
-------
n : step index
t_s : n dt [s]
theta_rad : theta_n, the real pendulum's angle as measured [rad]
phi_rad : phi_n, the virtual pendulum's angle [rad] (empty in a free decay)
fv_rad_s2 : f''_{v,n} of eq. (2) [rad/s^2] (empty in a free decay)
fr_rad_s2 : f''_{r,n}, second difference of the commanded drive [rad/s^2]
drive_rad : drive_n sent to the actuator, after clamping [rad]
lateness_s : start of the step minus its deadline n dt [s] (empty in fast mode)
compute_s : time from the step's start to the end of its work [s] (empty in fast mode)
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["COLUMNS", "RunRecord", "RecordData", "read_record", "sidecar_path", "update_sidecar"]

COLUMNS = (
    "n",
    "t_s",
    "theta_rad",
    "phi_rad",
    "fv_rad_s2",
    "fr_rad_s2",
    "drive_rad",
    "lateness_s",
    "compute_s",
)


def sidecar_path(csv_path) -> Path:
    """The JSON sidecar next to a record's CSV."""
    return Path(csv_path).with_suffix(".json")


def _fmt(x) -> str:
    if x is None:
        return ""
    if isinstance(x, int):
        return str(x)
    return "" if not math.isfinite(x) else repr(float(x))


def _write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def update_sidecar(csv_path, extra: dict) -> None:
    """Add fields to a closed record's sidecar (replaced atomically)."""
    side = sidecar_path(csv_path)
    meta = json.loads(side.read_text())
    meta.update(extra)
    _write_json_atomic(side, meta)


class RunRecord:
    """Writer of a run record.

    Parameters
    ----------
    path : str or Path
        The CSV file; the sidecar is ``path`` with the suffix ``.json``.
    metadata : dict
        Everything known before the run (parameters, sources, backend, seed,
        software version, start time); must be JSON-able without NaN.
    force : bool
        Overwrite existing files; otherwise an existing CSV or sidecar is an
        error (`FileExistsError`).
    """

    def __init__(self, path, metadata: dict, *, force: bool = False):
        self.path = Path(path)
        self.sidecar = sidecar_path(self.path)
        if not force:
            for p in (self.path, self.sidecar):
                if p.exists():
                    raise FileExistsError(f"{p} exists; pass --force to overwrite it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.metadata = dict(metadata)
        self.metadata.update(
            {"record": self.path.name, "columns": list(COLUMNS), "complete": False, "closed": False}
        )
        _write_json_atomic(self.sidecar, self.metadata)
        self._f = open(self.path, "w", newline="")
        self._f.write(",".join(COLUMNS) + "\n")
        self._f.flush()
        self.rows = 0
        self.closed = False

    def append(self, n, t, theta, phi, fv, fr, drive, lateness=None, compute=None) -> None:
        """Write one sample line and flush it to the operating system."""
        self._f.write(
            ",".join(_fmt(v) for v in (n, t, theta, phi, fv, fr, drive, lateness, compute)) + "\n"
        )
        self._f.flush()
        self.rows += 1

    def close(self, summary: dict) -> None:
        """Close the CSV and replace the sidecar with metadata plus ``summary``."""
        if self.closed:
            return
        self.closed = True
        try:
            self._f.flush()
            os.fsync(self._f.fileno())
        finally:
            self._f.close()
        meta = dict(self.metadata)
        meta.update(summary)
        meta["rows"] = self.rows
        meta["closed"] = True
        meta["complete"] = summary.get("stopped") == "completed"
        _write_json_atomic(self.sidecar, meta)


@dataclass(frozen=True)
class RecordData:
    """A record read back.

    Attributes
    ----------
    columns : dict of str to ndarray
        One float array per column of `COLUMNS` (NaN for empty fields).
    metadata : dict
        The sidecar's content ({} when it is missing).
    """

    columns: dict
    metadata: dict

    def __getitem__(self, name):
        return self.columns[name]

    @property
    def n_rows(self) -> int:
        """Number of samples."""
        return len(self.columns["n"])


def read_record(path) -> RecordData:
    """Read a run record (CSV and its sidecar) into arrays.

    Raises
    ------
    ValueError
        The file is not a record (its header is not `COLUMNS`).
    """
    p = Path(path)
    with open(p, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != COLUMNS:
        raise ValueError(f"{p}: expected a run record with columns {','.join(COLUMNS)}")
    body = [r for r in rows[1:] if len(r) == len(COLUMNS)]
    cols = {}
    for j, name in enumerate(COLUMNS):
        cols[name] = np.array([float(r[j]) if r[j] != "" else np.nan for r in body])
    sc = sidecar_path(p)
    meta = json.loads(sc.read_text()) if sc.exists() else {}
    return RecordData(cols, meta)
