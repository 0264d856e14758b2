"""Run records: an append-only CSV of samples and a JSON sidecar of metadata.

The one module that writes and reads the format (schema
``interreality.record``, `RECORD_SCHEMA_VERSION`): the rig writes records
(`rig.run`, `rig.loop`), the rig's follower and the calibration's reader
(`ident.io`) read them, so the format lives on the ground floor.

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

Sidecar fields
--------------
schema, schema_version
    "interreality.record", `RECORD_SCHEMA_VERSION` (a sidecar without them
    is version 1).

record, columns
    The CSV's file name; `COLUMNS`.

complete, closed, rows
    See above; rows is the number of samples written.

stopped, message, steps, safe_state, final_drive, final_state, timing
    The run's summary, written at the end.

release_s
    (Free decays.) When the pendulum was let go, on the record's clock t_s
    [s] (`release_time`): the one meaning of the key (a calibration's
    per-decay ``fit_start_s`` is where its fit begins).

theta_start_rad
    (Free decays.) The first angle recorded [rad].

Size: the writer, the reader and the sidecar of one format stay together,
so that the format is defined in one place (the text of a block of lines
lives in `stability._record_text`).
"""

from __future__ import annotations

import errno
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .limits import (
    MAX_INPUT_BYTES,
    complete_length,
    head_stream,
    partial_line_note,
    read_input_text,
)
from .outputs import (
    SIDECAR_KIND,
    atomic_write_json,
    check_replace,
    no_space,
    open_exclusive,
)
from .replacing import swap_in

__all__ = [
    "RECORD_SCHEMA",
    "RECORD_SCHEMA_VERSION",
    "COLUMNS",
    "RunRecord",
    "RecordData",
    "read_record",
    "sidecar_path",
    "partial_record_path",
    "is_record",
    "update_sidecar",
    "read_sidecar",
    "is_record_header",
    "release_time",
]

RECORD_SCHEMA = "interreality.record"
RECORD_SCHEMA_VERSION = 1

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


def is_record_header(names) -> bool:
    """True when a CSV's header names (a sequence of str) are a run record's `COLUMNS`."""
    return [str(n).strip() for n in names] == list(COLUMNS)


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
        if side.is_symlink() or not side.is_file() or side.stat().st_size > MAX_INPUT_BYTES:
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


def format_lines(rows) -> str:
    """CSV lines of many samples at once: the text `RunRecord.append` writes line by line.

    The step index as a whole number, every other field as ``repr`` of the
    float (shortest round-trip form) and empty when None or not finite, as
    `_fmt` does one field at a time; the floats are converted to text in one
    pass over a flat list (``map(repr, ...)``), not field by field.

    Parameters
    ----------
    rows : sequence of tuple
        (n, t, theta, phi, fv, fr, drive, lateness, compute) each; None for an
        empty field.

    Returns
    -------
    str
        The lines, each ending in a newline.
    """
    if not rows:
        return ""
    a = np.array([r[1:] for r in rows], dtype=float)  # None -> NaN
    flat = a.ravel()
    text = list(map(repr, flat.tolist()))
    for k in np.flatnonzero(~np.isfinite(flat)).tolist():
        text[k] = ""
    width = a.shape[1]
    per_row = [text[k : k + width] for k in range(0, len(text), width)]
    lines = [",".join((str(r[0]), *f)) for r, f in zip(rows, per_row, strict=True)]
    return "\n".join(lines) + "\n"


def _write_json_atomic(path: Path, obj: dict, durable: bool = True, exclusive=False) -> None:
    atomic_write_json(path, obj, durable=durable, exclusive=exclusive)


def read_sidecar(csv_path) -> dict:
    """A record's sidecar, read and checked; {} when there is none.

    Raises
    ------
    ValueError
        The sidecar is larger than `stability.outputs.MAX_INPUT_BYTES`, not a
        JSON object, or of another schema or a newer schema version; the
        message names the file.
    """
    side = sidecar_path(csv_path)
    if not side.exists():
        return {}
    text = read_input_text(side, "record sidecar")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"record sidecar: {side}: expected JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"record sidecar: {side}: expected a JSON object")
    schema = meta.get("schema", RECORD_SCHEMA)
    version = meta.get("schema_version", 1)
    if schema != RECORD_SCHEMA or version != RECORD_SCHEMA_VERSION:
        raise ValueError(
            f"record sidecar: {side}: expected schema {RECORD_SCHEMA!r} version "
            f"{RECORD_SCHEMA_VERSION}, found {schema!r} version {version!r}"
        )
    return meta


def update_sidecar(csv_path, extra: dict) -> None:
    """Add fields to a closed record's sidecar (replaced atomically)."""
    side = sidecar_path(csv_path)
    meta = read_sidecar(csv_path)
    meta.update(extra)
    _write_json_atomic(side, meta)


def release_time(t_s, theta_rad, resolution_rad: float | None) -> float | None:
    """When a free decay's pendulum was let go: the sidecar's ``release_s`` [s].

    The last sample before the angle first leaves its starting value by more
    than three encoder counts (``3 resolution_rad``; 3 mrad for a
    continuous angle), on the record's clock ``t_s``. On hardware the
    recording is armed before the hand lets go; a pendulum started displaced
    (a simulated one, or the emulator's ``--theta0``) is released at t = 0.

    Parameters
    ----------
    t_s, theta_rad : array_like, shape (n,)
        The record's ``t_s`` and ``theta_rad`` columns [s], [rad].
    resolution_rad : float or None
        One encoder count [rad]; None for a continuous angle.

    Returns
    -------
    float or None
        None when the angle never moves, or there are fewer than 2 samples.
    """
    th = np.asarray(theta_rad, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if th.size < 2:
        return None
    thr = 3 * (resolution_rad or 1e-3)
    moved = np.nonzero(np.abs(th - th[0]) > thr)[0]
    return None if moved.size == 0 else float(t[max(moved[0] - 1, 0)])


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
    buffer_rows : int
        Lines kept before they are written together (0: each line is
        written and flushed as it comes).

    Notes
    -----
    With ``buffer_rows`` > 0 (runs that are not real time: a fast run lasts
    milliseconds) lines are written ``buffer_rows`` at a time and at `close`,
    without a flush a line; a run killed before then leaves fewer lines and
    its sidecar's ``"complete": false``, so the record is complete or visibly
    incomplete. Such a run's first sidecar is put into place whole but not
    synced to the disk (`stability.outputs.atomic_write_text` with
    ``durable`` false): `close` syncs the CSV, then the final sidecar and the
    folder, so a closed record is on the disk as a real-time one is; a power
    cut during the run itself can leave an empty first sidecar, which the
    reader reports (a process killed cannot).

    The CSV is created with ``O_EXCL | O_NOFOLLOW`` (a planted symbolic
    link is not followed), the sidecar says ``"complete": false`` until
    `close` replaces it atomically, and a full disk raises an `OSError`
    naming the file ("no space left on device writing PATH").
    """

    def __init__(self, path, metadata: dict, *, force: bool = False, buffer_rows: int = 0):
        self.final = Path(path)
        for p in (self.final, sidecar_path(self.final)):
            check_replace(p, force, "--out", is_record, kind=SIDECAR_KIND)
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
                "schema": RECORD_SCHEMA,
                "schema_version": RECORD_SCHEMA_VERSION,
                "record": self.final.name,
                "columns": list(COLUMNS),
                "complete": False,
                "closed": False,
            }
        )
        # a run that is not real time (buffered lines) lasts milliseconds, and `close`
        # syncs the CSV and the final sidecar: its first sidecar is put into place
        # (a process killed leaves it whole) but not synced
        try:  # a new file: never put over another run's that came since the check above
            _write_json_atomic(self.sidecar, self.metadata, not buffer_rows, exclusive=True)
        except FileExistsError:
            raise FileExistsError(
                f"--out {self.sidecar}: appeared while this run was starting (another run "
                "writing the same record?); not replaced"
            ) from None
        try:
            self._f = open_exclusive(self.path, "w", newline="")
        except FileExistsError:
            raise FileExistsError(
                f"--out {self.path}: appeared while opening; not followed"
            ) from None
        self._write(",".join(COLUMNS) + "\n")
        self.rows = 0
        self.closed = False
        self._buffer_rows = max(0, int(buffer_rows))
        self._buf: list = []

    def _write(self, line: str) -> None:
        try:
            self._f.write(line)
            self._f.flush()
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise no_space(self.path, exc) from exc
            raise

    def append(self, n, t, theta, phi, fv, fr, drive, lateness=None, compute=None) -> None:
        """Write one sample line and flush it to the operating system (or buffer it).

        With ``buffer_rows``, the line is kept and written with the others of
        its batch (`flush`), the same text in one write.
        """
        if self._buffer_rows:
            self._buf.append((n, t, theta, phi, fv, fr, drive, lateness, compute))
            self.rows += 1
            if len(self._buf) >= self._buffer_rows:
                self.flush()
            return
        self._write(
            ",".join(_fmt(v) for v in (n, t, theta, phi, fv, fr, drive, lateness, compute)) + "\n"
        )
        self.rows += 1

    def append_columns(self, n0: int, columns) -> None:
        """Write the lines of consecutive steps n0, n0 + 1, ... at once (a fast run's block).

        The same text as `append` of each row (`stability._record_text`,
        tested), without timing fields, written after any buffered lines.

        Parameters
        ----------
        n0 : int
            Step index of the first line.
        columns : sequence of 6 ndarray, each shape (n,)
            t, theta, phi, fv, fr, drive (the arguments of `append`).
        """
        from ._record_text import format_columns

        self.flush()
        self._write_lines(format_columns(n0, columns, empty_after=2), count=True)

    def _write_lines(self, text: str, count: bool = False) -> None:
        """Write ``text`` line by line, so that a full disk cuts the record at a line.

        With ``count``, each line written is counted in ``rows`` (lines
        buffered by `append` were counted there).
        """
        done = 0
        try:
            write = self._f.write
            for line in text.splitlines(keepends=True):
                write(line)
                done += 1
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise no_space(self.path, exc) from exc
            raise
        finally:
            if count:
                self.rows += done

    def flush(self) -> None:
        """Write the buffered lines (`append` with ``buffer_rows``), formatted together.

        Each line goes to the file object as it is (no flush between them), so
        that a full disk cuts the record at a line, as when lines are written
        one by one.
        """
        if not self._buf:
            return
        rows, self._buf = self._buf, []
        self._write_lines(format_lines(rows))

    def close(self, summary: dict) -> None:
        """Close the CSV and replace the sidecar with metadata plus ``summary``.

        A completed run that replaces an older record is then renamed over it.
        """
        if self.closed:
            return
        self.closed = True
        buffered = bool(self._buf)
        try:
            try:
                self.flush()
                self._f.flush()
                os.fsync(self._f.fileno())
            finally:
                self._f.close()
        except OSError as exc:
            if exc.errno != errno.ENOSPC:
                raise
            err = no_space(self.path, exc)
            if buffered:  # the run ended before its lines were written: the sidecar says so
                meta = dict(self.metadata)
                meta.update(summary)
                meta.update({"stopped": "fault", "message": str(err), "closed": True})
                meta["complete"] = False
                try:
                    _write_json_atomic(self.sidecar, meta)
                except OSError:
                    pass
            raise err from exc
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


def _round_trip(pd) -> dict:
    """pandas < 3 parses floats to the nearest bit only when asked (pandas 3 always does)."""
    return {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


def read_record(path) -> RecordData:
    """Read a run record (CSV and its sidecar) into arrays.

    A last line without its newline (a run killed, or a disk that filled,
    while it was written) is dropped, and ``notes`` says so
    (`stability.limits.partial_line_note`).

    Raises
    ------
    ValueError
        The file is not a record (its header is not `COLUMNS`, a field is
        not a number), it is a folder, or its sidecar cannot be read
        (`read_sidecar`).
    """
    import pandas as pd

    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a folder; expected a run record (.csv)")
    length, partial = complete_length(p)
    with open(p, "rb") as f:
        head = f.readline(1 << 16)
    if not head.endswith(b"\n") or not is_record_header(head.decode("utf-8", "replace").split(",")):
        raise ValueError(f"{p}: expected a run record with columns {','.join(COLUMNS)}")
    notes = [partial_line_note(p, length)] if partial else []
    n_cols = len(COLUMNS)
    if length > len(head):
        try:
            with open(p, "rb") as f:
                frame = pd.read_csv(
                    head_stream(f, length),
                    header=None,
                    skiprows=1,
                    names=list(COLUMNS),
                    dtype=float,
                    na_values=[""],
                    keep_default_na=False,
                    engine="c",
                    **_round_trip(pd),
                )
        except (ValueError, pd.errors.ParserError) as exc:
            raise ValueError(f"{p}: expected {n_cols} numbers a line ({exc})") from None
        cols = {k: frame[k].to_numpy(float) for k in COLUMNS}
    else:
        cols = {k: np.empty(0) for k in COLUMNS}
    return RecordData(cols, read_sidecar(p), tuple(notes))
