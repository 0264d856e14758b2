"""The readers of text recordings: delimited columns, and the rig's own records.

Columns chosen by name (from a header line) or by position; the delimiter
found from the first data line; a last line without its line end dropped
(and said in the metadata); groups (runs or packets) in one file split into
one `ident.Recording` each. Read by pandas' C parser (a 1e7-line file in
seconds). A file that starts with the header of the rig's records
(`stability.records`) is read by that format's own reader, and a record
of a coupled run is refused. Called by `ident.read_recording`
(`ident.io`), with the `ident.ReadOptions` of `ident.recording`.
"""

from __future__ import annotations

import io as _io
import math
from pathlib import Path

import numpy as np

from stability.limits import complete_length, head_stream, partial_line_note
from stability.records import is_record_header, read_record

from .recording import ReadOptions, Recording, RecordingError, _finish, _rad_options

__all__: list[str] = []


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
