"""Replacing outputs: a complete new output takes the place of the old one in one step.

- `swap_in`: a file by `os.replace`; a folder (a sweep store, a report's
  figures/) by Linux's renameat2 RENAME_EXCHANGE (`exchange_paths`), so that
  at every instant the path holds the old or the new output, whole; a
  documented fallback where the exchange is not available.
- `FolderOutputs`: a job with several outputs in one folder (a report)
  writes them beside the old ones, in a staging folder, and swaps each in
  once all are complete; a failed or killed job leaves the old ones as
  they were.

The rules of which outputs may be replaced at all are `stability.outputs`.
"""

from __future__ import annotations

import errno
import functools
import json
import os
import platform
import secrets
import sys
from pathlib import Path

from .limits import MAX_INPUT_BYTES
from .outputs import (
    _fsync_dir,
    _json_head,
    _our_temporary,
    _tmp_name,
    _unlink_quiet,
    atomic_write_json,
    atomic_write_text,
    foreign_files,
    no_space,
)

_NO_SPACE = "no space left on device writing "

__all__ = ["RENAME_EXCHANGE", "exchange_paths", "swap_in", "FolderOutputs"]

# -- swapping a complete output into place ------------------------------------------------------

#: renameat2(2) flag: exchange the two paths atomically (Linux >= 3.15; ext4, xfs, btrfs, tmpfs).
RENAME_EXCHANGE = 2
_AT_FDCWD = -100
#: renameat2's system call number, for a C library without the function (glibc < 2.28)
_SYS_RENAMEAT2 = {"x86_64": 316, "aarch64": 276, "riscv64": 276}


@functools.cache
def _renameat2():
    """The C library's ``renameat2(olddirfd, oldpath, newdirfd, newpath, flags)``, or None."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None
    fn = getattr(libc, "renameat2", None)
    if fn is not None:
        fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
        fn.restype = ctypes.c_int
        return fn
    nr, call = _SYS_RENAMEAT2.get(platform.machine()), getattr(libc, "syscall", None)
    if nr is None or call is None:
        return None
    call.restype = ctypes.c_long

    def syscall(olddirfd, oldpath, newdirfd, newpath, flags):
        return call(
            ctypes.c_long(nr),
            ctypes.c_int(olddirfd),
            ctypes.c_char_p(oldpath),
            ctypes.c_int(newdirfd),
            ctypes.c_char_p(newpath),
            ctypes.c_uint(flags),
        )

    return syscall


def exchange_paths(a, b) -> bool:
    """Exchange two existing paths in one atomic step (Linux renameat2, RENAME_EXCHANGE).

    Parameters
    ----------
    a, b : str or Path
        Two paths on the same file system (files or folders, of any kind).

    Returns
    -------
    bool
        True when exchanged; False where the system cannot (no renameat2:
        another system, a Linux older than 3.15, a C library without it; or a
        file system without RENAME_EXCHANGE); nothing is changed then.

    Raises
    ------
    OSError
        Any other failure (a missing path, different file systems).
    """
    fn = _renameat2()
    if fn is None:
        return False
    import ctypes

    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(e, os.strerror(e), str(a), None, str(b))


def _rename(a, b) -> None:  # one step of `swap_in` (the tests interrupt it between steps)
    os.rename(a, b)


def swap_in(new, final) -> Path:
    """Put the complete output ``new`` in the place of ``final`` (a file or a folder).

    - A file over a file (or nothing there): one `os.replace`, atomic.
    - A folder (either side): ``new`` is first renamed to a temporary name
      beside ``final`` (so that a name such as ``PATH.partial.zarr`` never
      holds the old output), then exchanged with ``final`` in one atomic
      step (`exchange_paths`, renameat2 RENAME_EXCHANGE), then the old one,
      now under the temporary name, is removed. At every instant ``final``
      holds either the old or the new output, whole; a process killed
      between the steps leaves at most a temporary ``.NAME.*.tmp`` beside
      it, never mistaken for output.
    - Fallback where the exchange is not available (not Linux, an old
      kernel, a file system without it): ``final`` is renamed aside, the new
      one renamed in, the old one removed; between the two renames (a few
      microseconds) nothing is at ``final``, and a kill exactly there leaves
      the old output whole under ``.FINAL.*.old.tmp`` beside it.

    Returns
    -------
    Path
        ``final``.
    """
    new, final = Path(new), Path(final)
    there = final.exists() or final.is_symlink()
    folder = new.is_dir() or (there and final.is_dir() and not final.is_symlink())
    if not there or not folder:
        os.replace(new, final)
        _fsync_dir(final.parent)
        return final
    hold = _tmp_name(final, keep_suffix=False)
    _rename(new, hold)
    try:
        swapped = exchange_paths(hold, final)
    except BaseException:
        _rename(hold, new)
        raise
    if swapped:
        _fsync_dir(final.parent)
        _unlink_quiet(hold)  # the old output
        return final
    old = final.with_name(hold.name.removesuffix(".tmp") + ".old.tmp")
    _rename(final, old)
    try:
        _rename(hold, final)
    except BaseException:
        _rename(old, final)
        _rename(hold, new)
        raise
    _fsync_dir(final.parent)
    _unlink_quiet(old)
    return final


# -- several outputs in one folder (a report) -------------------------------------------------


def _alive(pid_text: str) -> bool:
    """True when the process of that id (as text) runs on this machine."""
    try:
        pid = int(pid_text)
    except ValueError:
        return False
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: it runs
        return True
    return True


class FolderOutputs:
    """Replace the named outputs of a folder, each on its own, once all the new ones are complete.

    The job writes its new outputs beside the old ones, into a staging
    folder inside the folder, ``FOLDER/.new-outputs.<tag>.tmp/`` (`stage`),
    laid out as the folder itself; the old outputs are not moved while it
    runs. `commit` then swaps each new output into place on its own
    (`swap_in`: one atomic step each, folders too), report.json last, and
    removes the old outputs among ``names`` that the job did not write
    again; the folder's other files are never touched. `discard` (the job
    failed) removes the staging folder: the old outputs are as they were. A
    job killed before `commit` leaves the old outputs whole and its staging
    folder, which the next `begin` in that folder removes; a job killed
    during `commit` (a few milliseconds) leaves every output whole, each the
    old or the new one, and the next `begin` finishes that commit.

    Paths that the job records while it writes in the staging folder name
    the staging folder; `relocate` (objects) and `relocate_files` (the JSON
    files written there: sidecars, store attributes) make them name the
    final place.

    Parameters
    ----------
    folder : str or Path
    names : sequence of str
        The outputs (files or folders) the job writes in ``folder``; the
        last is swapped in last (a report's report.json).
    """

    PREFIX = ".new-outputs."

    def __init__(self, folder, names):
        self.folder = Path(folder)
        self.names = tuple(names)
        self.stage: Path | None = None

    def existing(self) -> list[str]:
        """The outputs among ``names`` already in the folder."""
        return [
            n for n in self.names if (self.folder / n).exists() or (self.folder / n).is_symlink()
        ]

    def stale(self) -> list[Path]:
        """Staging folders of jobs killed before their commit (their process is gone; a
        job still running in the same folder keeps its own)."""
        if not self.folder.is_dir():
            return []
        return sorted(
            p
            for p in self.folder.iterdir()
            if p.name.startswith(self.PREFIX)
            and p.name.endswith(".tmp")
            and p != self.stage
            and not _alive(p.name[len(self.PREFIX) :].split("-", 1)[0])
        )

    def begin(self) -> Path:
        """Clear up after killed jobs, create this job's staging folder; return it.

        A staging folder of a job killed before its commit is removed (the old
        outputs were never moved); one killed during its commit (its marker
        `COMMIT` written: every new output was complete) is finished, so the
        folder holds that whole new report rather than a mixture; an old output
        left beside its place by a killed swap (``.NAME.*.tmp``) is removed.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        for p in self.stale():
            made = self._marker(p)
            if made is None:
                _unlink_quiet(p)  # a symlink is unlinked, never followed
            else:
                self._finish(p, made)
        for n in self.names:
            for q in self.folder.glob(f".{n}.*.tmp"):
                if not _alive(q.name[len(n) + 2 :].split("-", 1)[0]):
                    _unlink_quiet(q)
        tag = f"{os.getpid()}-{secrets.token_hex(4)}"
        self.stage = self.folder / f"{self.PREFIX}{tag}.tmp"
        self.stage.mkdir()
        return self.stage

    #: Written into the staging folder when its commit starts: {"made": [names]}.
    COMMIT = ".commit.json"

    def _marker(self, stage: Path):
        p = stage / self.COMMIT
        if stage.is_symlink() or p.is_symlink() or not p.is_file():
            return None
        d = _json_head(p)
        made = d.get("made") if isinstance(d, dict) else None
        if not (isinstance(made, list) and all(m in self.names for m in made)):
            return None
        return made

    def _finish(self, stage: Path, made: list) -> None:
        """Swap the outputs ``made`` still in ``stage`` into place (the last one last),
        remove the old outputs not written again, then ``stage``."""
        *first, last = made or [None]
        for n in first:
            if (stage / n).exists():
                swap_in(stage / n, self.folder / n)
        for n in self.names:  # an old output the job did not write again (checked ours)
            p = self.folder / n
            if n not in made and (p.exists() or p.is_symlink()) and not foreign_files(p):
                _unlink_quiet(p)
        if last is not None and (stage / last).exists():
            swap_in(stage / last, self.folder / last)
        _unlink_quiet(stage)

    def _pairs(self):
        if self.stage is None:
            return []
        s, f = str(self.stage), str(self.folder)
        pairs = [(s, f)]
        sa, fa = os.path.abspath(s), os.path.abspath(f)
        if sa != s:
            pairs.insert(0, (sa, fa))  # the longer first: "/abs/x/.new..." before "x/.new..."
        return pairs

    def relocate(self, obj):
        """``obj`` with every path into the staging folder made a path into the folder.

        Strings and paths are rewritten, dicts, lists and tuples walked;
        anything else is returned as it is.
        """
        pairs = self._pairs()

        def walk(o):
            if isinstance(o, str):
                for a, b in pairs:
                    o = o.replace(a, b)
                return o
            if isinstance(o, Path):
                return Path(walk(str(o)))
            if isinstance(o, dict):
                return {walk(k) if isinstance(k, str) else k: walk(v) for k, v in o.items()}
            if isinstance(o, list):
                return [walk(v) for v in o]
            if isinstance(o, tuple):
                return tuple(walk(v) for v in o)
            return o

        return walk(obj) if pairs else obj

    def relocate_files(self, limit: int = MAX_INPUT_BYTES) -> int:
        """Rewrite the JSON files under the staging folder that name it (sidecars, Zarr
        metadata: ``*.json``, ``.zattrs``, ``.zmetadata``); returns how many."""
        if self.stage is None:
            return 0
        needles = [a for a, _ in self._pairs()]
        n = 0
        for p in self.stage.rglob("*"):
            if p.is_symlink() or not p.is_file() or _our_temporary(p):
                continue
            if not (p.suffix == ".json" or p.name in (".zattrs", ".zmetadata")):
                continue
            if p.stat().st_size > limit:
                continue
            text = p.read_text(encoding="utf-8")
            if not any(json.dumps(a)[1:-1] in text for a in needles):
                continue
            atomic_write_text(p, json.dumps(self.relocate(json.loads(text)), indent=1) + "\n")
            n += 1
        return n

    def commit(self) -> list[str]:
        """Swap each new output into place, remove the old ones not written again.

        Returns
        -------
        list of str
            The names swapped in.
        """
        if self.stage is None:
            return []
        made = [n for n in self.names if (self.stage / n).exists()]
        atomic_write_json(self.stage / self.COMMIT, {"made": made})
        self._finish(self.stage, made)
        self.stage = None
        return made

    def discard(self, exc: BaseException | None = None) -> None:
        """The job failed: remove what it wrote; the old outputs are as they were.

        ``exc``, a full disk naming a file in the staging folder, is raised as
        `stability.no_space` naming that file's place in the folder.
        """
        where = None
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            where = exc.filename or str(exc.strerror or "").removeprefix(_NO_SPACE)
            where = self.relocate(str(where))
        if self.stage is not None:
            _unlink_quiet(self.stage)
        self.stage = None
        if where is not None:
            raise no_space(where) from exc
