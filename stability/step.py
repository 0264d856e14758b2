"""The loop step of the rig: the one definition that the rig runs, the batch
engine compiles and the sampled-data theory linearises.

Order of operations at step n (the paper, text around eq. 2):

1. take theta_n (measured, or the simulated real pendulum's position);
2. f''_{v,n} = (theta_n - 2 theta_{n-1} + theta_{n-2}) / dt^2      (eq. 2);
3. advance the virtual pendulum, eq. (1), one dt with a fifth-order
   Runge-Kutta step, f''_v held, giving phi_n;
4. drive_n = phi_{n - d}  (d = output delay in whole steps, default 0);
5. (simulation only) f''_{r,n} = (drive_n - 2 drive_{n-1} + drive_{n-2}) / dt^2
   and the real pendulum, eq. (3), advances one dt, f''_r held.

Both pendula carry their own velocity in the integrator state. With the
"difference" velocity mode the simulated real pendulum's velocity is instead
reset to (theta_n - theta_{n-1}) / dt before each step (the literal reading
of "the velocity is calculated using the position at the previous time
step"; see the errata in docs/theory.md).

Histories at the start: theta_{-1} = theta_{-2} = 0, phi_{-1} = phi_{-2} =
phi_0, both pendula at rest.

The step is written in lanes: its kernel, `loop_chunk`, advances a chunk of
up to `CHUNK` points held as one flat array (a row a quantity, rows at
distances that are constants of the compiled code), the whole loop step
(eq. 2, both pendula's Runge-Kutta steps) one loop over the lanes with its
stages in registers, with no branch and no call inside (sin and cos are the
step's own `sincos`, inlined; the damping terms, the velocity mode and the
quadrant are selects), so that the compiler evaluates 8 lanes (AVX-512) or
4 (AVX2) in one set of packed instructions, with no run-time overlap
checks. `loop_lanes`, `virtual_lanes` and `real_lanes` take lane-major
arrays (a row a quantity, a column a point) and run the same kernel (or its
virtual and real halves) on chunks copied in and out; the batch engine
keeps its chunks from step to step. One point is one lane of the same code
(`virtual_step`, `real_step`, `loop_step`): each lane's arithmetic is the
same in the same order, so a point gives the same bits alone or in a block.
`rk5_lanes` (`rk5_pendulum`) is one pendulum's Cash-Karp step in lanes, the
same `_rk5` the kernel inlines.

Everything here is numba-compiled over plain floats and float64 arrays, with
no fastmath and fused multiply-adds only where written (`fma`), so that one
call gives the same bits wherever it is made.
Compiled functions called from Python return floats or write into arrays they
are given: a cached compiled function that returns a new array to Python can
fail to box it once another cached function that inlines it has been loaded
(numba's "NRT_adapt_ndarray_to_python: descr is NULL").

State vector layout (`STATE_*` indices), length ``STATE_SIZE + delay``:

=========  ==========================================================
PHI, PHID  virtual pendulum angle [rad] and angular velocity [rad/s]
TH, THD    simulated real pendulum angle [rad] and velocity [rad/s]
TH1, TH2   measured theta_{n-1}, theta_{n-2} [rad]
DR1, DR2   drive_{n-1}, drive_{n-2} [rad]
THP        real pendulum angle at the start of the previous step [rad]
BUF...     phi_{n-1} ... phi_{n-d}, the delay line [rad]
=========  ==========================================================

Parameter vector layout (`PAR_*` indices), length ``PAR_SIZE``: see
`LoopParameters.as_array` via `parameter_vector`.

Size: one compiled family over one state and parameter layout: the step,
its Runge-Kutta lanes, the batch kernels and the step's Jacobian all index
the ``STATE_*`` and ``PAR_*`` slots defined here, and the step is defined
here and nowhere else (tests/test_architecture.py checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import binding as _llvm_binding
from llvmlite import ir as _llvm_ir
from numba import types
from numba.core import cgutils as _cgutils
from numba.extending import intrinsic

from .params import LoopParameters

__all__ = [
    "STEP_VERSION",
    "ButcherTableau",
    "CASH_KARP",
    "rk5_lanes",
    "virtual_lanes",
    "real_lanes",
    "loop_lanes",
    "loop_chunk",
    "chunk_in",
    "chunk_out",
    "chunk_put",
    "chunk_get",
    "CHUNK",
    "CHUNK_SIZE",
    "W_ROWS",
    "W_THETA",
    "W_DRIVE",
    "W_FV",
    "W_FR",
    "STATE_PHI",
    "STATE_PHID",
    "STATE_TH",
    "STATE_THD",
    "STATE_TH1",
    "STATE_TH2",
    "STATE_DR1",
    "STATE_DR2",
    "STATE_THP",
    "STATE_SIZE",
    "PAR_SIZE",
    "parameter_vectors",
    "second_difference",
    "pendulum_accel",
    "sincos",
    "rk5_pendulum",
    "virtual_step",
    "real_step",
    "loop_step",
    "parameter_vector",
    "initial_state",
    "state_size",
    "checked_state_size",
    "JACOBIAN_BYTES_PER_ENTRY",
    "LoopTrajectory",
    "simulate_loop",
    "loop_jacobian",
    "loop_jacobian_into",
]


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta scheme as data.

    Attributes
    ----------
    name : str
    order : int
        Order of the propagated solution.
    a : tuple of tuple of float
        Lower-triangular stage coefficients, row i has i entries.
    b : tuple of float
        Weights of the propagated solution.
    c : tuple of float
        Nodes, c_i = sum_j a_ij.
    """

    name: str
    order: int
    a: tuple
    b: tuple
    c: tuple


# Cash and Karp, ACM Trans. Math. Softw. 16, 201 (1990): the "standard
# fifth-order Runge-Kutta routine" of Numerical Recipes (rkck), fifth-order
# solution.
CASH_KARP = ButcherTableau(
    name="cash-karp-5",
    order=5,
    a=(
        (),
        (1 / 5,),
        (3 / 40, 9 / 40),
        (3 / 10, -9 / 10, 6 / 5),
        (-11 / 54, 5 / 2, -70 / 27, 35 / 27),
        (1631 / 55296, 175 / 512, 575 / 13824, 44275 / 110592, 253 / 4096),
    ),
    b=(37 / 378, 0.0, 250 / 621, 125 / 594, 0.0, 512 / 1771),
    c=(0.0, 1 / 5, 3 / 10, 3 / 5, 1.0, 7 / 8),
)

# Coefficients as module constants, frozen into the compiled code.
_A = CASH_KARP.a
A21 = _A[1][0]
A31, A32 = _A[2]
A41, A42, A43 = _A[3]
A51, A52, A53, A54 = _A[4]
A61, A62, A63, A64, A65 = _A[5]
B1, B2, B3, B4, B5, B6 = CASH_KARP.b

STATE_PHI = 0
STATE_PHID = 1
STATE_TH = 2
STATE_THD = 3
STATE_TH1 = 4
STATE_TH2 = 5
STATE_DR1 = 6
STATE_DR2 = 7
STATE_THP = 8
STATE_SIZE = 9  # plus the delay line

PAR_DT = 0
PAR_BETA_V = 1
PAR_OMEGA_V2 = 2
PAR_AV = 3
PAR_BETA_R = 4
PAR_CQ_R = 5
PAR_CC_R = 6
PAR_OMEGA_R2 = 7
PAR_AR = 8
PAR_DELAY = 9
PAR_VELOCITY = 10
PAR_SIZE = 11

#: Version of the loop step's numbers: changed whenever a point's bits change (the
#: scheme, sin and cos, the order of operations). Stores record it, and a sweep is
#: resumed only by the step that began it.
STEP_VERSION = "cash-karp-5/sincos-fma3-fdlibm/4"

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
# inlined into their callers (numba IR), so that lane loops calling them vectorise
_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
# the chunk kernels and what they inline: a division by zero gives inf or NaN (IEEE)
# instead of raising, so that no lane loop holds the branch and call of
# ZeroDivisionError, which keeps a loop from vectorising (dt > 0 is checked before)
_jit_lanes = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
_jit_lanes_inline = numba.njit(
    cache=True, fastmath=False, nogil=True, error_model="numpy", forceinline=True
)


@_jit_lanes_inline
def second_difference(x_n, x_n1, x_n2, dt):
    """f'' of eq. (2): (x_n - 2 x_{n-1} + x_{n-2}) / dt^2 [rad/s^2]."""
    return (x_n - 2.0 * x_n1 + x_n2) / (dt * dt)


# sin and cos of the step: Cody-Waite reduction by pi/2 with fused multiply-adds
# and pi/2 in three doubles (the first product exact, the second split exactly by
# an fma), then the minimax polynomials of FreeBSD's k_sin.c and k_cos.c on
# [-pi/4, pi/4] (Sun Microsystems' fdlibm, "freely granted" licence), the quadrant
# taken from the bits of the rounded quotient, chosen by one pair of selects and
# signed by flipping sign bits: no branch, no table, no call, so that the compiler
# can evaluate it for several lanes in one vector instruction.
_INVPIO2 = 6.36619772367581382433e-01  # 2 / pi
_PIO2_1 = 1.5707963267948966  # pi/2 rounded to a double
_PIO2_2 = 6.123233995736766e-17  # pi/2 - _PIO2_1 rounded
_PIO2_3 = -1.4973849048591698e-33  # pi/2 - _PIO2_1 - _PIO2_2 rounded (5.6e-50 left)
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_RND = 6755399441055744.0  # 1.5 * 2**52: y + _RND rounds y to a whole number n, n mod 4
# in the last two bits of its significand


@intrinsic
def fma(typingctx, a, b, c):
    """a b + c rounded once (the processor's fused multiply-add, ``llvm.fma.f64``).

    Compiled code only. One rounding instead of two, so it gives the same bits
    in scalar and in packed (vfmadd) instructions, unlike a contraction the
    compiler may or may not make.
    """
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@intrinsic
def _bits(typingctx, a):
    # the 64 bits of a double as an integer (compiled code only; a bitcast, no instruction)
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))

    return sig, codegen


@intrinsic
def _double(typingctx, a):
    # the double of 64 bits (the inverse of _bits)
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return sig, codegen


@_jit_lanes_inline
def _two_sum(a, b):
    # s + e = a + b exactly (Knuth's TwoSum, no branch)
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@_jit_lanes_inline
def sincos(x):
    """sin(x) and cos(x) of the loop step, branch-free, within 1 ulp of the C library.

    Reduction: n = round(2x / pi) (one fused multiply-add), y = x - n pi/2 as
    a double-double (y0, y1) with pi/2 = P1 + P2 + P3 in three doubles
    (about 160 bits): x - n P1 is exact (one fma; both terms are multiples of
    2**-52 and the difference is below 1), n P2 is split exactly by an fma
    into a double and its rounding error, a TwoSum takes the difference, and
    n P3 goes into the tail. Exact up to the last bits of y for |n| < 2**20
    (|x| < 1.6e6 rad): the double nearest a multiple of pi/2 in |x| <= 1e4 is
    45.553093477052 (29 pi/2), 6.2e-19 away, and y keeps 53 bits of that.
    sin and cos of y by the minimax polynomials of FreeBSD's k_sin.c and
    k_cos.c (error < 2**-58 on [-pi/4, pi/4]) with the tail y1, their Horner
    steps as fused multiply-adds (`fma`); the quadrant n mod 4 is the last two
    bits of the rounded quotient's significand: bit 0 swaps the polynomials
    (one pair of selects, packed blends), bit 1 and bit 1 of n + 1 flip the
    signs of sin and cos (an exclusive or of the sign bit). Measured against
    ``math.sin`` and ``math.cos``: at most 1 ulp apart over |x| <= 1e4
    (tests/test_step.py).

    Parameters
    ----------
    x : float
        Angle [rad].

    Returns
    -------
    (float, float)
        sin(x), cos(x); NaN for x infinite or NaN.
    """
    kf = fma(x, _INVPIO2, _RND)
    fn = kf - _RND
    r = fma(-fn, _PIO2_1, x)  # exact
    t = fn * _PIO2_2
    tl = fma(fn, _PIO2_2, -t)  # t + tl = fn _PIO2_2 exactly
    y0, e = _two_sum(r, -t)
    y1 = fma(-fn, _PIO2_3, e - tl)
    z = y0 * y0
    w = z * z
    # k_sin.c with the tail y1, Horner steps as fused multiply-adds
    rs = fma(z * w, fma(z, _S6, _S5), fma(z, fma(z, _S4, _S3), _S2))
    v = z * y0
    sk = y0 - fma(-v, _S1, fma(z, fma(-v, rs, 0.5 * y1), -y1))
    # k_cos.c
    rc = fma(w * w, fma(z, fma(z, _C6, _C5), _C4), z * fma(z, fma(z, _C3, _C2), _C1))
    hz = 0.5 * z
    w1 = 1.0 - hz
    ck = w1 + (((1.0 - w1) - hz) + fma(z, rc, -(y0 * y1)))
    # quadrant q = n mod 4: sin is s, c, -s, -c and cos is c, -s, -c, s for q = 0..3
    q = _bits(kf)
    odd = (q & 1) != 0
    sin_y = ck if odd else sk
    cos_y = sk if odd else ck
    sin_x = _double(_bits(sin_y) ^ ((q & 2) << 62))
    cos_x = _double(_bits(cos_y) ^ (((q + 1) & 2) << 62))
    return sin_x, cos_x


@_jit_lanes_inline
def pendulum_accel(x, v, beta, cq, cc, omega2, forcing):
    """Angular acceleration of a horizontally driven damped pendulum.

    .. math:: \\ddot x = -2\\beta\\dot x - c_q \\dot x|\\dot x|
              - c_c\\,\\mathrm{sign}(\\dot x) - \\Omega^2 \\sin x - F \\cos x

    With ``forcing = a_v f''_v`` this is the virtual pendulum, eqs. (1)/(4);
    with ``forcing = -a_r f''_r`` the real one, eq. (3) (the lever arm
    reverses the sign). ``cq = cc = 0`` gives the paper's linear damping.
    sin and cos are those of `sincos`; the damping terms are chosen by
    selects, not branches, so that lanes vectorise.

    Parameters
    ----------
    x : float
        Angle [rad].
    v : float
        Angular velocity [rad/s].
    beta : float
        Linear damping rate [1/s].
    cq : float
        Quadratic damping coefficient [1/rad].
    cc : float
        Coulomb friction [rad/s^2].
    omega2 : float
        Squared natural angular frequency [rad^2/s^2].
    forcing : float
        Coupling term a f'' [rad/s^2], held over the step.

    Returns
    -------
    float
        Angular acceleration [rad/s^2].
    """
    s, c = sincos(x)
    acc = -2.0 * beta * v - omega2 * s - forcing * c
    quad = cq * v * abs(v) if cq != 0.0 else 0.0
    coul = cc if v > 0.0 else (-cc if v < 0.0 else 0.0)
    return (acc - quad) - coul


# Rows of the lane scratch array ``w`` (shape (W_ROWS, L)) of the lane functions:
# 0..11 the Runge-Kutta stages k1x, k1v, ..., k6x, k6v; then the inputs of one
# pendulum's step; then what a loop step hands back.
_W_X, _W_V, _W_H, _W_BETA, _W_CQ, _W_CC, _W_OM2, _W_F = range(12, 20)
W_THETA, W_DRIVE, W_FV, W_FR = range(20, 24)
W_ROWS = 24


@_jit_lanes_inline
def _rk5(x, v, h, beta, cq, cc, omega2, f):
    # one lane of the Cash-Karp step: every stage in registers (no stores between stages)
    k1v = pendulum_accel(x, v, beta, cq, cc, omega2, f)
    x2 = x + h * (A21 * v)
    v2 = v + h * (A21 * k1v)
    k2v = pendulum_accel(x2, v2, beta, cq, cc, omega2, f)
    x3 = x + h * (A31 * v + A32 * v2)
    v3 = v + h * (A31 * k1v + A32 * k2v)
    k3v = pendulum_accel(x3, v3, beta, cq, cc, omega2, f)
    x4 = x + h * (A41 * v + A42 * v2 + A43 * v3)
    v4 = v + h * (A41 * k1v + A42 * k2v + A43 * k3v)
    k4v = pendulum_accel(x4, v4, beta, cq, cc, omega2, f)
    x5 = x + h * (A51 * v + A52 * v2 + A53 * v3 + A54 * v4)
    v5 = v + h * (A51 * k1v + A52 * k2v + A53 * k3v + A54 * k4v)
    k5v = pendulum_accel(x5, v5, beta, cq, cc, omega2, f)
    x6 = x + h * (A61 * v + A62 * v2 + A63 * v3 + A64 * v4 + A65 * v5)
    v6 = v + h * (A61 * k1v + A62 * k2v + A63 * k3v + A64 * k4v + A65 * k5v)
    k6v = pendulum_accel(x6, v6, beta, cq, cc, omega2, f)
    xn = x + h * (B1 * v + B3 * v3 + B4 * v4 + B6 * v6)
    vn = v + h * (B1 * k1v + B3 * k3v + B4 * k4v + B6 * k6v)
    return xn, vn


@_jit
def rk5_lanes(w):
    """Advance L independent pendula by one Cash-Karp fifth-order step.

    Integrates y = (x, v), y' = (v, `pendulum_accel`) with the tableau
    `CASH_KARP` and the forcing held constant, for every lane (column) of the
    scratch array. One loop over the lanes holds the whole step, its six
    stages in registers, branch-free and call-free (sin, cos and the
    acceleration are inlined), so that the compiler evaluates 4 lanes in
    one set of packed instructions. Each lane's arithmetic is the same, in
    the same order, whatever the number of lanes: one lane gives the same
    bits as the same lane among many. A block with no quadratic or Coulomb
    term in any lane (cq = cc = +0.0: the virtual pendulum always, the real
    one in the paper's loop) runs a copy with those terms as constants, the
    same bits in 5 instead of 6 parts of the time.

    Parameters
    ----------
    w : ndarray, shape (W_ROWS, L)
        Rows x, v (updated in place), h [s], beta [1/s], cq [1/rad],
        cc [rad/s^2], omega2 [rad^2/s^2], forcing [rad/s^2].
    """
    n = w.shape[1]
    # no quadratic or Coulomb term in any lane (both +0.0, the virtual pendulum's
    # case and the paper's): the same code with those terms as constants, which the
    # compiler folds where that is exact (a select of 0.0, x - 0.0), the same bits
    linear = True
    for i in range(n):
        linear = linear & ((_bits(w[_W_CQ, i]) | _bits(w[_W_CC, i])) == 0)
    if linear:
        for i in range(n):
            x, v, h, beta = w[_W_X, i], w[_W_V, i], w[_W_H, i], w[_W_BETA, i]
            xn, vn = _rk5(x, v, h, beta, 0.0, 0.0, w[_W_OM2, i], w[_W_F, i])
            w[_W_X, i] = xn
            w[_W_V, i] = vn
        return
    for i in range(n):
        xn, vn = _rk5(
            w[_W_X, i],
            w[_W_V, i],
            w[_W_H, i],
            w[_W_BETA, i],
            w[_W_CQ, i],
            w[_W_CC, i],
            w[_W_OM2, i],
            w[_W_F, i],
        )
        w[_W_X, i] = xn
        w[_W_V, i] = vn


@_jit
def rk5_pendulum(x, v, h, beta, cq, cc, omega2, forcing):
    """Advance one pendulum by h with the Cash-Karp fifth-order step (`rk5_lanes`, one lane).

    Returns
    -------
    (float, float)
        Angle [rad] and angular velocity [rad/s] after the step.
    """
    w = np.empty((W_ROWS, 1))
    w[_W_X, 0] = x
    w[_W_V, 0] = v
    w[_W_H, 0] = h
    w[_W_BETA, 0] = beta
    w[_W_CQ, 0] = cq
    w[_W_CC, 0] = cc
    w[_W_OM2, 0] = omega2
    w[_W_F, 0] = forcing
    rk5_lanes(w)
    return w[_W_X, 0], w[_W_V, 0]


# The chunk: a block of at most CHUNK lanes as one flat array, a row a quantity of
# CHUNK values (row r of lane e at r * CHUNK + e): the loop state's STATE_SIZE rows, the
# parameters' PAR_SIZE rows, then theta_n, drive_n, f''_v,n and f''_r,n (rows W_THETA
# ... W_FR, the rows of the same outputs in ``w``). Every row is at a distance from
# every other that is a constant of the compiled code, so that the compiler proves the
# lane loop free of overlaps between the rows it reads and writes, and vectorises it
# with no run-time checks (with rows a run-time stride apart, the one loop of the whole
# step needs too many of them and stays scalar).
#: Lanes of a chunk (`loop_chunk`).
CHUNK = 32
_B_PAR = STATE_SIZE  # first parameter row of a chunk
assert W_THETA == STATE_SIZE + PAR_SIZE and W_FR == W_ROWS - 1
#: Length of a chunk's array (`loop_chunk`).
CHUNK_SIZE = W_ROWS * CHUNK


@_jit_lanes_inline
def _history_step(b, e, x_n, row1, row2, dt):
    # f'' of eq. (2) for lane e of a chunk from the new sample x_n and the history in
    # rows row1 (one sample back) and row2 (two back), then the history moved on by one
    # sample: the measured angle of the virtual pendulum's drive, the drive of the real
    k = CHUNK
    x1 = b[row1 * k + e]
    f = second_difference(x_n, x1, b[row2 * k + e], dt)
    b[row2 * k + e] = x1
    b[row1 * k + e] = x_n
    return f


@_jit_lanes_inline
def _virtual_lane(b, e):
    # steps 1-4 of the loop (no delay) for lane e of a chunk: eq. (2), then eq. (1) one
    # dt on with f''_v held (the virtual pendulum has no quadratic or Coulomb term)
    k = CHUNK
    dt = b[(_B_PAR + PAR_DT) * k + e]
    fv = _history_step(b, e, b[W_THETA * k + e], STATE_TH1, STATE_TH2, dt)
    phi, phid = _rk5(
        b[STATE_PHI * k + e],
        b[STATE_PHID * k + e],
        dt,
        b[(_B_PAR + PAR_BETA_V) * k + e],
        0.0,
        0.0,
        b[(_B_PAR + PAR_OMEGA_V2) * k + e],
        b[(_B_PAR + PAR_AV) * k + e] * fv,
    )
    b[STATE_PHI * k + e] = phi
    b[STATE_PHID * k + e] = phid
    b[W_FV * k + e] = fv
    b[W_DRIVE * k + e] = phi


@_jit_lanes_inline
def _real_lane(b, e, cq, cc):
    # step 5 for lane e of a chunk: f''_r of the drive (eq. 2), the velocity mode (a
    # select), eq. (3) one dt on with f''_r held; cq, cc the damping terms (constants
    # 0.0 in a linear chunk)
    k = CHUNK
    dt = b[(_B_PAR + PAR_DT) * k + e]
    fr = _history_step(b, e, b[W_DRIVE * k + e], STATE_DR1, STATE_DR2, dt)
    th = b[STATE_TH * k + e]
    velocity = b[(_B_PAR + PAR_VELOCITY) * k + e]
    thd = (th - b[STATE_THP * k + e]) / dt if velocity != 0.0 else b[STATE_THD * k + e]
    b[STATE_THP * k + e] = th
    thn, thdn = _rk5(
        th,
        thd,
        dt,
        b[(_B_PAR + PAR_BETA_R) * k + e],
        cq,
        cc,
        b[(_B_PAR + PAR_OMEGA_R2) * k + e],
        -b[(_B_PAR + PAR_AR) * k + e] * fr,
    )
    b[STATE_TH * k + e] = thn
    b[STATE_THD * k + e] = thdn
    b[W_FR * k + e] = fr


@_jit_lanes_inline
def _linear(b, m):
    # no quadratic or Coulomb term in any lane (both +0.0: the paper's loop): the lane
    # loop with those terms as constants, which the compiler folds where that is exact
    # (a select of 0.0, x - 0.0): the same bits in 5 instead of 6 parts of the time
    linear = True
    for e in range(m):
        cq = b[(_B_PAR + PAR_CQ_R) * CHUNK + e]
        cc = b[(_B_PAR + PAR_CC_R) * CHUNK + e]
        linear = linear & ((_bits(cq) | _bits(cc)) == 0)
    return linear


@_jit_lanes_inline
def _kernel(b, m, part):
    # the kernel's body over the m lanes of chunk b: part 0 the whole step, 1 its
    # virtual half (steps 1-4), 2 its real half (step 5); each half one vectorised loop
    # over the lanes, the real half with the damping terms as constants 0.0 where no
    # lane has them (the same bits in 5 instead of 6 parts of the time)
    if part == 0:
        for e in range(m):
            b[W_THETA * CHUNK + e] = b[STATE_TH * CHUNK + e]
    if part != 2:
        for e in range(m):
            _virtual_lane(b, e)
    if part != 1:
        if _linear(b, m):
            for e in range(m):
                _real_lane(b, e, 0.0, 0.0)
        else:
            for e in range(m):
                cq = b[(_B_PAR + PAR_CQ_R) * CHUNK + e]
                cc = b[(_B_PAR + PAR_CC_R) * CHUNK + e]
                _real_lane(b, e, cq, cc)


# The kernel is compiled once, as a C function, and called by its address under a
# symbol of the process (`_call_kernel`): numba links a compiled function's code into
# every caller's library, re-optimised and re-generated there, and the vectorised
# kernel's code (about 2000 zmm instructions) is what made a cold first sweep compile
# for a minute (measured: 55-67 s against 14-16 s; a call costs a few ns a chunk).
_KERNEL_SYMBOL = "interreality_loop_chunk_" + STEP_VERSION.replace("/", "_").replace("-", "_")


@numba.cfunc(
    types.void(types.CPointer(types.float64), types.int64, types.int64),
    cache=True,
    nopython=True,
    error_model="numpy",
)
def _kernel_c(ptr, m, part):
    _kernel(numba.carray(ptr, (CHUNK_SIZE,)), m, part)


_llvm_binding.add_symbol(_KERNEL_SYMBOL, _kernel_c.address)


@intrinsic
def _call_kernel(typingctx, b, m, part):
    # a call of the compiled kernel by its symbol: b a chunk (float64, 1-D, C), m and
    # part whole numbers
    sig = types.void(b, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        i64 = _llvm_ir.IntType(64)
        fnty = _llvm_ir.FunctionType(
            _llvm_ir.VoidType(), [_llvm_ir.DoubleType().as_pointer(), i64, i64]
        )
        fn = _cgutils.get_or_insert_function(builder.module, fnty, _KERNEL_SYMBOL)
        m_, part_ = (
            context.cast(builder, v, t, types.int64)
            for v, t in zip(args[1:], signature.args[1:], strict=True)
        )
        builder.call(fn, [builder.bitcast(arr.data, fnty.args[0]), m_, part_])
        return context.get_dummy_value()

    return sig, codegen


@_jit_lanes
def loop_chunk(b, m):
    """One whole loop step in simulation for the m lanes of a chunk (no delay line).

    The kernel of every simulated loop step: `loop_lanes`, the batch engine
    and a single run (`loop_step`, one lane) all run it. One loop over the
    lanes holds the whole step, eq. (2), the virtual pendulum's Cash-Karp
    step, the drive's second difference and the real pendulum's step, every
    stage in registers, with no branch and no call (sin and cos are the
    step's `sincos`), vectorised across the lanes (8 a zmm register with
    AVX-512, 4 with AVX2). Each lane's arithmetic is the same in the same
    order, so a point gives the same bits alone or among lanes.

    Parameters
    ----------
    b : ndarray, shape (CHUNK_SIZE,)
        The chunk (`chunk_in`): row r of lane e at ``r * CHUNK + e``, the loop
        state's STATE_SIZE rows (updated), the parameters' PAR_SIZE rows, and
        the rows W_THETA, W_DRIVE, W_FV, W_FR, which hold on exit theta_n
        (before the step) [rad], drive_n [rad], f''_v,n and f''_r,n [rad/s^2].
    m : int
        Lanes in use, 0 <= m <= CHUNK.
    """
    _call_kernel(b, m, 0)


@_jit_lanes
def _virtual_chunk(b, m):
    _call_kernel(b, m, 1)


@_jit_lanes
def _real_chunk(b, m):
    _call_kernel(b, m, 2)


@_jit_lanes
def chunk_in(xs, ps, i0, m, b):
    """Points i0 .. i0 + m - 1 of point-major arrays into a chunk (`loop_chunk`).

    Parameters
    ----------
    xs : ndarray, shape (N, STATE_SIZE)
        Loop states, one row a point (no delay line).
    ps : ndarray, shape (N, PAR_SIZE)
        Parameter vectors, one row a point.
    i0, m : int
        First point and number of points (m <= CHUNK).
    b : ndarray, shape (CHUNK_SIZE,)
        The chunk, written.
    """
    for e in range(m):
        for r in range(STATE_SIZE):
            b[r * CHUNK + e] = xs[i0 + e, r]
        for r in range(PAR_SIZE):
            b[(_B_PAR + r) * CHUNK + e] = ps[i0 + e, r]


@_jit_lanes
def chunk_out(b, m, xs, i0):
    """The loop states of a chunk's m lanes back into rows i0 .. i0 + m - 1 of ``xs``."""
    for e in range(m):
        for r in range(STATE_SIZE):
            xs[i0 + e, r] = b[r * CHUNK + e]


@_jit_lanes
def chunk_put(b, e, x, p):
    """One point's loop state ``x`` (STATE_SIZE,) and parameters ``p`` (PAR_SIZE,) into lane e."""
    for r in range(STATE_SIZE):
        b[r * CHUNK + e] = x[r]
    for r in range(PAR_SIZE):
        b[(_B_PAR + r) * CHUNK + e] = p[r]


@_jit_lanes
def chunk_get(b, e, x):
    """The loop state of lane e of a chunk into ``x`` (STATE_SIZE,)."""
    for r in range(STATE_SIZE):
        x[r] = b[r * CHUNK + e]


@_jit_lanes_inline
def _rows_in(src, r0, nr, row0, i0, m, b):
    # rows r0 .. r0 + nr - 1 of a lane-major array, lanes i0 .. i0 + m - 1, into chunk
    # rows row0 ...
    for r in range(nr):
        for e in range(m):
            b[(row0 + r) * CHUNK + e] = src[r0 + r, i0 + e]


@_jit_lanes_inline
def _rows_out(b, row0, nr, m, dst, r0, i0):
    for r in range(nr):
        for e in range(m):
            dst[r0 + r, i0 + e] = b[(row0 + r) * CHUNK + e]


@_jit_lanes
def _lanes_in(xs, ps, w, i0, m, b):
    # lanes i0 .. i0 + m - 1 of lane-major arrays (a column a point) into a chunk, with
    # rows W_THETA and W_DRIVE of w (theta_n, drive_n: what a half step reads; a whole
    # step writes them), so that one compiled copy serves the three callers
    _rows_in(xs, 0, STATE_SIZE, 0, i0, m, b)
    _rows_in(ps, 0, PAR_SIZE, _B_PAR, i0, m, b)
    _rows_in(w, W_THETA, 2, W_THETA, i0, m, b)


@_jit_lanes
def _lanes_out(b, m, xs, w, i0):
    _rows_out(b, 0, STATE_SIZE, m, xs, 0, i0)
    _rows_out(b, W_THETA, W_ROWS - W_THETA, m, w, W_THETA, i0)


@_jit
def virtual_lanes(xs, ps, w):
    """Steps 1-4 of the loop for L points: from measured theta_n to drive_n.

    Structure of arrays: quantity by row, lane by column. The lanes go
    through `loop_chunk`'s kernel in chunks of `CHUNK` (its virtual half).

    Parameters
    ----------
    xs : ndarray, shape (STATE_SIZE + delay, L)
        Loop states, one column a point, updated in place (virtual pendulum,
        theta history, delay line).
    ps : ndarray, shape (PAR_SIZE, L)
        Parameter vectors of `parameter_vector`, one column a point.
    w : ndarray, shape (W_ROWS, L)
        Scratch; on entry row W_THETA holds theta_n [rad]; on exit rows
        W_DRIVE and W_FV hold drive_n [rad] (the actuator command f_{r,n})
        and f''_{v,n} [rad/s^2] of eq. (2).
    """
    n = xs.shape[1]
    b = np.empty(CHUNK_SIZE)
    for i0 in range(0, n, CHUNK):
        m = min(CHUNK, n - i0)
        _lanes_in(xs, ps, w, i0, m, b)
        _virtual_chunk(b, m)
        _lanes_out(b, m, xs, w, i0)
    if xs.shape[0] > STATE_SIZE:  # a delay line in some lane: drive_n = phi_{n-d}
        for i in range(n):
            d = int(ps[PAR_DELAY, i])
            if d > 0:
                phi = xs[STATE_PHI, i]
                w[W_DRIVE, i] = xs[STATE_SIZE + d - 1, i]
                for k in range(d - 1, 0, -1):
                    xs[STATE_SIZE + k, i] = xs[STATE_SIZE + k - 1, i]
                xs[STATE_SIZE, i] = phi


@_jit
def real_lanes(xs, ps, w):
    """Step 5 of the loop for L points: the simulated real pendulum, eq. (3), one dt on.

    The lanes go through `loop_chunk`'s kernel in chunks of `CHUNK` (its
    real half).

    Parameters
    ----------
    xs : ndarray, shape (STATE_SIZE + delay, L)
        Loop states, one column a point, updated in place (real pendulum,
        drive history).
    ps : ndarray, shape (PAR_SIZE, L)
        Parameter vectors, one column a point; the real pendulum's entries
        may differ from the nominal ones the virtual pendulum is given.
    w : ndarray, shape (W_ROWS, L)
        Scratch; on entry row W_DRIVE holds drive_n [rad]; on exit row W_FR
        holds f''_{r,n} [rad/s^2], the second difference of the drive.
    """
    n = xs.shape[1]
    b = np.empty(CHUNK_SIZE)
    for i0 in range(0, n, CHUNK):
        m = min(CHUNK, n - i0)
        _lanes_in(xs, ps, w, i0, m, b)
        _real_chunk(b, m)
        _lanes_out(b, m, xs, w, i0)


@_jit
def loop_lanes(xs, ps, w):
    """One whole loop step in simulation for L points (`loop_chunk` in chunks).

    ``xs`` (STATE_SIZE + delay, L) and ``ps`` (PAR_SIZE, L) hold a point per
    column. On exit the rows W_THETA, W_DRIVE, W_FV, W_FR of ``w`` hold
    theta_n (before the step), drive_n, f''_v,n and f''_r,n of every lane.
    With a delay line, `virtual_lanes` then `real_lanes` (the same kernel's
    two halves, the delay line between them).
    """
    n = xs.shape[1]
    if xs.shape[0] > STATE_SIZE:
        for i in range(n):
            w[W_THETA, i] = xs[STATE_TH, i]
        virtual_lanes(xs, ps, w)
        real_lanes(xs, ps, w)
        return
    b = np.empty(CHUNK_SIZE)
    for i0 in range(0, n, CHUNK):
        m = min(CHUNK, n - i0)
        _lanes_in(xs, ps, w, i0, m, b)
        loop_chunk(b, m)  # m an int64 always: one compiled kernel (no second for m = 32)
        _lanes_out(b, m, xs, w, i0)


@_jit
def virtual_step(x, p, theta_n):
    """Steps 1-4 of the loop for one point (`virtual_lanes`, one lane).

    Parameters
    ----------
    x : ndarray, shape (STATE_SIZE + delay,)
        Loop state, updated in place.
    p : ndarray, shape (PAR_SIZE,)
        Parameter vector of `parameter_vector`.
    theta_n : float
        Angle of the real pendulum at step n [rad].

    Returns
    -------
    (float, float)
        drive_n [rad] and f''_{v,n} [rad/s^2] of eq. (2).
    """
    w = np.empty((W_ROWS, 1))
    w[W_THETA, 0] = theta_n
    virtual_lanes(x.reshape((x.size, 1)), p.reshape((p.size, 1)), w)
    return w[W_DRIVE, 0], w[W_FV, 0]


@_jit
def real_step(x, p, drive):
    """Step 5 of the loop for one point (`real_lanes`, one lane).

    Returns
    -------
    float
        f''_{r,n} [rad/s^2], the second difference of the drive.
    """
    w = np.empty((W_ROWS, 1))
    w[W_DRIVE, 0] = drive
    real_lanes(x.reshape((x.size, 1)), p.reshape((p.size, 1)), w)
    return w[W_FR, 0]


@_jit
def loop_step(x, p):
    """One whole loop step in simulation for one point (`loop_lanes`, one lane).

    Parameters
    ----------
    x : ndarray, shape (STATE_SIZE + delay,)
        Loop state, updated in place; on entry x[STATE_TH] is theta_n.
    p : ndarray, shape (PAR_SIZE,)

    Returns
    -------
    (float, float, float, float)
        theta_n [rad], drive_n [rad], f''_v,n and f''_r,n [rad/s^2].
    """
    w = np.empty((W_ROWS, 1))
    loop_lanes(x.reshape((x.size, 1)), p.reshape((p.size, 1)), w)
    return w[W_THETA, 0], w[W_DRIVE, 0], w[W_FV, 0], w[W_FR, 0]


def parameter_vector(
    params: LoopParameters,
    *,
    true_f_r_hz: float | None = None,
    linear: bool = False,
) -> np.ndarray:
    """Pack `LoopParameters` into the float64 vector the compiled step reads.

    Parameters
    ----------
    params : LoopParameters
        Must have dt_s > 0.
    true_f_r_hz : float, optional
        Natural frequency of the simulated real pendulum [Hz] when it differs
        from the nominal f_r that sets the virtual pendulum (omega_v =
        wbar 2 pi f_r). Default: the nominal one.
    linear : bool
        Drop the quadratic and Coulomb damping terms (for linearisation).

    Returns
    -------
    ndarray, shape (PAR_SIZE,)
    """
    if params.dt_s <= 0:
        raise ValueError(f"dt: expected a number > 0 for the loop step, found {params.dt_s!r}")
    w0 = params.omega0
    wr = 2.0 * math.pi * (params.f_r_hz if true_f_r_hz is None else true_f_r_hz)
    dm = params.damping_r
    p = np.zeros(PAR_SIZE)
    p[PAR_DT] = params.dt_s
    p[PAR_BETA_V] = params.beta_v_per_s
    p[PAR_OMEGA_V2] = (params.wbar * w0) ** 2
    p[PAR_AV] = params.a_v
    p[PAR_BETA_R] = dm.beta_per_s
    p[PAR_CQ_R] = 0.0 if linear else dm.quadratic_per_rad
    p[PAR_CC_R] = 0.0 if linear else dm.coulomb_rad_per_s2
    p[PAR_OMEGA_R2] = wr * wr
    p[PAR_AR] = params.a_r
    p[PAR_DELAY] = params.delay_steps
    p[PAR_VELOCITY] = 1.0 if params.velocity == "difference" else 0.0
    return p


def parameter_vectors(base: LoopParameters, wbar, a_v, a_r) -> np.ndarray:
    """`parameter_vector` of many operating points, one row a point, bit for bit.

    Row i is ``parameter_vector(base.replace(wbar=wbar[i], a_v=a_v[i],
    a_r=a_r[i]))``: omega_v^2 = (wbar omega_0)^2 computed as there, the rest
    of ``base`` repeated.

    Parameters
    ----------
    base : LoopParameters
        Everything but the operating point (dt_s > 0).
    wbar, a_v, a_r : array_like, shape (N,)
        Frequency ratios and couplings (>= 0; `stability.split_couplings`
        gives a_v, a_r from abar).

    Returns
    -------
    ndarray, shape (N, PAR_SIZE)
    """
    w = np.atleast_1d(np.asarray(wbar, dtype=float))
    av = np.broadcast_to(np.asarray(a_v, dtype=float), w.shape)
    ar = np.broadcast_to(np.asarray(a_r, dtype=float), w.shape)
    if not (np.all(np.isfinite(w)) and np.all(w > 0)):
        raise ValueError(f"wbar: expected numbers > 0, found {w[~(w > 0)][:1]!r}")
    for name, v in (("av", av), ("ar", ar)):
        if not (np.all(np.isfinite(v)) and np.all(v >= 0)):
            raise ValueError(f"{name}: expected numbers >= 0, found {v[~(v >= 0)][:1]!r}")
    p0 = parameter_vector(base.replace(wbar=1.0, a_v=0.0, a_r=0.0))
    ps = np.repeat(p0[None, :], w.size, axis=0)
    ps[:, PAR_OMEGA_V2] = (w * base.omega0) ** 2
    ps[:, PAR_AV] = av
    ps[:, PAR_AR] = ar
    return ps


def state_size(delay_steps: int) -> int:
    """Length of the loop state for a given output delay [steps]."""
    return STATE_SIZE + int(delay_steps)


#: Planned memory of the loop Jacobians per entry [bytes]: each n x n float64 matrix and
#: the eigenvalue solver's complex work arrays and eigenvectors (six doubles an entry).
JACOBIAN_BYTES_PER_ENTRY = 48


def checked_state_size(
    delay_steps: int, lanes: int = 1, flag: str = "delay_steps", jacobian: bool = False
) -> int:
    """`state_size`, checked before ``lanes`` loop states (or Jacobians) are allocated.

    Parameters
    ----------
    delay_steps : int
        Output delay [loop steps]; the Jacobian is (STATE_SIZE + delay)^2.
    lanes : int
        Jacobians (or loop states) held at once.
    flag : str
        The argument named by the refusal.
    jacobian : bool
        Jacobians of the state (else loop states: a float64 an entry, and as
        much again for a copy).

    Raises
    ------
    stability.MemoryLimitError
        ``lanes`` x `JACOBIAN_BYTES_PER_ENTRY` x n^2 (or 16 x n) bytes pass the
        planned-memory limit.
    """
    from .limits import check_memory

    n = state_size(delay_steps)
    per_lane = JACOBIAN_BYTES_PER_ENTRY * float(n) * n if jacobian else 16.0 * n
    check_memory(flag, per_lane * lanes, f"a loop state of {n} values")
    return n


def initial_state(phi0_rad: float, delay_steps: int = 0, theta0_rad: float = 0.0) -> np.ndarray:
    """The loop state before step 0: both pendula at rest.

    phi_{-1} = phi_{-2} = phi_0 (virtual pendulum at rest at phi_0), theta_0 =
    theta_{-1} = theta_{-2} = theta0 (default 0, the paper's start), the
    delay line full of phi_0.

    Returns
    -------
    ndarray, shape (STATE_SIZE + delay_steps,)
    """
    x = np.zeros(checked_state_size(delay_steps))
    x[STATE_PHI] = phi0_rad
    x[STATE_TH] = theta0_rad
    x[STATE_TH1] = theta0_rad
    x[STATE_TH2] = theta0_rad
    x[STATE_THP] = theta0_rad
    x[STATE_DR1] = phi0_rad
    x[STATE_DR2] = phi0_rad
    x[STATE_SIZE:] = phi0_rad
    return x


@dataclass(frozen=True)
class LoopTrajectory:
    """Time histories of a simulated loop run.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Sample times n dt [s].
    theta_rad, phi_rad : ndarray, shape (n,)
        theta_n (real) and phi_n (virtual) [rad].
    drive_rad : ndarray, shape (n,)
        drive_n [rad].
    fv, fr : ndarray, shape (n,)
        f''_v,n and f''_r,n [rad/s^2].
    final_state : ndarray, shape (STATE_SIZE + delay,)
        Loop state after the last step.
    """

    t_s: np.ndarray
    theta_rad: np.ndarray
    phi_rad: np.ndarray
    drive_rad: np.ndarray
    fv: np.ndarray
    fr: np.ndarray
    final_state: np.ndarray


@_jit
def _run(x, p, n, out):
    for i in range(n):
        th, dr, fv, fr = loop_step(x, p)
        out[i, 0] = th
        out[i, 1] = x[STATE_PHI]
        out[i, 2] = dr
        out[i, 3] = fv
        out[i, 4] = fr


def simulate_loop(
    params: LoopParameters,
    n_steps: int,
    phi0_rad: float = 0.3,
    *,
    state: np.ndarray | None = None,
    true_f_r_hz: float | None = None,
) -> LoopTrajectory:
    """Run the loop step ``n_steps`` times on the simulated real pendulum.

    Parameters
    ----------
    params : LoopParameters
    n_steps : int
        Number of loop steps (round(duration / dt) on the command line).
    phi0_rad : float
        Initial virtual angle [rad], ignored when ``state`` is given.
    state : ndarray, optional
        Loop state to start from (copied, not mutated).
    true_f_r_hz : float, optional
        See `parameter_vector`.

    Returns
    -------
    LoopTrajectory
    """
    n = int(n_steps)
    if n < 0:
        raise ValueError(f"n_steps: expected a whole number >= 0, found {n_steps!r}")
    p = parameter_vector(params, true_f_r_hz=true_f_r_hz)
    if state is None:
        x = initial_state(phi0_rad, params.delay_steps)
    else:
        x = np.array(state, dtype=float, copy=True)
        if x.shape != (state_size(params.delay_steps),):
            raise ValueError(
                f"state: expected shape ({state_size(params.delay_steps)},), found {x.shape}"
            )
    out = np.empty((n, 5))
    _run(x, p, n, out)
    return LoopTrajectory(
        t_s=np.arange(n) * params.dt_s,
        theta_rad=out[:, 0],
        phi_rad=out[:, 1],
        drive_rad=out[:, 2],
        fv=out[:, 3],
        fr=out[:, 4],
        final_state=x,
    )


@_jit
def loop_jacobian_into(p, h, m):
    """Exact linearisation of `loop_step` about the rest state, written into ``m``.

    Central differences of the very step code: the map is odd about x = 0
    (sin odd, cos even, everything else linear), so the O(h^2) truncation is
    of relative size h^2 / 6 (~1e-15 for h = 1e-7) and no second copy of
    the step exists.

    Parameters
    ----------
    p : ndarray, shape (PAR_SIZE,)
        Parameter vector (linear damping only: the Coulomb term has no
        linearisation at rest).
    h : float
        Perturbation [rad or rad/s].
    m : ndarray, shape (n_state, n_state)
        Output: M with x_{n+1} = M x_n to first order, n_state = STATE_SIZE + delay.
    """
    n_state = m.shape[0]
    xp = np.empty(n_state)
    xm = np.empty(n_state)
    for j in range(n_state):
        for i in range(n_state):
            xp[i] = 0.0
            xm[i] = 0.0
        xp[j] = h
        xm[j] = -h
        loop_step(xp, p)
        loop_step(xm, p)
        for i in range(n_state):
            m[i, j] = (xp[i] - xm[i]) / (2.0 * h)


def loop_jacobian(p, n_state, h=1e-7):
    """M = d(loop_step)/dx at rest; see `loop_jacobian_into`.

    Returns
    -------
    ndarray, shape (n_state, n_state)
    """
    m = np.empty((int(n_state), int(n_state)))
    loop_jacobian_into(p, float(h), m)
    return m
