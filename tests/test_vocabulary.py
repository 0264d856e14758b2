"""One vocabulary: one split rule, one builder of parameter vectors, one parameter object."""

import numpy as np
import pytest

from rig import point_inputs
from stability import (
    PAPER,
    DampingModel,
    LoopParameters,
    ModelParameters,
    ParameterUncertainty,
    check_dt,
    parameter_vector,
    parameter_vectors,
    split_abar,
    split_couplings,
)


def test_the_batch_splits_abar_by_split_abars_rule():
    # CLI.md's rule, scalar (split_abar) and per point (split_couplings, the batch's):
    # the same a_v, a_r, and the same refusal of a_r = 0 with abar > 0
    abar = np.array([0.0, 0.1, 0.25, 0.4])
    for a_r in (None, 0.3, np.array([0.2, 0.3, 0.5, 0.8])):
        av, ar = split_couplings(abar, a_r)
        for k, a in enumerate(abar):
            r = None if a_r is None else float(np.broadcast_to(a_r, abar.shape)[k])
            c = split_abar(float(a), a_r=r)
            assert (av[k], ar[k]) == pytest.approx((c.a_v, c.a_r), rel=1e-15)
    assert split_couplings([0.0], 0.0)[0][0] == split_abar(0.0, a_r=0.0).a_v == 0.0
    with pytest.raises(ValueError, match="ar: expected a number > 0 when abar > 0"):
        split_abar(0.2, a_r=0.0)
    with pytest.raises(ValueError, match="ar: expected a number > 0 when abar > 0"):
        split_couplings([0.0, 0.2], [0.3, 0.0])
    base = LoopParameters(dt_s=PAPER.dt_s)
    with pytest.raises(ValueError, match="ar: expected a number > 0 when abar > 0"):
        point_inputs(base, [1.0, 1.0], [0.0, 0.2], a_r=[0.3, 0.0])  # was a_v = 0 silently


def test_parameter_vectors_are_parameter_vector_row_by_row():
    base = LoopParameters(
        dt_s=0.035, damping_r=DampingModel(0.3, 0.02, 0.005), delay_steps=2, velocity="difference"
    )
    w = np.array([0.5, 0.98, 1.37])
    av, ar = np.array([0.1, 0.2, 0.0]), np.array([0.4, 0.19, 0.0])
    ps = parameter_vectors(base, w, av, ar)
    for k in range(w.size):
        one = parameter_vector(base.replace(wbar=w[k], a_v=av[k], a_r=ar[k]))
        assert np.array_equal(ps[k], one)  # bit for bit: a batch's point is a single run
    ps2, _ = point_inputs(base, w, np.sqrt(av * ar), a_r=ar[0])
    assert ps2.shape == ps.shape
    with pytest.raises(ValueError, match="wbar: expected numbers > 0"):
        parameter_vectors(base, [0.0], [0.1], [0.1])


def test_model_parameters_and_uncertainty_speak_the_json_names():
    m = ModelParameters.from_rates(0.4, 1.6, 0.035, 1, "state", beta_r=0.5)
    assert m.to_dict() == {
        "beta": 0.4,
        "f_r": 1.6,
        "dt": 0.035,
        "delay_steps": 1,
        "velocity": "state",
        "beta_r": 0.5,
    }
    p = m.at(1.1, 0.2, 0.3)
    assert (p.wbar, p.a_v, p.a_r, p.beta_r_per_s, p.delay_steps) == (1.1, 0.2, 0.3, 0.5, 1)
    assert ModelParameters.of(p) == m
    with pytest.raises(ValueError, match="fr: expected a number > 0"):
        ModelParameters(f_r_hz=0.0)
    u = ParameterUncertainty(0.2, None)
    assert u.given and u.to_dict() == {"sigma_beta": 0.2, "sigma_fr": 0.0}
    assert ParameterUncertainty.paper().to_dict() == {
        "sigma_beta": PAPER.sigma_beta_per_s,
        "sigma_fr": PAPER.sigma_f_hz,
    }
    assert not ParameterUncertainty().given
    with pytest.raises(ValueError, match="sigma-fr: expected a number >= 0"):
        ParameterUncertainty(None, -1.0)


def test_one_dt_check_for_the_theory_and_the_loop():
    # a quarter of the shortest natural period, 1 / (4 f_r max(1, wbar_max))
    assert check_dt(0.035, 1.57) == 0.035
    with pytest.raises(ValueError, match="dt: expected at most a quarter"):
        check_dt(1 / (4 * 1.57) * 1.001, 1.57)
    with pytest.raises(ValueError, match="dt: expected at most a quarter"):
        check_dt(0.1, 1.57, wbar_max=2.0)  # 1 / (4 * 1.57 * 2) = 0.0796 s
