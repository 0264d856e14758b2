"""Follow a growing run record from another thread or process.

A run record (`rig.record`) is an append-only CSV, one line per loop step,
flushed as each step ends, and a JSON sidecar replaced atomically: once
before the first sample (``"closed": false``) and once when the run ends,
after the CSV has been synced (``"closed": true``, with the summary). A
`RecordFollower` reads what has been appended since its last call, returns
only whole lines (a line still being written is kept until its newline
arrives) and says when the sidecar reports the run closed::

    follower = RecordFollower("runs/run.csv")
    while not follower.closed:
        rows = follower.poll()          # dict of column name -> ndarray
        print(follower.rows, rows["theta_rad"][-1:])
        time.sleep(0.1)

or, equivalently, ``for rows in follower.follow(interval_s=0.1): ...``.

The follower never writes and never holds a lock: the writer (the loop) does
not wait for it, so following a run leaves the loop's timing as it is.

A run that replaces an existing record (``--force``) writes to
`rig.partial_record_path` until it completes and is then renamed over the
old one; `writing_path` names the file to follow, and the follower keeps
following it across that rename (it holds the file open, and finds the
closing sidecar under the record's final name).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from stability.records import partial_record_path, read_sidecar, sidecar_path

__all__ = ["RecordFollower", "writing_path"]


def writing_path(path, force: bool = False) -> Path:
    """The CSV that ``RunRecord(path, force=force)`` created now would write to.

    Parameters
    ----------
    path : str or Path
        The record asked for (``--out``).
    force : bool
        Whether an existing record is being replaced.

    Returns
    -------
    Path
        ``path``, or `rig.partial_record_path` of it when ``force`` is given
        and a record (or its sidecar) is already there.
    """
    p = Path(path)
    if force and (p.exists() or sidecar_path(p).exists()):
        return partial_record_path(p)
    return p


def _field(s: str) -> float:
    return float(s) if s else math.nan


class RecordFollower:
    """Reader of the new whole rows of a run record as it grows.

    Parameters
    ----------
    path : str or Path
        The record's CSV; its sidecar is the same path with the suffix
        ``.json``. Neither needs to exist yet: until the writer creates them,
        `poll` returns no rows.

    Attributes
    ----------
    path : Path
        The CSV followed.
    columns : tuple of str
        The record's column names, from its header line (empty until the
        header has been read).
    rows : int
        Whole rows returned so far by `poll`.
    metadata : dict
        The sidecar's content at the last `poll` ({} before it exists).
    closed : bool
        True once a `poll` has seen the sidecar say the run is closed and has
        read the CSV to its end: no row will follow.

    Notes
    -----
    `poll` reads the sidecar before the CSV. The writer syncs the CSV before
    it replaces the sidecar with the closing one, so when the sidecar says
    closed, the CSV read after it holds every row. A torn last line that is
    still without its newline at that point (a writer killed mid-line) is
    dropped, as `rig.read_record` drops it. Lines whose number of fields
    differs from the header are skipped the same way.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.sidecar = sidecar_path(self.path)
        self.columns: tuple = ()
        self.rows = 0
        self.metadata: dict = {}
        self.closed = False
        self._partial = b""
        self._sidecar_mtime = None
        self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Let go of the CSV (done by itself once the record is closed)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    # ------------------------------------------------------------------ API
    def poll(self) -> dict:
        """The whole rows appended since the previous call.

        Returns
        -------
        dict of str to ndarray
            One float array per column (NaN for an empty field), all of the
            same length, which is 0 when nothing new is complete (and before
            the header is known: then the dict is empty).
        """
        if self.closed:
            return self._empty()
        closing = self._read_sidecar()
        lines = self._read_lines()
        if closing:
            self._partial = b""
            self.closed = True
            self.close()
        return self._parse(lines)

    def follow(self, interval_s: float = 0.1, timeout_s: float | None = None):
        """Yield `poll`'s rows every ``interval_s`` seconds until closed.

        Parameters
        ----------
        interval_s : float
            Pause between polls [s].
        timeout_s : float or None
            Stop after this long without a new row or sidecar change [s]
            (a writer that died without closing); None waits forever.

        Yields
        ------
        dict of str to ndarray
            As `poll`; chunks without rows are not yielded, except the last
            one after which `closed` is True.
        """
        quiet_since = time.monotonic()
        while True:
            before = (self.rows, self._sidecar_mtime)
            chunk = self.poll()
            if self.closed:
                yield chunk
                return
            if chunk and len(chunk[self.columns[0]]):
                yield chunk
            now = time.monotonic()
            if (self.rows, self._sidecar_mtime) != before:
                quiet_since = now
            elif timeout_s is not None and now - quiet_since > timeout_s:
                return
            time.sleep(interval_s)

    # ------------------------------------------------------------ internals
    def _read_sidecar(self) -> bool:
        side = self.sidecar
        if not side.exists():
            final = self.metadata.get("record")
            if not final or final == self.path.name:
                return False
            # a replacing run renamed over the old record once closed: its final name
            side = sidecar_path(self.path.with_name(final))
        try:
            st = side.stat()
        except FileNotFoundError:
            return False
        key = (st.st_mtime_ns, st.st_size, st.st_ino)
        if key != self._sidecar_mtime:
            try:
                meta = read_sidecar(side.with_suffix(".csv"))
            except ValueError:
                return False  # replaced between stat and read, or half written: next poll
            if not meta:
                return False
            if side != self.sidecar and not meta.get("closed"):
                return False  # not (yet) ours
            self._sidecar_mtime = key
            self.metadata = meta
        return bool(self.metadata.get("closed", "rows" in self.metadata))

    def _read_lines(self) -> list:
        if self._fh is None:
            try:
                self._fh = open(self.path, "rb")  # held: follows the file across a rename
            except FileNotFoundError:
                return []
        data = self._fh.read()
        data = self._partial + data
        parts = data.split(b"\n")
        self._partial = parts.pop()  # b"" when data ended with a newline
        lines = [p.decode().rstrip("\r") for p in parts]
        if not self.columns and lines:
            self.columns = tuple(lines.pop(0).split(","))
        return lines

    def _empty(self) -> dict:
        return {c: np.empty(0) for c in self.columns}

    def _parse(self, lines: list) -> dict:
        k = len(self.columns)
        body = [r for r in (ln.split(",") for ln in lines) if len(r) == k]
        self.rows += len(body)
        if not body:
            return self._empty()
        table = np.array([[_field(s) for s in r] for r in body], dtype=float)
        return {c: table[:, j].copy() for j, c in enumerate(self.columns)}
