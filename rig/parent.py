"""A helper process that ends when the process it serves is gone.

The toolkit starts processes that serve another one: a sweep's worker
processes (``sweep --processes``), the device emulator of a report's
emulated experiment, the live view of ``run --live``. When the process they
serve stops normally, or on Ctrl-C or SIGTERM, it stops them. Killed
(SIGKILL, the kernel's out-of-memory killer), it cannot, and each would stay
for good: a pool worker blocked on its queue holding its memory, an
emulator stepping its pendulum, a web server serving a record that no
longer grows. So each watches its parent: once the process that started it
is no longer its parent (the kernel hands an orphan to another process),
it is sent SIGTERM, which each of them handles as its own stop (a pool
worker simply ends), and ended outright if it has not stopped
`GRACE_S` later.

A child of the command line learns its parent from the environment
(`PARENT_ENV`, which `reports.cli.main` reads and removes, so that its own
children do not inherit it); a pool worker from its initializer.
"""

from __future__ import annotations

import os
import signal
import threading
import time

__all__ = ["PARENT_ENV", "exit_with_parent", "parent_env"]

#: The environment variable naming the process a child of the command line serves (its pid).
PARENT_ENV = "INTERREALITY_PARENT_PID"

#: How often the parent is looked for [s].
POLL_S = 0.5

#: Time a child has to stop after its SIGTERM before it is ended outright [s].
GRACE_S = 10.0


def parent_env(env=None) -> dict:
    """The environment for a child that must end with this process.

    Parameters
    ----------
    env : mapping, optional
        The child's environment without it (default: this process's).

    Returns
    -------
    dict
        ``env`` with `PARENT_ENV` set to this process's pid.
    """
    out = dict(os.environ if env is None else env)
    out[PARENT_ENV] = str(os.getpid())
    return out


def exit_with_parent(pid: int, poll_s: float = POLL_S, grace_s: float = GRACE_S):
    """Stop this process once ``pid`` is no longer its parent.

    A daemon thread looks at ``os.getppid()`` every ``poll_s``; when it is not
    ``pid`` (the parent has ended, or had ended before the watch began), it
    sends this process SIGTERM and, if the process still runs ``grace_s``
    later, ends it (``os._exit(1)``).

    Parameters
    ----------
    pid : int
        The parent's process id (> 1).
    poll_s, grace_s : float
        [s].

    Returns
    -------
    threading.Thread
        The watching thread (a daemon: it never keeps the process alive).
    """
    pid = int(pid)
    if pid <= 1:
        raise ValueError(f"pid: expected a parent's process id > 1, found {pid}")

    def watch() -> None:
        while os.getppid() == pid:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s)
        os._exit(1)

    t = threading.Thread(target=watch, name="interreality-parent-watch", daemon=True)
    t.start()
    return t
