r"""The robust evaluation of the law as one compiled kernel (numba), for speed.

On 3x3 matrices the law's cost is Python and numpy call overhead, not arithmetic
(~25 us of ~0.5 us calls). The same numpy code compiled by numba runs in ~9 us. The code
below is plain numpy and also runs uncompiled when numba is missing or ``REDRES_JIT=0``;
both modes give the same values to rounding. The math is that of :mod:`redres_core.law`:

.. math::

    M = U \Lambda U^T,\quad D = (\Lambda/\lambda_{ref})^{(k-2)/2},\quad
    A^T = D U^T J^T = U_b S V^T,\quad J^{\#} = U D\, U_b S^{-1} V^T

(with eigenpairs ordered so that D decreases from 1), and
:math:`\tau = M (y + J^{\#}(b - J y))`, :math:`b = \ddot r - \dot J\dot q + J M^{-1} n`,
:math:`y = -\hat K_D \dot q` (or 0).
"""

from __future__ import annotations

import os

import numpy as np

from redres_core.model import FloatArray


def robust_pinv(J: FloatArray, w: FloatArray, U: FloatArray, k: float,  # noqa: N803
                reg: float) -> tuple[FloatArray, float, float]:
    """J# (n x m), cond of J M^(k-2) J^T and sigma_min/sigma_max of A, from M = U diag(w) U^T.

    ``w`` ascending (LAPACK order), ``reg`` the DLS threshold (0 = exact).
    """
    p = 0.5 * (k - 2.0)
    if p >= 0.0:                         # order the eigenpairs so that D decreases from 1
        w = w[::-1].copy()
        U = U[:, ::-1].copy()  # noqa: N806
    d = (w / w[0]) ** p
    Bt = np.ascontiguousarray(U.T) @ np.ascontiguousarray(J.T)  # noqa: N806
    for i in range(Bt.shape[0]):
        Bt[i, :] *= d[i]                 # A^T = (J U D)^T: rows graded, largest first
    ub, s, vt = np.linalg.svd(Bt, full_matrices=False)
    ratio = s[-1] / s[0] if s[0] > 0.0 else 0.0
    cond = 1.0 / (ratio * ratio) if ratio > 0.0 else np.inf
    if reg > 0.0 and ratio < reg:
        eps_s = reg * s[0]
        inv_s = s / (s * s + np.where(s < eps_s, eps_s * eps_s - s * s, 0.0))
    else:
        inv_s = 1.0 / s
    Ud = np.ascontiguousarray(U * d)  # noqa: N806
    return Ud @ np.ascontiguousarray((ub * inv_s) @ vt), cond, ratio


def robust_torque(M: FloatArray, nle: FloatArray, r: FloatArray, J: FloatArray,  # noqa: N803
                  dJv: FloatArray, v: FloatArray, rd: FloatArray, rd_dot: FloatArray,  # noqa: N803
                  rd_ddot: FloatArray, k: float, kp: FloatArray, kd: FloatArray,
                  kd_null: FloatArray, damping: bool, reg: float
                  ) -> tuple[FloatArray, float, float, FloatArray, float, bool]:
    """tau [N m], cond, sigma ratio, r''_cmd [m/s^2], ||r_d - r|| [m], M positive definite."""
    w, U = np.linalg.eigh(M)  # noqa: N806
    err = rd - r
    rdd_cmd = rd_ddot + kd * (rd_dot - J @ v) + kp * err
    if not w[0] > 0.0:
        return np.full(M.shape[0], np.nan), np.inf, 0.0, rdd_cmd, np.sqrt(err @ err), False
    J_sharp, cond, ratio = robust_pinv(J, w, U, k, reg)  # noqa: N806
    b = rdd_cmd - dJv + J @ (U @ ((nle @ U) / w))
    if damping:
        y = -kd_null * v
        acc = y + J_sharp @ (b - J @ y)
    else:
        acc = J_sharp @ b
    return M @ acc, cond, ratio, rdd_cmd, np.sqrt(err @ err), True


JIT = False
if os.environ.get("REDRES_JIT", "1") != "0":
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a pinned dependency
        numba = None
    if numba is not None:
        robust_pinv = numba.njit(cache=True, nogil=True)(robust_pinv)
        robust_torque = numba.njit(cache=True, nogil=True)(robust_torque)
        JIT = True


def warmup() -> None:
    """Compile (or load from numba's cache) the kernels now rather than at the first step."""
    M = np.diag([3.0, 2.0, 1.0])  # noqa: N806
    J = np.array([[1.0, 0.5, 0.2], [0.0, 1.0, 0.3]])  # noqa: N806
    z2, z3 = np.zeros(2), np.zeros(3)
    robust_torque(M, z3, z2, J, z2, z3, z2, z2, z2, 2.0, np.ones(2), np.ones(2), np.ones(3),
                  True, 0.0)
