"""The compiled loop of :mod:`torch_manifold.tasks.fused_kernel` (imported only when numba is installed).

One pass per row: the chain's kinematics (:mod:`.kinematics`), then the end-link error of
:mod:`torch_manifold.tasks.end_error_numpy` (position ``p - p*``, orientation ``log(R R*^T)`` with ``J_l^{-1}``) and
its Jacobian. The formulas are those of the numpy twin, written out per entry; ``cache=True`` keeps the machine code
between processes.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import leaf
from .kinematics import row_jacobian, row_kinematics

_SMALL = 1e-4  # as end_error_numpy
_NEAR_PI_COS = -0.9


@leaf()
def rotation_log(M, e, Jinv, u):
    """``e = log(M)`` (3,) and ``J_l^{-1}(e)`` (3, 3) of a rotation ``M (3, 3)`` (end_error_numpy's formulas);
    ``u (3,)`` scratch."""
    vx, vy, vz = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    cos = min(1.0, max(-1.0, 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)))
    sin = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    theta = math.atan2(sin, cos)
    if cos >= _NEAR_PI_COS:
        scale = 0.5 * theta / sin if sin > 0.0 else 0.5
        e[0], e[1], e[2] = scale * vx, scale * vy, scale * vz
    else:  # near a half turn: the row of (M + M^T)/2 - cos I with the largest diagonal is along the axis
        k = 0
        for i in (1, 2):
            if M[i, i] > M[k, k]:
                k = i
        for j in range(3):
            u[j] = 0.5 * (M[k, j] + M[j, k]) - (cos if j == k else 0.0)
        norm = max(math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]), 1e-300)
        scale = theta / norm if u[0] * vx + u[1] * vy + u[2] * vz >= 0.0 else -theta / norm
        e[0], e[1], e[2] = scale * u[0], scale * u[1], scale * u[2]
    if theta < _SMALL:
        c = 1.0 / 12 + theta * theta / 720
        hcoth = 1.0 - c * theta * theta
    else:
        half = 0.5 * theta
        hcoth = half / math.tan(half)
        c = (1.0 - hcoth) / (theta * theta)
    for i in range(3):
        for j in range(3):
            Jinv[i, j] = c * e[i] * e[j] + (hcoth if i == j else 0.0)
    Jinv[0, 1] += 0.5 * e[2]
    Jinv[0, 2] -= 0.5 * e[1]
    Jinv[1, 0] -= 0.5 * e[2]
    Jinv[1, 2] += 0.5 * e[0]
    Jinv[2, 0] += 0.5 * e[1]
    Jinv[2, 1] -= 0.5 * e[0]


@njit(cache=True)
def workspace(n, k):
    """Scratch arrays of :func:`error_row` for ``n`` variables and ``k`` moving joints."""
    return (np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.empty((6, n)), np.empty((k, 3)),
            np.empty((k, 3)), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3))


@njit(cache=True, inline="always")
def error_row(q, b, origins, revolute, variable, multiplier, offset, tail, position, orientation, readers,
              p_star, t, work, r, J):
    """Row ``b`` of :func:`end_error_rows` against target row ``t`` into ``r (m,)``, ``J (m, n)``."""
    F, G, end, Jg, axes, points, M, e, Jinv, u = work
    n = q.shape[1]
    P = 3 if position else 0
    row_kinematics(q, b, origins, revolute, variable, multiplier, offset, tail, F, G, axes, points, end)
    row_jacobian(revolute, variable, multiplier, axes, points, end, Jg)
    if position:
        for i in range(3):
            r[i] = end[i, 3] - p_star[t, i]
            for j in range(n):
                J[i, j] = Jg[i, j]
    if orientation:
        R = readers[t]
        for i in range(3):
            for j in range(3):
                M[i, j] = end[i, 0] * R[0, j] + end[i, 1] * R[1, j] + end[i, 2] * R[2, j]
        rotation_log(M, e, Jinv, u)
        for i in range(3):
            r[P + i] = e[i]
            for j in range(n):
                J[P + i, j] = Jinv[i, 0] * Jg[3, j] + Jinv[i, 1] * Jg[4, j] + Jinv[i, 2] * Jg[5, j]


@njit(cache=True)
def end_error_rows(q, origins, revolute, variable, multiplier, offset, tail, position, orientation,
                   readers, p_star):
    """Residuals ``r (B, m)`` and Jacobians ``(B, m, n)`` of the end-link error, every row of the kind
    (``m`` = 3 position + 3 orientation as flagged), against ``readers (1 or B, 4, 4)`` (``R*^T`` in the upper
    left block) and ``p_star (1 or B, 3)`` (either may be empty when its part is off)."""
    B, n = q.shape[0], q.shape[1]
    m = (3 if position else 0) + (3 if orientation else 0)
    r, J = np.empty((B, m)), np.empty((B, m, n))
    work = workspace(n, origins.shape[0])
    single = max(readers.shape[0], p_star.shape[0]) == 1
    for b in range(B):
        error_row(q, b, origins, revolute, variable, multiplier, offset, tail, position, orientation, readers,
                  p_star, 0 if single else b, work, r[b], J[b])
    return r, J
