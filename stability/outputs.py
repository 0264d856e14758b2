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
- `swap_in`: a complete replacement (a file or a folder) takes the place of
  the old output.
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
    "atomic_write_text",
    "atomic_write_json",
    "written_beside",
    "open_exclusive",
    "swap_in",
    "remove_ours",
    "no_space",
    "FolderOutputs",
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
    (or an ``interreality.*`` schema) in its metadata; a report folder whose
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


def check_replace(path, force: bool, flag: str, recognise=None) -> Path:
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
    return p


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


@contextlib.contextmanager
def _into_place(tmp: Path, final: Path):
    """The body writes ``tmp``; then it is renamed over ``final`` and the folder synced.

    On any failure ``tmp`` is removed and ``final`` left as it was; a full disk
    is raised as `no_space` naming ``final``.
    """
    try:
        yield
        os.replace(tmp, final)
    except OSError as exc:
        _unlink_quiet(tmp)
        if exc.errno == errno.ENOSPC:
            raise no_space(final, exc) from exc
        raise
    except BaseException:
        _unlink_quiet(tmp)
        raise
    _fsync_dir(final.parent)


def atomic_write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically: temporary file beside it, fsync, rename.

    A reader sees either the old file or the whole new one, never a cut one;
    a full disk raises `no_space` and leaves no temporary file.

    Returns
    -------
    Path
    """
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_bytes(path, data: bytes) -> Path:
    """`atomic_write_text` for bytes."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(p, keep_suffix=False)
    with _into_place(tmp, p):
        with open_exclusive(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return p


def atomic_write_json(path, obj, indent: int | None = 1) -> Path:
    """Write one JSON object atomically (no NaN or Infinity; they are not JSON)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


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


def swap_in(new, final) -> Path:
    """Put the complete output ``new`` in the place of ``final`` (file or folder).

    ``final`` (if any) is first renamed to ``FINAL.replaced`` beside it, then
    ``new`` is renamed to ``final``, then the old one is removed: at every
    instant either the old or the new output is whole on disk.

    Returns
    -------
    Path
        ``final``.
    """
    new, final = Path(new), Path(final)
    old = final.with_name(final.name + ".replaced")
    if old.exists():
        _unlink_quiet(old)
    had = final.exists() or final.is_symlink()
    if had:
        os.rename(final, old)
    try:
        os.rename(new, final)
    except BaseException:
        if had:
            os.rename(old, final)
        raise
    if had:
        _unlink_quiet(old)
    _fsync_dir(final.parent)
    return final


# -- several outputs in one folder (a report) -------------------------------------------------


class FolderOutputs:
    """Replace the named outputs in a folder, each on its own, only once the new ones are made.

    `begin` moves each existing output among ``names`` into ``FOLDER/.replaced/``
    (the folder's other files are never touched); the job then writes its
    outputs in place; `commit` removes the old ones, `rollback` (the job
    failed) moves the new, partial ones to ``FOLDER/.failed/`` and the old
    ones back. A job killed in between leaves the old outputs whole in
    ``.replaced/``; the next `begin` puts them back first.

    Parameters
    ----------
    folder : str or Path
    names : sequence of str
        The outputs (files or folders) the job writes in ``folder``.
    """

    BACKUP = ".replaced"
    FAILED = ".failed"

    def __init__(self, folder, names):
        self.folder = Path(folder)
        self.names = tuple(names)
        self.backup = self.folder / self.BACKUP
        self.moved: list[str] = []

    def existing(self) -> list[str]:
        """The outputs among ``names`` already in the folder."""
        return [
            n for n in self.names if (self.folder / n).exists() or (self.folder / n).is_symlink()
        ]

    def _restore_interrupted(self) -> None:
        if not self.backup.is_dir():
            return
        for p in sorted(self.backup.iterdir()):
            cur = self.folder / p.name
            if cur.exists() or cur.is_symlink():
                self._to_failed(cur)
            os.rename(p, cur)
        self.backup.rmdir()

    def _to_failed(self, p: Path) -> None:
        failed = self.folder / self.FAILED
        failed.mkdir(exist_ok=True)
        dest = failed / p.name
        if dest.exists() or dest.is_symlink():
            _unlink_quiet(dest)
        os.rename(p, dest)

    def begin(self) -> None:
        """Set the existing outputs aside (restoring those of an interrupted earlier job first)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._restore_interrupted()
        taken = self.existing()
        if taken:
            self.backup.mkdir()
        for n in taken:
            os.rename(self.folder / n, self.backup / n)
            self.moved.append(n)

    def commit(self) -> None:
        """The new outputs are complete: remove the old ones."""
        if self.backup.exists():
            _unlink_quiet(self.backup)
        self.moved = []

    def rollback(self) -> None:
        """The job failed: its outputs go to ``.failed/``, the old ones come back."""
        for n in self.moved:
            cur = self.folder / n
            if cur.exists() or cur.is_symlink():
                self._to_failed(cur)
            os.rename(self.backup / n, cur)
        if self.backup.is_dir():
            self.backup.rmdir()
        self.moved = []
