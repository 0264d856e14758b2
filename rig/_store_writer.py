"""The write pipeline of a sweep: finished tiles to the Zarr store, on a thread of its own.

Computing and writing overlap: the sweep hands each finished tile to
`StoreWriter.put` (which copies it into the in-memory dataset and returns at
once), and a writer thread writes the store's chunks whole, each as soon as
every point in it is finished (or when the chunk has waited ``flush_s``, or
at `StoreWriter.close`), through zarr directly (one write per chunk and
variable, no xarray region machinery; a chunk is written again only when
points came into it since it was last written). In each chunk the results are written
first and ``done`` last, and zarr's local store replaces a chunk file
atomically, so after a SIGKILL every point marked done holds its data and
``resume`` computes only the rest.

Zarr's asynchronous API hands every codec call and file operation to the
event loop's thread pool; for a sweep's small chunks the hand-offs cost more
than the work (the GIL passed back and forth). The store's own loops
(`private_loop`) run them inline on the store's thread instead: the empty
200 x 200 store 19-26 ms of CPU against 38-60 ms, the same files.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import queue
import sys
import threading
import time

import numpy as np

__all__ = [
    "StoreMaker",
    "StoreWriter",
    "chunk_rows",
    "defer_dask_import",
    "private_loop",
    "run_private",
    "spawned_with_env",
]


class _InlineExecutor(concurrent.futures.ThreadPoolExecutor):
    """Runs each submitted call at once on the submitting thread (starts no thread).

    A `concurrent.futures.ThreadPoolExecutor` by type, since
    ``loop.set_default_executor`` accepts no other.
    """

    def submit(self, fn, /, *args, **kwargs):
        done = concurrent.futures.Future()
        try:
            done.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the caller's await raises it
            done.set_exception(exc)
        return done


def private_loop() -> asyncio.AbstractEventLoop:
    """A new event loop whose ``run_in_executor(None, ...)`` calls run inline on its thread.

    zarr's codecs and its local store's file calls (``asyncio.to_thread``) then
    stay on the thread that runs the loop.
    """
    loop = asyncio.new_event_loop()
    loop.set_default_executor(_InlineExecutor(max_workers=1))
    return loop


def run_private(make_coro):
    """``make_coro()`` run to its end on a `private_loop`; returns its result.

    On a thread that already runs an event loop (a notebook's), on a thread
    of its own, since a thread runs one loop at a time.
    """
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        loop = private_loop()
        try:
            return loop.run_until_complete(make_coro())
        finally:
            loop.close()
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sweep-store") as pool:
        return pool.submit(run_private, make_coro).result()


_ENV_LOCK = threading.Lock()


def spawned_with_env(pool, workers: int, env: dict) -> None:
    """Start every worker of a spawning process pool now, with ``env`` added to its environment.

    A spawned child inherits the environment of the moment it starts, and a
    `concurrent.futures.ProcessPoolExecutor` starts its workers as jobs
    arrive; so ``workers`` trivial jobs are submitted (each starts a worker,
    none being idle yet) and awaited with ``env`` set, and this process's
    environment is restored before anything else runs in it.

    Parameters
    ----------
    pool : concurrent.futures.ProcessPoolExecutor
        A pool with a "spawn" or "forkserver" context and no worker started yet.
    workers : int
        Its max_workers.
    env : dict of str to str
        Variables for the workers.
    """
    import os

    with _ENV_LOCK:
        old = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            futs = [pool.submit(os.getpid) for _ in range(int(workers))]
            for f in futs:
                f.result()
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


class _DaskOnDemand:
    # xarray's record of the dask module (xarray.namedarray.pycompat.DuckArrayModule):
    # its array type is dask.array.Array once dask.array is imported and nothing
    # before (no object is a dask array until then); anything else (version, module,
    # available) makes the real record, which imports dask as xarray would
    @property
    def type(self):
        m = sys.modules.get("dask.array")
        a = getattr(m, "Array", None)
        return () if a is None else (a,)

    def __getattr__(self, name):
        from xarray.namedarray import pycompat

        real = pycompat.DuckArrayModule("dask")
        pycompat._cached_duck_array_modules["dask"] = real
        return getattr(real, name)


def defer_dask_import() -> bool:
    """Let xarray build numpy-backed datasets without importing dask.array (1/3 of a start-up).

    xarray asks, for every variable it builds, whether the data is a dask
    array, and answers by importing dask.array (with scipy.fft, scipy.special
    and pandas behind it: 0.4 s of CPU, a third of a sweep command's start).
    This gives xarray a record of dask that answers "not a dask array" until
    dask.array has been imported by whoever uses it (``open_zarr``, the Dask
    executor), and the real record from then on. Nothing changes if xarray
    already holds its record or keeps it elsewhere (another xarray version).

    Returns
    -------
    bool
        Whether the record was installed.
    """
    try:
        from xarray.namedarray import pycompat

        cache = pycompat._cached_duck_array_modules
    except (ImportError, AttributeError):
        return False
    if "dask" in cache or "dask.array" in sys.modules or not isinstance(cache, dict):
        return False
    cache["dask"] = _DaskOnDemand()
    return True


#: Points per chunk of a sweep's store (about; whole abar rows when a row is one tile):
#: four of the groups a local executor computes together (rig.executors.GROUP_POINTS).
#: A chunk write costs 3.5-4 ms of CPU whatever its size (7 files, each written and
#: renamed into place: 0.3 ms a rename on this disk); a 200 x 200 sweep's 10 chunks of
#: 4096 points took 35-43 ms, its 3 of 16384 take 16-18 ms. A kill loses at most the
#: chunks not yet whole (each written at the latest ``flush_s`` after its first points)
CHUNK_POINTS = 16384


def chunk_rows(n_wbar: int, tile: int) -> int:
    """abar rows per chunk: whole rows up to about `CHUNK_POINTS` points, one when a row is tiled.

    Parameters
    ----------
    n_wbar : int
        Points along wbar.
    tile : int
        Points per tile (along wbar).
    """
    if min(n_wbar, tile) < n_wbar:
        return 1
    return max(1, CHUNK_POINTS // max(1, n_wbar))


class StoreWriter:
    """Writes finished tiles of ``ds`` into the Zarr store at ``path``, whole chunks at a time.

    The store is opened on the writer's own thread (zarr's asynchronous API on
    a `private_loop`), so that the sweep's thread never waits for zarr: `put`
    copies a tile into ``ds`` and queues it; the writer maps it to the
    store's chunks.

    Parameters
    ----------
    ds : xarray.Dataset or SweepArrays
        The sweep's dataset in memory (filled by `put`; resumed points already in it).
    path : str or Path
        The Zarr store made for ``ds``.
    names : sequence of str
        Result variables, written before ``done``.
    flush_s : float
        A chunk with finished points waits at most this long [s] for the rest.
    translate : callable, optional
        ``translate(exc)`` gives the exception to raise for an error of the
        writer (e.g. a full disk named by the store); default: the error itself.
    """

    def __init__(self, ds, path, names, flush_s: float = 5.0, translate=None):
        self._path = str(path)
        self._names = list(names)
        self._loop = None  # the writer thread's event loop (zarr's asynchronous API)
        self._arrays: dict = {}  # name -> zarr AsyncArray, opened by the writer thread
        self._values = {n: ds[n].values for n in (*self._names, "done")}
        self._chunks: tuple = ()
        self._shape = self._values["done"].shape
        self._flush_s = float(flush_s)
        self._lock = threading.Lock()
        self._dirty: set = set()  # chunks with points not yet written
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._translate = translate
        self.writes = 0
        self._thread = threading.Thread(target=self._work, name="sweep-store-writer", daemon=True)
        self._thread.start()

    def put(self, i: int, j0: int, j1: int, values) -> None:
        """Finished points of row ``i``, columns ``j0:j1``: into the dataset, then to the writer.

        Parameters
        ----------
        values : sequence of ndarray
            One array per result variable (in the order of ``names``), length j1 - j0.
        """
        if self._error is not None:
            self._raise()
        with self._lock:
            for n, v in zip(self._names, values, strict=True):
                self._values[n][i, j0:j1] = v
            self._values["done"][i, j0:j1] = 1
        self._queue.put((i, j0, j1))

    def close(self) -> None:
        """Write every chunk still waiting and stop the thread; raise what the writer met."""
        self._queue.put(None)
        self._thread.join()
        if self._error is not None:
            self._raise()

    def _raise(self):
        err = self._error
        new = err if self._translate is None else self._translate(err)
        if new is err:
            raise err
        raise new from err

    def _keys(self, tile) -> list:
        """The chunks a tile ``(i, j0, j1)`` lies in, marked dirty."""
        i, j0, j1 = tile
        ci, cj = self._chunks
        keys = [(i // ci, bj) for bj in range(j0 // cj, (j1 - 1) // cj + 1)]
        with self._lock:
            self._dirty.update(keys)
        return keys

    def _complete(self, key) -> bool:
        r, c = self._region(key)
        with self._lock:
            return bool(self._values["done"][r, c].all())

    def _region(self, key):
        (bi, bj), (ci, cj) = key, self._chunks
        return (
            slice(bi * ci, min(self._shape[0], (bi + 1) * ci)),
            slice(bj * cj, min(self._shape[1], (bj + 1) * cj)),
        )

    def _write(self, key) -> None:
        r, c = self._region(key)
        with self._lock:  # a consistent copy: results and done of the same moment
            if key not in self._dirty:  # written already since its last points came
                return
            self._dirty.discard(key)
            block = {n: np.array(self._values[n][r, c]) for n in self._arrays}
        try:  # results together, then done: resume trusts done
            self._gather([(n, (r, c), block[n]) for n in self._names])
            self._gather([("done", (r, c), block["done"])])
        except BaseException:
            with self._lock:
                self._dirty.add(key)
            raise
        self.writes += 1

    def _open(self) -> None:
        """The store's arrays through zarr's asynchronous API, on this thread's own loop.

        A chunk's variables are then written together, in one pass of the
        loop, their codec and file calls inline (`private_loop`): 10 chunk
        writes of 6 variables took 35-43 ms of CPU, against 0.09-0.11 s
        through zarr's synchronous API (its event-loop thread, a round trip a
        write).
        """
        import zarr.api.asynchronous as za

        self._loop = private_loop()

        async def opened():
            g = await za.open_group(self._path, mode="r+")
            return {n: await g.getitem(n) for n in (*self._names, "done")}

        self._arrays = self._loop.run_until_complete(opened())
        self._chunks = tuple(self._arrays["done"].chunks)

    def _gather(self, writes) -> None:
        """Write ``(name, region, values)`` together; raise the first error once all are done."""

        async def all_of():
            return await asyncio.gather(
                *(self._arrays[n].setitem(sel, v) for n, sel, v in writes), return_exceptions=True
            )

        for got in self._loop.run_until_complete(all_of()):
            if isinstance(got, BaseException):
                raise got

    def _work(self) -> None:
        try:
            self._open()
            self._serve()
        except BaseException as exc:  # handed to the sweep at its next put or close
            self._error = exc
        finally:
            if self._loop is not None:
                self._loop.close()

    def _serve(self) -> None:
        waiting: dict = {}  # chunk -> time its first finished points arrived
        closing = False
        while not closing or waiting:
            try:
                timeout = None
                if waiting:
                    oldest = min(waiting.values())
                    timeout = max(0.0, oldest + self._flush_s - time.monotonic())
                items = [self._queue.get(timeout=timeout) if not closing else None]
                while not closing:  # every notice already queued: one write a chunk
                    try:
                        items.append(self._queue.get_nowait())
                    except queue.Empty:
                        break
                for item in items:
                    if item is None:
                        closing = True
                    else:
                        for key in self._keys(item):
                            waiting.setdefault(key, time.monotonic())
            except queue.Empty:
                pass
            now = time.monotonic()
            for key in list(waiting):
                if closing or self._complete(key) or now - waiting[key] >= self._flush_s:
                    del waiting[key]
                    self._write(key)


class StoreMaker:
    """``make(*args)`` (a new store: `rig.store.prepare_store`) on a thread of its own.

    The sweep computes its tiles meanwhile (the compiled engine releases the
    GIL): zarr takes 0.1-0.3 s to import, and the empty store is written
    whole (`rig.store.create_store`) before any result goes in, so nothing of
    the store's rules changes.

    Parameters
    ----------
    make : callable
        Makes the store; returns what the sweep fills.
    *args
        Its arguments.
    """

    def __init__(self, make, *args):
        self._out: list = []
        self._thread = threading.Thread(
            target=self._make, args=(make, args), name="sweep-store-maker"
        )
        self._thread.start()

    def _make(self, make, args):
        try:
            self._out.append(make(*args))
        except BaseException as exc:  # handed to the sweep by result()
            self._out.append(exc)

    def ready(self) -> bool:
        """Whether the store is made (or failed)."""
        return not self._thread.is_alive()

    def result(self):
        """What ``make`` returned (the dataset to fill); raises what making the store met."""
        self._thread.join()
        got = self._out[0]
        if isinstance(got, BaseException):
            raise got
        return got
