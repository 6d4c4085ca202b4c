"""The compiled loop of :mod:`torch_manifold.sampling.compiled_corrector` (imported only when numba is installed).

One traversal correction of every walker at once, the arithmetic of :func:`~torch_manifold.sampling.tracer.correct`
(the masked :func:`~torch_manifold.solvers.solve` loop with its look-ahead) written out per row: the damped step,
the joint wrap, the look-ahead prediction from the bordered null direction, the end-link error at the trial and
at the look-ahead row, and the ``"freeze"`` or ``"crossing"`` rule. Rows advance in lock step, so the iteration
count and the stopping test are those of the plain loop.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..solvers._numba_linalg import bordered_null_row
from ..solvers._numba_solve import evaluate, project, start_rows, step_row, sumsq


@njit(cache=True, error_model="numpy")
def correct_rows(q0, r0, J0, evaluated, chain, position, orientation, readers, p_star, rows, tol, max_iter,
                 damping, floor, gain, crossing, wrap_mode, mask, v_now, active, secant, step):
    """Correct every row of ``q0 (W, n)`` (``r0, J0`` at it when ``evaluated``); returns
    ``q, r, J, rn, finished, iterations, rn0, q_look, r_look, J_look, v_look, look_valid, ok`` (``ok`` False: an
    active row's bordered system was singular, the caller runs the plain loop instead)."""
    W, n = q0.shape
    m = rows.shape[0]
    q, r, J, rn, finished, rn0, single, work, full_r, full_J = start_rows(
        q0, r0, J0, evaluated, chain, position, orientation, readers, p_star, rows, tol)
    A, y, piv = np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64)
    B_n, piv_n = np.empty((n, n)), np.empty(n, dtype=np.int64)
    d = np.empty((W, n))
    if crossing:
        for b in range(W):
            step_row(J[b], r[b], damping, floor, -1.0, gain, A, y, piv, d[b])
    q_look, r_look, J_look = np.zeros((W, n)), np.zeros((W, m)), np.zeros((W, m, n))
    v_look, valid = np.zeros((W, n)), np.zeros(W, dtype=np.bool_)
    dq, q_try, v_next, q_ahead = np.empty(n), np.empty((1, n)), np.empty(n), np.empty((1, n))
    r_try, J_try, r_ahead, J_ahead, d_try = np.empty(m), np.empty((m, n)), np.empty(m), np.empty((m, n)), np.empty(n)
    no_limit = np.zeros(n)
    it = 0
    while it < max_iter:
        done = True
        for b in range(W):
            if active[b] and not finished[b]:
                done = False
                break
        if done:
            break
        it += 1
        for b in range(W):
            t = 0 if single else b
            if crossing:
                dq[:] = d[b]
            else:
                step_row(J[b], r[b], damping, floor, -1.0, gain, A, y, piv, dq)
            for j in range(n):
                q_try[0, j] = q[b, j] + dq[j]
            project(q_try[0], wrap_mode, mask, False, no_limit, no_limit)
            if not bordered_null_row(J[b], v_now[b], B_n, v_next, piv_n) and active[b]:
                return q, r, J, rn, finished, it, rn0, q_look, r_look, J_look, v_look, valid, False
            for j in range(n):
                if secant:
                    q_ahead[0, j] = q_try[0, j] + (1.5 * step) * v_next[j] - (0.5 * step) * v_now[b, j]
                else:
                    q_ahead[0, j] = q_try[0, j] + step * v_next[j]
            evaluate(q_try, 0, chain, position, orientation, readers, p_star, t, rows, work, full_r, full_J, r_try,
                      J_try)
            evaluate(q_ahead, 0, chain, position, orientation, readers, p_star, t, rows, work, full_r, full_J,
                      r_ahead, J_ahead)
            rn_try = math.sqrt(sumsq(r_try))
            stop = rn_try <= tol
            if crossing:
                step_row(J_try, r_try, damping, floor, -1.0, gain, A, y, piv, d_try)
                dot = 0.0
                for j in range(n):
                    dot += dq[j] * d_try[j]
                stop = stop or dot < 0.0
            if not finished[b]:
                q_look[b], r_look[b], J_look[b], v_look[b], valid[b] = q_ahead[0], r_ahead, J_ahead, v_next, True
                q[b], r[b], J[b], rn[b] = q_try[0], r_try, J_try, rn_try
                if crossing:
                    d[b] = d_try
            finished[b] = finished[b] or stop
    return q, r, J, rn, finished, it, rn0, q_look, r_look, J_look, v_look, valid, True
