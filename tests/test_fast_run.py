"""A fast run on the sim backend in one compiled call equals the Python loop bit for bit.

The truth is the Python loop of `rig.loop.run_loop` (a subclass of
`SimBackend` is stepped one Python step at a time, reading and writing
through the backend's own methods); the compiled path (`rig._fast_loop`)
must give the same record bytes, the same classifier state and the same
final state. The record text of the compiled path (`format_columns`, orjson's
shortest digits laid out as ``repr``) is checked against ``format_lines``
on doubles of every kind.
"""

import numpy as np
import pytest

from rig import LoopConfig, RunRecord, SimBackend, SimOptions, run_loop
from rig.run import RunSpec, _classifier_for
from stability import LoopParameters
from stability._record_text import format_columns
from stability.records import format_lines


class _PythonSim(SimBackend):
    """The same simulated pendulum, which the compiled path does not take (not a SimBackend)."""


def _pair(tmp_path, w, a, n_steps, options, limit):
    p = LoopParameters.from_abar(w, a)
    cfg = LoopConfig(n_steps, drive_limit_rad=limit)
    out = []
    for kind in (SimBackend, _PythonSim):
        be = kind(p, options)
        spec = RunSpec(p, n_steps * p.dt_s, sim=options)
        rec = RunRecord(tmp_path / f"{kind.__name__}.csv", {"kind": "run"}, buffer_rows=4096)
        r = run_loop(be, p, cfg, record=rec, classifier=_classifier_for(spec, be))
        out.append((r, (tmp_path / f"{kind.__name__}.csv").read_bytes(), be))
    return out


CASES = {
    # the paper's Fig. 2 points (mixed, dual), a runaway, 45 s each
    "mixed": (0.98, 0.19, 1286, SimOptions(), None),
    "dual": (0.72, 0.22, 1286, SimOptions(), None),
    "runaway": (1.0, 0.4, 1286, SimOptions(), None),
    # every realism option the compiled path carries, over two blocks of 4096 steps, whose
    # length is not a multiple of the actuator's delay line (its ring crosses the block's end)
    "realism": (
        0.98,
        0.19,
        5000,
        SimOptions(
            counts_per_rev=4096,
            noise_rad=2e-4,
            actuator_delay_steps=3,
            true_beta_per_s=0.3,
            true_f_r_hz=1.02,
            quadratic_per_rad=0.01,
            seed=7,
        ),
        0.25,
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_compiled_fast_run_equals_the_python_loop(tmp_path, case):
    w, a, n, opts, limit = CASES[case]
    (fast, text_fast, be_fast), (slow, text_slow, be_slow) = _pair(tmp_path, w, a, n, opts, limit)
    assert text_fast == text_slow
    assert fast.steps == slow.steps == n
    assert fast.final.to_dict() == slow.final.to_dict()
    assert (fast.theta_final_rad, fast.phi_final_rad) == (slow.theta_final_rad, slow.phi_final_rad)
    np.testing.assert_array_equal(be_fast._x, be_slow._x)  # the simulated pendulum's state
    assert be_fast.last_drive == be_slow.last_drive
    if case == "runaway":
        assert fast.final.state == "runaway"


def test_record_text_of_a_block_equals_repr_line_by_line():
    rng = np.random.default_rng(3)
    bits = rng.integers(0, 2**64, size=30000, dtype=np.uint64).view(np.float64)  # any double
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1.7976931348623157e308, 2.0**53]
    decades = np.concatenate([10.0 ** np.arange(-20, 21), -(10.0 ** np.arange(-20, 21)) * 1.5])
    vals = np.concatenate(
        [
            bits,
            rng.normal(size=6000),
            np.round(rng.normal(size=600), 3),
            decades,
            special,
            np.arange(600) * 0.035,
        ]
    )
    vals = vals[: vals.size // 6 * 6].reshape(-1, 6)
    rows = [(11 + i, *r, None, None) for i, r in enumerate(vals.tolist())]
    assert format_columns(11, vals.T, empty_after=2) == format_lines(rows)
    assert format_columns(0, np.empty((6, 0))) == ""


def test_a_run_without_classifier_takes_the_compiled_path_too(tmp_path):
    p = LoopParameters.from_abar(0.98, 0.19)
    r = run_loop(SimBackend(p), p, LoopConfig(300))
    s = run_loop(_PythonSim(p), p, LoopConfig(300))
    assert r.final is None and s.final is None
    assert (r.theta_final_rad, r.phi_final_rad) == (s.theta_final_rad, s.phi_final_rad)


def _syncs(monkeypatch):
    """Record what each os.fsync syncs (the path behind the descriptor), then sync it."""
    import os

    real, synced = os.fsync, []

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return synced


def test_a_fast_runs_first_sidecar_is_not_synced_and_its_closed_record_is(tmp_path, monkeypatch):
    # the first sidecar of a run that is not real time (buffered lines, milliseconds) is
    # put into place unsynced; its close syncs the CSV, the final sidecar and the folder,
    # as a real-time record's close does; a real-time record syncs its first sidecar too
    synced = _syncs(monkeypatch)
    for name, rows in (("fast", 4096), ("real", 0)):
        del synced[:]
        rec = RunRecord(tmp_path / f"{name}.csv", {"kind": "run"}, buffer_rows=rows)
        first = list(synced)
        side = tmp_path / f"{name}.json"
        assert '"complete": false' in side.read_text()
        rec.append(0, 0.0, 0.1, 0.2, 0.0, 0.0, 0.0)
        rec.close({"stopped": "completed"})
        closing = synced[len(first) :]
        assert closing == [str(tmp_path / f"{name}.csv"), closing[1], str(tmp_path)]
        assert closing[1].startswith(str(tmp_path / f".{name}.json."))
        assert '"complete": true' in side.read_text()
        assert first == ([] if rows else [first[0], str(tmp_path)])
        assert rows or first[0].startswith(str(tmp_path / f".{name}.json."))
        assert sorted(p.name for p in tmp_path.iterdir() if p.stem == name) == [
            f"{name}.csv",
            f"{name}.json",
        ]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
