"""The record follower (rig.follow) against the record as read back whole (rig.read_record).

Truth is the file itself once the writer has closed it: every row the
follower returned while the record grew must be, bit for bit and in order,
the rows `read_record` reads from the finished file, none twice and none
torn.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np

from rig import (
    COLUMNS,
    LoopConfig,
    RecordFollower,
    RunRecord,
    SimBackend,
    read_record,
    run_loop,
    writing_path,
)
from stability import LoopParameters


def _concat(chunks, name):
    parts = [c[name] for c in chunks if c]
    return np.concatenate(parts) if parts else np.empty(0)


def test_follower_reads_a_growing_record_from_a_writer_thread(tmp_path):
    path = tmp_path / "g.csv"
    rng = np.random.default_rng(7)
    n_rows = 400
    values = rng.normal(size=(n_rows, 6))
    follower = RecordFollower(path)
    assert follower.poll() == {} and not follower.closed  # nothing written yet
    started = threading.Event()

    def write():
        rec = RunRecord(path, {"kind": "run"})
        started.set()
        for n in range(n_rows):
            th, ph, fv, fr, dr, la = values[n]
            # every 7th row leaves phi empty: NaN on both sides
            rec.append(n, n * 0.01, th, None if n % 7 == 0 else ph, fv, fr, dr, la, abs(la))
            if n % 25 == 0:
                time.sleep(0.002)
        rec.close({"stopped": "completed"})

    w = threading.Thread(target=write)
    w.start()
    started.wait(5)
    chunks, open_seen = [], False
    t0 = time.monotonic()
    while not follower.closed and time.monotonic() - t0 < 30:
        chunk = follower.poll()
        if not follower.closed:
            open_seen = True  # polled at least once while the run was open
            assert follower.metadata.get("closed") is False
        chunks.append(chunk)
        time.sleep(0.001)
    w.join()
    assert follower.closed and open_seen
    assert follower.metadata["closed"] is True and follower.metadata["rows"] == n_rows
    assert follower.columns == COLUMNS
    whole = read_record(path)
    assert follower.rows == whole.n_rows == n_rows
    assert sum(len(c["n"]) for c in chunks if c) == n_rows
    for name in COLUMNS:
        np.testing.assert_array_equal(_concat(chunks, name), whole[name])
    assert follower.poll()["n"].size == 0  # closed: nothing more


def test_a_line_without_its_newline_waits_until_complete(tmp_path):
    path = tmp_path / "p.csv"
    rec = RunRecord(path, {})
    rec.append(0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    follower = RecordFollower(path)
    assert follower.poll()["theta_rad"].tolist() == [0.1]
    with open(path, "a") as f:  # a writer caught mid-line
        f.write("1,0.035,0.123456789")
    assert follower.poll()["n"].size == 0 and follower.rows == 1
    with open(path, "a") as f:
        f.write("0123,,1.5,2.5,3.5,,\n")
    got = follower.poll()
    assert got["n"].tolist() == [1.0] and follower.rows == 2
    assert got["theta_rad"][0] == 0.1234567890123 and np.isnan(got["phi_rad"][0])
    assert not follower.closed


def test_a_torn_last_line_of_a_closed_record_is_dropped(tmp_path):
    # the writer died mid-line and something closed the sidecar afterwards
    path = tmp_path / "t.csv"
    path.write_text(",".join(COLUMNS) + "\n0,0.0,0.1,0.2,0.3,0.4,0.5,,\n1,0.035,0.1")
    (tmp_path / "t.json").write_text(json.dumps({"closed": True, "rows": 1}))
    follower = RecordFollower(path)
    got = follower.poll()
    assert follower.closed and got["n"].tolist() == [0.0]
    assert follower.rows == read_record(path).n_rows == 1


def test_follow_yields_a_real_time_run_until_closed(tmp_path):
    # a real loop (simulated pendulum, paced on the host clock) in a thread
    p = LoopParameters.from_abar(0.98, 0.19, dt_s=0.02)
    path = tmp_path / "r.csv"
    n_steps = 60  # 1.2 s; overruns tolerated: this test is about following, not timing
    rec = RunRecord(path, {"kind": "run"})
    cfg = LoopConfig(n_steps, realtime=True, max_overruns=n_steps)
    w = threading.Thread(target=run_loop, args=(SimBackend(p), p, cfg), kwargs={"record": rec})
    w.start()
    follower = RecordFollower(path)
    chunks = list(follower.follow(interval_s=0.05, timeout_s=10))
    w.join()
    assert follower.closed and follower.metadata["stopped"] == "completed"
    assert len(chunks) >= 2  # rows arrived while the run went on, then the close
    whole = read_record(path)
    assert follower.rows == whole.n_rows == n_steps
    np.testing.assert_array_equal(_concat(chunks, "theta_rad"), whole["theta_rad"])


def test_follow_gives_up_on_a_writer_that_never_closes(tmp_path):
    path = tmp_path / "d.csv"
    rec = RunRecord(path, {})
    rec.append(0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5)  # then the writer is gone (SIGKILL)
    follower = RecordFollower(path)
    t0 = time.monotonic()
    chunks = list(follower.follow(interval_s=0.01, timeout_s=0.2))
    assert 0.2 <= time.monotonic() - t0 < 5
    assert not follower.closed and follower.rows == 1 and len(chunks) == 1


def test_a_replacing_run_is_followed_across_its_rename(tmp_path):
    # --force over an older record: the new one is written beside it and renamed
    # over it once complete; the follower sees the new rows and the new close
    path = tmp_path / "f.csv"
    old = RunRecord(path, {"kind": "old", "software": "interreality"})
    old.append(0, 0.0, 9.0, 9.0, 9.0, 9.0, 9.0)
    old.close({"stopped": "completed"})
    live = writing_path(path, force=True)
    assert live != path and writing_path(path) == path
    rec = RunRecord(path, {"kind": "new", "software": "interreality"}, force=True)
    assert rec.path == live  # the writer agrees on where it writes
    follower = RecordFollower(live)
    for n in range(3):
        rec.append(n, n * 0.01, 0.1 * n, 0.2, 0.3, 0.4, 0.5)
    assert follower.poll()["theta_rad"].tolist() == [0.0, 0.1, 0.2]
    rec.append(3, 0.03, 0.3, 0.2, 0.3, 0.4, 0.5)
    rec.close({"stopped": "completed"})
    assert not live.exists()  # renamed over the old record
    got = follower.poll()
    assert follower.closed and got["theta_rad"].tolist() == [0.3]
    assert follower.metadata["kind"] == "new" and follower.metadata["rows"] == 4
    assert read_record(path).n_rows == follower.rows == 4
