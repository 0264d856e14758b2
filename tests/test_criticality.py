"""Criticality of the tongue's edges: l1 against independent numerics.

References: Kuznetsov, Elements of Applied Bifurcation Theory (3rd ed.),
eq. (3.20) for l1 and eq. (4.22) for the Neimark-Sacker coefficient; the
checks below do not use that formula: finite-difference derivatives of
`stability.equations.nonlinear_rhs` (numpy code, not the sympy derivation),
the decay of the amplitude at the edge (the normal form's r' = omega l1 r^3),
periodic orbits by shooting, and runs of the rig's loop step.
"""

import math

import numpy as np
import pytest

from stability import LoopParameters, simulate_loop
from stability.criticality import (
    CouplingSplit,
    derive_cubic,
    hopf_coefficients,
    periodic_orbit,
    tongue_criticality,
)
from stability.equations import nonlinear_rhs


def _fd_tensor(wbar, a_v, a_r, beta_v, beta_r, omega0, h=2e-3):
    """d^3 F_i / dx_j dx_k dx_l at rest by the product of three central differences.

    delta_j delta_k delta_l F(0) / (8 h^3) is exact for cubic polynomials, O(h^2) here.
    """
    p = LoopParameters(
        wbar=float(wbar),
        a_v=float(a_v),
        a_r=float(a_r),
        beta_v_per_s=beta_v,
        f_r_hz=omega0 / (2 * math.pi),
        damping_r=__import__("stability").DampingModel(beta_r),
    )
    eye = np.eye(4)
    c = np.zeros((4, 4, 4, 4))
    for j in range(4):
        for k in range(4):
            for m in range(4):
                acc = np.zeros(4)
                for s1 in (1, -1):
                    for s2 in (1, -1):
                        for s3 in (1, -1):
                            x = h * (s1 * eye[j] + s2 * eye[k] + s3 * eye[m])
                            acc += s1 * s2 * s3 * nonlinear_rhs(0.0, x, p)
                c[:, j, k, m] = acc / (8 * h**3)
    return c


def test_symbolic_forms_against_finite_differences():
    d = derive_cubic()
    assert d["B_zero"]  # the system is odd
    pts = [(0.75, 0.3, 0.3), (1.35, 0.05, 1.8), (0.9, 0.6, 0.15)]
    w0 = 2 * math.pi * 1.57
    for w, av, ar in pts:
        sym = np.array(
            [
                np.broadcast_to(np.asarray(v, float), ())
                for v in np.array(d["C"](w, av, ar, 0.45, 0.6, w0), dtype=object).ravel()
            ]
        ).reshape(4, 4, 4, 4)
        fd = _fd_tensor(w, av, ar, 0.45, 0.6, w0)
        assert np.allclose(sym, fd, rtol=1e-4, atol=1e-4 * np.abs(sym).max())

    # l1 through the finite-difference tensor equals the symbolic one
    b = tongue_criticality([0.2, 0.3], split=CouplingSplit(ratio=3.0))
    for edge in ("low", "high"):
        c = getattr(b, edge)

        def fd(wbar, a_v, a_r, bv, br, om):
            return np.stack(
                [_fd_tensor(*z, bv, br, om) for z in zip(wbar, a_v, a_r, strict=True)], -1
            )

        alt = hopf_coefficients(c.wbar, c.a_v, c.a_r, cubic=fd)
        assert np.allclose(alt.l1, c.l1, rtol=1e-4)


def test_l1_against_the_amplitude_decay_on_the_edge():
    """On the edge sigma = 0 and the normal form gives d(1/X^2)/dt = -omega l1 / 2."""
    from scipy.integrate import solve_ivp
    from scipy.signal import find_peaks

    r = tongue_criticality([0.3])
    w = float(r.boundary.wbar_low[0])
    p = LoopParameters(wbar=w, a_v=0.3, a_r=0.3)
    x0 = np.array([0.08, 0.0, 0.0, 0.0])
    from stability.equations import linear_state_matrix

    lam, vr = np.linalg.eig(linear_state_matrix(p))
    k = int(np.argmax(np.where(lam.imag > 0, lam.real, -np.inf)))
    x0 = 0.08 * np.real(vr[:, k] / vr[0, k])
    t = np.linspace(0, 120, 120001)
    sol = solve_ivp(
        lambda t, y: nonlinear_rhs(t, y, p),
        (0, 120),
        x0,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=t,
    )
    th = sol.y[0]
    pk, _ = find_peaks(th)
    sel = sol.t[pk] > 20  # the damped modes have died out
    slope = np.polyfit(sol.t[pk][sel], 1 / th[pk][sel] ** 2, 1)[0]
    expect = -r.low.omega_rad_s[0] * r.low.l1[0] / 2
    assert slope == pytest.approx(expect, rel=0.03)


def test_periodic_orbits_follow_the_predicted_amplitude():
    """Shooting at three distances inside the lower edge: X^2 / d -> k^2 as d -> 0."""
    a = 0.3
    r = tongue_criticality([a])
    w, k = float(r.boundary.wbar_low[0]), float(r.low.amp[0])
    ds = np.array([0.0025, 0.005, 0.01])
    amps = []
    for d in ds:
        o = periodic_orbit(LoopParameters(wbar=w + d, a_v=a, a_r=a), k * math.sqrt(d))
        assert o.stable  # l1 < 0: the orbit born inside is stable
        amps.append(o.amplitude_rad)
    amps = np.array(amps)
    intercept = np.polyfit(ds, amps**2 / ds, 1)[1]
    assert r.low.l1[0] < 0
    assert intercept == pytest.approx(k * k, rel=0.01)


def test_subcritical_lower_edge_near_the_tip_is_hard():
    """a_r / a_v = 10, abar = 0.13, dt = 35 ms: l1 > 0 on the lower edge.

    Just outside the edge (the rest state stable) a start below the unstable orbit
    decays to rest and a start above it ends on a large oscillation.
    """
    split = CouplingSplit(ratio=10.0)
    r = tongue_criticality([0.13], dt=0.035, split=split)
    assert r.low.l1[0] > 0
    w = float(r.boundary.wbar_low[0]) - 0.005
    p = LoopParameters(wbar=w, a_v=float(r.a_v[0]), a_r=float(r.a_r[0]))
    n = int(300 / 0.035)
    small = simulate_loop(p, n, 0.05).theta_rad
    large = simulate_loop(p, n, 0.5).theta_rad
    tail = int(10 / 0.035)
    assert np.max(np.abs(small[-tail:])) < 2e-3
    assert np.max(np.abs(large[-tail:])) > 0.5
    # with equal couplings the same point is supercritical
    assert tongue_criticality([0.13], dt=0.035).low.l1[0] < 0


def test_sampled_l1_tends_to_the_continuous_one():
    a = np.array([0.3])
    cont = tongue_criticality(a)
    errs = []
    for dt in (0.002, 0.001, 0.0005):
        s = tongue_criticality(a, dt=dt)
        errs.append(
            [abs(s.low.l1[0] / cont.low.l1[0] - 1), abs(s.high.l1[0] / cont.high.l1[0] - 1)]
        )
    errs = np.array(errs)
    # first order in dt, like the edges (docs/theory.md section 5)
    assert np.all(errs[1] < 0.65 * errs[0]) and np.all(errs[2] < 0.65 * errs[1])
    assert np.all(errs[2] < 0.1)


def test_sampled_amplitude_against_loop_runs_inside_the_edge():
    """dt = 35 ms, abar = 0.364, lower edge: runs of the loop step settle on X = k sqrt(d)."""
    a = 0.364
    r = tongue_criticality([a], dt=0.035)
    w, k = float(r.boundary.wbar_low[0]), float(r.low.amp[0])
    assert r.low.l1[0] < 0
    ds = np.array([0.004, 0.008, 0.016])
    xs = []
    for d in ds:
        tr = simulate_loop(LoopParameters(wbar=w + d, a_v=a, a_r=a), int(400 / 0.035), 0.3)
        xs.append(np.max(np.abs(tr.theta_rad[-int(5 / 0.035) :])))
    xs = np.array(xs)
    intercept = np.polyfit(ds, xs**2 / ds, 1)[1]
    assert intercept == pytest.approx(k * k, rel=0.05)


def test_generated_forms_are_the_derivation():
    """The package's _cubic_forms.py is the text generate_cubic_source() derives now."""
    from pathlib import Path

    import stability
    from stability.criticality import generate_cubic_source

    path = Path(stability.__file__).parent / "_cubic_forms.py"
    assert path.read_text() == generate_cubic_source()


def test_bautin_points_are_the_tongues_whatever_rows_are_asked():
    # the Bautin list of the tongue (`compute_tongue`, `tongue --criticality`) is
    # searched along each edge from the tip to abar 0.999, so rows 0.3..0.4 (no sign
    # change of l1 among them) and rows 0.1..0.4 give the same list; the reference is a
    # dense scan of 2000 rows from the tip, refined between rows (bautin_over="rows")
    from stability.onset import ABAR_MAX, CouplingSplit, tongue_criticality
    from stability.tongue import tongue_tip

    split = CouplingSplit(a_r=0.6)
    few = tongue_criticality([0.3, 0.35, 0.4], split=split, bautin_over="tongue").bautin
    more = tongue_criticality(np.linspace(0.1, 0.4, 7), split=split, bautin_over="tongue").bautin
    assert tongue_criticality([0.3, 0.35, 0.4], split=split).bautin == []  # between rows
    tip = tongue_tip().abar
    dense = tongue_criticality(
        np.linspace(tip * (1 + 1e-6) + 1e-9, ABAR_MAX, 2000),
        split=split,
        wbar_min=1e-6,
        wbar_max=1e6,
        bautin_over="rows",
    ).bautin
    assert len(dense) >= 2 and [b.edge for b in few] == [b.edge for b in dense]
    for a, b, c in zip(few, more, dense, strict=True):
        assert a == b
        assert abs(a.abar - c.abar) < 1e-5 and abs(a.wbar - c.wbar) < 1e-4
    assert min(b.abar for b in few) < 0.1  # below the first row asked: near the tip


def test_sampled_bautin_points_over_the_tongue_and_their_cache(tmp_path, monkeypatch):
    # the sampled loop (dt = 35 ms), a_r = 0.364 (the emulated rig's lever): the points
    # that rows 0.3..0.4 do not bracket are found, they match a dense scan of 200 rows
    # between 0.1 and 0.2 (refined between rows), and a second request reads the cache
    import time

    from stability.onset import CouplingSplit, tongue_bautin, tongue_criticality

    monkeypatch.setenv("INTERREALITY_CACHE_DIR", str(tmp_path))
    split = CouplingSplit(a_r=0.364)
    pts = tongue_bautin(0.45, 1.57, 0.035, split=split)
    assert list(tmp_path.glob("bautin-*.json"))
    ref = tongue_criticality(
        np.linspace(0.1, 0.2, 200), 0.45, 1.57, 0.035, split=split, bautin_over="rows"
    ).bautin
    assert len(pts) == len(ref) >= 1
    for a, b in zip(pts, ref, strict=True):
        assert a.edge == b.edge and abs(a.abar - b.abar) < 1e-5
    t0 = time.perf_counter()
    again = tongue_criticality(
        [0.3, 0.4], 0.45, 1.57, 0.035, split=split, bautin_over="tongue"
    ).bautin
    assert again == pts and time.perf_counter() - t0 < 1.0
