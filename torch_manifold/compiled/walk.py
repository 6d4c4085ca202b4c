"""The compiled loop of :mod:`torch_manifold.sampling.compiled_walk` (imported only when numba is installed).

The tracer's step (:func:`torch_manifold.sampling.tracer.step`) written out per walker: the correction (damped
Newton or zigzag), the acceptance, the closure test against the stored samples of the walker's group, the store,
the next tangent (the bordered null direction of the Jacobian the last correction was taken from, or at the sample
when it needed none) and the next prediction. A walker's correction depends on its own row only (a finished row
never moves again), so walking the rows one at a time gives the samples of the plain loop's lock step. The plain
loop evaluates every correction together with the prediction it would make from it (one batched task call); one
row at a time, the next step evaluates that prediction once, so a step costs one task evaluation per iteration
plus one.

With one start per group, :func:`first_step` (the walkers at their starts, the first predictions, the start stored)
and :func:`along_paths` (the samples in path order, the per-group diagnostics) replace the tracer's Python setup and
assembly around the :func:`walk_rows` calls.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import leaf
from .linalg import bordered_null_row
from .solve import copy_into, evaluate, project, step_row, sumsq
from .task_error import workspace


@njit(cache=True, error_model="numpy")
def scratch(n, m, moving):
    """Scratch arrays of :func:`correct_row` and :func:`walker_step` for ``n`` variables, ``m`` residual rows,
    ``moving`` chain joints."""
    m_full = 6
    return (np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64), np.empty((n, n)), np.empty(n, dtype=np.int64),
            np.empty(n), np.empty(n), np.empty(n), np.zeros(n), workspace(n, moving), np.empty(m_full),
            np.empty((m_full, n)), np.empty((m, n)))


@leaf(error_model="numpy")
def correct_row(q, r, J, b, task, t, tol, max_iter, damping, floor, gain, crossing, wrap_mode, mask, sc):
    """Correct row ``b`` of ``q (W, n)`` in place (``r, J`` at it on entry, at the corrected row on exit; the
    Jacobian the last correction was taken from in ``sc[12]``). Returns ``residual norm, finished, iterations``."""
    chain, position, orientation, readers, p_star, rows = task
    A, y, piv, d, dq, d_try, no_limit, work, full_r, full_J, J_before = (sc[0], sc[1], sc[2], sc[5], sc[6], sc[7],
                                                                         sc[8], sc[9], sc[10], sc[11], sc[12])
    n = q.shape[1]
    rn = math.sqrt(sumsq(r[b]))
    finished = rn <= tol
    if crossing:
        step_row(J[b], r[b], damping, floor, -1.0, gain, A, y, piv, d)
    it = 0
    while not finished and it < max_iter:
        it += 1
        if crossing:
            copy_into(dq, d)
        else:
            step_row(J[b], r[b], damping, floor, -1.0, gain, A, y, piv, dq)
        copy_into(J_before, J[b])
        for j in range(n):
            q[b, j] += dq[j]
        project(q[b], wrap_mode, mask, False, no_limit, no_limit)
        evaluate(q, b, chain, position, orientation, readers, p_star, t, rows, work, full_r, full_J, r[b], J[b])
        rn = math.sqrt(sumsq(r[b]))
        finished = rn <= tol
        if crossing:
            step_row(J[b], r[b], damping, floor, -1.0, gain, A, y, piv, d_try)
            dot = 0.0
            for j in range(n):
                dot += dq[j] * d_try[j]
            finished = finished or dot < 0.0
            copy_into(d, d_try)
    return rn, finished, it


@leaf(error_model="numpy")
def embed_row(q, per_idx, lin_idx, out):
    """``out (E,)``: the closure embedding of ``q (n,)`` (``cos``, ``sin`` of the periodic joints, the others)."""
    k = per_idx.shape[0]
    for i in range(k):
        out[i] = math.cos(q[per_idx[i]])
        out[k + i] = math.sin(q[per_idx[i]])
    for i in range(lin_idx.shape[0]):
        out[2 * k + i] = q[lin_idx[i]]


@leaf(error_model="numpy")
def lin_sq(e, start, const):
    """``|e[start:]|^2 + const / 2`` (``ClosureBank._lin_sq``)."""
    acc = 0.0
    for i in range(start, e.shape[0]):
        acc += e[i] * e[i]
    return acc + 0.5 * const


_MARGIN = 1e-9  # a stored sample is passed over only when it is provably this much farther than beta
_EPS4 = 1e-15  # ~4 x float64 epsilon: the rounding of d^2 = |e|^2 + |e'|^2 - 2 e.e' relative to |e|^2 + |e'|^2


@leaf(error_model="numpy")
def extend_path(embT, g, j, p, P, path, last):
    """Walker ``p``'s arc length up to its stored column of step ``j`` (just written) into ``path (G, >= (j + 1) P)``:
    the length up to its previous valid column plus the chord to it (0 at its first); an invalid (NaN) column gets
    the length so far, so every walker's lengths are non-decreasing. ``last (G, P)``: each walker's last valid step
    (-1: none yet)."""
    col, prev = j * P + p, last[g, p] * P + p
    if math.isnan(embT[g, 0, col]):  # not a sample
        path[g, col] = path[g, prev] if last[g, p] >= 0 else 0.0
        return
    chord = 0.0
    if last[g, p] >= 0:
        for i in range(embT.shape[1]):
            d = embT[g, i, col] - embT[g, i, prev]
            chord += d * d
    path[g, col] = path[g, prev] + math.sqrt(chord) if last[g, p] >= 0 else 0.0
    last[g, p] = j


@leaf(error_model="numpy")
def path_lengths(embT, steps, P, path, last):
    """:func:`extend_path` over the stored steps ``0 .. steps - 1`` of every walker (``last`` filled with -1)."""
    for g in range(embT.shape[0]):
        for p in range(P):
            last[g, p] = -1
            for j in range(steps):
                extend_path(embT, g, j, p, P, path, last)


@leaf(error_model="numpy")
def _first_reaching(path, g, p, P, lo, hi, target):
    """The first step ``j`` in ``lo .. hi`` with ``path[g, j P + p] >= target`` (``hi + 1`` if none)."""
    while lo <= hi:
        mid = (lo + hi) // 2
        if path[g, mid * P + p] >= target:
            hi = mid - 1
        else:
            lo = mid + 1
    return lo


@leaf(error_model="numpy")
def closure_row(e, g, p, k, P, skip, embT, sq, all_periodic, lin_start, const, beta, pair, path, last):
    """Whether the embedded sample ``e (E,)`` of walker ``p`` of group ``g`` at step ``k`` lies within ``beta`` of
    an eligible stored sample (``ClosureBank.hits``); ``pair (P,)`` marks the walkers it met.

    Each walker's stored samples are searched along its path: a sample at distance ``D`` rules out every later
    one less than ``D - beta`` further along the path (the triangle inequality on the path's chords, ``path``,
    ``last`` of :func:`extend_path`), which a binary search on the arc lengths passes over. A long walk then tests
    a few samples per step instead of all of them; the samples it does test get the bank's own arithmetic."""
    e_sq = 0.0 if all_periodic else lin_sq(e, lin_start, const)
    hit = False
    for p2 in range(P):
        lo = max(0, skip - k) if p2 == (p ^ 1) else 0  # the partner's samples near the start do not count
        hi = min(k - 1, last[g, p2], k - skip if p2 == p else k - 1)  # nor the walker's own last ones
        j = lo
        while j <= hi:
            col = j * P + p2
            dot = 0.0
            for i in range(e.shape[0]):
                dot += e[i] * embT[g, i, col]
            scale = const if all_periodic else e_sq + sq[g, 0, col]  # |e|^2 + |e'|^2
            d2 = scale - 2.0 * dot
            near = dot > 0.5 * (const - beta * beta) if all_periodic else d2 < beta * beta
            if near:
                pair[p2], hit = True, True
                break
            # the path length within which nothing is near, less the rounding of d (NaN: not a sample, 0)
            reach = math.sqrt(d2) - beta - (_MARGIN + _EPS4 * scale / beta) if d2 > 0.0 else 0.0
            j = _first_reaching(path, g, p2, P, j + 1, hi, path[g, col] + reach) if reach > 0.0 else j + 1
    return hit


@leaf(error_model="numpy")
def walker_step(b, k, task, t, q_pred, v, bank, solver, limits, new, sc):
    """Step ``k`` of active walker ``b`` into the ``new`` arrays (nothing of the run's state changes): correct,
    accept, test closure and, when it goes on, its next tangent. False: that tangent's bordered system was
    singular."""
    embT, sq, all_periodic, per_idx, lin_idx, const, P, skip, beta, path, last = bank
    tol, max_iter, damping, floor, gain, crossing, zigzag, wrap_mode, mask = solver
    q_new, r_new, J_new, rn, ok, stops, outside, pair, v_new, e = new
    n = q_new.shape[1]
    copy_into(q_new[b], q_pred[b])
    evaluate(q_new, b, task[0], task[1], task[2], task[3], task[4], t, task[5], sc[9], sc[10], sc[11], r_new[b],
             J_new[b])
    rn0 = math.sqrt(sumsq(r_new[b]))
    rn[b], finished, it = correct_row(q_new, r_new, J_new, b, task, t, tol, max_iter, damping, floor, gain, crossing,
                                      wrap_mode, mask, sc)
    ok[b] = finished and math.isfinite(rn[b]) and (not zigzag or rn[b] <= rn0)
    if ok[b] and limits[0]:
        for j in range(n):
            if not (limits[1][j] <= q_new[b, j] <= limits[2][j]):
                outside[b] = True
        ok[b] = not outside[b]
    if not ok[b]:
        return True
    embed_row(q_new[b], per_idx, lin_idx, e[b])
    stops[b] = closure_row(e[b], b // P, b % P, k, P, skip, embT, sq, all_periodic, 2 * per_idx.shape[0], const,
                           beta, pair[b], path, last)
    if stops[b]:
        return True
    return bordered_null_row(sc[12] if it > 0 else J_new[b], v[b], sc[3], v_new[b], sc[4])


@leaf(error_model="numpy")
def store_row(b, k, k0, q_pred, state, bank, secant, new, hist):
    """Commit walker ``b``'s step ``k``: the bank's column, the history row, why it stopped, and for a walker that
    goes on its sample, tangents and next prediction. Returns whether it goes on."""
    q, v, v_prev, active, closed, at_limit, met = state
    embT, sq, all_periodic, per_idx, lin_idx, const, P, skip, beta, path, last = bank
    q_new, r_new, J_new, rn, ok, stops, outside, pair, v_new, e = new
    n = q.shape[1]
    g, p = b // P, b % P
    col = k * P + p
    for i in range(e.shape[1]):
        embT[g, i, col] = e[b, i] if ok[b] else math.nan
    if not all_periodic:
        sq[g, 0, col] = lin_sq(e[b], 2 * per_idx.shape[0], const) if ok[b] else math.nan
    extend_path(embT, g, k, p, P, path, last)
    for p2 in range(P):
        met[g, p, p2] = met[g, p, p2] or pair[b, p2]
    closed[b] = closed[b] or stops[b]
    at_limit[b] = at_limit[b] or outside[b]
    copy_into(hist[0][k - k0 - 1, b], q_new[b])
    hist[1][k - k0 - 1, b], hist[2][k - k0 - 1, b] = rn[b], ok[b]
    active[b] = ok[b] and not stops[b]
    if not active[b]:
        return False
    for j in range(n):
        q[b, j], v_prev[b, j], v[b, j] = q_new[b, j], v[b, j], v_new[b, j]
        if secant:
            q_pred[b, j] = q[b, j] + (1.5 * beta) * v[b, j] - (0.5 * beta) * v_prev[b, j]
        else:
            q_pred[b, j] = q[b, j] + beta * v[b, j]
    return True


@njit(cache=True, error_model="numpy")
def walk_rows(task, q_pred, q, v, v_prev, active, closed, at_limit, met, embT, sq, all_periodic, per_idx, lin_idx,
              const, k0, k_end, P, skip, beta, secant, tol, max_iter, damping, floor, gain, crossing, zigzag,
              wrap_mode, mask, limits, lower, upper, q_hist, rn_hist, valid_hist):
    """Steps ``k0 + 1 .. k_end`` of every walker from its predictions ``q_pred (W, n)``, every array updated in
    place (the predictions, the tracer's state and closure bank; the samples, residual norms and acceptance of
    each step into row ``k - k0 - 1`` of the histories). Returns the last step completed and whether the walk
    stopped before its next step because an active walker's bordered null-direction system was singular (nothing
    of that step is stored: the caller runs it)."""
    W, n = q.shape
    m = task[5].shape[0]
    sc = scratch(n, m, task[0][0].shape[0])
    # the walkers' arc lengths, from the bank itself: plain steps may have stored samples since the last call
    path, last = np.empty((embT.shape[0], embT.shape[2])), np.empty((embT.shape[0], P), dtype=np.int64)
    path_lengths(embT, k0 + 1, P, path, last)
    bank = (embT, sq, all_periodic, per_idx, lin_idx, const, P, skip, beta, path, last)
    solver = (tol, max_iter, damping, floor, gain, crossing, zigzag, wrap_mode, mask)
    new = (np.empty((W, n)), np.empty((W, m)), np.empty((W, m, n)), np.empty(W), np.zeros(W, dtype=np.bool_),
           np.zeros(W, dtype=np.bool_), np.zeros(W, dtype=np.bool_), np.zeros((W, P), dtype=np.bool_),
           np.empty((W, n)), np.empty((W, embT.shape[1])))
    return walk_steps(task, q_pred, (q, v, v_prev, active, closed, at_limit, met), bank, solver,
                      (limits, lower, upper), k0, k_end, secant, new, sc, (q_hist, rn_hist, valid_hist))


@leaf(error_model="numpy")
def walk_steps(task, q_pred, state, bank, solver, limits, k0, k_end, secant, new, sc, hist):
    """The loop of :func:`walk_rows` on the scratch it allocated (``new``: a step's answers per walker, ``sc``: the
    corrections' scratch)."""
    active, W = state[3], q_pred.shape[0]
    single = max(task[3].shape[0], task[4].shape[0]) == 1
    for k in range(k0 + 1, k_end + 1):
        for b in range(W):  # nothing is stored until every active walker has its answer
            copy_into(new[0][b], q_pred[b])
            new[3][b] = math.nan
            new[4][b], new[5][b], new[6][b], new[7][b] = False, False, False, False
            if active[b] and not walker_step(b, k, task, 0 if single else b, q_pred, state[1], bank, solver, limits,
                                             new, sc):
                return k - 1, True
        moving = False
        for b in range(W):
            moving = store_row(b, k, k0, q_pred, state, bank, secant, new, hist) or moving
        if not moving:
            return k, False
    return k_end, False


@njit(cache=True, error_model="numpy")
def first_step(start, v0, rn0, per_idx, lin_idx, const, all_periodic, cols, rows, beta, secant):
    """Step 0 of one start per group (``tracer._Walkers`` with ``S = 1``): both walkers of group ``g`` (``2 g``
    along ``+v0``, ``2 g + 1`` along ``-v0``) at its start ``start (G, n)``, their tangents, their first predictions,
    the start stored once (walker ``2 g``) in a closure bank of ``cols`` columns and in histories of ``rows`` steps.
    Returns ``q, v, q_pred (W, n)``, the bank's ``embT, sq`` and the histories ``q (rows, W, n)``, ``rn``, ``valid``."""
    G, n = start.shape
    W = 2 * G
    q, v, q_pred = np.empty((W, n)), np.empty((W, n)), np.empty((W, n))
    for b in range(W):
        sign = 1.0 if b % 2 == 0 else -1.0
        for j in range(n):
            q[b, j], v[b, j] = start[b // 2, j], sign * v0[b // 2, j]
            if secant:  # v_prev = v at the start, as the plain predictor computes it
                q_pred[b, j] = q[b, j] + (1.5 * beta) * v[b, j] - (0.5 * beta) * v[b, j]
            else:
                q_pred[b, j] = q[b, j] + beta * v[b, j]
    E = 2 * per_idx.shape[0] + lin_idx.shape[0]
    embT = np.zeros((G, E, cols))
    sq = np.zeros((1, 1, 0)) if all_periodic else np.zeros((G, 1, cols))
    e = np.empty(E)
    qh, rh, vh = np.empty((rows, W, n)), np.empty((rows, W)), np.zeros((rows, W), dtype=np.bool_)
    for g in range(G):
        embed_row(start[g], per_idx, lin_idx, e)
        for i in range(E):
            embT[g, i, 0], embT[g, i, 1] = e[i], math.nan
        if not all_periodic:
            sq[g, 0, 0], sq[g, 0, 1] = lin_sq(e, 2 * per_idx.shape[0], const), math.nan
    for b in range(W):
        copy_into(qh[0, b], q[b])
        rh[0, b], vh[0, b] = rn0[b // 2], b % 2 == 0
    return q, v, q_pred, embT, sq, qh, rh, vh


@njit(cache=True, error_model="numpy")
def along_paths(qh, rh, vh, steps, wrap_mode, mask, closed, active, at_limit):
    """The stored samples of steps ``0 .. steps`` in path order per group (walker ``2 g + 1``'s reversed, then walker
    ``2 g``'s), wrapped: ``q (N, n)``, residual norms ``(N,)``, group ``(N,)``, and per group ``closed``,
    ``budget_hit``, ``failed`` and ``at_limit`` from the walkers' flags ``(W,)`` (``tracer.assemble`` with
    ``S = 1``)."""
    W, n = qh.shape[1], qh.shape[2]
    N = 0
    for s in range(steps + 1):
        for b in range(W):
            N += vh[s, b]
    q, rn, group = np.empty((N, n)), np.empty(N), np.empty(N, dtype=np.int64)
    no_limit = np.zeros(0)
    i = 0
    for b1 in range(1, W, 2):
        for s in range(2 * steps + 2):
            b, row = (b1, steps - s) if s <= steps else (b1 - 1, s - steps - 1)
            if vh[row, b]:
                copy_into(q[i], qh[row, b])
                project(q[i], wrap_mode, mask, False, no_limit, no_limit)
                rn[i], group[i] = rh[row, b], b // 2
                i += 1
    G = W // 2
    closed_g, budget_g = np.zeros(G, dtype=np.bool_), np.zeros(G, dtype=np.bool_)
    failed, limit_stops = np.zeros(G, dtype=np.int64), np.zeros(G, dtype=np.int64)
    for b in range(W):
        g = b // 2
        closed_g[g] = closed_g[g] or closed[b]
        budget_g[g] = budget_g[g] or active[b]
        failed[g] += not closed[b] and not active[b] and not at_limit[b]
        limit_stops[g] += at_limit[b]
    return q, rn, group, closed_g, budget_g, failed, limit_stops
