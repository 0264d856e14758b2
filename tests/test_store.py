"""The sweep's store written by zarr directly: the store xarray writes, read the same way."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from rig import SweepSpec, open_sweep, sweep
from rig.store import RESULTS, SweepArrays, create_store, store_layout
from stability import LoopParameters


def _files(root: Path) -> dict:
    """Every file of a store: its path inside the store and its bytes."""
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p.relative_to(root)): p.read_bytes() for p in files}


def _filled(spec):
    """The layout of ``spec`` with some points finished (their chunks written) and some not."""
    lay = store_layout(spec)
    rng = np.random.default_rng(7)
    m, n = lay["done"].values.shape
    for name in ("X", "growth_per_s", "freq_hz", "phase_rad"):
        lay[name].values[:4] = rng.normal(size=(4, n))
    lay["state"].values[:4] = rng.integers(0, 4, size=(4, n))
    lay["done"].values[:4] = 1
    return lay


def test_the_store_zarr_writes_is_the_one_xarray_writes(tmp_path):
    # the truth is xarray's own writer (Dataset.to_zarr, Zarr format 2, consolidated), the
    # way the store was written before: the same dataset written both ways gives the same
    # files byte for byte (metadata, attributes, chunk files, the chunks left unwritten)
    # and reads back identical, encodings (chunks, compressor, fill value) included
    spec = SweepSpec(
        np.linspace(0.8, 1.2, 5),
        np.linspace(0.1, 0.35, 11),
        LoopParameters(),
        a_r=0.25,
        sources={"beta": "flag"},
    )
    lay = _filled(spec)
    enc = {v: {"chunks": (4, 5)} for v in (*RESULTS, "done")}
    create_store(lay, tmp_path / "zarr.zarr", enc)
    ds = lay.to_dataset()
    old = {k: {**v, "write_empty_chunks": False} for k, v in enc.items()}
    ds.to_zarr(tmp_path / "xarray.zarr", mode="w-", encoding=old, consolidated=True, zarr_format=2)
    new, ref = _files(tmp_path / "zarr.zarr"), _files(tmp_path / "xarray.zarr")
    assert new.keys() == ref.keys()
    assert "X/0.0" in new and "X/2.0" not in new  # chunks of rows 8..10: NaN, not written
    assert [k for k in new if new[k] != ref[k]] == []
    got, want = open_sweep(tmp_path / "zarr.zarr"), open_sweep(tmp_path / "xarray.zarr")
    xr.testing.assert_identical(got, want)
    for name in want.variables:
        # repr: the fill value NaN compares unequal to itself
        assert repr(sorted(got[name].encoding.items())) == repr(
            sorted(want[name].encoding.items())
        ), name
    assert json.loads(got.attrs["sources"]) == {"beta": "flag"}


def test_arrays_and_dataset_are_one_layout():
    # SweepArrays.to_dataset shares the arrays; SweepArrays.of gives them back
    spec = SweepSpec(np.linspace(0.8, 1.2, 3), np.array([0.2, 0.3]), LoopParameters())
    lay = store_layout(spec)
    ds = lay.to_dataset()
    names = ["X", "state", "growth_per_s", "freq_hz", "phase_rad", "done", "a_v", "a_r"]
    assert list(ds.data_vars) == names
    assert ds["state"].attrs["flag_values"] == [0, 1, 2, 3] and ds.attrs == lay.attrs
    lay["X"].values[1, 2] = 0.5
    assert ds["X"].values[1, 2] == 0.5  # the same memory
    back = SweepArrays.of(ds)
    assert back["X"].values is lay["X"].values and back.sizes == {"wbar": 3, "abar": 2}


def test_the_sweep_command_writes_its_store_without_xarray(tmp_path):
    # the command's start-up: neither xarray nor pandas nor dask is imported on its path
    # (0.5 s of CPU); the store it writes is the in-process sweep's, read by xarray
    code = (
        "import sys\n"
        "from reports.cli import main\n"
        f"rc = main(['sweep', '--wbar', '0.9:1.1:3', '--abar', '0.2:0.3:2', '--out', "
        f"{str(tmp_path / 'c.zarr')!r}, '--quiet', '--json'])\n"
        "print([m for m in ('xarray', 'pandas', 'dask') if m in sys.modules], rc, "
        "file=sys.stderr)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stderr.strip().splitlines()[-1] == "[] 0"
    assert json.loads(p.stdout)["points"] == 6
    spec = SweepSpec(np.linspace(0.9, 1.1, 3), np.linspace(0.2, 0.3, 2), LoopParameters())
    mem = sweep(spec).dataset
    got = open_sweep(tmp_path / "c.zarr").load()
    for name in (*RESULTS, "done", "a_v", "a_r"):
        np.testing.assert_array_equal(got[name].values, mem[name].values)
    same = [k for k in spec.attrs() if k != "sources"]  # the command also names its sources
    assert {k: got.attrs[k] for k in same} == {k: mem.attrs[k] for k in same}
    assert got.attrs["software"] == "interreality"


def test_the_sweep_command_ends_without_teardown_and_loses_nothing(tmp_path):
    # the console script's end through os._exit (reports.cli._QuickExit): the exit
    # status, the whole JSON on a pipe, the log messages (-v) and the store are all there;
    # an exit handler registered while the command runs still runs; a refused command
    # (status 2) ends as Python ends
    out = tmp_path / "q.zarr"
    code = (
        "import atexit, sys\n"
        "from reports.cli import main\n"
        "sys.argv = ['interreality', 'sweep', '--wbar', '0.9:1.1:3', '--abar', '0.2', "
        f"'--out', {str(out)!r}, '-v', '--json']\n"
        "import zarr\n"  # zarr's own exit handler, registered before the command's
        "from reports import cli\n"
        "real = cli._quick_exit._end\n"
        "def end():\n"
        "    if cli._quick_exit.status is not None:\n"
        "        print('quick exit', file=sys.stderr)\n"
        "    real()\n"
        "cli._quick_exit._end = end\n"
        "orig_run = cli.COMMANDS['sweep'].run\n"
        "def run(args):\n"
        "    atexit.register(lambda: print('handler ran', file=sys.stderr))\n"
        "    return orig_run(args)\n"
        "cli.COMMANDS['sweep'].run = run\n"
        "sys.exit(main())\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)  # the whole object, flushed before the end
    assert d["points"] == 3 and d["out"] == str(out)
    err = p.stderr.splitlines()
    assert err.index("handler ran") < err.index("quick exit")
    assert open_sweep(out)["done"].values.all()
    again = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert again.returncode == 2 and "exists" in again.stderr
    assert "quick exit" not in again.stderr


def test_a_sweep_result_gives_its_dataset_over_its_arrays_and_is_frozen(tmp_path):
    import pytest

    spec = SweepSpec(np.array([1.0, 1.1]), np.array([0.2, 0.25]), LoopParameters())
    res = sweep(spec, tmp_path / "r.zarr")
    arrays = res.arrays
    ds = res.dataset
    assert isinstance(ds, xr.Dataset) and res.dataset is ds  # made once
    assert np.shares_memory(ds["state"].values, arrays["state"].values)
    xr.testing.assert_equal(ds.drop_encoding(), open_sweep(res.path).load().drop_encoding())
    with pytest.raises(AttributeError):
        res.computed = 0


def test_only_a_simulated_sweep_ends_without_teardown():
    from reports.cli import build_parser
    from reports.commands import sweep as command

    def quick(*flags):
        return command.exit_without_teardown(build_parser().parse_args(["sweep", *flags]))

    assert quick("--wbar", "1", "--abar", "0.2")
    assert quick("--trace", "--abar", "0.2")
    assert not quick("--wbar", "1", "--abar", "0.2", "--noise", "0.001")  # an emulated campaign
    assert not quick("--wbar", "1", "--abar", "0.2", "--drive-limit", "0.5")
    assert not quick("--wbar", "1", "--abar", "0.2", "--backend", "serial:/dev/null")


def test_a_store_made_and_filled_where_an_event_loop_runs_is_the_same_store(tmp_path):
    # a notebook's thread runs an asyncio loop: the store's private loop (zarr's
    # asynchronous API, rig._store_writer.run_private) then runs on a thread of its own,
    # and the sweep's store is the one a plain call writes, byte for byte
    import asyncio

    spec = SweepSpec(np.linspace(0.9, 1.1, 3), np.array([0.2, 0.3]), LoopParameters())
    plain = sweep(spec, tmp_path / "plain.zarr").path

    async def in_a_loop():
        return sweep(spec, tmp_path / "loop.zarr").path

    looped = asyncio.run(in_a_loop())
    a, b = _files(Path(plain)), _files(Path(looped))
    assert a.keys() == b.keys()
    # the attributes name the time of writing; every other file is the same
    assert [k for k in a if a[k] != b[k] and not k.endswith((".zattrs", ".zmetadata"))] == []
    xr.testing.assert_equal(open_sweep(plain), open_sweep(looped))


def test_the_store_writer_hands_on_what_opening_its_store_met(tmp_path):
    # the writer opens the store on its own thread: a store that is not there is
    # raised by close (and by the next put), not lost on the thread
    import pytest

    from rig._store_writer import StoreWriter

    spec = SweepSpec(np.linspace(0.9, 1.1, 3), np.array([0.2]), LoopParameters())
    w = StoreWriter(store_layout(spec), tmp_path / "missing.zarr", RESULTS)
    # the put raises it when the thread has met it already, else the close
    with pytest.raises(FileNotFoundError):  # zarr's error for a missing group
        try:
            w.put(
                0, 0, 3, [np.zeros(3), np.zeros(3, np.int8), np.zeros(3), np.zeros(3), np.zeros(3)]
            )
        finally:
            w.close()
    assert not (tmp_path / "missing.zarr").exists()


def test_a_store_with_a_state_that_is_no_state_code_is_refused(tmp_path, capsys):
    # a store edited by hand (or by another program): a code the format does not have
    # (rig.batch.STATE_CODES 0..3, -1 not computed) is refused by the reader, and the
    # commands that read stores say so in one line
    import zarr
    from conftest import cli

    out = tmp_path / "s.zarr"
    sweep(SweepSpec(np.linspace(0.6, 1.5, 4), np.array([0.25, 0.4]), LoopParameters()), out)
    assert open_sweep(out)["state"].values.min() >= 0  # whole, as written
    g = zarr.open_group(str(out), mode="r+")
    st = g["state"][:]
    st[0, 0] = 7
    g["state"][:] = st
    with pytest.raises(ValueError, match=r"state holds 7, not a state code \(-1 not computed, 0"):
        open_sweep(out)
    code, _, err = cli(capsys, "identify", "--campaign", str(out), "--out", str(tmp_path / "i"))
    assert code == 2 and err.count("\n") == 1 and "state holds 7" in err
