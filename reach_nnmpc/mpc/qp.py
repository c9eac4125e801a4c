"""``solve_qp``: a small dense convex QP, min ½ pᵀHp + gᵀp subject to A p ≤ b, compiled (numba).

The subproblem of the Gauss-Newton SQP (``sqp.py``): 12–28 variables, the torque box and the linearised joint
limits that can become active (a few dozen rows). Method: Mehrotra's predictor-corrector primal-dual interior
point (Nocedal & Wright, *Numerical Optimization*, 2nd ed., §16.6): slacks s = b − A p > 0 and multipliers λ > 0
are driven to s∘λ = σμ → 0 along Newton steps of the KKT system, each reduced to one n × n Cholesky solve of
H + Aᵀ diag(λ/s) A. It needs no feasible starting point and no active-set bookkeeping, and ~10–20 iterations of
an n = 12 system cost well under a millisecond, which is why it was chosen over an active-set method here.

H must be symmetric positive definite (the caller regularises); rows of A should be of comparable scale (the caller
normalises them). Returns the iterations used, or −1 when the tolerances were not met within ``max_iter`` (the
point returned is then the last iterate, which the SQP's line search judges on its own).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]

_FRACTION_TO_BOUNDARY = 0.99


@njit(cache=True, nogil=True)
def _cholesky(m: FloatArray) -> bool:  # pragma: no cover - compiled
    """m (symmetric positive definite) → its lower Cholesky factor L, in place; False if not positive definite."""
    n = m.shape[0]
    for j in range(n):
        d = m[j, j]
        for k in range(j):
            d -= m[j, k] * m[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        m[j, j] = d
        for i in range(j + 1, n):
            s = m[i, j]
            for k in range(j):
                s -= m[i, k] * m[j, k]
            m[i, j] = s / d
    return True


@njit(cache=True, nogil=True)
def _cholesky_solve(lower: FloatArray, rhs: FloatArray, out: FloatArray) -> None:  # pragma: no cover - compiled
    """out = (L Lᵀ)⁻¹ rhs for the factor L from ``_cholesky``."""
    n = lower.shape[0]
    for i in range(n):  # L y = rhs
        s = rhs[i]
        for k in range(i):
            s -= lower[i, k] * out[k]
        out[i] = s / lower[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ out = y
        s = out[i]
        for k in range(i + 1, n):
            s -= lower[k, i] * out[k]
        out[i] = s / lower[i, i]


@njit(cache=True, nogil=True)
def _step_to_boundary(v: FloatArray, dv: FloatArray) -> float:  # pragma: no cover - compiled
    """The largest t with v + t·dv ≥ 0 (v > 0); 1e300 when no component decreases."""
    t = 1e300
    for i in range(v.shape[0]):
        if dv[i] < 0.0:
            t = min(t, -v[i] / dv[i])
    return t


@njit(cache=True, nogil=True)
def _factor(h: FloatArray, a: FloatArray, s: FloatArray, lam: FloatArray,
            m: FloatArray) -> bool:  # pragma: no cover - compiled
    """m = Cholesky factor of H + Aᵀ diag(λ/s) A, the reduced KKT matrix (shared by predictor and corrector)."""
    n = h.shape[0]
    for i in range(n):
        for j in range(n):
            m[i, j] = h[i, j]
    for r in range(a.shape[0]):
        d = lam[r] / s[r]
        for i in range(n):
            dai = d * a[r, i]
            if dai == 0.0:
                continue
            for j in range(i + 1):
                m[i, j] += dai * a[r, j]
    for i in range(n):
        for j in range(i + 1, n):
            m[i, j] = m[j, i]
    return _cholesky(m)


@njit(cache=True, nogil=True)
def _direction(lower: FloatArray, a: FloatArray, s: FloatArray, lam: FloatArray, r_d: FloatArray,
               r_p: FloatArray, r_c: FloatArray, dp: FloatArray, ds: FloatArray,
               dlam: FloatArray) -> None:  # pragma: no cover - compiled
    """The Newton step of H dp + Aᵀ dλ = −r_d, A dp + ds = −r_p, Λ ds + S dλ = −r_c, eliminated to
    (H + Aᵀ D A) dp = −r_d − Aᵀ (D r_p − S⁻¹ r_c) with D = Λ S⁻¹."""
    n = lower.shape[0]
    mc = a.shape[0]
    rhs = np.empty(n)
    for i in range(n):
        rhs[i] = -r_d[i]
    for r in range(mc):
        w = (lam[r] * r_p[r] - r_c[r]) / s[r]
        for i in range(n):
            rhs[i] -= a[r, i] * w
    _cholesky_solve(lower, rhs, dp)
    for r in range(mc):
        adp = 0.0
        for i in range(n):
            adp += a[r, i] * dp[i]
        dlam[r] = (lam[r] * (adp + r_p[r]) - r_c[r]) / s[r]
        ds[r] = -(r_c[r] + s[r] * dlam[r]) / lam[r]


@njit(cache=True, nogil=True)
def solve_qp(h: FloatArray, g: FloatArray, a: FloatArray, b: FloatArray, tol: float, max_iter: int,
             p: FloatArray, lam: FloatArray) -> int:  # pragma: no cover - compiled; tested through the wrapper
    """Writes the minimiser into ``p`` (n,) and the multipliers of A p ≤ b into ``lam`` (rows,)."""
    n = h.shape[0]
    mc = a.shape[0]
    for i in range(n):
        p[i] = 0.0
    if mc == 0:  # unconstrained: H p = −g
        m = h.copy()
        if not _cholesky(m):
            return -1
        _cholesky_solve(m, -g, p)
        return 0
    s = np.empty(mc)
    for r in range(mc):
        s[r] = max(b[r], 1.0)
        lam[r] = 1.0
    r_d = np.empty(n)
    r_p = np.empty(mc)
    r_c = np.empty(mc)
    m = np.empty((n, n))
    dp = np.empty(n)
    ds = np.empty(mc)
    dlam = np.empty(mc)
    dp_aff = np.empty(n)
    ds_aff = np.empty(mc)
    dlam_aff = np.empty(mc)
    g_scale = 1.0
    b_scale = 1.0
    for i in range(n):
        g_scale = max(g_scale, abs(g[i]))
    for r in range(mc):
        b_scale = max(b_scale, abs(b[r]))
    for it in range(max_iter):
        # residuals
        worst_d = 0.0
        for i in range(n):
            v = g[i]
            for j in range(n):
                v += h[i, j] * p[j]
            for r in range(mc):
                v += a[r, i] * lam[r]
            r_d[i] = v
            worst_d = max(worst_d, abs(v))
        worst_p = 0.0
        mu = 0.0
        for r in range(mc):
            v = s[r] - b[r]
            for i in range(n):
                v += a[r, i] * p[i]
            r_p[r] = v
            worst_p = max(worst_p, abs(v))
            mu += s[r] * lam[r]
        mu /= mc
        if worst_d <= tol * g_scale and worst_p <= tol * b_scale and mu <= tol:
            return it
        # predictor (affine scaling)
        if not _factor(h, a, s, lam, m):
            return -1
        for r in range(mc):
            r_c[r] = s[r] * lam[r]
        _direction(m, a, s, lam, r_d, r_p, r_c, dp_aff, ds_aff, dlam_aff)
        t = min(1.0, _step_to_boundary(s, ds_aff), _step_to_boundary(lam, dlam_aff))
        mu_aff = 0.0
        for r in range(mc):
            mu_aff += (s[r] + t * ds_aff[r]) * (lam[r] + t * dlam_aff[r])
        mu_aff /= mc
        sigma = (mu_aff / mu) ** 3
        # corrector
        for r in range(mc):
            r_c[r] = s[r] * lam[r] + ds_aff[r] * dlam_aff[r] - sigma * mu
        _direction(m, a, s, lam, r_d, r_p, r_c, dp, ds, dlam)
        t = min(1.0, _FRACTION_TO_BOUNDARY * min(_step_to_boundary(s, ds), _step_to_boundary(lam, dlam)))
        for i in range(n):
            p[i] += t * dp[i]
        for r in range(mc):
            s[r] = max(s[r] + t * ds[r], 1e-300)
            lam[r] = max(lam[r] + t * dlam[r], 1e-300)
    return -1


@njit(cache=True, nogil=True)
def sqp_step(v: FloatArray, hess: FloatArray, grad: FloatArray, margins: FloatArray, jac: FloatArray,
             tol: float, regularisation: float, elastic_weight: float, max_iter: int,
             step: FloatArray) -> float:  # pragma: no cover - compiled; tested through SqpSolver
    """The SQP subproblem at v (sqp.py), built and solved in one call: min ½ pᵀ(H/σ + εI)p + (∂J/σ)ᵀp over the box
    −1 ≤ v + p ≤ 1 and the linearised margins g + ∂g·p ≥ −tol (the rows that can become active inside the box,
    normalised; an elastic slack ζ ≥ 0 with cost ``elastic_weight``·max(1, ‖∂J/σ‖∞) when v violates a margin),
    σ = max diag H. Writes p into ``step``; returns the largest margin multiplier in cost per unit of margin, or
    −1 when the QP failed (``step`` is then 0)."""
    n = v.shape[0]
    n_margins = margins.shape[0]
    scale = 1e-12
    for i in range(n):
        scale = max(scale, hess[i, i])
    keep = np.zeros(n_margins, dtype=np.bool_)
    norms = np.zeros(n_margins)
    elastic = False
    n_keep = 0
    for r in range(n_margins):
        if margins[r] < -tol:
            elastic = True
        sq = 0.0
        reach = 0.0
        for i in range(n):
            sq += jac[r, i] * jac[r, i]
            reach += abs(jac[r, i])
        norms[r] = np.sqrt(sq)
        if norms[r] > 1e-12 and margins[r] < 2.0 * reach + tol:
            keep[r] = True
            n_keep += 1
    nz = n + 1 if elastic else n
    n_rows = 2 * n + n_keep + (1 if elastic else 0)
    h = np.zeros((nz, nz))
    g = np.zeros(nz)
    g_max = 0.0
    for i in range(n):
        for j in range(n):
            h[i, j] = hess[i, j] / scale
        g[i] = grad[i] / scale
        g_max = max(g_max, abs(g[i]))
    for i in range(nz):
        h[i, i] += regularisation
    a = np.zeros((n_rows, nz))
    b = np.empty(n_rows)
    for i in range(n):
        a[i, i] = 1.0
        b[i] = 1.0 - v[i]
        a[n + i, i] = -1.0
        b[n + i] = 1.0 + v[i]
    row = 2 * n
    for r in range(n_margins):
        if keep[r]:
            for i in range(n):
                a[row, i] = -jac[r, i] / norms[r]
            b[row] = (margins[r] + tol) / norms[r]
            if elastic:
                a[row, n] = -1.0
            row += 1
    if elastic:
        a[row, n] = -1.0
        b[row] = 0.0
        g[n] = elastic_weight * max(1.0, g_max)
    p = np.zeros(nz)
    lam = np.zeros(n_rows)
    code = solve_qp(h, g, a, b, 1e-9, max_iter, p, lam)
    finite = True
    for i in range(nz):
        finite = finite and np.isfinite(p[i])
    if code < 0 and not finite:
        for i in range(n):
            step[i] = 0.0
        return -1.0
    for i in range(n):
        step[i] = min(max(p[i], -1.0 - v[i]), 1.0 - v[i])
    lam_max = 0.0
    row = 2 * n
    for r in range(n_margins):
        if keep[r]:
            lam_max = max(lam_max, lam[row] * scale / norms[r])
            row += 1
    return lam_max
