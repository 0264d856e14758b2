"""One writer at a time for an output: two sweeps given the same --out.

A sweep makes its store at ``--out`` (or beside it, ``PATH.partial.zarr``,
to replace an old one) and writes it for seconds to hours. Two sweeps given
the same path at the same time used to both find it free, both make a store
there, the second removing the first's (its own kind of output) and each
then writing chunks into the other's: both said they had succeeded, and
the store held a mixture. Now a sweep or campaign holds an exclusive lock
on ``.NAME.lock`` beside its output (`fcntl.flock`, released by the kernel
when the process ends however it ends, SIGKILL included) from before it
looks at the path until its store is in place; a second one is refused at
once, naming the holder's process id. The lock file is removed when the
lock is let go; one left by a killed sweep is taken over by the next. On a
file system without locks (``flock`` fails otherwise than "held": NFS
without a lock service) the output is written unlocked, as before.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

__all__ = ["OutputBusyError", "lock_path", "output_lock"]


class OutputBusyError(FileExistsError):
    """Another process of this toolkit is writing the output (a usage error: exit 2)."""


def lock_path(path) -> Path:
    """The lock file of the output ``path``: ``.NAME.lock`` in the same folder."""
    p = Path(os.path.abspath(path))
    return p.with_name(f".{p.name}.lock")


@contextlib.contextmanager
def output_lock(path, flag: str = "--out"):
    """Hold the output ``path`` for this process while the body runs.

    Parameters
    ----------
    path : str or Path
        The output (a sweep store or NetCDF file; it need not exist).
    flag : str
        The flag that named it, for the message.

    Raises
    ------
    OutputBusyError
        Another process holds it: ``"--out PATH: another sweep (process N)
        is writing it; ..."``.
    """
    import fcntl

    lock = lock_path(path)
    lock.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    locked = True
    for _ in range(100):  # a lock file removed between our open and our flock: open again
        fd = os.open(lock, flags, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            busy = exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            os.close(fd)
            if not busy:  # a file system without locks (ENOLCK): written unlocked, as before
                locked = False
                break
            raise OutputBusyError(
                f"{flag} {path}: another sweep (process {holder}) is writing it; wait for it "
                f"to end, or choose another {flag}"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:  # pragma: no cover - a lock file replaced a hundred times in a row
        raise OutputBusyError(f"{flag} {path}: its lock {lock} keeps changing; not written")
    if not locked:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        yield None
        return
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield lock
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)
