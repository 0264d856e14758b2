"""reports._background: a report stage in a forked child at a lower priority."""

import os
import subprocess
import sys
import time

import pytest

from reports._background import Background


def _where(x):
    return os.getpid(), os.nice(0), x * 2


def _fails():
    raise ValueError("no edge in range")


def test_result_comes_from_a_niced_child():
    me, mine = os.getpid(), os.nice(0)
    bg = Background(_where, 21, nice=5, fork=True)
    assert bg.forked
    pid, nice, value = bg.result()
    assert pid != me and nice == min(mine + 5, 19) and value == 42
    with pytest.raises(RuntimeError, match="already taken"):
        bg.result()


def test_the_childs_exception_is_raised_here():
    with pytest.raises(ValueError, match="no edge in range"):
        Background(_fails, fork=True).result()


def test_without_fork_it_runs_here_when_asked():
    bg = Background(_where, 1, fork=False)
    assert not bg.forked
    assert bg.result() == (os.getpid(), os.nice(0), 2)


def test_cancel_stops_a_child_whose_result_is_not_taken():
    bg = Background(time.sleep, 60, fork=True)
    t = time.perf_counter()
    bg.cancel()
    assert time.perf_counter() - t < 10 and not bg._proc.is_alive()


def test_a_child_that_dies_is_an_error_not_a_hang():
    bg = Background(os._exit, 3, fork=True)
    with pytest.raises(RuntimeError, match="exit status 3"):
        bg.result()


_AFTER_A_PARALLEL_CALL = """
import numba, numpy as np, os
from reports._background import Background, fork_is_safe

@numba.njit(parallel=True)
def total(x):
    s = 0.0
    for i in numba.prange(x.size):
        s += x[i]
    return s

assert fork_is_safe()  # nothing parallel has run yet
x = np.ones(1000)
total(x)
layer = numba.threading_layer()
bg = Background(total, x)  # the job itself makes a parallel call
print(layer, fork_is_safe(), bg.forked, bg.result())
"""


def test_after_an_openmp_call_the_job_runs_here_and_its_parallel_call_works():
    # numba's GNU OpenMP pool terminates a forked child on its first parallel
    # call (the report after an in-process sweep died so): no fork then
    out = subprocess.run(
        [sys.executable, "-c", _AFTER_A_PARALLEL_CALL],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout.split()
    layer, safe, forked, value = out
    assert float(value) == 1000.0
    assert forked == safe  # it forks exactly where forking is safe
    assert safe == str(layer != "omp")
