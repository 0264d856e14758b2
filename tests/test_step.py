"""The loop step: Runge-Kutta order, histories, delay, velocity modes."""

import math

import numpy as np
import pytest
from conftest import steps
from scipy.integrate import solve_ivp

from stability import (
    CASH_KARP,
    DampingModel,
    LoopParameters,
    initial_state,
    loop_jacobian,
    loop_step,
    parameter_vector,
    rk5_pendulum,
    simulate_loop,
    state_size,
)
from stability.step import STATE_DR1, STATE_DR2, STATE_PHI, STATE_TH1, STATE_TH2, pendulum_accel


def _integrate(n, T=2.0, x0=1.2, beta=0.45, cq=0.0, omega2=40.0, forcing=3.0, every=1):
    h = T / n
    x, v = x0, 0.0
    out = []
    for i in range(n):
        x, v = rk5_pendulum(x, v, h, beta, cq, 0.0, omega2, forcing)
        if (i + 1) % every == 0:
            out.append((x, v))
    return np.array(out)


def test_tableau_is_consistent():
    for i, row in enumerate(CASH_KARP.a):
        assert sum(row) == pytest.approx(CASH_KARP.c[i])
    assert sum(CASH_KARP.b) == pytest.approx(1.0)


def test_runge_kutta_step_is_fifth_order():
    # Truth: DOP853 at rtol 1e-13 on the nonlinear, damped, forced pendulum
    # (smooth: the quadratic term v|v| is only C1 at v = 0 and lowers the order).
    def rhs(t, y):
        return [y[1], pendulum_accel(y[0], y[1], 0.45, 0.0, 0.0, 40.0, 3.0)]

    # Error: the largest over 16 common instants, so that no single instant
    # where an error component happens to cross zero spoils the ratio.
    t_eval = np.linspace(0, 2.0, 17)[1:]
    ref = solve_ivp(
        rhs, (0, 2.0), [1.2, 0.0], method="DOP853", rtol=1e-13, atol=1e-13, t_eval=t_eval
    ).y.T
    ns = [32, 64, 128, 256]
    errs = [np.abs(_integrate(n, every=n // 16) - ref).max() for n in ns]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(ns) - 1)]
    assert all(4.6 < o < 5.6 for o in orders), orders


def test_initial_histories():
    x = initial_state(0.3, delay_steps=2)
    assert x.size == state_size(2)
    assert x[STATE_PHI] == 0.3 and x[STATE_DR1] == 0.3 and x[STATE_DR2] == 0.3
    assert x[STATE_TH1] == 0.0 and x[STATE_TH2] == 0.0


def test_uncoupled_loop_is_a_free_virtual_pendulum():
    # With a_v = a_r = 0 theta stays at rest and phi follows eq. (1) freely.
    p = LoopParameters(wbar=1.2, a_v=0.0, a_r=0.0, dt_s=0.035)
    tr = simulate_loop(p, 200, phi0_rad=0.3)
    assert np.all(tr.theta_rad == 0.0)
    w2 = (1.2 * p.omega0) ** 2

    def rhs(t, y):
        return [y[1], -2 * 0.45 * y[1] - w2 * math.sin(y[0])]

    t_eval = (np.arange(200) + 1) * 0.035  # phi_n is the state after n+1 steps
    ref = solve_ivp(
        rhs, (0, t_eval[-1]), [0.3, 0.0], t_eval=t_eval, method="DOP853", rtol=1e-12, atol=1e-12
    ).y[0]
    err = np.abs(tr.phi_rad - ref).max()
    # Half the period: the error falls by about 2^5 (fifth-order global error).
    half = simulate_loop(p.replace(dt_s=0.0175), 400, phi0_rad=0.3).phi_rad[1::2]
    err_half = np.abs(half - ref).max()
    assert err < 1e-5
    assert 20 < err / err_half < 45


def test_first_step_second_differences():
    p = LoopParameters.from_abar(1.0, 0.2, dt_s=0.035)
    tr = simulate_loop(p, 3, phi0_rad=0.3)
    dt2 = 0.035**2
    assert tr.fv[0] == 0.0  # theta_0 = theta_-1 = theta_-2 = 0
    assert tr.fr[0] == pytest.approx((tr.phi_rad[0] - 0.3) / dt2)
    assert tr.fr[1] == pytest.approx((tr.phi_rad[1] - 2 * tr.phi_rad[0] + 0.3) / dt2)
    assert tr.fv[2] == pytest.approx(
        (tr.theta_rad[2] - 2 * tr.theta_rad[1] + tr.theta_rad[0]) / dt2
    )


@pytest.mark.parametrize("d", [1, 2, 3])
def test_output_delay_shifts_the_drive(d):
    p = LoopParameters.from_abar(0.95, 0.25, delay_steps=d)
    tr = simulate_loop(p, 120, phi0_rad=0.3)
    np.testing.assert_array_equal(tr.drive_rad[:d], 0.3)
    np.testing.assert_array_equal(tr.drive_rad[d:], tr.phi_rad[:-d])


def test_velocity_modes_differ_and_state_mode_decays_like_exp_beta():
    # Free real pendulum (no coupling) from theta0: with its own velocity it
    # decays at the rate beta of eq. (3); the "difference" reset does not.
    for mode in ("state", "difference"):
        p = LoopParameters(wbar=1.0, a_v=0.0, a_r=0.0, velocity=mode)
        x = initial_state(0.0, theta0_rad=0.01)
        tr = simulate_loop(p, 1300, state=x)
        env0 = np.abs(tr.theta_rad[:100]).max()
        env1 = np.abs(tr.theta_rad[1200:1300]).max()
        rate = -math.log(env1 / env0) / (1200 * 0.035)
        if mode == "state":
            assert rate == pytest.approx(0.45, rel=0.02)
        else:
            assert abs(rate - 0.45) > 0.02


def test_fast_runs_are_deterministic_and_match_stepwise_calls():
    p = LoopParameters.from_abar(0.98, 0.19)
    a = simulate_loop(p, 500)
    b = simulate_loop(p, 500)
    np.testing.assert_array_equal(a.theta_rad, b.theta_rad)
    x = initial_state(0.3)
    pv = parameter_vector(p)
    th = [loop_step(x, pv)[0] for _ in range(500)]
    np.testing.assert_array_equal(np.array(th), a.theta_rad)


def test_jacobian_is_the_linearisation():
    p = LoopParameters.from_abar(1.05, 0.3, delay_steps=1)
    pv = parameter_vector(p, linear=True)
    n = state_size(1)
    m = loop_jacobian(pv, n, 1e-7)
    rng = np.random.default_rng(1)
    x = rng.normal(size=n) * 1e-6
    y = x.copy()
    loop_step(y, pv)
    np.testing.assert_allclose(y, m @ x, rtol=1e-6, atol=1e-17)


def test_invalid_parameters_raise():
    with pytest.raises(ValueError, match="wbar"):
        LoopParameters(wbar=0.0)
    with pytest.raises(ValueError, match="delay_steps"):
        LoopParameters(delay_steps=-1)
    with pytest.raises(ValueError, match="velocity"):
        LoopParameters(velocity="guess")
    with pytest.raises(ValueError, match="dt"):
        parameter_vector(LoopParameters(dt_s=0.0))


def test_a_point_gives_the_same_bits_alone_and_among_lanes():
    # five different points (frequency, coupling split, delay, damping model, velocity
    # mode) stepped together as lanes and one by one: identical to the last bit (with
    # AVX2 the first four lanes run in packed instructions, the fifth in scalar ones)
    from stability import loop_lanes
    from stability.step import W_DRIVE, W_FR, W_FV, W_ROWS, W_THETA

    cases = [
        LoopParameters.from_abar(0.98, 0.19),
        LoopParameters.from_abar(0.72, 0.22, a_r=0.364),
        LoopParameters.from_abar(1.10, 0.30, delay_steps=2),
        LoopParameters.from_abar(1.00, 0.25, damping_r=DampingModel(0.5, 0.02, 0.005)),
        LoopParameters.from_abar(0.90, 0.20, velocity="difference"),
    ]
    d = max(c.delay_steps for c in cases)
    ps = np.array([parameter_vector(c) for c in cases])
    xs = np.array(
        [np.pad(initial_state(0.3, c.delay_steps), (0, d - c.delay_steps)) for c in cases]
    )
    singles = [initial_state(0.3, c.delay_steps) for c in cases]
    w = np.empty((W_ROWS, len(cases)))
    xs = np.ascontiguousarray(xs.T)  # a point per column (structure of arrays)
    ps = np.ascontiguousarray(ps.T)
    for _ in range(400):
        loop_lanes(xs, ps, w)
        for k, x in enumerate(singles):
            out = loop_step(x, np.ascontiguousarray(ps[:, k]))
            assert out == (w[W_THETA, k], w[W_DRIVE, k], w[W_FV, k], w[W_FR, k])
    for k, x in enumerate(singles):
        assert np.array_equal(xs[: x.size, k], x)


def test_a_point_gives_the_same_bits_alone_and_in_a_chunk_of_the_batch_kernel():
    # 37 points without a delay line: one full chunk of 32 lanes (the kernel's packed
    # loop, 8 lanes a register with AVX-512, 4 with AVX2, and whole-chunk copies) with a
    # quadratic and Coulomb term in one lane (the general copy of the lane loop), then 5
    # lanes of the linear copy (the scalar remainder): every lane equals the same point
    # stepped alone (`loop_step`, one lane), and the batch engine's chunks
    # (`rig.advance_batch`) end where the single runs end, to the last bit
    from rig import advance_batch
    from rig.classify import ClassifierConfig, classifier_init
    from stability import loop_lanes
    from stability.step import CHUNK, W_DRIVE, W_FR, W_FV, W_ROWS, W_THETA

    rng = np.random.default_rng(14)
    n = CHUNK + 5
    cases = []
    for k in range(n):
        wbar, abar = rng.uniform(0.5, 1.7), rng.uniform(0.0, 0.4)
        if k == 3:
            cases.append(
                LoopParameters.from_abar(wbar, abar, damping_r=DampingModel(0.5, 0.02, 0.005))
            )
        elif k % 7 == 0:
            cases.append(LoopParameters.from_abar(wbar, abar, velocity="difference"))
        elif k % 5 == 0:
            cases.append(LoopParameters.from_abar(wbar, abar, a_r=0.364))
        else:
            cases.append(LoopParameters.from_abar(wbar, abar))
    ps = np.array([parameter_vector(c) for c in cases])
    x0 = np.array([initial_state(0.3) for _ in cases])
    xs = np.ascontiguousarray(x0.T)
    pt = np.ascontiguousarray(ps.T)
    w = np.empty((W_ROWS, n))
    singles = [x.copy() for x in x0]
    n_steps = 300
    for _ in range(n_steps):
        loop_lanes(xs, pt, w)
        for k, x in enumerate(singles):
            out = loop_step(x, np.ascontiguousarray(ps[k]))
            assert out == (w[W_THETA, k], w[W_DRIVE, k], w[W_FV, k], w[W_FR, k])
    np.testing.assert_array_equal(xs.T, np.array(singles))
    cfg = ClassifierConfig.for_loop(0.035, 1.57)
    cs = np.repeat(classifier_init(cfg)[None, :], n, axis=0)
    xb = x0.copy()
    advance_batch(xb, ps, cs, n_steps)
    np.testing.assert_array_equal(xb, np.array(singles))


def _ulps(got, ref):
    return np.abs(got - ref) / np.spacing(np.abs(ref))


def test_the_steps_sin_and_cos_within_one_ulp_of_the_c_library():
    # the step's own branch-free sin and cos against the C library's (numpy's sin and
    # cos call it), over a dense grid of [-10, 10] and of [-1e4, 1e4], random angles up
    # to |x| = 1e4 (many turns over the top), every multiple of pi/2 up to 1e4 and its
    # neighbours (where the reduction cancels most), the double nearest a multiple of
    # pi/2 in that range (45.553093477052, 6.2e-19 from 29 pi/2: a search over every
    # multiple with 300-bit pi), and tiny angles of both signs; measured: at most 1 ulp
    # apart, 97 % identical
    import numba

    from stability import sincos

    @numba.njit
    def many(x, s, c):
        for i in range(x.size):
            s[i], c[i] = sincos(x[i])

    rng = np.random.default_rng(7)
    k = np.arange(-6366, 6367) * (np.pi / 2)
    worst = np.array([45.553093477052])
    tiny = 10.0 ** rng.uniform(-300, -1, 2000)
    x = np.concatenate(
        [
            np.linspace(-10, 10, 400_001),
            np.linspace(-1e4, 1e4, 400_001),
            rng.uniform(-1e4, 1e4, 400_000),
            k,
            np.nextafter(k, np.inf),
            np.nextafter(k, -np.inf),
            worst,
            np.nextafter(worst, np.inf),
            np.nextafter(worst, -np.inf),
            tiny,
            -tiny,
        ]
    )
    s, c = np.empty_like(x), np.empty_like(x)
    many(x, s, c)
    assert _ulps(s, np.sin(x)).max() <= 1.0
    assert _ulps(c, np.cos(x)).max() <= 1.0
    assert (s == np.sin(x)).mean() > 0.9
    # the worst case alone: cos(x) = -6.189806365883577e-19 (mpmath, 300 bits), to 1 ulp
    sw, cw = np.empty(1), np.empty(1)
    many(worst, sw, cw)
    assert abs(cw[0] + 6.189806365883577e-19) <= np.spacing(6.189806365883577e-19)
    nan = np.array([np.nan, np.inf, -np.inf])
    many(nan, s[:3], c[:3])
    assert np.isnan(s[:3]).all() and np.isnan(c[:3]).all()


def test_figure_2_runs_move_by_less_than_1e_12_against_libm():
    # the paper's Fig. 2 points through the batch engine (the step's sincos) and through
    # the plain reference kernel of the benchmarks (the same loop with the C library's
    # sin and cos): X agrees to 1e-12 rad (measured: 0 and 1e-20)
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from reference_kernel import reference_X

    from rig import run_points

    w, a = [0.98, 0.72], [0.19, 0.22]
    n = steps(45)
    ref = reference_X(w, a, n)
    got = run_points(LoopParameters(), w, a, n_steps=n).X
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert got[0] > 1.0 and got[1] < 1e-5  # locked, and at rest (the paper's I and II)


def test_tongue_edges_move_by_less_than_1e_12_against_libm():
    # the sampled-data edges (rho(M) = 1, M the central-difference Jacobian of the very
    # step, stability.sampled) with the step's sincos and with the C library's: M of the
    # same loop written with libm (the reference kernel's Cash-Karp step, the paper's
    # loop), the same differences; the edge moves by (rho_libm - rho_step) / (d rho/d abar)
    # at the edge (first order; measured: M identical to the last bit, the shift 0)
    import sys
    from pathlib import Path

    import numba

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from reference_kernel import _rk

    from stability import sampled_critical_abar
    from stability.sampled import _H, loop_matrix

    @numba.njit
    def libm_step(x, p):
        dt = p[0]
        th = x[2]
        fv = (th - 2.0 * x[4] + x[5]) / (dt * dt)
        x[5] = x[4]
        x[4] = th
        x[0], x[1] = _rk(x[0], x[1], dt, p[1], p[2], p[3] * fv)
        fr = (x[0] - 2.0 * x[6] + x[7]) / (dt * dt)
        x[7] = x[6]
        x[6] = x[0]
        x[8] = th
        x[2], x[3] = _rk(th, x[3], dt, p[4], p[7], -p[8] * fr)

    def libm_matrix(params):
        p = parameter_vector(params, linear=True)
        m = np.empty((9, 9))
        for j in range(9):
            xp, xm = np.zeros(9), np.zeros(9)
            xp[j], xm[j] = _H, -_H
            libm_step(xp, p)
            libm_step(xm, p)
            m[:, j] = (xp - xm) / (2.0 * _H)
        return m

    def rho(m):
        return np.max(np.abs(np.linalg.eigvals(m)))

    for wbar in (0.8, 0.98, 1.2):
        a = float(sampled_critical_abar(wbar))
        assert 0.0 < a < 1.0
        here = LoopParameters.from_abar(wbar, a)
        m_step, m_libm = loop_matrix(here), libm_matrix(here)
        np.testing.assert_allclose(m_libm, m_step, rtol=0, atol=1e-9)  # the same loop
        da = 1e-6
        slope = (
            rho(loop_matrix(LoopParameters.from_abar(wbar, a + da)))
            - rho(loop_matrix(LoopParameters.from_abar(wbar, a - da)))
        ) / (2 * da)
        assert abs(slope) > 0.01
        assert abs((rho(m_libm) - rho(m_step)) / slope) < 1e-12
