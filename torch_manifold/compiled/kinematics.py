"""The compiled loops of :class:`~torch_manifold.kinematics.numba_chain.NumbaChain` (imported only when numba
is installed).

Per row: the joint frames ``F_j = F_{j-1} O'_j Rz(t_j)`` (or ``Tz(t_j)``) with ``t_j = multiplier_j q[variable_j]
+ offset_j``, the end pose ``F_k T_tail`` and the geometric Jacobian (rows linear, angular; a mimic joint's column
added to its master's). The algebra of :class:`~torch_manifold.kinematics.NumpyChain`, written out per entry;
``cache=True`` keeps the machine code between processes. The per-row functions are inlined into their callers in
other modules (``inline="always"``), and numba's disk cache checks only each function's own file: after editing
this file in a source checkout, delete the ``__pycache__/*.nbi`` and ``*.nbc`` files of :mod:`torch_manifold.compiled`
(an install rewrites every file, which invalidates them all).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def advance(F, G, origins, jt, revolute, t):
    """``F <- F O_jt Rz(t)`` (revolute) or ``F O_jt Tz(t)`` (prismatic) of rigid transforms ``(4, 4)``: their last
    row is ``(0, 0, 0, 1)``, so only the top three rows are computed (``F``'s last row is left as it is); ``G`` a
    scratch ``(4, 4)``. The joint origin is read in place from ``origins (k, 4, 4)`` (no view per joint)."""
    for i in range(3):
        f0, f1, f2 = F[i, 0], F[i, 1], F[i, 2]
        for j in range(3):
            G[i, j] = f0 * origins[jt, 0, j] + f1 * origins[jt, 1, j] + f2 * origins[jt, 2, j]
        G[i, 3] = f0 * origins[jt, 0, 3] + f1 * origins[jt, 1, 3] + f2 * origins[jt, 2, 3] + F[i, 3]
    if revolute:
        c, s = math.cos(t), math.sin(t)
        for i in range(3):
            F[i, 0] = c * G[i, 0] + s * G[i, 1]
            F[i, 1] = c * G[i, 1] - s * G[i, 0]
            F[i, 2] = G[i, 2]
            F[i, 3] = G[i, 3]
    else:
        for i in range(3):
            F[i, 0], F[i, 1], F[i, 2] = G[i, 0], G[i, 1], G[i, 2]
            F[i, 3] = G[i, 3] + t * G[i, 2]


@njit(cache=True, inline="always")
def times(A, B, out):
    """``out <- A B`` of rigid transforms ``(4, 4)`` (the last row ``(0, 0, 0, 1)`` is written, not computed)."""
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            out[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]
        out[i, 3] = a0 * B[0, 3] + a1 * B[1, 3] + a2 * B[2, 3] + A[i, 3]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True, inline="always")
def row_kinematics(q, b, origins, revolute, variable, multiplier, offset, tail, F, G, axes, points, end):
    """World joint axes and origins ``(k, 3)`` and the end pose ``end (4, 4)`` of row ``b`` of ``q``."""
    for i in range(4):
        for j in range(4):
            F[i, j] = 1.0 if i == j else 0.0
    for jt in range(origins.shape[0]):
        advance(F, G, origins, jt, revolute[jt], q[b, variable[jt]] * multiplier[jt] + offset[jt])
        for i in range(3):
            axes[jt, i] = F[i, 2]
            points[jt, i] = F[i, 3]
    times(F, tail, end)


@njit(cache=True, inline="always")
def row_jacobian(revolute, variable, multiplier, axes, points, end, Jg):
    """The geometric Jacobian ``Jg (6, n)`` of one row from its joint axes, origins and end pose."""
    Jg[:, :] = 0.0
    for jt in range(axes.shape[0]):
        v, m = variable[jt], multiplier[jt]
        za, zb, zc = axes[jt, 0], axes[jt, 1], axes[jt, 2]
        if revolute[jt]:
            da, db, dc = end[0, 3] - points[jt, 0], end[1, 3] - points[jt, 1], end[2, 3] - points[jt, 2]
            Jg[0, v] += m * (zb * dc - zc * db)
            Jg[1, v] += m * (zc * da - za * dc)
            Jg[2, v] += m * (za * db - zb * da)
            Jg[3, v] += m * za
            Jg[4, v] += m * zb
            Jg[5, v] += m * zc
        else:
            Jg[0, v] += m * za
            Jg[1, v] += m * zb
            Jg[2, v] += m * zc


@njit(cache=True)
def fk_and_jacobian(q, origins, revolute, variable, multiplier, offset, tail):
    """End poses ``(B, 4, 4)`` and geometric Jacobians ``(B, 6, n)`` of float64 ``q (B, n)``."""
    B, k = q.shape[0], origins.shape[0]
    F, G = np.empty((4, 4)), np.empty((4, 4))
    axes, points = np.empty((k, 3)), np.empty((k, 3))
    end, Jg = np.empty((B, 4, 4)), np.empty((B, 6, q.shape[1]))
    for b in range(B):
        row_kinematics(q, b, origins, revolute, variable, multiplier, offset, tail, F, G, axes, points, end[b])
        row_jacobian(revolute, variable, multiplier, axes, points, end[b], Jg[b])
    return end, Jg


@njit(cache=True)
def joint_frames(q, origins, revolute, variable, multiplier, offset, tail):
    """World transforms ``(B, k + 2, 4, 4)``: the base, each moving joint after its motion, the end link."""
    B, k = q.shape[0], origins.shape[0]
    out = np.empty((B, k + 2, 4, 4))
    G = np.empty((4, 4))
    for b in range(B):
        F = out[b, 0]
        for i in range(4):
            for j in range(4):
                F[i, j] = 1.0 if i == j else 0.0
        for jt in range(k):
            out[b, jt + 1] = out[b, jt]
            advance(out[b, jt + 1], G, origins, jt, revolute[jt], q[b, variable[jt]] * multiplier[jt] + offset[jt])
        times(out[b, k], tail, out[b, k + 1])
    return out
