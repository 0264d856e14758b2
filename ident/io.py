"""Reading free-decay recordings into (t [s], theta [rad]) with validation.

Formats:

* ``csv`` / ``text``: delimited columns (comma, semicolon, tab or white
  space), with a header line of names or none; columns chosen by name or by
  position (INDEX counts from 0); columns other than time, angle and the
  optional per-sample uncertainty are ignored. A single-column angle file
  with ``sample_rate_hz`` needs no time column.
* ``mat``: MATLAB v5 files (scipy.io.loadmat): a variable, a row of it, and
  for a cell array the segments to use (their times from ``time_variable``).
* the rig's own decay records (`rig.record` format), recognised by their
  header; read without importing rig/.

Angles in rad, deg, or encoder counts (with counts per revolution), times
a scale factor. Validation raises `RecordingError` (a ValueError) naming the
file, what was found and what is accepted.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["RecordingError", "ReadOptions", "Recording", "read_recording", "validate"]

RIG_COLUMNS = ("n", "t_s", "theta_rad", "phi_rad", "fv_rad_s2", "fr_rad_s2", "drive_rad")


class RecordingError(ValueError):
    """A recording that cannot be read as a free decay."""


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
        For files without a time column.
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
        Angle resolution when known otherwise (one encoder count).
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
        if self.sample_rate_hz is not None and not self.sample_rate_hz > 0:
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
        The file path (and segment).
    metadata : dict
        What the reader learnt (format, columns used, units, rig sidecar).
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
    return np.asarray(x, dtype=float) * k * opts.angle_scale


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


def _split(line: str) -> list[str]:
    for d in (",", ";", "\t"):
        if d in line:
            return [c.strip() for c in line.split(d)]
    return line.split()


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


def _read_text(path: Path, opts: ReadOptions) -> Recording:
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: expected a text file of columns, found binary data") from exc
    lines = [
        ln
        for ln in text.splitlines()[opts.skip_rows :]
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise RecordingError(f"{path}: no data lines after skipping {opts.skip_rows}")
    first = _split(lines[0])
    header = None
    if not all(_is_number(c) for c in first):
        header = first
        lines = lines[1:]
    if header and tuple(header[: len(RIG_COLUMNS)]) == RIG_COLUMNS:
        return _read_rig(path, opts)
    rows = []
    for k, ln in enumerate(lines):
        parts = _split(ln)
        try:
            rows.append([float(c) if c != "" else math.nan for c in parts])
        except ValueError:
            raise RecordingError(
                f"{path}: line {k + 1 + opts.skip_rows + (1 if header else 0)} "
                f"is not numeric: {ln[:60]!r} (use --skip-rows for header "
                "lines)"
            ) from None
    ncols = min(len(r) for r in rows)
    if max(len(r) for r in rows) != ncols:
        raise RecordingError(f"{path}: rows have different numbers of columns")
    data = np.array(rows)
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
    if ti is None:
        t = np.arange(len(data)) / opts.sample_rate_hz
    else:
        t = data[:, ti]
    theta = _to_rad(data[:, ai], opts)
    sigma = None if si is None else np.abs(_to_rad(data[:, si], opts))
    meta = {
        "format": "text",
        "time_column": ti,
        "angle_column": ai,
        "sigma_column": si,
        "header": header,
        "angle_unit": opts.angle_unit,
        "angle_scale": opts.angle_scale,
    }
    return Recording(t, theta, sigma, _resolution(opts), str(path), meta)


def _read_rig(path: Path, opts: ReadOptions) -> Recording:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    body = [r for r in rows[1:] if len(r) == len(head)]
    ti, ai = head.index("t_s"), head.index("theta_rad")
    t = np.array([float(r[ti]) for r in body])
    theta = np.array([float(r[ai]) for r in body]) * opts.angle_scale
    side = path.with_suffix(".json")
    meta = {"format": "rig", "sidecar": None}
    res = opts.resolution_rad
    if side.exists():
        sc = json.loads(side.read_text())
        meta["sidecar"] = {
            k: sc.get(k) for k in ("kind", "backend", "backend_options", "parameters")
        }
        cpr = (sc.get("backend_options") or {}).get("counts_per_rev")
        if not cpr and sc.get("backend") == "serial":
            cpr = (sc.get("rig") or {}).get("counts_per_rev")  # the device's encoder
        if cpr and res is None:
            res = 2 * math.pi / cpr
    return Recording(t, theta, None, res, str(path), meta)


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
        theta = _to_rad(y[opts.row], opts)
        if tcells[s] is not None:
            t = np.ravel(np.asarray(tcells[s], dtype=float))
        elif dt:
            t = np.arange(theta.size) * dt
        else:
            raise RecordingError(f"{path}: no time variable; give --time-variable or --sample-rate")
        if t.size != theta.size:
            raise RecordingError(f"{path}: segment {s}: {t.size} times for {theta.size} angles")
        meta = {
            "format": "mat",
            "variable": var,
            "time_variable": tvar,
            "row": opts.row,
            "segment": s,
        }
        out.append(Recording(t, theta, None, _resolution(opts), f"{path}[{s}]", meta))
    return out


def read_recording(path, options: ReadOptions | None = None) -> list[Recording]:
    """Read one file into one or more recordings (one per MAT segment).

    Parameters
    ----------
    path : str or Path
    options : ReadOptions, optional

    Returns
    -------
    list of Recording
        Each validated with `validate`.

    Raises
    ------
    RecordingError
        Unreadable or invalid data, with the reason.
    """
    opts = options or ReadOptions()
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    fmt = opts.format
    if fmt == "auto":
        with open(p, "rb") as f:
            head = f.read(128)
        fmt = "mat" if head.startswith(b"MATLAB") or p.suffix.lower() == ".mat" else "text"
    recs = _read_mat(p, opts) if fmt == "mat" else [_read_text(p, opts)]
    return [validate(r) for r in recs]


def validate(rec: Recording, min_samples: int = 20) -> Recording:
    """Check a recording: times, finiteness, samples, clipping, wrap-around.

    Raises
    ------
    RecordingError
    """
    t, th, src = rec.t_s, rec.theta_rad, rec.source
    if t.size < min_samples:
        raise RecordingError(f"{src}: too few samples ({t.size}; expected at least {min_samples})")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(th)):
        bad = int(np.sum(~np.isfinite(t)) + np.sum(~np.isfinite(th)))
        raise RecordingError(f"{src}: {bad} NaN or infinite values (expected finite numbers)")
    dt = np.diff(t)
    if np.any(dt == 0):
        raise RecordingError(
            f"{src}: repeated times at sample {int(np.argmax(dt == 0)) + 1} "
            "(expected strictly increasing times)"
        )
    if np.any(dt < 0):
        raise RecordingError(
            f"{src}: times go backwards at sample "
            f"{int(np.argmax(dt < 0)) + 1} (expected strictly increasing)"
        )
    jumps = np.abs(np.diff(th))
    if np.any(jumps > 1.5 * math.pi):
        k = int(np.argmax(jumps > 1.5 * math.pi))
        raise RecordingError(
            f"{src}: the angle jumps by {jumps[k]:.3g} rad at t = {t[k]:.4g} s "
            "(encoder wrap-around; expected a continuous angle)"
        )
    # clipping: a flat run at the extreme value
    for extreme in (th.max(), th.min()):
        at = np.isclose(th, extreme, rtol=0, atol=1e-12)
        run = _longest_run(at)
        span = th.max() - th.min()
        if run >= max(5, t.size // 50) and span > 0 and _longest_run_is_not_rest(th, at):
            raise RecordingError(
                f"{src}: the angle stays at its extreme {extreme:.4g} for "
                f"{run} samples (clipped or saturated; expected a free swing)"
            )
    return rec


def _longest_run(mask) -> int:
    best = cur = 0
    for v in mask:
        cur = cur + 1 if v else 0
        best = max(best, cur)
    return best


def _longest_run_is_not_rest(th, at) -> bool:
    """A flat run at an extreme is clipping unless the pendulum is at rest there."""
    idx = np.nonzero(at)[0]
    # at rest means the extreme is also where the signal ends up (flat tail)
    return not (idx[-1] == th.size - 1 and np.ptp(th[-max(5, th.size // 20) :]) < 1e-9)
