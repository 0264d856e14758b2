"""The tongue likelihood's f_r-beta ridge: a scan along it and the profile likelihood's sigmas.

Near a row's two edges f_r and beta are nearly degenerate (both edges move
with either), so the likelihood of `ident.fit_tongue` is a narrow ridge in
u = (f_r / f_nom - 1, ln(beta / beta_nom), ...): `_ridge_scan` looks along
it for a better minimum than Newton's, and `_profile_sigmas` gives the
sigmas of f_r and beta where the Hessian has no curvature.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3).
"""

from __future__ import annotations

import numpy as np

__all__: list = []


def _profile_sigmas(model, u, f_u):
    """Profile-likelihood sigmas of u_f = f_r / f_nom - 1 and u_b = ln(beta / beta_nom).

    On a grid of 25 values of u_f within +-3 % of u's and, at each, 41 of u_b
    within +-0.4 about the ridge (the column's best is followed from the
    middle out), the profile nll_f(u_f) = min over u_b; sigma is half the
    width of the interval where the profile is within 1/2 of its minimum
    (the 68 % interval of a likelihood ratio), likewise for u_b, and the
    correlation that of the points within it. None when an interval reaches
    the grid's end (the likelihood is flat beyond it).
    """
    df = np.linspace(-0.03, 0.03, 25)
    db = np.linspace(-0.4, 0.4, 41)
    DF, DB = np.meshgrid(df, db, indexing="ij")
    U = np.repeat(u[None, :], DF.size, axis=0)
    U[:, 0] = u[0] + DF.ravel()
    U[:, 1] = u[1] + DB.ravel()
    v = model.nll(U).reshape(DF.shape)
    lo = min(float(np.min(v)), f_u)

    def half_width(prof, x):
        inside = np.nonzero(prof <= lo + 0.5)[0]
        if inside.size == 0 or inside[0] == 0 or inside[-1] == x.size - 1:
            return None
        return 0.5 * (x[inside[-1]] - x[inside[0]]) + 0.5 * (x[1] - x[0])

    sf = half_width(v.min(axis=1), df)
    sb = half_width(v.min(axis=0), db)
    if sf is None or sb is None:
        return None
    m = v <= lo + 0.5
    rho = float(np.corrcoef(DF[m], DB[m])[0, 1]) if m.sum() > 2 else 0.0
    return sf, sb, rho if np.isfinite(rho) else 0.0


#: the ridge scan: relative half span in f_r and points, half span in ln beta and points
_SCAN_F, _SCAN_NF, _SCAN_B, _SCAN_NB = 0.015, 11, 0.1, 15


def _ridge_scan(model, u, H, free, f_u):
    """A point of the likelihood's f_r-beta ridge better than u by 0.05 in ln L, or None.

    Near a row's two edges f_r and beta are nearly degenerate (both edges
    move with either): the likelihood is a narrow ridge along which the
    labels' probit steps leave local minima, where Newton's stencil stops.
    The scan evaluates one batch of points along the ridge: f_r within
    +-1.5 % of u's (11 values) and, at each, ln beta within +-0.1 (15 values)
    about the ridge's line ln beta = ln beta_u + k (f - f_u) / f_nom, k =
    -H_fb / H_bb from the Hessian at u (0 when it is not usable).
    """
    if not (free[0] and free[1]):
        return None
    idx = list(np.nonzero(free)[0])
    i0, i1 = idx.index(0), idx.index(1)
    k = 0.0
    if H is not None and np.all(np.isfinite(H)) and H[i1, i1] > 0:
        k = float(np.clip(-H[i0, i1] / H[i1, i1], -50.0, 50.0))
    df = np.linspace(-_SCAN_F, _SCAN_F, _SCAN_NF)
    db = np.linspace(-_SCAN_B, _SCAN_B, _SCAN_NB)
    DF, DB = np.meshgrid(df, db, indexing="ij")
    U = np.repeat(u[None, :], DF.size, axis=0)
    U[:, 0] = u[0] + DF.ravel()
    U[:, 1] = u[1] + k * DF.ravel() + DB.ravel()
    v = model.nll(U)
    j = int(np.argmin(v))
    return U[j] if v[j] < f_u - 0.05 else None
