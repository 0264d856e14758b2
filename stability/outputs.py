"""Safe files: outputs that replace only what the toolkit wrote, atomic writes, bounded inputs.

Every floor writes files, so these rules live on the ground floor, once:

- `check_replace`: an existing output is replaced only with ``force`` and
  only when the toolkit wrote it (`written_by_us` recognises its own
  outputs by their metadata: a sweep store's attributes, a JSON file's
  ``software`` or ``schema``, a figure's embedded creator, a record's
  sidecar, a report folder's report.json); anything else is refused with
  one line naming the path (`ForeignOutputError`).
- `atomic_write_text`, `atomic_write_json`, `written_beside`: the new file
  is written to a temporary name in the same folder (created with
  ``O_EXCL | O_NOFOLLOW``: a planted symlink is never followed), flushed,
  fsync'ed and renamed over the target; on any failure the temporary file
  is removed and the old output is untouched. Temporary names start with a
  dot and end in ``.tmp`` (or ``.tmp.EXT``): no reader takes them for output.
- `stability.replacing`: a complete replacement takes the place of the old
  output in one atomic step (`swap_in`), and a job with several outputs in
  one folder (a report) writes them beside the old ones (`FolderOutputs`).
- `no_space`: a full disk as one `OSError` naming the file ("no space left
  on device writing PATH").

Bounded inputs, complete lines of files still being written, and planned
memory are `stability.limits`.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
from pathlib import Path

from .limits import (
    MAX_INPUT_BYTES,
    complete_length,  # noqa: F401  the partial-line rule, also importable from here
    head_stream,  # noqa: F401
    partial_line_note,  # noqa: F401
)

__all__ = [
    "ForeignOutputError",
    "written_by_us",
    "foreign_files",
    "is_our_store",
    "check_replace",
    "json_kind",
    "SIDECAR_KIND",
    "check_apart",
    "same_path",
    "record_sidecar",
    "atomic_write_text",
    "atomic_write_json",
    "written_beside",
    "open_exclusive",
    "remove_ours",
    "no_space",
]

_MARK = b"interreality"
_SNIFF = 1 << 16  # bytes looked at for a figure's embedded creator


class ForeignOutputError(ValueError):
    """An output path holds something the toolkit did not write (exit status 2)."""


# -- recognising our own outputs --------------------------------------------------------------


def _json_head(path: Path, limit: int = MAX_INPUT_BYTES):
    try:
        if path.stat().st_size > limit:
            return None
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _ours_json(d) -> bool:
    if not isinstance(d, dict):
        return False
    if d.get("software") == "interreality":
        return True
    if str(d.get("schema", "")).startswith("interreality."):
        return True
    prov = d.get("provenance")
    return isinstance(prov, dict) and prov.get("software") == "interreality"


def _ours_store(path: Path) -> bool:
    """A Zarr store (v3 zarr.json or v2 .zattrs) whose attributes carry software = interreality."""
    v3 = _json_head(path / "zarr.json")
    if isinstance(v3, dict) and _ours_json(v3.get("attributes")):
        return True
    return _ours_json(_json_head(path / ".zattrs"))


def is_our_store(path) -> bool:
    """True when ``path`` is a Zarr store this toolkit wrote, or an empty folder."""
    p = Path(path)
    if p.is_symlink() or not p.is_dir():
        return False
    return not any(p.iterdir()) or _ours_store(p)


def _ours_file(path: Path) -> bool:
    ext = path.suffix.lower()
    if ext == ".json":
        return _ours_json(_json_head(path))
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(_SNIFF)
            tail = b""
            if ext == ".pdf" and size > _SNIFF:  # the info dictionary is at the end
                f.seek(max(0, size - _SNIFF))
                tail = f.read(_SNIFF)
    except OSError:
        return False
    if ext in (".png", ".svg", ".pdf", ".html", ".toml", ".nc"):
        return _MARK in head or _MARK in tail
    if ext == ".jsonl":  # a journal (an adaptive campaign's): its first line says whose
        try:
            return _ours_json(json.loads(head.split(b"\n", 1)[0]))
        except ValueError:
            return False
    if ext in (".csv", ".txt"):
        first = head.split(b"\n", 1)[0]
        if first.startswith(b"#") and _MARK in first:  # a provenance header line
            return True
        side = _json_head(path.with_suffix(".json"))  # a record's sidecar
        return _ours_json(side) and side.get("record") == path.name
    return False


def written_by_us(path) -> bool:
    """True when ``path`` is an output this toolkit wrote (or holds nothing to lose).

    Recognised: a Zarr store or JSON file with ``software = "interreality"``
    (or an ``interreality.*`` schema) in its metadata, a JSON-lines journal
    whose first line says so; a report folder whose
    report.json is ours; a figure (PNG, SVG, PDF), HTML page, rig file or
    NetCDF file carrying the toolkit's name in its metadata; a CSV whose
    first line is a provenance header, or a record whose sidecar names it.
    An empty file or an empty folder is replaceable (nothing is lost). A
    symbolic link is never ours.
    """
    p = Path(path)
    if p.is_symlink():
        return False
    if p.is_dir():
        if not any(p.iterdir()):
            return True
        return _ours_store(p) or _ours_json(_json_head(p / "report.json"))
    if p.is_file():
        return p.stat().st_size == 0 or _ours_file(p)
    return False


def _our_temporary(p: Path) -> bool:
    """A temporary file or folder of `atomic_write_text` / `written_beside` / a store's creation."""
    return p.name.startswith(".") and ".tmp" in p.name


def foreign_files(path) -> list[Path]:
    """Files under ``path`` that this toolkit did not write (empty: all of it is ours).

    A folder is walked: a Zarr store of ours counts as one output, a record's
    CSV is ours through its sidecar, a temporary file of ours by its name.
    A symbolic link is never ours.
    """
    p = Path(path)
    if p.is_symlink():
        return [p]
    if p.is_dir():
        if _ours_store(p):
            return []
        out: list[Path] = []
        for c in sorted(p.iterdir()):
            out += foreign_files(c)
        return out
    if p.is_file():
        return [] if (written_by_us(p) or _our_temporary(p)) else [p]
    return [p] if p.exists() else []


#: The kind of a record's sidecar (its schema; `json_kind` gives it to older sidecars too).
SIDECAR_KIND = "interreality.record"


def json_kind(path) -> str | None:
    """The kind of a JSON output of ours: its ``schema`` ("interreality.calibration",
    "interreality.report"), `SIDECAR_KIND` for a record's sidecar, else None."""
    d = _json_head(Path(path))
    if not (isinstance(d, dict) and _ours_json(d)):
        return None
    if isinstance(d.get("schema"), str):
        return d["schema"]
    return SIDECAR_KIND if "record" in d else None


def check_replace(path, force: bool, flag: str, recognise=None, kind=None) -> Path:
    """Allow writing ``path``: new, or (with ``force``) an output this toolkit wrote.

    Parameters
    ----------
    path : str or Path
    force : bool
        The user's --force.
    flag : str
        The flag that named the path ("--out"), for the message.
    recognise : callable, optional
        ``recognise(path) -> bool`` for outputs `written_by_us` does not know.
    kind : str, optional
        What is written (a `json_kind`): a JSON output of ours of another
        kind is not replaced (``calibrate --out proj/report.json --force``).

    Returns
    -------
    Path

    Raises
    ------
    FileExistsError
        ``path`` exists and ``force`` is not set.
    ForeignOutputError
        ``path`` exists and was not written by this toolkit.
    """
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return p
    if not force:
        raise FileExistsError(f"{flag} {p}: exists; pass --force to replace it")
    if not (written_by_us(p) or (recognise is not None and recognise(p))):
        raise ForeignOutputError(
            f"{flag} {p}: not an output of interreality; --force replaces only what "
            "interreality wrote, so it is left as it is"
        )
    found = json_kind(p) if kind is not None and p.is_file() else None
    if found is not None and found != kind:
        raise ForeignOutputError(
            f"{flag} {p}: holds {found}, not {kind}; --force replaces an output only with "
            "one of its kind, so it is left as it is"
        )
    return p


def same_path(a, b) -> bool:
    """True when ``a`` and ``b`` name one file: the same path once resolved, or a hard link."""
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        return os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def record_sidecar(path) -> Path | None:
    """The sidecar (metadata) of a record ``NAME.csv``: ``NAME.json``; None for other files."""
    p = Path(path)
    return p.with_suffix(".json") if p.suffix.lower() == ".csv" else None


def check_apart(outputs, inputs) -> None:
    """Refuse an output that would overwrite an input of the same command.

    Parameters
    ----------
    outputs, inputs : sequence of (str, path)
        The flag and the path of each output and input (a record ``X.csv``
        stands for its sidecar ``X.json`` too: it is written beside an
        output record and read beside an input one). An output that is a
        folder replaced whole (a sweep store) also covers what lies inside it.

    Raises
    ------
    ValueError
        One line naming both flags and the path.
    """
    ins = []
    for flag, p in inputs:
        ins.append((f"{flag} {p}", Path(p)))
        side = record_sidecar(p)
        if side is not None:
            ins.append((f"the sidecar of {flag} {p}", side))
    outputs = list(outputs)
    for k, (oflag, o) in enumerate(outputs):
        for oflag2, o2 in outputs[:k]:
            if same_path(o, o2):
                raise ValueError(
                    f"{oflag} {o}: is also {oflag2} {o2}; expected a separate file for each output"
                )
    for oflag, o in outputs:
        outs = [(f"{oflag} {o}:", Path(o))]
        side = record_sidecar(o) if oflag == "--out" else None
        if side is not None:
            outs.append((f"--out {o}: its sidecar {side}", side))
        for olabel, op in outs:
            for ilabel, ip in ins:
                inside = op.is_dir() and not op.is_symlink() and _within(ip, op)
                if same_path(op, ip) or inside:
                    raise ValueError(
                        f"{olabel} {'holds' if inside and not same_path(op, ip) else 'is also'} "
                        f"{ilabel}; an output never overwrites an input of the same command"
                    )


def _within(path, folder) -> bool:
    try:
        Path(os.path.realpath(path)).relative_to(os.path.realpath(folder))
    except ValueError:
        return False
    return True


# -- atomic writes ----------------------------------------------------------------------------


def no_space(path, exc: OSError | None = None) -> OSError:
    """The error of a full disk, naming the file: "no space left on device writing PATH"."""
    err = OSError(errno.ENOSPC, f"no space left on device writing {path}")
    err.filename = str(path)
    if exc is not None:
        err.__cause__ = exc
    return err


def open_exclusive(path, mode: str = "w", **kw):
    """Open a new file for writing without following a symlink (O_CREAT | O_EXCL | O_NOFOLLOW).

    Raises
    ------
    FileExistsError
        Something (a file, a planted symlink) is already there.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    if "a" in mode:
        flags |= os.O_APPEND
    fd = os.open(path, flags, 0o644)
    try:
        return os.fdopen(fd, mode, **kw)
    except Exception:
        os.close(fd)
        raise


def _tmp_name(path: Path, keep_suffix: bool) -> Path:
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tail = f".tmp{path.suffix}" if keep_suffix else ".tmp"
    return path.with_name(f".{path.name}.{tag}{tail}")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _unlink_quiet(p: Path) -> None:
    with contextlib.suppress(OSError):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _link_new(tmp: Path, final: Path) -> None:
    """``tmp`` becomes ``final``, which must not exist (`FileExistsError` if it does).

    A hard link, which fails if ``final`` exists however recently it came;
    on a file system without hard links (FAT, some network mounts) a check
    and a rename, which leave a window of microseconds.
    """
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
            raise
        if final.exists() or final.is_symlink():
            raise FileExistsError(errno.EEXIST, "File exists", str(final)) from None
        os.replace(tmp, final)
        return
    os.unlink(tmp)


@contextlib.contextmanager
def _into_place(tmp: Path, final: Path, durable: bool = True, exclusive: bool = False):
    """The body writes ``tmp``; then it is renamed over ``final`` and the folder synced.

    On any failure ``tmp`` is removed and ``final`` left as it was; a full disk
    is raised as `no_space` naming ``final``. With ``durable`` false the
    folder is not synced. With ``exclusive`` ``tmp`` is linked as ``final``
    instead, which fails (`FileExistsError`) if something is there, however
    recently it came: a new file never replaces another process's.
    """
    try:
        yield
        if exclusive:
            _link_new(tmp, final)
        else:
            os.replace(tmp, final)
    except OSError as exc:
        _unlink_quiet(tmp)
        if exc.errno == errno.ENOSPC:
            raise no_space(final, exc) from exc
        raise
    except BaseException:
        _unlink_quiet(tmp)
        raise
    if durable:
        _fsync_dir(final.parent)


def atomic_write_text(
    path, text: str, encoding: str = "utf-8", durable: bool = True, exclusive: bool = False
) -> Path:
    """Write ``text`` to ``path`` atomically: temporary file beside it, fsync, rename.

    A reader sees either the old file or the whole new one, never a cut one;
    a full disk raises `no_space` and leaves no temporary file.

    Parameters
    ----------
    path : str or Path
    text : str
    encoding : str
    durable : bool
        Sync the file before the rename and its folder after it (the file is
        then on the disk when the call returns, through a power cut). False:
        the rename alone, atomic for every other process (a process killed
        at any point leaves the old file or the new one) but not through a
        power cut, which can leave the file empty; for a file that a
        durable write replaces milliseconds later.
    exclusive : bool
        A new file: `FileExistsError` if ``path`` exists when the whole file
        is put there (linked, not renamed), so that two writers never replace
        each other's.

    Returns
    -------
    Path
    """
    return atomic_write_bytes(path, text.encode(encoding), durable=durable, exclusive=exclusive)


def atomic_write_bytes(path, data: bytes, durable: bool = True, exclusive: bool = False) -> Path:
    """`atomic_write_text` for bytes."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(p, keep_suffix=False)
    with _into_place(tmp, p, durable, exclusive):
        with open_exclusive(tmp, "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
    return p


def atomic_write_json(
    path, obj, indent: int | None = 1, durable: bool = True, exclusive: bool = False
) -> Path:
    """Write one JSON object atomically (no NaN or Infinity; they are not JSON).

    ``durable`` and ``exclusive`` as in `atomic_write_text`.
    """
    text = json.dumps(obj, indent=indent, allow_nan=False) + "\n"
    return atomic_write_text(path, text, durable=durable, exclusive=exclusive)


@contextlib.contextmanager
def written_beside(path):
    """A temporary path beside ``path`` (same suffix) that becomes ``path`` on success.

    For writers that take a path (matplotlib's savefig, NetCDF): the body
    writes the yielded path; when it returns, the file is fsync'ed and
    renamed over ``path``; when it raises, the temporary file is removed and
    ``path`` is untouched.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(p, keep_suffix=True)
    open_exclusive(tmp, "wb").close()  # claim the name; no symlink followed
    with _into_place(tmp, p):
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())


def remove_ours(path) -> None:
    """Remove an output this toolkit wrote (file or folder); refuse anything else."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return
    if not written_by_us(p):
        raise ForeignOutputError(f"{p}: not an output of interreality; not removed")
    _unlink_quiet(p) if p.is_dir() else p.unlink()
