"""The compiled loop of :mod:`torch_manifold.collision.compiled_clearance` (imported only when numba is installed).

Per configuration: the chain's joint frames (:mod:`.kinematics`), the sphere centres ``X_s = F_a(s) [p_s; 1]``,
every world row (sphere, box, capsule element x robot sphere) and self row (sphere pair) by the formulas of
:mod:`torch_manifold.collision._kernels`, their smooth minima ``-t log sum exp(-d / t)`` (world, self, and the two
combined) and, when asked, the gradient of the combined one: the soft-min weights times each row's ``d d / d X``,
gathered per anchor frame and carried to the joints (``z x (X - o)`` for a revolute joint, ``z`` for a prismatic
one, times the mimic multiplier).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..jit import leaf
from .kinematics import advance, times

EPS = 1e-12  # as collision._kernels.EPS
_EPS2 = EPS * EPS


@leaf()
def _frames(q, b, origins, revolute, variable, multiplier, offset, tail, F, G):
    """Joint frames ``F (k + 2, 4, 4)`` of row ``b`` (base, each joint after its motion, end link)."""
    k = origins.shape[0]
    for i in range(4):
        for j in range(4):
            F[0, i, j] = 1.0 if i == j else 0.0
    for jt in range(k):
        for i in range(4):  # a loop: an array assignment may copy through a temporary, which a leaf cannot allocate
            for j in range(4):
                F[jt + 1, i, j] = F[jt, i, j]
        advance(F[jt + 1], G, origins, jt, revolute[jt], q[b, variable[jt]] * multiplier[jt] + offset[jt])
    times(F[k], tail, F[k + 1])


@leaf()
def _box_axis(X, s, c, R, half, o, i):
    """Coordinate ``p_i`` of centre ``s`` in box ``o``'s frame and ``e_i = |p_i| - half_i``."""
    p = R[o, 0, i] * (X[s, 0] - c[o, 0]) + R[o, 1, i] * (X[s, 1] - c[o, 1]) + R[o, 2, i] * (X[s, 2] - c[o, 2])
    return p, abs(p) - half[o, i]


@leaf()
def _box_slope(p, e, root, inside_axis):
    """``d d / d p_i`` of one box axis (outside part, plus the inside part on the axis nearest to the face)."""
    sign = 1.0 if p > 0.0 else (-1.0 if p < 0.0 else 0.0)
    slope = sign * e / root if e > 0.0 else 0.0
    return slope + sign if inside_axis else slope


@leaf()
def _box(X, s, c, R, half, o, rho, g, r):
    """Box ``o``'s SDF minus ``rho`` at centre ``s``; its gradient in ``g[r]``."""
    p0, e0 = _box_axis(X, s, c, R, half, o, 0)
    p1, e1 = _box_axis(X, s, c, R, half, o, 1)
    p2, e2 = _box_axis(X, s, c, R, half, o, 2)
    root = math.sqrt(max(e0, 0.0) ** 2 + max(e1, 0.0) ** 2 + max(e2, 0.0) ** 2 + _EPS2)
    big = 0 if (e0 >= e1 and e0 >= e2) else (1 if e1 >= e2 else 2)
    top = max(e0, max(e1, e2))
    d0 = _box_slope(p0, e0, root, big == 0 and top < 0.0)
    d1 = _box_slope(p1, e1, root, big == 1 and top < 0.0)
    d2 = _box_slope(p2, e2, root, big == 2 and top < 0.0)
    for i in range(3):
        g[r, i] = R[o, i, 0] * d0 + R[o, i, 1] * d1 + R[o, i, 2] * d2
    return root - EPS + min(top, 0.0) - rho


@leaf()
def _capsule(X, s, a, d, o, rsum, g, r):
    """Segment ``a_o + t d_o`` distance minus ``rsum`` at centre ``s``; its gradient in ``g[r]``."""
    v0, v1, v2 = X[s, 0] - a[o, 0], X[s, 1] - a[o, 1], X[s, 2] - a[o, 2]
    d0, d1, d2 = d[o, 0], d[o, 1], d[o, 2]
    dd = max(d0 * d0 + d1 * d1 + d2 * d2, 1e-300)
    t = (v0 * d0 + v1 * d1 + v2 * d2) / dd
    t = min(max(t, 0.0), 1.0)
    w0, w1, w2 = v0 - t * d0, v1 - t * d1, v2 - t * d2
    root = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2 + _EPS2)
    # inside the segment t moves with x, but only along d, to which w is orthogonal: the gradient is w / |w|
    g[r, 0], g[r, 1], g[r, 2] = w0 / root, w1 / root, w2 / root
    return root - EPS - rsum


@leaf()
def _soft(d, count, t, w):
    """``-t log sum exp(-d / t)`` of ``d[:count]`` and its weights in ``w`` (``+inf`` and zero weights when
    there is nothing)."""
    if count == 0:
        return math.inf
    m = d[0]
    for r in range(1, count):
        m = min(m, d[r])
    total = 0.0
    for r in range(count):
        w[r] = math.exp(-(d[r] - m) / t)
        total += w[r]
    for r in range(count):
        w[r] /= total
    return m - t * math.log(total)


@leaf()
def _ball(X, s, c0, c1, c2, rsum, g, r):
    """``|X_s - c| - rsum``; its gradient in ``g[r]``."""
    v0, v1, v2 = X[s, 0] - c0, X[s, 1] - c1, X[s, 2] - c2
    root = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2 + _EPS2)
    g[r, 0], g[r, 1], g[r, 2] = v0 / root, v1 / root, v2 / root
    return root - EPS - rsum


@leaf()
def _world_rows(X, sph_c, sph_rsum, box_c, box_R, box_h, rho, cap_a, cap_d, cap_rsum, dw, gw):
    """Every world row ``element * S + sphere`` (spheres, boxes, capsules) into ``dw``, gradients into ``gw``."""
    S = X.shape[0]
    r = 0
    for o in range(sph_c.shape[0]):
        for s in range(S):
            dw[r] = _ball(X, s, sph_c[o, 0], sph_c[o, 1], sph_c[o, 2], sph_rsum[o, s], gw, r)
            r += 1
    for o in range(box_c.shape[0]):
        for s in range(S):
            dw[r] = _box(X, s, box_c, box_R, box_h, o, rho[s], gw, r)
            r += 1
    for o in range(cap_a.shape[0]):
        for s in range(S):
            dw[r] = _capsule(X, s, cap_a, cap_d, o, cap_rsum[o, s], gw, r)
            r += 1
    return r


@leaf()
def _joint_gradient(F, revolute, variable, multiplier, anchor, X, gX, Gf, Mf, out):
    """``out (n,)`` += the joint-space gradient of sphere gradients ``gX (S, 3)`` at centres ``X (S, 3)``."""
    k = revolute.shape[0]
    Gf[:, :] = 0.0
    Mf[:, :] = 0.0
    for s in range(X.shape[0]):
        a = anchor[s]
        x0, x1, x2, g0, g1, g2 = X[s, 0], X[s, 1], X[s, 2], gX[s, 0], gX[s, 1], gX[s, 2]
        Gf[a, 0] += g0
        Gf[a, 1] += g1
        Gf[a, 2] += g2
        Mf[a, 0] += x1 * g2 - x2 * g1
        Mf[a, 1] += x2 * g0 - x0 * g2
        Mf[a, 2] += x0 * g1 - x1 * g0
    G0, G1, G2 = Gf[k + 1, 0], Gf[k + 1, 1], Gf[k + 1, 2]
    M0, M1, M2 = Mf[k + 1, 0], Mf[k + 1, 1], Mf[k + 1, 2]
    for jt in range(k - 1, -1, -1):  # joint jt moves the frames jt + 1 .. k + 1
        G0, G1, G2 = G0 + Gf[jt + 1, 0], G1 + Gf[jt + 1, 1], G2 + Gf[jt + 1, 2]
        M0, M1, M2 = M0 + Mf[jt + 1, 0], M1 + Mf[jt + 1, 1], M2 + Mf[jt + 1, 2]
        z0, z1, z2 = F[jt + 1, 0, 2], F[jt + 1, 1, 2], F[jt + 1, 2, 2]
        if revolute[jt]:
            o0, o1, o2 = F[jt + 1, 0, 3], F[jt + 1, 1, 3], F[jt + 1, 2, 3]
            c0, c1, c2 = o1 * G2 - o2 * G1, o2 * G0 - o0 * G2, o0 * G1 - o1 * G0
            out[variable[jt]] += multiplier[jt] * (z0 * (M0 - c0) + z1 * (M1 - c1) + z2 * (M2 - c2))
        else:
            out[variable[jt]] += multiplier[jt] * (z0 * G0 + z1 * G1 + z2 * G2)


@njit(cache=True)
def smooth_clearance(q, origins, revolute, variable, multiplier, offset, tail, anchor, local, sph_c, sph_rsum,
                     box_c, box_R, box_h, rho, cap_a, cap_d, cap_rsum, self_i, self_j, self_rsum, t, want_grad):
    """Smooth world and self clearances ``(B,)`` each, their smooth minimum ``(B,)`` and, with ``want_grad``, its
    gradient ``(B, n)`` (zeros otherwise) at float64 ``q (B, n)``; ``t`` is the temperature."""
    B, n, k, S = q.shape[0], q.shape[1], origins.shape[0], local.shape[0]
    R_w = (sph_c.shape[0] + box_c.shape[0] + cap_a.shape[0]) * S
    P = self_i.shape[0]
    world, self_d, total, grad = np.empty(B), np.empty(B), np.empty(B), np.zeros((B, n))
    F, G = np.empty((k + 2, 4, 4)), np.empty((4, 4))
    X, gX = np.empty((S, 3)), np.empty((S, 3))
    dw, gw, ww = np.empty(R_w), np.empty((R_w, 3)), np.empty(R_w)
    ds, gs, ws = np.empty(P), np.empty((P, 3)), np.empty(P)
    Gf, Mf = np.empty((k + 2, 3)), np.empty((k + 2, 3))
    pair, wpair = np.empty(2), np.empty(2)
    for b in range(B):
        _frames(q, b, origins, revolute, variable, multiplier, offset, tail, F, G)
        for s in range(S):
            a = anchor[s]
            for i in range(3):
                X[s, i] = F[a, i, 0] * local[s, 0] + F[a, i, 1] * local[s, 1] + F[a, i, 2] * local[s, 2] + F[a, i, 3]
        _world_rows(X, sph_c, sph_rsum, box_c, box_R, box_h, rho, cap_a, cap_d, cap_rsum, dw, gw)
        for r in range(P):
            j = self_j[r]
            ds[r] = _ball(X, self_i[r], X[j, 0], X[j, 1], X[j, 2], self_rsum[r], gs, r)
        world[b] = _soft(dw, R_w, t, ww)
        self_d[b] = _soft(ds, P, t, ws)
        pair[0], pair[1] = world[b], self_d[b]
        finite = 0 if math.isinf(pair[0]) else 1
        if math.isinf(pair[1]) and finite == 1:
            total[b], wpair[0], wpair[1] = pair[0], 1.0, 0.0
        elif finite == 0:
            total[b], wpair[0], wpair[1] = pair[1], 0.0, 1.0 if not math.isinf(pair[1]) else 0.0
        else:
            total[b] = _soft(pair, 2, t, wpair)
        if not want_grad or math.isinf(total[b]):
            continue
        gX[:, :] = 0.0
        for r in range(R_w):
            s, c = r % S, wpair[0] * ww[r]
            gX[s, 0] += c * gw[r, 0]
            gX[s, 1] += c * gw[r, 1]
            gX[s, 2] += c * gw[r, 2]
        for r in range(P):
            i, j, c = self_i[r], self_j[r], wpair[1] * ws[r]
            for e in range(3):
                gX[i, e] += c * gs[r, e]
                gX[j, e] -= c * gs[r, e]
        _joint_gradient(F, revolute, variable, multiplier, anchor, X, gX, Gf, Mf, grad[b])
    return world, self_d, total, grad
