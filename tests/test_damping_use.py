"""The damping object end to end: a calibration's damping model reaches the theory, the
runs, the sweeps and the report, and each says what it used of it."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import cli

from stability import (
    CALIBRATION_SCHEMA,
    CALIBRATION_SCHEMA_VERSION,
    DampingModel,
    ModelParameters,
    ParameterUncertainty,
    TongueRequest,
    compute_tongue,
)

#: the calibrated pendulum of these tests (made up, within the ranges of data/real):
#: beta 0.4 1/s linear part, quadratic drag 0.3 1/rad, f_r 1.57 Hz
BETA, QUAD, FR = 0.4, 0.3, 1.57


def _cal_file(path, quadratic=QUAD, coulomb=0.0, model="quadratic"):
    """A calibration file of the schema `interreality calibrate` writes."""
    path.write_text(
        json.dumps(
            {
                "schema": CALIBRATION_SCHEMA,
                "schema_version": CALIBRATION_SCHEMA_VERSION,
                "beta": BETA,
                "beta_sigma": 0.02,
                "f_r": FR,
                "f_r_sigma": 0.002,
                "damping_model": model,
                "damping_coefficients": {
                    "beta_per_s": BETA,
                    "quadratic_per_rad": quadratic,
                    "coulomb_rad_per_s2": coulomb,
                },
            }
        )
    )
    return path


@pytest.fixture
def cal(tmp_path):
    return _cal_file(tmp_path / "cal.json")


def test_tongue_uses_the_linear_part_and_names_the_quadratic_term(capsys, cal):
    code, out, err = cli(capsys, "tongue", "--calibration", str(cal), "--abar", "0.2:0.3:2")
    assert code == 0 and "damping: quadratic (calibration)" in out  # the summary says so
    code, out, err = cli(
        capsys, "tongue", "--calibration", str(cal), "--abar", "0.2:0.3:2", "--json"
    )
    assert code == 0, err
    d = json.loads(out)
    dm = d["damping"]
    assert (dm["model"], dm["source"]) == ("quadratic", "calibration")
    assert (dm["beta_per_s"], dm["quadratic_per_rad"], dm["coulomb_rad_per_s2"]) == (
        BETA,
        QUAD,
        0.0,
    )
    assert dm["terms_used"] == ["linear"] and dm["not_applicable"] == ["quadratic"]
    assert "quadratic term is not applicable" in dm["used"] and dm["linear_theory_applies"]
    # the equivalent beta at 0.3 rad, against the small-amplitude harmonic balance
    # beta + 4 c_q omega_0 A / (3 pi) (Den Hartog, Mechanical Vibrations, sec. 2.15); at
    # A = 0.3 rad the pendulum's orbit differs from the harmonic one by A^2/16 ~ 0.6 %
    w0, a = 2 * math.pi * FR, 0.3
    eq = dm["equivalent_linear"]
    assert eq["amplitude_rad"] == a
    assert eq["beta_per_s"] == pytest.approx(BETA + 4 * QUAD * w0 * a / (3 * math.pi), rel=0.01)
    # the edges are those of the linear part alone
    code, out, err = cli(
        capsys, "tongue", "--beta", str(BETA), "--fr", str(FR), "--abar", "0.2:0.3:2", "--json"
    )
    plain = json.loads(out)

    def edges(rows):
        return [(r["wbar_low"], r["wbar_high"], r["edge"]) for r in rows]

    assert edges(d["boundaries"]) == edges(plain["boundaries"])
    assert plain["damping"]["model"] == "linear" and plain["damping"]["source"] == "flag"


def test_coulomb_friction_is_named_where_the_linear_theory_does_not_apply(capsys, tmp_path):
    cal = _cal_file(tmp_path / "c.json", quadratic=0.0, coulomb=0.05, model="coulomb")
    code, out, err = cli(capsys, "tongue", "--calibration", str(cal), "--abar", "0.3", "--json")
    assert code == 0, err
    dm = json.loads(out)["damping"]
    assert dm["model"] == "coulomb" and not dm["linear_theory_applies"]
    assert dm["not_applicable"] == ["coulomb"]
    assert "does not apply at small amplitude" in dm["used"]
    assert dm["equivalent_linear"]["small_amplitude_limit_per_s"] is None


def _run(capsys, tmp_path, name, *flags, duration="4"):
    code, out, err = cli(
        capsys,
        *("run", "--wbar", "1.0", "--abar", "0.2", "--duration", duration, "--seed", "1"),
        *("--out", str(tmp_path / f"{name}.csv"), "--json", *flags),
    )
    assert code == 0, err
    return json.loads(out)


def test_a_calibration_sets_the_simulated_pendulums_damping(capsys, tmp_path, cal):
    by_cal = _run(capsys, tmp_path, "bycal", "--calibration", str(cal))
    by_flag = _run(capsys, tmp_path, "flag", "--beta", str(BETA), "--fr", str(FR),
                   "--quadratic", str(QUAD))  # fmt: skip
    linear = _run(capsys, tmp_path, "lin", "--beta", str(BETA), "--fr", str(FR))
    # the calibration's quadratic drag is simulated exactly as --quadratic simulates it
    for k in ("theta_final", "phi_final", "X", "steps"):
        assert by_cal[k] == by_flag[k], k
    assert by_cal["theta_final"] != linear["theta_final"]
    dm = by_cal["damping"]
    assert (dm["model"], dm["source"]) == ("quadratic", "calibration")
    assert dm["quadratic_per_rad"] == QUAD
    assert dm["terms_used"] == ["linear", "quadratic"] and not dm["not_applicable"]
    assert by_flag["damping"]["source"] == "flag" and linear["damping"]["model"] == "linear"
    # the record's sidecar says so too
    side = json.loads((tmp_path / "bycal.json").read_text())
    assert side["damping"]["model"] == "quadratic"
    # the flag over the calibration (CLI.md's precedence)
    off = _run(capsys, tmp_path, "off", "--calibration", str(cal), "--quadratic", "0")
    assert off["theta_final"] == linear["theta_final"] and off["damping"]["model"] == "linear"


def test_a_calibration_sets_the_swept_pendulums_damping(capsys, tmp_path, cal):
    import xarray as xr

    code, out, err = cli(
        capsys,
        *("sweep", "--wbar", "1.0", "--abar", "0.2", "--duration", "30"),
        *("--calibration", str(cal)),
        *("--out", str(tmp_path / "s.zarr"), "--json"),
    )
    assert code == 0, err
    d = json.loads(out)
    assert d["damping"]["model"] == "quadratic" and d["damping"]["source"] == "calibration"
    X = float(xr.open_zarr(tmp_path / "s.zarr")["X"].values.ravel()[0])
    # the batch engine is the run's step code, bit for bit (rig.batch): the same X (the
    # largest |theta| after 25 s)
    run = _run(capsys, tmp_path, "r", "--calibration", str(cal), "--phi0", "0.3", duration="30")
    assert X == run["X"] and X > 0
    lin = _run(capsys, tmp_path, "l", "--beta", str(BETA), "--fr", str(FR), duration="30")
    assert X != lin["X"]


def test_tongue_request_of_the_parameter_objects():
    model = ModelParameters(BETA, FR, 0.0, damping_r=DampingModel(BETA, QUAD))
    req = TongueRequest.of(model, ParameterUncertainty(0.02, None), "calibration", abar=[0.3])
    assert req.model == model and req.uncertainty.sigma_f == 0.0 and req.has_band
    d = compute_tongue(req).to_dict()
    assert (d["beta"], d["f_r"], d["sigma_beta"], d["sigma_fr"]) == (BETA, FR, 0.02, 0.0)
    assert d["damping"]["not_applicable"] == ["quadratic"]
    with pytest.raises(ValueError, match="damping_r: expected the linear part"):
        TongueRequest(beta=0.45, damping_r=DampingModel(BETA))


def _normalised(obj):
    """The object without what a clock or a timer sets."""
    if isinstance(obj, dict):
        return {
            k: _normalised(v)
            for k, v in obj.items()
            if k not in {"time", "start_time", "end_time", "elapsed_s", "timing", "wall_s"}
        }
    if isinstance(obj, list):
        return [_normalised(v) for v in obj]
    return obj


#: one process: a quadratic decay recorded, calibrated (the model chosen by the data),
#: and that calibration given to tongue and run; prints each command's JSON
_PIPELINE = """
import contextlib, io, json, sys
from reports.cli import main
outs = []
for argv in (
    ["record-decay", "--duration", "20", "--noise", "0.001", "--seed", "1",
     "--quadratic", "0.2", "--out", "decay.csv", "-q"],
    ["calibrate", "decay.csv", "--out", "cal.json", "--json"],
    ["tongue", "--calibration", "cal.json", "--abar", "0.25", "--json"],
    ["run", "--calibration", "cal.json", "--wbar", "1", "--abar", "0.2", "--duration", "3",
     "--seed", "2", "--out", "run.csv", "--json"],
):
    f = io.StringIO()
    with contextlib.redirect_stdout(f):
        assert main(argv) == 0, argv
    outs.append(f.getvalue())
print(json.dumps(outs[1:]))
"""


def test_the_same_calibration_under_two_hash_seeds(tmp_path):
    results = []
    for seed in ("0", "4242"):
        work = tmp_path / seed
        work.mkdir()
        env = dict(os.environ, PYTHONHASHSEED=seed)
        p = subprocess.run(
            [sys.executable, "-c", _PIPELINE],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert p.returncode == 0, p.stderr
        outs = [_normalised(json.loads(o)) for o in json.loads(p.stdout)]
        files = [_normalised(json.loads((work / n).read_text())) for n in ("cal.json", "run.json")]
        # the SHA-256 of the calibration file covers its time of writing: set aside (its
        # content, times aside, is compared above)
        files[1]["inputs"]["calibration"].pop("sha256")
        csv = (work / "run.csv").read_bytes()
        results.append((outs, files, csv))
    assert results[0] == results[1]
    cal_out, tongue_out, run_out = results[0][0]
    assert cal_out["damping_model"] == "quadratic"  # the data choose the model...
    assert tongue_out["damping"]["not_applicable"] == ["quadratic"]  # ...the theory names it
    assert run_out["damping"]["terms_used"] == ["linear", "quadratic"]  # ...the run uses it


@pytest.mark.slow
def test_the_report_uses_the_calibrations_damping(tmp_path, capsys, cal):
    code, out, err = cli(
        capsys, "report", "--quick", "--calibration", str(cal), "--out", str(tmp_path / "r"),
        "--json",
    )  # fmt: skip
    assert code == 0, err
    c = json.loads(Path(json.loads(out)["data"]).read_text())
    dm = c["damping"]
    assert (dm["model"], dm["source"]) == ("quadratic", "calibration")
    assert dm["quadratic_per_rad"] == QUAD
    assert dm["theory"]["not_applicable"] == ["quadratic"]
    assert dm["simulation"]["terms_used"] == ["linear", "quadratic"]
    assert "theory: the linear part" in dm["used"] and "simulation: the whole" in dm["used"]
    assert c["theory"]["damping"] == dm["theory"]
    # the report's simulated runs are those of `run --calibration` (its commands)
    cmd = next(v for k, v in c["provenance"]["commands"].items() if k.startswith("simulation run"))
    assert "--calibration" in cmd
    assert np.isfinite(dm["equivalent_linear"]["beta_per_s"])
