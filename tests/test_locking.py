"""One writer at a time for a sweep's store (rig.locking).

The truth is what a second writer of the same --out meets and what the
store holds afterwards: while a process holds the output, a sweep of it
(new, --force, --resume) and a campaign are refused at once with one line
naming the holder, and nothing is made; two sweeps of different parameters
started together leave one store, whole, of the one that succeeded. A run
record's first sidecar is put in place exclusively: a run whose record
appears while it starts (another run of the same --out) stops and leaves
the other's alone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rig import OutputBusyError, RigDescription, SweepSpec, campaign, output_lock, sweep
from rig.locking import lock_path
from stability import LoopParameters

SWEEP = ["sweep", "--wbar", "0.9:1.1:3", "--abar", "0.2", "--duration", "5", "-q"]


def test_a_held_output_refuses_every_sweep_of_it(tmp_path, capsys, monkeypatch):
    from reports.cli import main

    monkeypatch.chdir(tmp_path)
    assert main([*SWEEP, "--out", "old.zarr"]) == 0  # a store to --force and to --resume
    capsys.readouterr()
    for out, extra in (("s.zarr", []), ("old.zarr", ["--force"]), ("old.zarr", ["--resume"])):
        before = sorted(p.name for p in tmp_path.iterdir())
        with output_lock(out) as lock:
            assert lock == lock_path(out) and lock.read_text() == f"{os.getpid()}\n"
            assert main([*SWEEP, "--out", out, *extra]) == 2
            err = capsys.readouterr().err
            assert err == (
                f"interreality: --out {out}: another sweep (process {os.getpid()}) is writing "
                "it; wait for it to end, or choose another --out\n"
            )
            assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*before, lock.name])
        assert not lock.exists()  # let go: removed
    assert main([*SWEEP, "--out", "s.zarr", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 3
    assert not lock_path("s.zarr").exists()
    # the library's sweep and campaign hold their output the same way
    spec = SweepSpec(np.array([1.0]), np.array([0.2]), LoopParameters(), duration_s=2.0)
    with output_lock(tmp_path / "c.zarr"):
        with pytest.raises(OutputBusyError, match="another sweep"):
            sweep(spec, tmp_path / "c.zarr")
        with pytest.raises(OutputBusyError, match="another sweep"):
            campaign(spec, "sim", RigDescription(), tmp_path / "c.zarr")
    assert not (tmp_path / "c.zarr").exists()


def test_two_sweeps_of_one_output_leave_the_store_of_the_one_that_succeeded(tmp_path):
    # started together, with different damping: one exits 0, the other 2 (the lock's
    # refusal, or "exists" when it looks after the first has made its store), and the store
    # is the winner's, every point done; before the lock both exited 0 and the store mixed
    cmd = [sys.executable, "-m", "reports.cli", "sweep", "--wbar", "0.5:1.7:200"]
    cmd += ["--abar", "0:0.4:100", "--out", "s.zarr", "-q", "--beta"]
    procs = [
        subprocess.Popen([*cmd, b], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for b in ("0.45", "0.2")
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = [p.returncode for p in procs]
    assert sorted(codes) == [0, 2], [o[1] for o in outs]
    loser = outs[codes.index(2)][1].decode()
    assert "another sweep (process" in loser or "exists" in loser, loser
    winner = ("0.45", "0.2")[codes.index(0)]
    import xarray as xr

    with xr.open_zarr(tmp_path / "s.zarr") as ds:
        assert ds.attrs["beta"] == float(winner)
        assert bool(ds["done"].all())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.zarr"]


@pytest.mark.parametrize("links", [True, False])
def test_an_exclusive_atomic_write_never_replaces_a_file_that_came_first(
    tmp_path, monkeypatch, links
):
    # linked into place (or, on a file system without hard links, checked and renamed)
    import errno

    import stability.outputs as so

    if not links:

        def no_link(*a):
            raise OSError(errno.EPERM, "Operation not permitted")

        monkeypatch.setattr(so.os, "link", no_link)
    p = tmp_path / "a.json"
    so.atomic_write_json(p, {"who": "first"}, exclusive=True)
    with pytest.raises(FileExistsError):
        so.atomic_write_json(p, {"who": "second"}, exclusive=True)
    assert json.loads(p.read_text()) == {"who": "first"}
    assert [q.name for q in tmp_path.iterdir()] == ["a.json"]  # no temporary left
    so.atomic_write_json(p, {"who": "third"})  # a replacing write still replaces
    assert json.loads(p.read_text()) == {"who": "third"}


def test_a_run_whose_record_appears_while_it_starts_leaves_the_other_alone(tmp_path, monkeypatch):
    # another run's sidecar arrives between this run's check of the path and its own first
    # sidecar (two runs given one --out): this run stops, the other's sidecar is untouched,
    # and no CSV of this run is made
    import stability.records as sr

    real = sr._write_json_atomic
    theirs = tmp_path / "r.json"

    def theirs_first(p, *a, **k):
        if p == theirs and not theirs.exists():
            theirs.write_text('{"theirs": true}\n')
        real(p, *a, **k)

    monkeypatch.setattr(sr, "_write_json_atomic", theirs_first)
    with pytest.raises(FileExistsError, match="appeared while this run was starting"):
        sr.RunRecord(tmp_path / "r.csv", {"kind": "run"}, buffer_rows=4096)
    assert theirs.read_text() == '{"theirs": true}\n'
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.json"]


def test_on_a_file_system_without_locks_the_sweep_is_written_unlocked(tmp_path, monkeypatch):
    # flock failing otherwise than "held" (ENOLCK: NFS without a lock service) does not stop
    # the sweep: it is written as it was before the lock, and no lock file is left
    import errno
    import fcntl

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    with output_lock(tmp_path / "s.zarr") as lock:
        assert lock is None
    spec = SweepSpec(np.array([1.0, 1.1]), np.array([0.2]), LoopParameters(), duration_s=2.0)
    r = sweep(spec, tmp_path / "s.zarr")
    assert r.computed == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.zarr"]
