r"""The law in arbitrary precision (mpmath): the reference of the study and of the tests.

Written apart from the float64 implementation (:mod:`redres_core.law`: no QR, no SVD, no
regularization), so comparing the two measures the float64 error. The inputs are the
float64 M, J, ... of a state, converted exactly; every operation then runs in a private
mpmath context of the digits asked for (:func:`context`). mpmath is imported only when a
context is made: the core runs without it.

.. math::

    W = M^{k-2} = U \operatorname{diag}(w_i^{k-2}) U^T \quad (M = U \operatorname{diag}(w_i) U^T)

    J^\# = W J^T (J W J^T)^{-1}

    \tau = M \bigl(y + J^\# (b - J y)\bigr)

with :math:`b = \ddot r_{cmd} - \dot J \dot q + J M^{-1} n` and the damping acceleration
:math:`y = -K_{d,null}\,\dot q` (zero without damping): the seed's final law
:math:`\tau = M J^\# b + M (I - J^\# J) M^{-1} \tau_0` with :math:`\tau_0 = M y`.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def context(dps: int) -> Any:
    """A private mpmath context (``mpmath.mp.clone()``) working with ``dps`` digits."""
    import mpmath

    ctx = mpmath.mp.clone()
    ctx.dps = dps
    return ctx


def matrix(ctx: Any, a: Any) -> Any:
    """The float64 vector (a column) or matrix ``a`` as a ``ctx`` matrix, exactly."""
    return ctx.matrix(np.asarray(a, dtype=float).tolist())


def power_sym(ctx: Any, M: Any, p: float) -> Any:
    """:math:`M^p` of a symmetric positive definite ``ctx`` matrix (eigendecomposition)."""
    w, U = ctx.eigsy(M)
    return U * ctx.diag([wi ** p for wi in w]) * U.T


def weighted_pinv(ctx: Any, J: Any, M: Any, k: float) -> tuple[Any, Any]:
    r"""``(J#, G)``: :math:`J^\# = W J^T G^{-1}`, :math:`G = J W J^T`, :math:`W = M^{k-2}`
    (``ctx`` matrices J (task x joints) and M)."""
    W = power_sym(ctx, M, k - 2.0)
    G = J * W * J.T
    return W * J.T * ctx.inverse(G), G


def law_torque(M: Any, J: Any, J_sharp: Any, b: Any, y: Any) -> Any:
    r""":math:`\tau = M (y + J^\# (b - J y))` [N m] (``ctx`` matrices; ``b`` [m/s²] task,
    ``y`` [rad/s²] joint column vectors)."""
    return M * (y + J_sharp * (b - J * y))


__all__ = ["context", "law_torque", "matrix", "power_sym", "weighted_pinv"]
