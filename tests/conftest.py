"""Shared fixtures. Reference values name their source in each test."""

import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_parameter_sets(n, seed=7):
    """(beta_v, beta_r, f_r, wbar) drawn over physically sensible ranges."""
    r = np.random.default_rng(seed)
    return [
        (
            float(r.uniform(0.05, 1.5)),
            float(r.uniform(0.05, 1.5)),
            float(r.uniform(0.5, 3.0)),
            float(r.uniform(0.5, 1.8)),
        )
        for _ in range(n)
    ]


def steps(duration_s, dt_s=0.035):
    """Loop steps of a run: round(duration / dt) (CLI.md; dt defaults to the paper's 35 ms)."""
    return round(duration_s / dt_s)


def cli(capsys, *args):
    """Run the command line in-process: (exit status, stdout, stderr)."""
    from reports.cli import main

    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err
