"""Where the tiles of a sweep are computed: this process, local processes, or Dask.

Each executor has ``map(fn, jobs)`` (results as they finish), ``close()``
and ``group_points``: how many points the sweep gathers into one job
(`group_tiles`). `rig.grid.sweep` picks one and hands it
`rig.grid.compute_tiles`.
"""

from __future__ import annotations

__all__: list = []

#: Points computed together in this process (several short rows at once).
GROUP_POINTS = 4096


def group_tiles(tiles, points: int) -> list:
    """Consecutive tiles gathered until a group holds ``points`` points (0: one tile each)."""
    groups, group, size = [], [], 0
    for t in tiles:
        group.append(t)
        size += t[2] - t[1]
        if size >= points:
            groups.append(group)
            group, size = [], 0
    if group:
        groups.append(group)
    return groups


class LocalExecutor:
    """Tiles in this process, one group after the other, each on ``threads`` numba threads."""

    group_points = GROUP_POINTS

    def __init__(self, threads: int = 1):
        import numba

        self.threads = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
        self._old = numba.get_num_threads()
        numba.set_num_threads(self.threads)

    def map(self, fn, jobs):
        for job in jobs:
            yield fn(*job, self.threads > 1)

    def close(self):
        import numba

        numba.set_num_threads(self._old)


class ProcessExecutor:
    """Tiles on local worker processes (concurrent.futures), one tile a job."""

    group_points = 0

    def __init__(self, workers: int):
        import multiprocessing as mp
        import os
        from concurrent.futures import ProcessPoolExecutor

        from ._store_writer import spawned_with_env
        from .parent import exit_with_parent

        # spawned workers start as ``python -c``: PYTHONSAFEPATH=1 keeps the current folder
        # off their sys.path; given to the workers only, this process's environment unchanged;
        # each ends when this process is gone (`rig.parent`: killed, it cannot stop them)
        self.pool = ProcessPoolExecutor(
            workers,
            mp_context=mp.get_context("spawn"),
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        )
        spawned_with_env(self.pool, workers, {"PYTHONSAFEPATH": "1"})

    def map(self, fn, jobs):
        from concurrent.futures import as_completed

        futs = [self.pool.submit(fn, *job) for job in jobs]
        try:
            for f in as_completed(futs):
                yield f.result()
        finally:
            for f in futs:
                f.cancel()

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Tiles on an existing Dask distributed cluster, one tile a job."""

    group_points = 0

    def __init__(self, address: str):
        from distributed import Client

        try:
            self.client = Client(address, timeout=10)
        except OSError as exc:
            raise ConnectionError(f"scheduler: cannot reach {address} ({exc})") from exc

    def map(self, fn, jobs):
        from distributed import as_completed

        futs = [self.client.submit(fn, *job, pure=False) for job in jobs]
        for f in as_completed(futs):
            yield f.result()

    def close(self):
        self.client.close()
