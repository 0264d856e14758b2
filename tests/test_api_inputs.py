"""Bad input to the Python API: one ValueError naming the argument, before anything is
allocated or run."""

import math
import tracemalloc

import numpy as np
import pytest
from conftest import cli as _cli

from ident import TongueDesign
from rig import RunSpec, SweepSpec, response_curve, run_experiment, run_points, sweep
from stability import LoopParameters, MemoryLimitError

P = LoopParameters()


@pytest.mark.parametrize(
    ("wbar", "abar", "match"),
    [
        ([np.nan, 1.0], [0.2], "wbar: expected finite numbers > 0, found nan"),
        ([0.0, 1.0], [0.2], "wbar: expected finite numbers > 0, found 0.0"),
        ([1.0], [0.2, -0.1], "abar: expected finite numbers >= 0, found -0.1"),
        ([1.0], [np.inf], "abar: expected finite numbers >= 0, found inf"),
        ([], [0.2], r"wbar: expected a 1-D axis of at least one value, found shape \(0,\)"),
        (np.ones((2, 2)), [0.2], r"wbar: expected a 1-D axis .* found shape \(2, 2\)"),
    ],
)
def test_a_sweep_spec_refuses_a_bad_axis(wbar, abar, match):
    with pytest.raises(ValueError, match=match):
        SweepSpec(wbar, abar, P)


def test_a_grid_too_big_is_refused_before_it_is_allocated():
    # 1e5 x 1e5 points at rig.store.BYTES_PER_POINT (48) plan 447 GiB, above the default
    # limit; the axes themselves are 1.6 MB
    w, a = np.linspace(0.5, 1.7, 100_000), np.linspace(0, 0.4, 100_000)
    tracemalloc.start()
    try:
        with pytest.raises(MemoryLimitError, match="wbar/abar: a grid of 10000000000 points"):
            sweep(SweepSpec(w, a, P))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6


def test_a_sweep_spec_takes_lists_as_float_axes():
    s = SweepSpec([1, 1.1], (0.3,), P)
    assert s.wbar.dtype == np.float64 and s.abar.tolist() == [0.3]


@pytest.mark.parametrize("n_steps", [-5, 12.7, float("nan"), 2.0**63])
def test_run_points_refuses_a_step_count_that_is_not_whole(n_steps):
    with pytest.raises(ValueError, match="n_steps: expected whole numbers >= 0"):
        run_points(P, [1.0], [0.2], n_steps=n_steps)


def test_run_points_pairs_its_points_or_broadcasts_one_value():
    with pytest.raises(ValueError, match="wbar, abar: expected one value per point .* 2 and 3"):
        run_points(P, [1.0, 1.1], [0.2, 0.3, 0.4], n_steps=10)
    # one wbar (or one abar) for all points: the same bits as the value written out
    one = run_points(P, [1.0], [0.2, 0.3], n_steps=1286)
    both = run_points(P, [1.0, 1.0], [0.2, 0.3], n_steps=1286)
    np.testing.assert_array_equal(one.X, both.X)
    np.testing.assert_array_equal(one.state, both.state)
    assert run_points(P, [], [0.2], n_steps=10).state.size == 0


@pytest.mark.parametrize("kick", [float("nan"), math.pi, -4.0, 100.0])
def test_a_response_curve_refuses_a_kick_over_the_top(kick, capsys):
    spec = SweepSpec([1.0, 1.1], [0.364], P)
    with pytest.raises(ValueError, match="kick: expected an angle .* below pi"):
        response_curve(spec, kick_rad=kick)
    args = ["response", "--abar", "0.364", "--wbar", "1:1.1:2", "--kick", repr(kick)]
    code, _, err = _cli(capsys, *args)
    assert code == 2 and err.count("\n") == 1 and "--kick: expected" in err


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((-0.45, 1.57, 0.035), "beta: expected a number >= 0, found -0.45"),
        ((0.45, float("nan"), 0.035), "f_r: expected a finite number, found nan"),
        ((0.45, 1.57, 0.0), "dt: expected a number > 0, found 0.0"),
    ],
)
def test_a_tongue_design_refuses_bad_nominal_parameters(args, match):
    with pytest.raises(ValueError, match=match):
        TongueDesign(*args)


def test_a_design_step_refuses_runs_it_cannot_read():
    d = TongueDesign(0.45, 1.57, 0.035)
    # a label that is not a state (a typo) used to count as undetermined
    with pytest.raises(ValueError, match="state: expected one of dual, mixed, .* 'locked'"):
        d.step([1.0], [0.25], ["locked"], [0.0], [0.01], remaining=10, X_rad=[0.1])
    with pytest.raises(ValueError, match="runs: expected wbar, abar and state of one length"):
        d.step([1.0], [0.25, 0.4], ["mixed"], [0.0], [0.01], remaining=10, X_rad=[0.1])
    with pytest.raises(ValueError, match="growth_per_s, growth_se_per_s, X_rad: expected one"):
        d.step([1.0], [0.25], ["mixed"], [0.0, 1.0], [0.01], remaining=10, X_rad=[0.1])
    # the seed's first point, as before, for no runs and for one good run
    first = d.step([], [], [], remaining=10)
    assert first.phase == "seed"
    assert d.step([first.wbar], [first.abar], ["dual"], [-0.1], [0.01], 10, [0.01]).phase == "seed"


def test_a_delay_whose_jacobian_does_not_fit_is_refused_before_it_is_allocated():
    # a delay of 1e6 steps: Jacobians of (9 + 1e6)^2 entries, 48 bytes each
    # (stability.step.JACOBIAN_BYTES_PER_ENTRY), about 44 TiB, above the default 4 GiB
    from stability import sampled_boundaries, spectral_radius

    match = "delay_steps: a loop state of 1000009 values does not fit in memory"
    with pytest.raises(MemoryLimitError, match=match):
        sampled_boundaries([0.3], dt=0.035, delay_steps=10**6)
    with pytest.raises(MemoryLimitError, match=match):
        spectral_radius(LoopParameters.from_abar(1.0, 0.3, delay_steps=10**6))


def test_a_delay_line_that_does_not_fit_is_refused_before_it_is_allocated():
    # a run's state holds its delay line: 1e10 steps of float64 (and a copy), 149 GiB
    p = LoopParameters.from_abar(1.0, 0.3, delay_steps=10**10)
    match = "delay_steps: a loop state of 10000000009 values does not fit in memory"
    with pytest.raises(MemoryLimitError, match=match):
        run_experiment(RunSpec(p))
    with pytest.raises(MemoryLimitError, match=match):
        run_points(p, [1.0], [0.3], n_steps=10)


@pytest.mark.parametrize("n", [-5, 0, 1, 2.5, float("nan"), True])
def test_a_band_refuses_a_sample_count_that_is_not_a_whole_number_from_2(n):
    from stability import TongueRequest, boundary_band

    with pytest.raises(ValueError, match="n-samples: expected a whole number >= 2"):
        TongueRequest(dt=0.035, sigma_beta=0.2, sigma_f=0.01, n_samples_sampled=n)
    with pytest.raises(ValueError, match="n-samples: expected a whole number >= 2"):
        boundary_band([0.3], n_samples=n)


def test_a_band_too_big_is_refused_before_its_draws_are_allocated():
    # 1e10 draws over one row plan 8 * 1e10 * 16 bytes (1.2 TiB); they used to be drawn,
    # numpy failing to allocate 149 GiB
    from stability import TongueRequest, boundary_band, compute_tongue

    match = "n-samples: a Monte Carlo of 10000000000 samples over 1 rows does not fit"
    with pytest.raises(MemoryLimitError, match=match):
        boundary_band([0.3], n_samples=10**10)
    req = TongueRequest(
        dt=0.035, sigma_beta=0.2, sigma_f=0.01, abar=(0.3,), n_samples_sampled=10**10
    )
    with pytest.raises(MemoryLimitError, match=match):
        compute_tongue(req)
