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

import errno
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stability.outputs import (
    atomic_write_json,
    check_replace,
    no_space,
    open_exclusive,
    swap_in,
)

__all__ = [
    "COLUMNS",
    "RunRecord",
    "RecordData",
    "read_record",
    "sidecar_path",
    "partial_record_path",
    "is_record",
    "update_sidecar",
]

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


def partial_record_path(csv_path) -> Path:
    """Where a run that replaces an existing record (--force) writes until it completes.

    ``runs/x.csv`` -> ``runs/x.partial.csv`` (sidecar ``runs/x.partial.json``);
    a completed run is then renamed over the old record, a run that fails
    or is killed leaves the old record as it was and its own beside it.
    """
    p = Path(csv_path)
    return p.with_name(p.stem + ".partial" + p.suffix)


def is_record(path) -> bool:
    """True when ``path`` is a record's CSV or sidecar written by this toolkit.

    Recognised by the sidecar: ``software = "interreality"`` and ``record``
    naming the CSV (for a partial record, the CSV it replaces).
    """
    p = Path(path)
    csv_p = p.with_suffix(".csv")
    side = sidecar_path(csv_p)
    try:
        if side.is_symlink() or not side.is_file() or side.stat().st_size > 10 * 2**20:
            return False
        meta = json.loads(side.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict) or meta.get("software") != "interreality":
        return False
    names = {csv_p.name, csv_p.name.replace(".partial.csv", ".csv")}
    return meta.get("record") in names


def _fmt(x) -> str:
    if x is None:
        return ""
    if isinstance(x, int):
        return str(x)
    return "" if not math.isfinite(x) else repr(float(x))


def _write_json_atomic(path: Path, obj: dict) -> None:
    atomic_write_json(path, obj)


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
        Replace an existing record written by this toolkit (anything else
        is refused, `stability.ForeignOutputError`); otherwise an existing
        CSV or sidecar is an error (`FileExistsError`). The new record is
        written to `partial_record_path` and renamed over the old one only
        when the run completes.

    Notes
    -----
    The CSV is created with ``O_EXCL | O_NOFOLLOW`` (a planted symbolic
    link is not followed), the sidecar says ``"complete": false`` until
    `close` replaces it atomically, and a full disk raises an `OSError`
    naming the file ("no space left on device writing PATH").
    """

    def __init__(self, path, metadata: dict, *, force: bool = False):
        self.final = Path(path)
        for p in (self.final, sidecar_path(self.final)):
            check_replace(p, force, "--out", is_record)
        replacing = any(
            p.exists() or p.is_symlink() for p in (self.final, sidecar_path(self.final))
        )
        self.path = partial_record_path(self.final) if replacing else self.final
        self.sidecar = sidecar_path(self.path)
        if replacing:  # a partial record left by an earlier --force run: ours, replaced
            for p in (self.path, self.sidecar):
                check_replace(p, True, "--out", is_record)
                if p.exists() or p.is_symlink():
                    p.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.metadata = dict(metadata)
        self.metadata.update(
            {
                "record": self.final.name,
                "columns": list(COLUMNS),
                "complete": False,
                "closed": False,
            }
        )
        _write_json_atomic(self.sidecar, self.metadata)
        try:
            self._f = open_exclusive(self.path, "w", newline="")
        except FileExistsError:
            raise FileExistsError(
                f"--out {self.path}: appeared while opening; not followed"
            ) from None
        self._write(",".join(COLUMNS) + "\n")
        self.rows = 0
        self.closed = False

    def _write(self, line: str) -> None:
        try:
            self._f.write(line)
            self._f.flush()
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise no_space(self.path, exc) from exc
            raise

    def append(self, n, t, theta, phi, fv, fr, drive, lateness=None, compute=None) -> None:
        """Write one sample line and flush it to the operating system."""
        self._write(
            ",".join(_fmt(v) for v in (n, t, theta, phi, fv, fr, drive, lateness, compute)) + "\n"
        )
        self.rows += 1

    def close(self, summary: dict) -> None:
        """Close the CSV and replace the sidecar with metadata plus ``summary``.

        A completed run that replaces an older record is then renamed over it.
        """
        if self.closed:
            return
        self.closed = True
        try:
            try:
                self._f.flush()
                os.fsync(self._f.fileno())
            finally:
                self._f.close()
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise no_space(self.path, exc) from exc
            raise
        meta = dict(self.metadata)
        meta.update(summary)
        meta["rows"] = self.rows
        meta["closed"] = True
        meta["complete"] = summary.get("stopped") == "completed"
        _write_json_atomic(self.sidecar, meta)
        if self.path != self.final and meta["complete"]:
            swap_in(self.path, self.final)
            swap_in(self.sidecar, sidecar_path(self.final))
            self.path, self.sidecar = self.final, sidecar_path(self.final)


@dataclass(frozen=True)
class RecordData:
    """A record read back.

    Attributes
    ----------
    columns : dict of str to ndarray
        One float array per column of `COLUMNS` (NaN for empty fields).
    metadata : dict
        The sidecar's content ({} when it is missing).
    notes : tuple of str
        What the reader noticed (a partial last line dropped).
    """

    columns: dict
    metadata: dict
    notes: tuple = ()

    def __getitem__(self, name):
        return self.columns[name]

    @property
    def n_rows(self) -> int:
        """Number of samples."""
        return len(self.columns["n"])


#: pandas < 3 parses floats to the nearest bit only when asked (pandas 3 always does)
_ROUND_TRIP = (
    {}
    if int(__import__("pandas").__version__.split(".")[0]) >= 3
    else {"float_precision": "round_trip"}
)


def read_record(path) -> RecordData:
    """Read a run record (CSV and its sidecar) into arrays.

    A last line without its newline (a run killed, or a disk that filled,
    while it was written) is dropped, and ``notes`` says so.

    Raises
    ------
    ValueError
        The file is not a record (its header is not `COLUMNS`, a field is
        not a number), or it is a folder.
    """
    import io

    import pandas as pd

    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a folder; expected a run record (.csv)")
    data = p.read_bytes()
    head, _, body = data.partition(b"\n")
    if head.decode("utf-8", "replace").strip().split(",") != list(COLUMNS):
        raise ValueError(f"{p}: expected a run record with columns {','.join(COLUMNS)}")
    notes = []
    if body and not body.endswith(b"\n"):
        cut = body.rfind(b"\n") + 1
        notes.append(
            f"{p}: its last line was cut ({len(body) - cut} bytes without a newline); dropped"
        )
        body = body[:cut]
    n_cols = len(COLUMNS)
    if body.strip():
        try:
            frame = pd.read_csv(
                io.BytesIO(body),
                header=None,
                names=list(COLUMNS),
                dtype=float,
                na_values=[""],
                keep_default_na=False,
                engine="c",
                **_ROUND_TRIP,
            )
        except (ValueError, pd.errors.ParserError) as exc:
            raise ValueError(f"{p}: expected {n_cols} numbers a line ({exc})") from None
        cols = {k: frame[k].to_numpy(float) for k in COLUMNS}
    else:
        cols = {k: np.empty(0) for k in COLUMNS}
    sc = sidecar_path(p)
    meta = json.loads(sc.read_text()) if sc.exists() else {}
    return RecordData(cols, meta, tuple(notes))
