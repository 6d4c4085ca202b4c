"""The safeguarded projection iteration on the GP field in machine code: the twin of the torch loop of
:func:`torch_manifold.projection.project` (its ``_iterate`` and :func:`~torch_manifold.projection.status.field_outcome`)
for a :class:`~torch_manifold.gp.ManifoldGP`, one row at a time (a row's iteration depends on that row only).

Per row: the field at ``q`` (:func:`~torch_manifold.compiled.gp_query.field_row`), its measure (the distance, or the
mean-shift step length ``l^2 |grad phi| / phi``, inf where ``phi <= 0``); while the measure is above ``tol`` and
steps remain: the step (``method`` 0 mean-shift ``l^2 g / phi``, 1 the paper's ``d g / |g|``, 2 Gauss-Newton
``-d grad d / |grad d|^2`` falling back to the paper's where ``grad d`` vanishes; the length capped at
``max_length`` when positive), the field at the trial point, and the progress test (mean-shift: a larger ``phi``, or
a shorter step at a ``phi`` within ``phi_round_off`` relative; else a smaller distance, or an equal one at a larger
``phi``); a step without progress is not taken and stops the row (stalled). Then the verdict masks of
``field_outcome``: ``near`` (distance below ``cap_limit``), ``on`` (distance ``<= tol``), ``moving`` (a non-zero
gradient) and the field's own criterion.
"""
from __future__ import annotations

import math

from ..jit import leaf
from .gp_query import LENGTH, REACH, ROUND_OFF, field_row

MEAN_SHIFT, FIELD, GAUSS_NEWTON = range(3)
_TINY = 2.2250738585072014e-308  # torch.finfo(float64).tiny


@leaf(error_model="numpy")
def _norm(v):
    acc = 0.0
    for j in range(v.shape[0]):
        acc += v[j] * v[j]
    return math.sqrt(acc)


@leaf(error_model="numpy")
def measure_of(phi, d, g, method, l):
    """The row's progress measure: the distance, or the mean-shift step length (inf where ``phi <= 0``)."""
    if method != MEAN_SHIFT:
        return d
    if not phi > 0.0:
        return math.inf
    acc = 0.0
    for j in range(g.shape[0]):
        step = (l * l) * g[j] / phi  # the step's entries, as the torch loop forms them before its norm
        acc += step * step
    return math.sqrt(acc)


@leaf(error_model="numpy")
def step_into(phi, d, g, dg, method, l, max_length, delta):
    """``delta (n,) <-`` the projection step of ``method`` from one row's query (zero where it cannot move)."""
    n = g.shape[0]
    for j in range(n):
        delta[j] = 0.0
    if method == MEAN_SHIFT:
        if phi > 0.0:
            for j in range(n):
                delta[j] = (l * l) * g[j] / phi
    elif d > 0.0 and math.isfinite(d):
        norm = _norm(g)
        if norm > _TINY:
            for j in range(n):
                delta[j] = d * g[j] / norm
        if method == GAUSS_NEWTON:
            sq = 0.0
            for j in range(n):
                sq += dg[j] * dg[j]
            if sq > _TINY:
                for j in range(n):
                    delta[j] = -d * dg[j] / sq
    if max_length > 0.0:
        length = _norm(delta)
        scale = max_length / (length if length > 1e-12 else 1e-12)
        if scale < 1.0:
            for j in range(n):
                delta[j] *= scale


@leaf(error_model="numpy")
def progress(phi, m, phi_try, m_try, ascent, round_off):
    """Whether the trial point is better by the field's own measure (the module docstring)."""
    if ascent:
        return phi_try > phi or (m_try < m and phi_try >= phi * (1.0 - round_off))
    return m_try < m or (m_try == m and phi_try > phi)


@leaf(error_model="numpy")
def project_rows(Q, kind, center, data, data2, rule, method, max_steps, tol, max_length, scratch, rows, values,
                 accepted, masks):
    """Project the rows of ``Q (B, n)``, written in place: ``rows (3, B, n)`` the rows reached, ``gradient`` and
    ``distance_gradient`` there, ``values (3, B)`` ``phi``, ``distance`` and ``measure`` there, ``accepted (B,)``
    int64 and the bool ``masks (5, B)`` ``stalled, near, on, moving, converged``; False (nothing written) where
    ``Q`` holds NaN or inf. Field arrays as :func:`~torch_manifold.compiled.gp_query.field_rows` (whose ``rule``
    also holds the mean-shift length-scale, the reach limit and the round-off); ``scratch (2 D + 5 n + 2,)``."""
    B, n = Q.shape
    D = center.shape[0]
    for b in range(B):
        for j in range(n):
            if not math.isfinite(Q[b, j]):
                return False
    l, round_off, cap_limit = rule[LENGTH], rule[ROUND_OFF], rule[REACH]
    e, ge = scratch[:D], scratch[D:2 * D]
    g2, slopes = scratch[2 * D:2 * D + n], scratch[2 * D + n:2 * D + n + 2]
    delta = scratch[2 * D + n + 2:2 * D + 2 * n + 2]
    x_try = scratch[2 * D + 2 * n + 2:2 * D + 3 * n + 2]
    g_try = scratch[2 * D + 3 * n + 2:2 * D + 4 * n + 2]
    dg_try = scratch[2 * D + 4 * n + 2:2 * D + 5 * n + 2]
    ascent = method == MEAN_SHIFT
    for b in range(B):
        x, g, dg = rows[0, b], rows[1, b], rows[2, b]
        for j in range(n):
            x[j] = Q[b, j]
        p, d = field_row(x, kind, center, data, data2, rule, e, ge, g2, slopes, g, dg)
        m = measure_of(p, d, g, method, l)
        done = m <= tol
        stuck = False
        steps = 0
        for _ in range(max_steps):
            if done:
                break
            step_into(p, d, g, dg, method, l, max_length, delta)
            for j in range(n):
                x_try[j] = x[j] + delta[j]
            p_try, d_try = field_row(x_try, kind, center, data, data2, rule, e, ge, g2, slopes, g_try, dg_try)
            m_try = measure_of(p_try, d_try, g_try, method, l)
            accept = progress(p, m, p_try, m_try, ascent, round_off)
            if accept:
                for j in range(n):
                    x[j], g[j], dg[j] = x_try[j], g_try[j], dg_try[j]
                p, d, m = p_try, d_try, m_try
                steps += 1
            else:
                stuck = True
            done = not accept or m <= tol
        values[0, b], values[1, b], values[2, b], accepted[b] = p, d, m, steps
        turns = False
        for j in range(n):
            if g[j] != 0.0:
                turns = True
        near, on = d < cap_limit, d <= tol
        masks[0, b], masks[1, b], masks[2, b], masks[3, b] = stuck, near, on, turns
        masks[4, b] = (on or (m <= tol and turns)) and near
    return True
