"""Numpy twins of :mod:`._kernels` (rows and minima), for plain CPU float64 queries of a few hundred rows.

At such batches a clearance query is a few dozen small elementwise ops, and each torch op costs several
times a numpy ufunc call to launch; the work itself is the same. The layout and the formulas are those
of :mod:`._kernels` (points ``X (3, S, B)``, rows ``object * S + sphere``); the torch kernels stay the
reference twin, and ``tests/test_collision_numpy_kernels.py`` holds both to 1e-12 and to the same
closest pairs. There is no autograd here: :class:`~torch_manifold.collision.CollisionModel` sends only
queries that want no gradient (hard or smooth min).
"""
from __future__ import annotations

import numpy as np
import torch

from ._kernels import EPS

_EPS2 = EPS * EPS


def min_rows(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d: (R, B)`` -> the minimum over rows and its row index, each ``(B,)`` (the first on ties)."""
    rows = d.argmin(0)
    return d[rows, np.arange(d.shape[1])], rows


def _norm_minus(sq: np.ndarray, minus: np.ndarray) -> np.ndarray:
    """``sqrt(sq + EPS^2) - EPS - minus`` in place of ``sq``."""
    sq += _EPS2
    np.sqrt(sq, out=sq)
    sq -= minus + EPS
    return sq


def centres(W: np.ndarray, frames: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Sphere centres ``(3, S, B)`` from the weights ``W (3 S, 16 K)`` and the joint frames ``(B, k, 4, 4)``
    (``used``: the ``K`` frames that carry spheres), as ``CollisionModel._centres``."""
    B = frames.shape[0]
    F = frames.reshape(B, -1, 16)[:, used]  # (B, K, 16)
    return (W @ F.reshape(B, -1).T).reshape(3, -1, B)


def sphere_rows(X: np.ndarray, c: np.ndarray, rsum: np.ndarray) -> np.ndarray:
    """:func:`._kernels.sphere_rows` on arrays, rows flattened: ``c (O, 3)``, ``rsum (O, S)`` -> ``(O S, B)``."""
    d = X[None] - c[:, :, None, None]  # (O, 3, S, B)
    d *= d
    return _norm_minus(d.sum(1), rsum[:, :, None]).reshape(-1, X.shape[-1])


def box_rows(X: np.ndarray, c: np.ndarray, R: np.ndarray, half: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """:func:`._kernels.box_rows` on arrays, rows flattened: ``c (O, 3)``, ``R (O, 3, 3)``, ``half (O, 3)``,
    ``rho (S,)`` -> ``(O S, B)``."""
    _, S, B = X.shape
    O = c.shape[0]
    Rt = R.transpose(0, 2, 1)
    e = (Rt.reshape(O * 3, 3) @ X.reshape(3, -1) - (Rt @ c[:, :, None]).reshape(O * 3, 1)).reshape(O, 3, S, B)
    np.abs(e, out=e)
    e -= half[:, :, None, None]
    inside = np.minimum(e.max(1), 0.0)
    np.maximum(e, 0.0, out=e)
    e *= e
    out = e.sum(1)
    out += _EPS2
    np.sqrt(out, out=out)
    out += inside
    out -= rho[None, :, None] + EPS
    return out.reshape(-1, B)


def capsule_rows(X: np.ndarray, a: np.ndarray, d: np.ndarray, rsum: np.ndarray) -> np.ndarray:
    """:func:`._kernels.capsule_rows` on arrays, rows flattened: segments ``a + t d`` (``(O, 3)`` each),
    ``rsum (O, S)`` -> ``(O S, B)``."""
    v = X[None] - a[:, :, None, None]  # (O, 3, S, B)
    d4 = d[:, :, None, None]
    t = (v * d4).sum(1) / np.maximum((d * d).sum(-1), 1e-300)[:, None, None]
    np.clip(t, 0.0, 1.0, out=t)
    v -= t[:, None] * d4
    v *= v
    return _norm_minus(v.sum(1), rsum[:, :, None]).reshape(-1, X.shape[-1])


def self_rows(X: np.ndarray, i: np.ndarray, j: np.ndarray, rsum: np.ndarray) -> np.ndarray:
    """:func:`._kernels.self_rows` on arrays: sphere pairs ``(i, j)`` with ``rsum (P,)`` -> ``(P, B)``."""
    d = X[:, i] - X[:, j]
    d *= d
    return _norm_minus(d.sum(0), rsum[:, None])


def self_min(X: np.ndarray, i: np.ndarray, j: np.ndarray, rsum: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`._kernels.self_min` on arrays."""
    return min_rows(self_rows(X, i, j, rsum))


def softmin(d: np.ndarray, temperature: float) -> np.ndarray:
    """``-t logsumexp(-d / t)`` over rows of ``d: (R, B)`` -> ``(B,)`` (the model's smooth min): torch's
    logsumexp on a view of ``d`` (its vectorised exp is several times numpy's at these sizes)."""
    return (torch.logsumexp(torch.from_numpy(d).mul(-1.0 / temperature), 0) * -temperature).numpy()


def world_rows(buf: dict[str, np.ndarray], X: np.ndarray) -> np.ndarray:
    """:func:`._kernels.world_rows` on arrays, rows flattened ``(E S, B)`` (row = element * S + sphere)."""
    parts = []
    if buf["_ob_sphere_r"].shape[0]:
        parts.append(sphere_rows(X, buf["_ob_sphere_c"], buf["_ob_sphere_rsum"]))
    if buf["_ob_box_h"].shape[0]:
        parts.append(box_rows(X, buf["_ob_box_c"], buf["_ob_box_R"], buf["_ob_box_h"], buf["radii"]))
    if buf["_ob_capsule_r"].shape[0]:
        parts.append(capsule_rows(X, buf["_ob_capsule_a"], buf["_ob_capsule_d"], buf["_ob_capsule_rsum"]))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, 0)


def closest_world(buf: dict[str, np.ndarray], X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`._kernels.closest_world` on arrays (``buf``: the model's buffers as arrays, by the same names):
    the smallest distance ``(B,)`` to any obstacle element and its row ``element * S + sphere``."""
    return min_rows(world_rows(buf, X))
