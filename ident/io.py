"""Reading free-decay recordings into (t [s], theta [rad]) with validation.

Formats:

* ``csv`` / ``text``: delimited columns (comma, semicolon, tab or white
  space), with a header line of names or none; columns chosen by name or by
  position (INDEX counts from 0); columns other than time, angle, the
  optional per-sample uncertainty and the optional group column are
  ignored. A single-column angle file with ``sample_rate_hz`` needs no time
  column. Read by pandas' C parser (a 1e7-line file in seconds).
* ``mat``: MATLAB v5 files (scipy.io.loadmat): a variable, a row of it, and
  for a cell array the segments to use (their times from ``time_variable``).
* the rig's own decay records (`stability.records`, the format's one
  reader), recognised by their header. A record of a coupled run (drive not
  zero, or a sidecar of kind ``run``) is refused.

What loggers write, handled here and said in ``Recording.metadata``:

* times in any unit (``time_unit`` s, ms, us, ns, or ``time_scale`` seconds
  per unit); ``start_s``/``stop_s`` select a window (seconds, the file's
  clock after scaling);
* runs or packets in one file (``group_column``, ``groups``): one
  recording per group;
* a last line without its line end (a record cut by a crash, or still being
  written) is dropped, and the metadata says so;
* whole-turn jumps between consecutive samples (an angle wrapped to one
  turn) and whole-turn offsets between packets separated by a gap are
  unwrapped; gaps in time are listed (the estimator predicts across them;
  nothing is interpolated);
* plausibility (`ident.checks.check_plausible`, applied by
  `read_recording`): sample intervals or an oscillation
  frequency that no pendulum has (microseconds read as seconds), and swings
  back and forth through several turns (degrees or counts read as radians)
  are refused with the likely unit and its flag, unless
  ``accept_implausible``.

Validation raises `RecordingError` (a ValueError) naming the file, what was
found and what is accepted.

This module holds `read_recording`, which recognises the format, and the
reader of MAT files; the text readers (delimited columns and the rig's
records) are `ident.read_text`'s, and the options and the result every
reader shares (`ReadOptions`, `Recording`, `RecordingError`) are
`ident.recording`'s (still importable from here).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from stability import limits as _limits

from .read_text import _read_text
from .recording import (  # noqa: F401  (importable from here, as before)
    GAP_FACTOR,
    TIME_UNITS,
    ReadOptions,
    Recording,
    RecordingError,
    _finish,
)

__all__ = ["read_recording"]


def _read_mat(path: Path, opts: ReadOptions) -> list[Recording]:
    from scipy.io import loadmat

    try:
        m = loadmat(path)
    except Exception as exc:
        raise RecordingError(f"{path}: cannot be read as a MATLAB v5 file ({exc})") from exc
    names = [k for k in m if not k.startswith("__")]
    var = opts.variable
    if var is None:
        cands = [k for k in names if m[k].dtype == object or m[k].size > 10]
        if len(cands) != 1:
            raise RecordingError(
                f"{path}: choose the angle variable with --variable (variables: {', '.join(names)})"
            )
        var = cands[0]
    if var not in m:
        raise RecordingError(f"{path}: variable {var!r} not found (variables: {', '.join(names)})")
    tvar = opts.time_variable
    if tvar is None:
        guess = [
            k
            for k in names
            if k.lower().startswith("time")
            and (k[4:].lower() == var[1:].lower() or len(names) <= 3)
        ]
        guess = [g for g in guess if g.lower().endswith(var.split("_")[-1].lower())] or guess
        tvar = guess[0] if guess else None
    a = m[var]
    tt = m[tvar] if tvar else None
    dt = None
    if "dt" in m and np.size(m["dt"]) == 1:
        dt = float(np.ravel(m["dt"])[0])
    if opts.sample_rate_hz:
        dt = 1.0 / opts.sample_rate_hz
    cells = list(np.ravel(a)) if a.dtype == object else [a]
    tcells = list(np.ravel(tt)) if tt is not None and tt.dtype == object else [tt] * len(cells)
    segs = opts.segments if opts.segments is not None else tuple(range(len(cells)))
    out = []
    for s in segs:
        if not 0 <= s < len(cells):
            raise RecordingError(
                f"{path}: segment {s} does not exist (expected 0..{len(cells) - 1})"
            )
        y = np.atleast_2d(np.asarray(cells[s], dtype=float))
        if y.shape[0] > y.shape[1]:
            y = y.T
        if not 0 <= opts.row < y.shape[0]:
            raise RecordingError(
                f"{path}: row {opts.row} of {var} does not exist (expected 0..{y.shape[0] - 1})"
            )
        if tcells[s] is not None:
            t = np.ravel(np.asarray(tcells[s], dtype=float)) * opts.seconds_per_unit
            spu = opts.seconds_per_unit
        elif dt:
            t = np.arange(y.shape[1]) * dt
            spu = 1.0
        else:
            raise RecordingError(f"{path}: no time variable; give --time-variable or --sample-rate")
        if t.size != y.shape[1]:
            raise RecordingError(f"{path}: segment {s}: {t.size} times for {y.shape[1]} angles")
        meta = {
            "format": "mat",
            "variable": var,
            "time_variable": tvar,
            "row": opts.row,
            "segment": s,
            "seconds_per_time_unit": spu,
            "notes": [],
        }
        out.append(_finish(t, y[opts.row], None, opts, f"{path}[{s}]", meta))
    return out


def read_recording(path, options: ReadOptions | None = None) -> list[Recording]:
    """Read one file into one or more recordings (one per MAT segment or group).

    Parameters
    ----------
    path : str or Path
    options : ReadOptions, optional

    Returns
    -------
    list of Recording
        Each validated with `ident.validate` (whole turns unwrapped, gaps
        listed) and checked with `ident.check_plausible` (`ident.checks`).

    Raises
    ------
    RecordingError
        Unreadable, invalid or implausible data, with the reason.
    """
    opts = options or ReadOptions()
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        kind = "is a folder" if p.is_dir() else "not a regular file (a device, a pipe)"
        raise RecordingError(f"{p}: {kind}; expected a recording file")
    if not os.access(p, os.R_OK):
        raise RecordingError(f"{p}: cannot be read (permission denied)")
    _limits.check_reading_memory(p, str(p))
    fmt = opts.format
    if fmt == "auto":
        with open(p, "rb") as f:
            head = f.read(128)
        fmt = "mat" if head.startswith(b"MATLAB") or p.suffix.lower() == ".mat" else "text"
    from .checks import check_plausible, validate

    recs = _read_mat(p, opts) if fmt == "mat" else _read_text(p, opts)
    out = []
    for r in recs:
        r = validate(r)
        check_plausible(r, accept=opts.accept_implausible)
        out.append(r)
    return out
