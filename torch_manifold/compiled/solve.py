"""The compiled loop of :mod:`torch_manifold.solvers.compiled_solve` and the per-row pieces it shares with the
traversal's compiled walk (imported only when numba is installed).

:func:`solve_rows` is the masked :func:`~torch_manifold.solvers.solve` loop without a look-ahead written out per
row: the damped step (clipped, scaled by the gain), the joint wrap and clip, the task's end-link error
(:func:`~torch_manifold.compiled.task_error.error_row`), with ``hold`` the Jacobian columns of joints held at an
enforced limit zeroed after every evaluation (:class:`~torch_manifold.solvers.LimitAware`'s rule, :func:`hold_row`),
and the ``"freeze"``, ``"halving"`` or ``"crossing"`` rule.
Rows advance in lock step, so the iteration count and the stopping test (every row, or ``need`` finished rows in
every group of ``group`` consecutive rows) are those of the plain loop.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import leaf
from .linalg import damped_row
from .task_error import error_row, workspace

_TWO_PI = 2.0 * math.pi
FREEZE, HALVING, CROSSING = 0, 1, 2
NEWTON_FLOOR = 1e-12  # the undamped Newton step's constant damping (solvers.rows.NEWTON_FLOOR)


@leaf(error_model="numpy")
def copy_into(dst, src):
    """``dst[...] = src`` of two arrays of the same size, entry by entry in C order: numpy's array assignment
    compiles its shape checks with their error messages (string formatting), seconds of a cold compile, and a
    reshaped view costs a runtime helper call (~0.1 us, many per walker step) where the flat iterators cost none."""
    d, s = dst.flat, src.flat
    for i in range(dst.size):
        d[i] = s[i]


@leaf(error_model="numpy")
def evaluate(q, b, chain, position, orientation, readers, p_star, t, rows, work, full_r, full_J, r, J):
    """``r (m,)``, ``J (m, n)`` of row ``b`` of ``q``: the end-link error's rows ``rows`` against target row ``t``."""
    origins, revolute, variable, multiplier, offset, tail = chain
    error_row(q, b, origins, revolute, variable, multiplier, offset, tail, position, orientation, readers, p_star,
              t, work, full_r, full_J)
    for i in range(rows.shape[0]):
        r[i] = full_r[rows[i]]
        copy_into(J[i], full_J[rows[i]])


@leaf(error_model="numpy")
def sumsq(x):
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * x[i]
    return acc


@leaf(error_model="numpy")
def project(x, mode, mask, clip, lower, upper):
    """``x (n,)`` in place as ``JointSpace.wrap`` (mode 1: every joint, 2: ``mask``; 0: none) and, with ``clip``,
    ``JointSpace.constrain`` (then clipped to ``[lower, upper]``)."""
    for j in range(x.shape[0]):
        if mode == 1 or (mode == 2 and mask[j]):
            x[j] = np.remainder(x[j] + math.pi, _TWO_PI) - math.pi
        if clip:
            if x[j] < lower[j]:
                x[j] = lower[j]
            elif x[j] > upper[j]:
                x[j] = upper[j]


@leaf(error_model="numpy")
def hold_row(x, r, J, lower, upper, A, y, piv, dq):
    """``J (m, n)`` of row ``x (n,)`` in place with the columns of joints held at a limit zeroed: a joint on its
    ``lower`` / ``upper`` bound whose undamped Newton step ``dq`` (scratch ``(n,)``) points further out."""
    n = x.shape[0]
    at = False
    for j in range(n):
        if x[j] <= lower[j] or x[j] >= upper[j]:
            at = True
    if not at:
        return
    damped_row(J, r, NEWTON_FLOOR, A, y, piv, dq)
    for j in range(n):
        if (x[j] <= lower[j] and dq[j] < 0.0) or (x[j] >= upper[j] and dq[j] > 0.0):
            for i in range(J.shape[0]):
                J[i, j] = 0.0


@leaf(error_model="numpy")
def step_row(J, r, damping, floor, max_step, gain, A, y, piv, out):
    """``out <- gain * clip(-J^T (J J^T + lam I)^{-1} r)``, ``lam = damping |r|^2 + floor``, clipped to norm
    ``max_step`` when it is positive (``DampedStep``)."""
    damped_row(J, r, damping * sumsq(r) + floor, A, y, piv, out)
    if max_step > 0.0:
        scale = max_step / (math.sqrt(sumsq(out)) + 1e-300)
        if not scale >= 1.0:  # NaN scales too, as numpy's clip
            for j in range(out.shape[0]):
                out[j] *= scale
    if gain != 1.0:
        for j in range(out.shape[0]):
            out[j] *= gain


@leaf(error_model="numpy")
def _enough(finished, group, need):
    for g in range(finished.shape[0] // group):
        count = 0
        for b in range(g * group, (g + 1) * group):
            count += finished[b]
        if count < need:
            return False
    return True


@njit(cache=True, error_model="numpy")
def start_rows(q0, r0, J0, evaluated, chain, position, orientation, readers, p_star, rows, tol, hold, lower, upper):
    """The solve loop's starting state: ``q`` (a copy of ``q0 (B, n)``), ``r, J`` (``r0, J0`` when
    ``evaluated``, else the task's rows, held columns zeroed with ``hold``), ``rn``, ``finished`` (``rn <= tol``),
    ``rn0``, whether one target row serves all, and the scratch of :func:`evaluate`."""
    B, n = q0.shape
    m = rows.shape[0]
    single = max(readers.shape[0], p_star.shape[0]) == 1
    q, r, J = q0.copy(), np.empty((B, m)), np.empty((B, m, n))
    work = workspace(n, chain[0].shape[0])
    m_full = (3 if position else 0) + (3 if orientation else 0)
    full_r, full_J = np.empty(m_full), np.empty((m_full, n))
    A, y, piv, dq = np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64), np.empty(n)
    for b in range(B):
        if evaluated:
            copy_into(r[b], r0[b])
            copy_into(J[b], J0[b])
        else:
            evaluate(q, b, chain, position, orientation, readers, p_star, 0 if single else b, rows, work, full_r,
                     full_J, r[b], J[b])
            if hold:
                hold_row(q[b], r[b], J[b], lower, upper, A, y, piv, dq)
    rn, finished = np.empty(B), np.zeros(B, dtype=np.bool_)
    for b in range(B):
        rn[b] = math.sqrt(sumsq(r[b]))
        finished[b] = rn[b] <= tol
    return q, r, J, rn, finished, rn.copy(), single, work, full_r, full_J


@njit(cache=True, error_model="numpy")
def solve_rows(q0, r0, J0, evaluated, chain, position, orientation, readers, p_star, rows, tol, max_iter,
               damping, floor, max_step, gain, rule, wrap_mode, mask, clip, lower, upper, group, need, hold):
    """Solve every row of ``q0 (B, n)`` (``r0, J0`` at it when ``evaluated``; ``hold``: LimitAware's rule on the
    ``lower`` / ``upper`` limits); returns ``q, r, J, rn, finished, iterations, rn0``."""
    B, n = q0.shape
    m = rows.shape[0]
    q, r, J, rn, finished, rn0, single, work, full_r, full_J = start_rows(
        q0, r0, J0, evaluated, chain, position, orientation, readers, p_star, rows, tol, hold, lower, upper)
    # trials are rows of a (B, n) array, so every evaluation has the same argument types (one compiled variant)
    sc = (np.ones(B), np.empty((B, n)), np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64), np.empty(n),
          np.empty((B, n)), np.empty(m), np.empty((m, n)), np.empty(n), work, full_r, full_J)
    task = (chain, position, orientation, readers, p_star, rows, single)
    it = iterate_rows(q, r, J, rn, finished, task, (tol, max_iter, damping, floor, max_step, gain, rule),
                      (wrap_mode, mask, clip, lower, upper), group, need, sc, hold)
    return q, r, J, rn, finished, it, rn0


@leaf(error_model="numpy")
def iterate_rows(q, r, J, rn, finished, task, solver, space, group, need, sc, hold):
    """The iterations of :func:`solve_rows` on the scratch it allocated; returns how many ran."""
    chain, position, orientation, readers, p_star, rows, single = task
    tol, max_iter, damping, floor, max_step, gain, rule = solver
    wrap_mode, mask, clip, lower, upper = space
    scale, d, A, y, piv, dq, q_try, r_try, J_try, d_try, work, full_r, full_J = sc
    B, n = q.shape
    if rule == CROSSING:
        for b in range(B):
            step_row(J[b], r[b], damping, floor, max_step, gain, A, y, piv, d[b])
    it = 0
    while it < max_iter and not _enough(finished, group, need):
        it += 1
        for b in range(B):
            if finished[b]:  # the masked loop's trials of finished rows are never taken
                continue
            if rule == CROSSING:
                copy_into(dq, d[b])
            else:
                step_row(J[b], r[b], damping, floor, max_step, gain, A, y, piv, dq)
            s = scale[b] if rule == HALVING else 1.0
            for j in range(n):
                q_try[b, j] = q[b, j] + s * dq[j] if rule == HALVING else q[b, j] + dq[j]
            project(q_try[b], wrap_mode, mask, clip, lower, upper)
            evaluate(q_try, b, chain, position, orientation, readers, p_star, 0 if single else b, rows, work, full_r,
                     full_J, r_try, J_try)
            if hold:
                hold_row(q_try[b], r_try, J_try, lower, upper, A, y, piv, d_try)
            rn_try = math.sqrt(sumsq(r_try))
            take, stop = True, rn_try <= tol
            if rule == HALVING:
                take = math.isfinite(rn_try) and rn_try < rn[b]
                stop = take and stop
                scale[b] = min(scale[b] * 2.0, 1.0) if take else scale[b] * 0.5
            elif rule == CROSSING:
                step_row(J_try, r_try, damping, floor, max_step, gain, A, y, piv, d_try)
                dot = 0.0
                for j in range(n):
                    dot += dq[j] * d_try[j]
                stop = stop or dot < 0.0
                copy_into(d[b], d_try)
            if take:
                copy_into(q[b], q_try[b])
                copy_into(r[b], r_try)
                copy_into(J[b], J_try)
                rn[b] = rn_try
            finished[b] = stop
    return it
