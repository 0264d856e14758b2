"""File formats and state codes, each defined once on the ground floor, reader beside writer."""

import json
import math

import numpy as np
import pytest

import ident.tongue_fit
import rig
from stability import (
    CALIBRATION_SCHEMA,
    CALIBRATION_SCHEMA_VERSION,
    RECORD_SCHEMA,
    RECORD_SCHEMA_VERSION,
    STATE_CODES,
    STATES,
    LoopParameters,
    read_calibration,
    read_record,
    read_sidecar,
    release_time,
    state_name,
    write_calibration,
)
from stability.records import RunRecord


def test_state_names_and_codes_are_one_table():
    assert STATES == ("dual", "mixed", "undetermined", "runaway")  # the dataset's flag order
    assert [state_name(c) for c in range(4)] == list(STATES)
    assert all(STATES[STATE_CODES[s]] == s for s in STATES)
    # the rig and the identification use the very same objects, no copies
    assert rig.STATES is STATES and rig.STATE_CODES is STATE_CODES
    assert ident.tongue_fit.STATES is STATES
    with pytest.raises(ValueError, match="state code: expected one of 0-3, found 4"):
        state_name(4)


def test_a_sweep_store_states_its_codes_from_the_table(tmp_path):
    from rig import SweepSpec, sweep
    from stability.states import FLAG_MEANINGS, FLAG_VALUES

    ds = sweep(SweepSpec(np.array([0.98]), np.array([0.19]), LoopParameters()), workers=1).dataset
    attrs = ds["state"].attrs
    assert list(attrs["flag_values"]) == FLAG_VALUES == [0, 1, 2, 3]
    assert attrs["flag_meanings"].split() == list(STATES) and FLAG_MEANINGS == " ".join(STATES)


def _decay_record(path, n=60, held=20):
    """A record of a pendulum held at 0.3 rad for `held` steps, then released (4096 counts):
    a linear free decay at the paper's beta 0.45 1/s and 1.57 Hz, sampled every 35 ms."""
    q = 2 * math.pi / 4096
    rec = RunRecord(path, {"kind": "decay"})
    for k in range(n):
        t = (k - held + 1) * 0.035
        th = 0.3 if k < held else 0.3 * math.exp(-0.45 * t) * math.cos(2 * math.pi * 1.57 * t)
        rec.append(k, k * 0.035, q * round(th / q), math.nan, math.nan, 0.0, 0.0)
    rec.close({"stopped": "completed"})
    return q


def test_record_sidecar_carries_its_schema_and_refuses_another(tmp_path):
    p = tmp_path / "r.csv"
    _decay_record(p)
    meta = read_sidecar(p)
    assert (meta["schema"], meta["schema_version"]) == (RECORD_SCHEMA, RECORD_SCHEMA_VERSION)
    assert read_record(p).n_rows == 60
    side = tmp_path / "r.json"
    side.write_text(json.dumps({**meta, "schema_version": RECORD_SCHEMA_VERSION + 1}))
    with pytest.raises(ValueError, match="expected schema 'interreality.record' version 1"):
        read_record(p)
    # a sidecar written before the schema fields is version 1
    side.write_text(json.dumps({k: v for k, v in meta.items() if not k.startswith("schema")}))
    assert read_record(p).metadata["record"] == "r.csv"


def test_one_partial_line_rule_for_every_reader_of_a_record(tmp_path):
    # a record cut mid-line: the run-record reader and the calibration's reader drop the
    # same line and say it in the same words (stability.outputs.partial_line_note)
    from ident import ReadOptions, read_recording

    p = tmp_path / "cut.csv"
    _decay_record(p, n=200, held=4)
    with open(p, "a") as f:
        f.write("200,7.0,0.1")  # a line without its end
    notes = read_record(p).notes
    (r,) = read_recording(p, ReadOptions())  # one recording (no groups)
    assert r.t_s.size == read_record(p).n_rows == 200
    assert len(notes) == 1 and "last line was cut (11 bytes with no line end)" in notes[0]
    assert r.metadata["partial_last_line_dropped"] and notes[0] in r.metadata["notes"]


def test_release_time_has_one_meaning(tmp_path):
    # the record's release_s and a calibration's per-decay release_s: when the pendulum
    # was let go. Truth: held for 4 steps (fewer than the calibration's clipping check
    # refuses), so the last held sample is at 3 dt.
    p = tmp_path / "h.csv"
    q = _decay_record(p, n=400, held=4)
    d = read_record(p)
    assert release_time(d["t_s"], d["theta_rad"], q) == pytest.approx(3 * 0.035)
    from ident import ReadOptions, calibrate

    per = calibrate([p], ReadOptions(resolution_rad=q), damping="linear").to_dict()["per_file"]
    # the fit's release is the largest turning point, within one sample of the held end
    assert abs(per[0]["release_s"] - 3 * 0.035) <= 0.035 + 1e-12
    assert per[0]["fit_start_s"] >= per[0]["release_s"] - 1e-12
    assert per[0]["fit_end_s"] > per[0]["fit_start_s"]


def test_calibration_written_and_read_by_one_module(tmp_path):
    d = {"beta": 0.5, "beta_sigma": 0.01, "f_r": 1.6, "f_r_sigma": 0.001}
    out = write_calibration(tmp_path / "c.json", d)
    assert list(out)[:2] == ["schema", "schema_version"]
    assert (out["schema"], out["schema_version"]) == (
        CALIBRATION_SCHEMA,
        CALIBRATION_SCHEMA_VERSION,
    )
    c = read_calibration(tmp_path / "c.json")
    assert (c.beta, c.beta_sigma, c.f_r, c.f_r_sigma) == (0.5, 0.01, 1.6, 0.001)
    with pytest.raises(ValueError, match="schema_version: expected 1, found 2"):
        write_calibration(tmp_path / "x.json", {**d, "schema_version": 2})
    assert not (tmp_path / "x.json").exists()
