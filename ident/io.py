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

The module holds every reader with the one `ReadOptions` they share (about
700 lines): a module per format would repeat the options' handling.
"""

from __future__ import annotations

import io as _io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stability.limits import complete_length, head_stream, partial_line_note
from stability.records import is_record_header, read_record

__all__ = [
    "RecordingError",
    "ReadOptions",
    "Recording",
    "read_recording",
    "TIME_UNITS",
]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
"""Seconds per unit of each ``time_unit``."""

GAP_FACTOR = 3.0
"""A step in time longer than this many median sample intervals is a gap."""


class RecordingError(ValueError):
    """A recording that cannot be read as a free decay."""


def _tuple_or_none(v):
    if v is None:
        return None
    if isinstance(v, (str, int)):
        return (v,)
    return tuple(v)


@dataclass(frozen=True)
class ReadOptions:
    """How to read a recording.

    Parameters
    ----------
    format : {"auto", "csv", "text", "mat"}
    time_column, angle_column, sigma_column : str or int or None
        Column names or 0-based positions. Defaults: a column named like
        time / t / t_s, and one named like theta / angle; else columns 0 and 1.
    angle_unit : {"rad", "deg", "counts"}
    counts_per_rev : int, optional
        Needed for ``angle_unit="counts"``; also sets the resolution.
    sample_rate_hz : float, optional
        For files without a time column [Hz].
    skip_rows : int
        Lines to skip before the data (or the header line).
    angle_scale : float
        Multiplies the angle after unit conversion.
    variable, time_variable : str, optional
        MAT file variables (angle, time).
    row : int
        Row of a MAT array (or of each cell) holding the angle.
    segments : tuple of int, optional
        Cells of a MAT cell array to use (default all).
    resolution_rad : float, optional
        Angle resolution when known otherwise (one encoder count) [rad].
    time_unit : {"s", "ms", "us", "ns"}
        Unit of the time column (`TIME_UNITS`).
    time_scale : float, optional
        Seconds per unit of the time column, for any other unit (overrides
        ``time_unit``).
    group_column : str or int, optional
        A column naming the run or packet of each line: one recording per
        group (in order of first appearance).
    groups : tuple of str, optional
        The groups to use (their values as written in the file); default all.
    start_s, stop_s : float, optional
        Keep only samples with start_s <= t <= stop_s [s, the file's clock
        after scaling].
    accept_implausible : bool
        Fit even when `check_plausible` finds the data implausible (the
        finding is kept as a warning).
    """

    format: str = "auto"
    time_column: str | int | None = None
    angle_column: str | int | None = None
    sigma_column: str | int | None = None
    angle_unit: str = "rad"
    counts_per_rev: int | None = None
    sample_rate_hz: float | None = None
    skip_rows: int = 0
    angle_scale: float = 1.0
    variable: str | None = None
    time_variable: str | None = None
    row: int = 0
    segments: tuple | None = None
    resolution_rad: float | None = None
    time_unit: str = "s"
    time_scale: float | None = None
    group_column: str | int | None = None
    groups: tuple | None = None
    start_s: float | None = None
    stop_s: float | None = None
    accept_implausible: bool = False

    def __post_init__(self):
        if self.format not in ("auto", "csv", "text", "mat"):
            raise RecordingError(f"format: expected auto, csv, text or mat, found {self.format!r}")
        if self.angle_unit not in ("rad", "deg", "counts"):
            raise RecordingError(
                f"angle-unit: expected rad, deg or counts, found {self.angle_unit!r}"
            )
        if self.angle_unit == "counts" and not self.counts_per_rev:
            raise RecordingError(
                "counts-per-rev: expected a whole number > 0 with --angle-unit counts, found none"
            )
        if self.counts_per_rev is not None and self.counts_per_rev <= 0:
            raise RecordingError(
                f"counts-per-rev: expected a whole number > 0, found {self.counts_per_rev!r}"
            )
        if self.sample_rate_hz is not None and not (
            math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0
        ):
            raise RecordingError(
                f"sample-rate: expected a number > 0, found {self.sample_rate_hz!r}"
            )
        if not (math.isfinite(self.angle_scale) and self.angle_scale != 0):
            raise RecordingError(
                f"angle-scale: expected a non-zero number, found {self.angle_scale!r}"
            )
        if self.skip_rows < 0:
            raise RecordingError(
                f"skip-rows: expected a whole number >= 0, found {self.skip_rows!r}"
            )
        if self.time_unit not in TIME_UNITS:
            raise RecordingError(
                f"time-unit: expected one of {', '.join(TIME_UNITS)}, found {self.time_unit!r}"
            )
        if self.time_scale is not None and not (
            math.isfinite(self.time_scale) and self.time_scale > 0
        ):
            raise RecordingError(
                f"time-scale: expected seconds per unit, a number > 0, found {self.time_scale!r}"
            )
        for name in ("start_s", "stop_s"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise RecordingError(f"{name[:-2]}: expected a finite time in seconds, found {v!r}")
        if self.start_s is not None and self.stop_s is not None and self.stop_s <= self.start_s:
            raise RecordingError(
                f"stop: expected a time after --start {self.start_s!r} s, found {self.stop_s!r}"
            )
        object.__setattr__(self, "groups", _tuple_or_none(self.groups))
        if self.groups is not None:
            object.__setattr__(self, "groups", tuple(str(g) for g in self.groups))
            if self.group_column is None:
                raise RecordingError("groups: expected --group-column NAME with --groups")

    @property
    def seconds_per_unit(self) -> float:
        """Seconds per unit of the time column."""
        return float(self.time_scale) if self.time_scale is not None else TIME_UNITS[self.time_unit]


@dataclass(frozen=True)
class Recording:
    """A free decay as read.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Sample times [s], strictly increasing.
    theta_rad : ndarray, shape (n,)
        Angle [rad] (any zero; the offset is estimated later).
    sigma_rad : ndarray or None
        Per-sample standard uncertainty [rad], if given.
    resolution_rad : float or None
        Angle resolution (one count) [rad], if known.
    source : str
        The file path (and segment or group).
    metadata : dict
        What the reader learnt and did (format, columns used, units, time
        scale, window, group, partial last line, unwrapping, gaps, rig
        sidecar); ``notes`` lists it in words.
    """

    t_s: np.ndarray
    theta_rad: np.ndarray
    sigma_rad: np.ndarray | None
    resolution_rad: float | None
    source: str
    metadata: dict = field(default_factory=dict)


_UNIT = {"rad": 1.0, "deg": math.pi / 180.0}


def _to_rad(x, opts: ReadOptions):
    if opts.angle_unit == "counts":
        k = 2 * math.pi / opts.counts_per_rev
    else:
        k = _UNIT[opts.angle_unit]
    return np.asarray(x, dtype=float) * (k * opts.angle_scale)


def _resolution(opts: ReadOptions):
    if opts.resolution_rad:
        return float(opts.resolution_rad)
    if opts.counts_per_rev:
        return 2 * math.pi / opts.counts_per_rev * abs(opts.angle_scale)
    return None


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _delimiter(line: str):
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return None


def _split(line: str, delim) -> list[str]:
    if delim is None:
        return line.split()
    return [c.strip() for c in line.split(delim)]


def _pick(name, spec, header, ncols, defaults, path):
    if spec is None:
        if header:
            low = [h.lower() for h in header]
            for cand in defaults:
                if cand in low:
                    return low.index(cand)
        return None
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        i = int(spec)
        if not 0 <= i < ncols:
            raise RecordingError(
                f"{path}: {name} column {i} does not exist (expected 0..{ncols - 1})"
            )
        return i
    if not header or spec not in header:
        have = ", ".join(header) if header else "no header"
        raise RecordingError(f"{path}: {name} column {spec!r} not found (columns: {have})")
    return header.index(spec)


def _first_lines(path: Path, limit: int, skip: int, nmax: int = 2):
    """The first ``nmax`` data lines after ``skip`` lines, and the physical line of each."""
    out = []
    with open(path, "rb") as f:
        text = _io.TextIOWrapper(head_stream(f, limit), errors="strict")
        try:
            for k, ln in enumerate(text):
                if k < skip:
                    continue
                if ln.strip() and not ln.lstrip().startswith("#"):
                    out.append((k, ln.rstrip("\r\n")))
                    if len(out) >= nmax:
                        break
        except UnicodeDecodeError as exc:
            raise RecordingError(
                f"{path}: expected a text file of columns, found binary data"
            ) from exc
    return out


def _bad_line(path: Path, limit: int, first_data: int, delim, ncols: int):
    """Locate the first line that is not numbers (error path only)."""
    with open(path, "rb") as f:
        text = _io.TextIOWrapper(head_stream(f, limit), errors="replace")
        for k, ln in enumerate(text):
            if k < first_data or not ln.strip() or ln.lstrip().startswith("#"):
                continue
            parts = _split(ln.rstrip("\r\n"), delim)
            if len(parts) != ncols:
                return k + 1, ln.strip(), "columns"
            for c in parts:
                if c != "" and not _is_number(c):
                    return k + 1, ln.strip(), "numeric"
    return None, None, None


def _read_text(path: Path, opts: ReadOptions) -> list[Recording]:
    import pandas as pd

    limit, partial = complete_length(path)
    lines = _first_lines(path, limit, opts.skip_rows)
    if not lines:
        if partial:
            raise RecordingError(f"{path}: no complete data line (the only line has no line end)")
        raise RecordingError(f"{path}: no data lines after skipping {opts.skip_rows}")
    delim = _delimiter(lines[0][1])
    first = _split(lines[0][1], delim)
    header = None
    first_data = lines[0][0]
    if not all(_is_number(c) for c in first):
        header = first
        if len(lines) < 2:
            raise RecordingError(
                f"{path}: a header ({', '.join(first)[:60]}) and no data lines "
                "(expected lines of numbers below it)"
            )
        first_data = lines[1][0]
    if header and is_record_header(header):
        return [_read_rig(path, opts)]
    ncols = len(header) if header else len(_split(lines[0][1], delim))
    ti = _pick("time", opts.time_column, header, ncols, ("time", "t", "t_s", "time_s"), path)
    ai = _pick(
        "angle",
        opts.angle_column,
        header,
        ncols,
        ("theta", "theta_rad", "angle", "angle_rad", "phi"),
        path,
    )
    si = _pick("sigma", opts.sigma_column, header, ncols, (), path)
    gi = _pick("group", opts.group_column, header, ncols, (), path)
    if opts.group_column is not None and gi is None:
        raise RecordingError(f"{path}: group column {opts.group_column!r} not found")
    if opts.sample_rate_hz is not None and opts.time_column is None:
        ti = None
        if ai is None:
            ai = 0 if ncols == 1 else 1
    elif ti is None and ai is None:
        if ncols == 1:
            raise RecordingError(f"{path}: one column and no time; give --sample-rate HZ")
        ti, ai = 0, 1
    elif ai is None:
        ai = 1 if ti == 0 else 0
    elif ti is None:
        if ncols == 1:
            raise RecordingError(f"{path}: one column and no time; give --sample-rate HZ")
        ti = 0 if ai != 0 else 1
    use = sorted({c for c in (ti, ai, si, gi) if c is not None})
    sep = r"\s+" if delim is None else delim
    dtypes = {c: (str if c == gi else np.float64) for c in use}
    try:
        with open(path, "rb") as f:
            df = pd.read_csv(
                head_stream(f, limit),
                sep=sep,
                header=None,
                skiprows=first_data,
                usecols=use,
                dtype=dtypes,
                comment="#",
                skip_blank_lines=True,
                skipinitialspace=delim is not None,
                engine="c",
                na_filter=True,
            )
    except (ValueError, pd.errors.ParserError) as exc:
        line, text, why = _bad_line(path, limit, first_data, delim, ncols)
        if why == "numeric":
            raise RecordingError(
                f"{path}: line {line} is not numeric: {text[:60]!r} (use --skip-rows for "
                "header lines)"
            ) from None
        if why == "columns":
            raise RecordingError(
                f"{path}: rows have different numbers of columns (line {line}: {text[:60]!r}; "
                f"expected {ncols})"
            ) from None
        raise RecordingError(f"{path}: cannot be read as columns of numbers ({exc})") from exc
    if len(df) == 0:
        raise RecordingError(f"{path}: no data lines (expected lines of numbers)")
    meta = {
        "format": "text",
        "time_column": ti,
        "angle_column": ai,
        "sigma_column": si,
        "group_column": gi,
        "header": header,
        "angle_unit": opts.angle_unit,
        "angle_scale": opts.angle_scale,
        "partial_last_line_dropped": partial,
        "notes": [],
    }
    if partial:
        meta["notes"].append(partial_line_note(path, limit))
    theta_all = df[ai].to_numpy(np.float64)
    if ti is None:
        t_all = np.arange(len(df)) / opts.sample_rate_hz
        meta["time_source"] = f"sample rate {opts.sample_rate_hz:g} Hz"
    else:
        t_all = df[ti].to_numpy(np.float64)
        if opts.seconds_per_unit != 1.0:
            t_all = t_all * opts.seconds_per_unit
        meta["time_source"] = f"column {ti}"
    meta["seconds_per_time_unit"] = 1.0 if ti is None else opts.seconds_per_unit
    sig_all = None if si is None else df[si].to_numpy(np.float64)
    labels_col = None if gi is None else df[gi]
    del df
    if gi is None:
        return [_finish(t_all, theta_all, sig_all, opts, str(path), meta)]
    labels = labels_col.astype(str).str.strip().to_numpy()
    codes, uniq = pd.factorize(labels, sort=False)
    names = [str(u) for u in uniq]
    want = opts.groups if opts.groups is not None else tuple(names)
    missing = [g for g in want if g not in names]
    if missing:
        raise RecordingError(
            f"{path}: group {missing[0]!r} not found in column {opts.group_column!r} "
            f"(groups: {', '.join(names[:20])}{' ...' if len(names) > 20 else ''})"
        )
    out = []
    for g in want:
        sel = codes == names.index(g)
        m = dict(meta, group=g, notes=list(meta["notes"]))
        out.append(
            _finish(
                t_all[sel],
                theta_all[sel],
                None if sig_all is None else sig_all[sel],
                opts,
                f"{path}[{opts.group_column}={g}]",
                m,
            )
        )
    return out


def _finish(t, theta_raw, sig_raw, opts: ReadOptions, source: str, meta: dict) -> Recording:
    """Units, window; angle and sigma converted (the raw angle kept for plausibility)."""
    if opts.start_s is not None or opts.stop_s is not None:
        lo = -np.inf if opts.start_s is None else opts.start_s
        hi = np.inf if opts.stop_s is None else opts.stop_s
        sel = (t >= lo) & (t <= hi)
        if not np.any(sel):
            raise RecordingError(
                f"{source}: no samples between --start {opts.start_s} and --stop "
                f"{opts.stop_s} s (the times run from {np.nanmin(t):.6g} to {np.nanmax(t):.6g} s)"
            )
        t, theta_raw = t[sel], theta_raw[sel]
        sig_raw = None if sig_raw is None else sig_raw[sel]
        meta["window_s"] = [opts.start_s, opts.stop_s]
        meta["notes"].append(f"window {opts.start_s} to {opts.stop_s} s")
    theta = _to_rad(theta_raw, opts)
    sigma = None if sig_raw is None else np.abs(_to_rad(sig_raw, opts))
    meta["raw_angle_per_rad"] = 1.0 / (_to_rad(1.0, opts).item())
    return Recording(t, theta, sigma, _resolution(opts), source, meta)


def _read_rig(path: Path, opts: ReadOptions) -> Recording:
    """A free-decay record of the rig, read by the format's own reader (`stability.records`)."""
    try:
        rd = read_record(path)
    except ValueError as exc:
        raise RecordingError(f"{path}: a run record that cannot be read ({exc})") from exc
    t = rd["t_s"]
    theta = rd["theta_rad"] * opts.angle_scale
    drive = rd["drive_rad"]
    partial = bool(rd.notes)
    meta = {"format": "rig", "sidecar": None, "partial_last_line_dropped": partial, "notes": []}
    meta["notes"] += list(rd.notes)
    res = opts.resolution_rad
    kind = None
    sc = rd.metadata
    if sc:
        meta["sidecar"] = {
            k: sc.get(k)
            for k in ("kind", "backend", "backend_options", "parameters", "complete", "release_s")
        }
        kind = sc.get("kind")
        if sc.get("complete") is False:
            meta["notes"].append("the sidecar says complete: false (the run did not close)")
        cpr = (sc.get("backend_options") or {}).get("counts_per_rev")
        if not cpr and sc.get("backend") == "serial":
            cpr = (sc.get("rig") or {}).get("counts_per_rev")  # the device's encoder
        if cpr and res is None:
            res = 2 * math.pi / cpr
    dmax = float(np.nanmax(np.abs(drive))) if np.any(np.isfinite(drive)) else 0.0
    if kind == "run" or dmax > 0:
        what = f"drive up to {dmax:.3g} rad" if dmax > 0 else "its sidecar says kind 'run'"
        raise RecordingError(
            f"{path}: a record of a coupled run ({what}), not a free decay; calibrate "
            "takes a free decay with zero drive (interreality record-decay)"
        )
    meta["seconds_per_time_unit"] = 1.0
    meta["raw_angle_per_rad"] = 1.0 / opts.angle_scale
    if opts.start_s is not None or opts.stop_s is not None:
        rec = _finish(t, theta / opts.angle_scale, None, _rad_options(opts), str(path), meta)
        return Recording(rec.t_s, rec.theta_rad, None, res, str(path), rec.metadata)
    return Recording(t, theta, None, res, str(path), meta)


def _rad_options(opts: ReadOptions) -> ReadOptions:
    """The options with the angle unit set to radians (records are in rad)."""
    from dataclasses import replace

    return replace(opts, angle_unit="rad", counts_per_rev=None)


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
    if p.is_dir():
        raise RecordingError(f"{p}: is a folder; expected a recording file")
    if not os.access(p, os.R_OK):
        raise RecordingError(f"{p}: cannot be read (permission denied)")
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
