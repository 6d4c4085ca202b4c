"""The GP field at a few configurations in machine code: the twin of the torch query of
:class:`torch_manifold.gp.ManifoldGP` (:mod:`torch_manifold.gp.evaluation`, :mod:`torch_manifold.gp.distance`).

Per row ``q (n,)``: the kernel features ``e (D,)`` (Euclidean joints as they are, chordal joints as ``cos, sin``,
wrap-mode joints wrapped to ``[-pi, pi)``), centred and clamped to the feature box; the sums
``phi = sum_i alpha_i k_i`` and ``grad_e phi = sum_i alpha_i k_i x_i / l^2 - phi e / l^2`` with the exponent
``x_i . e / l^2 - |e|^2 / (2 l^2) - |x_i|^2 / (2 l^2)`` clamped to ``[arg_min, 0]`` (as the torch kernel block);
the pullback of the gradient to joint space; and the guarded inversion ``d = sqrt(2 C (log phi_2 - log phi))``
(single-scale: ``C = l^2``, no second field) with its slopes, exactly as :func:`torch_manifold.gp.distance.invert`.

Arrays: ``kind (n,)``, ``center (D,)``, per field ``data (N, D + 2)`` holding each sample's ``Xs = x / l^2``, ``bias =
-|x|^2 / (2 l^2)`` and ``alpha`` (the second field's ``data2`` has 0 rows single-scale), the scalars in ``rule
(RULE_SIZE,)`` (one array: every argument of a compiled call costs its dispatch about 50 ns). Outputs ``values (2,
B)`` (``phi``, distance) and ``rows (2, B, n)`` (gradient, distance gradient).
"""
from __future__ import annotations

import math

from ..jit import leaf

#: entries of :func:`field_rows`'s ``rule (RULE_SIZE,)``: the inversion's cap, C, phi floor / 2, phi_2's floor
#: (two-scale), 2 C, -C, -2C; the feature clamp, ``1 / l^2`` of each field, the kernel exponent's floor; the
#: projection's length-scale ``l`` (mean-shift), the distance below which a row is within reach, mean-shift's round-off.
CAP, SCALE, GUARD, FLOOR2, TWO_SCALE, NEG_SCALE, LOG_SCALE, BOUND, IL2, IL2_2, ARG_MIN, LENGTH, REACH, ROUND_OFF = \
    range(14)
RULE_SIZE = 14


@leaf(error_model="numpy")
def features_row(q, kind, center, bound, e):
    """``e <- clamp(features(q) - center, -bound, bound)`` for one row ``q (n,)``; ``kind (n,)`` per joint: 0
    Euclidean, 1 chordal (its ``cos`` and ``sin`` columns follow the Euclidean ones, in joint order), 2 wrapped."""
    n = q.shape[0]
    free = 0
    for j in range(n):
        if kind[j] != 1:
            free += 1
    periodic = n - free
    f = 0
    p = 0
    for j in range(n):
        x = q[j]
        if kind[j] == 1:
            e[free + p] = math.cos(x)
            e[free + periodic + p] = math.sin(x)
            p += 1
        else:
            if kind[j] == 2:
                x = (x + math.pi) % (2 * math.pi) - math.pi  # Python's %, torch.remainder's rule
            e[f] = x
            f += 1
    for c in range(e.shape[0]):
        v = e[c] - center[c]
        e[c] = -bound if v < -bound else (bound if v > bound else v)


@leaf(error_model="numpy")
def kernel_sums(e, data, il2, arg_min, ge):
    """``phi`` of one centred feature row ``e (D,)`` (returned) and ``ge <- grad_e phi (D,)``; ``data (N, D + 2)``
    holds per sample ``Xs = x / l^2``, ``bias`` and ``alpha``."""
    D = e.shape[0]
    ee = 0.0
    for c in range(D):
        ee += e[c] * e[c]
        ge[c] = 0.0
    half = -0.5 * il2 * ee
    phi = 0.0
    for i in range(data.shape[0]):
        arg = data[i, D] + half
        for c in range(D):
            arg += e[c] * data[i, c]
        arg = arg_min if arg < arg_min else (0.0 if arg > 0.0 else arg)
        ka = data[i, D + 1] * math.exp(arg)
        phi += ka
        for c in range(D):
            ge[c] += ka * data[i, c]
    for c in range(D):
        ge[c] -= il2 * phi * e[c]
    return phi


@leaf(error_model="numpy")
def pullback_row(q, kind, ge, g):
    """``g (n,) <- `` the joint-space gradient of a feature-space gradient ``ge (D,)`` at ``q (n,)``."""
    n = q.shape[0]
    free = 0
    for j in range(n):
        if kind[j] != 1:
            free += 1
    periodic = n - free
    f = 0
    p = 0
    for j in range(n):
        if kind[j] == 1:
            g[j] = math.cos(q[j]) * ge[free + periodic + p] - math.sin(q[j]) * ge[free + p]
            p += 1
        else:
            g[j] = ge[f]
            f += 1


@leaf(error_model="numpy")
def invert_row(rule, phi, phi2, two, slopes):
    """The guarded distance of one row (returned) and ``slopes <- (dd/dphi, dd/dphi_2)`` (the second 0
    single-scale)."""
    p = phi if phi > rule[GUARD] else rule[GUARD]
    s = math.log(p) * rule[LOG_SCALE]
    p2 = 1.0
    if two:
        p2 = phi2 if phi2 > rule[FLOOR2] else rule[FLOOR2]
        s = s + math.log(p2) * rule[TWO_SCALE] if phi2 > rule[FLOOR2] else math.inf
    on = s > 0.0
    root = math.sqrt(s) if on and s < rule[CAP] * rule[CAP] else math.inf
    d = (root if root < rule[CAP] else rule[CAP]) if on else 0.0
    slopes[0] = rule[NEG_SCALE] / (p * root)
    slopes[1] = rule[SCALE] / (p2 * root) if two else 0.0
    return d


@leaf(error_model="numpy")
def field_row(q, kind, center, data, data2, rule, e, ge, g2, slopes, grad, dgrad):
    """One row: ``grad (n,) <- grad phi``, ``dgrad (n,) <- grad d``; returns ``(phi, d)``. ``e, ge (D,)``,
    ``g2 (n,)``, ``slopes (2,)`` scratch."""
    features_row(q, kind, center, rule[BOUND], e)
    phi = kernel_sums(e, data, rule[IL2], rule[ARG_MIN], ge)
    pullback_row(q, kind, ge, grad)
    two = data2.shape[0] > 0
    phi2 = 0.0
    if two:
        phi2 = kernel_sums(e, data2, rule[IL2_2], rule[ARG_MIN], ge)
        pullback_row(q, kind, ge, g2)
    d = invert_row(rule, phi, phi2, two, slopes)
    for j in range(q.shape[0]):
        dgrad[j] = grad[j] * slopes[0]
        if two:
            dgrad[j] = dgrad[j] + g2[j] * slopes[1]
    return phi, d


@leaf(error_model="numpy")
def field_rows(Q, kind, center, data, data2, rule, scratch, values, rows):
    """The field at ``Q (B, n)``: ``values (2, B)`` ``phi`` and the distance, ``rows (2, B, n)`` the gradient and the
    distance gradient, written in place; False (and nothing written) where ``Q`` holds NaN or inf. ``data (N, D +
    2)`` per sample ``Xs, bias, alpha`` (``data2`` the second field's, 0 rows single-scale), ``rule
    (RULE_SIZE,)``, ``scratch (2 D + n + 2,)``."""
    n = Q.shape[1]
    for b in range(Q.shape[0]):
        for j in range(n):
            if not math.isfinite(Q[b, j]):
                return False
    D = center.shape[0]
    e = scratch[:D]
    ge = scratch[D:2 * D]
    g2 = scratch[2 * D:2 * D + n]
    slopes = scratch[2 * D + n:2 * D + n + 2]
    for b in range(Q.shape[0]):
        values[0, b], values[1, b] = field_row(Q[b], kind, center, data, data2, rule, e, ge, g2, slopes, rows[0, b],
                                               rows[1, b])
    return True


@leaf(error_model="numpy")
def variance_rows(Q, kind, center, rule, X, L, scratch, out):
    """Posterior variance ``max(0, 1 - k^T K^{-1} k)`` of ``phi`` at ``Q (B, n)`` through the lower Cholesky factor
    ``L (N, N)`` of the exact fit (``k_i = exp(-|e - x_i|^2 il2 / 2)`` at the centred, clamped features ``e``), written
    to ``out (B,)``; False (nothing written) where ``Q`` holds NaN or inf. ``scratch (D + N,)``."""
    B, n = Q.shape
    D, N = center.shape[0], X.shape[0]
    for b in range(B):
        for j in range(n):
            if not math.isfinite(Q[b, j]):
                return False
    e, v = scratch[:D], scratch[D:D + N]
    il2 = rule[IL2]
    for b in range(B):
        features_row(Q[b], kind, center, rule[BOUND], e)
        total = 0.0
        for i in range(N):
            d2 = 0.0
            for c in range(D):
                t = e[c] - X[i, c]
                d2 += t * t
            acc = math.exp(-0.5 * il2 * d2)
            for k in range(i):
                acc -= L[i, k] * v[k]
            v[i] = acc / L[i, i]
            total += v[i] * v[i]
        out[b] = 1.0 - total if total < 1.0 else 0.0
    return True
