"""Where the linear theory stops: the onset with Coulomb friction (`rig.coulomb_onset`)."""

import numpy as np
import pytest

from rig import coulomb_onset
from stability import LoopParameters

BASE = LoopParameters(beta_v_per_s=0.45, f_r_hz=1.57, dt_s=0.035)


def test_a_stuck_pendulum_needs_a_finite_kick_inside_the_linear_tongue():
    # abar = a_r = 0.364 (the response line, the emulated rig's lever), Coulomb friction
    # 0.005 rad/s^2 (the emulated pendulum's): without friction a kick of 1e-5 rad grows
    # and locks at every point inside the linear tongue (its rest state is unstable,
    # the sampled theory); with friction it stays at rest, and a kick of 0.3 rad locks.
    r = coulomb_onset(BASE, 0.364, a_r=0.364, coulomb_rad_per_s2=0.005, n_wbar=3)
    assert r.linear_low < r.wbar.min() and r.wbar.max() < r.linear_high
    assert r.without["small"] == ["mixed"] * 3 and r.without["large"] == ["mixed"] * 3
    assert r.with_coulomb["small"] == ["dual"] * 3 and r.with_coulomb["large"] == ["mixed"] * 3
    thr = r.threshold_rad
    assert np.all(np.isfinite(thr)) and np.all((1e-5 < thr) & (thr < 0.3))
    # near the edges the rest state grows more slowly: a larger kick is needed
    assert thr[0] > thr[1] < thr[2]
    # the break-away scale: the drive a_r wbar^2 omega_0^2 phi_0 against c_c; the
    # threshold is of that order (a factor 1..20 above it)
    scale = 0.005 / (0.364 * (r.wbar * BASE.omega0) ** 2)
    assert np.all((thr > scale) & (thr < 20 * scale))
    d = r.to_dict()
    assert d["with_coulomb"]["small"] == ["dual"] * 3 and len(d["threshold_rad"]) == 3
    assert "stays at rest at 3 of 3 points" in r.summary()


def test_the_kick_threshold_scales_with_the_coulomb_friction():
    # at small amplitude the loop is linear but for the friction's sign(theta'), which
    # is scale-free: c_c -> 4 c_c with every amplitude x 4 leaves the equations as they
    # were, so the threshold is 4 times larger (the bisection's bracket is 1 % wide,
    # the sine's cubic term ~ 1e-6 at these amplitudes)
    one = coulomb_onset(BASE, 0.3, a_r=0.364, coulomb_rad_per_s2=0.005, n_wbar=1, rounds=12)
    four = coulomb_onset(BASE, 0.3, a_r=0.364, coulomb_rad_per_s2=0.02, n_wbar=1, rounds=12)
    assert four.threshold_rad[0] / one.threshold_rad[0] == pytest.approx(4.0, rel=0.03)


def test_bad_onset_requests_are_refused():
    with pytest.raises(ValueError, match="coulomb"):
        coulomb_onset(BASE, 0.3, a_r=0.364, coulomb_rad_per_s2=0.0)
    with pytest.raises(ValueError, match="kicks"):
        coulomb_onset(BASE, 0.3, a_r=0.364, coulomb_rad_per_s2=0.01, kick_small_rad=0.5)
    with pytest.raises(ValueError, match="no linear tongue"):
        coulomb_onset(BASE, 0.05, a_r=0.364, coulomb_rad_per_s2=0.01)
