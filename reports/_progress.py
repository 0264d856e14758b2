"""Progress on a terminal, quiet in pipes, with --json and with -q.

Long work shows a `tqdm` bar on stderr when stderr is a terminal and
neither ``--json`` nor ``-q/--quiet`` is given; otherwise nothing (notes go
to the ``interreality`` logger, shown with ``-v``). A real-time or serial
run is followed from its growing record by `rig.RecordFollower` in a
display thread: the loop itself does no display work and never waits for
it (the record is flushed as each step ends anyway).
"""

from __future__ import annotations

import logging
import math
import sys
import threading

__all__ = ["progress_wanted", "progress_bar", "RecordProgress", "log"]

log = logging.getLogger("interreality")


def progress_wanted(args, stream=None) -> bool:
    """True when a progress display belongs on ``stream`` (default stderr).

    Parameters
    ----------
    args : argparse.Namespace
        The command's arguments (``json``, ``quiet``, if present).
    stream : file, optional
        Where the display would go.
    """
    stream = sys.stderr if stream is None else stream
    if getattr(args, "json", False) or getattr(args, "quiet", False):
        return False
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(args, total: int, unit: str, desc: str | None = None):
    """A tqdm bar on stderr, or None when `progress_wanted` says no.

    Returns
    -------
    tqdm.tqdm or None
    """
    if not progress_wanted(args):
        return None
    import tqdm

    tqdm.tqdm.monitor_interval = 0  # no monitor thread beside the work
    return tqdm.tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True)


def _fmt(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.3f}"


class RecordProgress:
    """Follow a run's record in a thread and show elapsed, theta, phi and the state so far.

    Parameters
    ----------
    path : str or Path
        The record's CSV (it need not exist yet).
    total_steps : int
        Steps the run will make.
    dt_s : float
        Loop period [s].
    desc : str
        Label of the bar ("run", "decay").
    classifier : rig.ClassifierConfig, optional
        Classify the stream as it comes (the state so far); None for a decay.
    enabled : bool
        False: do nothing at all (a pipe, --json, -q).
    interval_s : float
        Pause between polls of the record [s].

    Notes
    -----
    Used as a context manager around the run; on exit it reads what is
    left, closes the bar and joins its thread.
    """

    def __init__(
        self,
        path,
        total_steps: int,
        dt_s: float,
        desc: str = "run",
        classifier=None,
        *,
        enabled: bool = True,
        interval_s: float = 0.25,
    ):
        self.path = path
        self.total = int(total_steps)
        self.dt_s = float(dt_s)
        self.desc = desc
        self.classifier = classifier
        self.enabled = enabled
        self.interval_s = float(interval_s)
        self._stop = threading.Event()
        self._thread = None
        self.rows_seen = 0

    def __enter__(self):
        if not self.enabled:
            return self
        # everything imported and built here, before the run starts: the
        # display thread only polls, so it never holds the interpreter long
        import tqdm

        from rig import RecordFollower, StreamClassifier

        tqdm.tqdm.monitor_interval = 0
        self._follower = RecordFollower(self.path)
        self._cls = None if self.classifier is None else StreamClassifier(self.classifier)
        self._bar = tqdm.tqdm(
            total=self.total,
            desc=self.desc,
            file=sys.stderr,
            bar_format="{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} steps "
            "[{elapsed}<{remaining}]{postfix}",
        )
        self._thread = threading.Thread(target=self._follow, name="progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        return False

    def _follow(self) -> None:
        follower, cls, bar = self._follower, self._cls, self._bar
        state = "-"
        try:
            while True:
                stopping = self._stop.wait(self.interval_s)
                rows = follower.poll()
                k = len(rows.get("n", ()))
                if k:
                    th, ph = rows["theta_rad"], rows["phi_rad"]
                    if cls is not None:
                        for a, b in zip(th, ph, strict=True):
                            cls.update(a, b)
                        state = cls.result().state or "-"
                    post = f"t={rows['t_s'][-1]:.1f} s theta={_fmt(th[-1])}"
                    if cls is not None:
                        post += f" phi={_fmt(ph[-1])} state={state}"
                    bar.set_postfix_str(post, refresh=False)
                    bar.update(k)
                    self.rows_seen = follower.rows
                if follower.closed or stopping:
                    break
        finally:
            follower.close()
            bar.close()
