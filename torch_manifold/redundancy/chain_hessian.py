"""The fast path of the Jacobian criteria on a revolute :class:`~torch_manifold.ChainTask`: no autograd.

For a serial chain of revolute joints the derivative of the world-frame geometric Jacobian ``J = [v; w] (6, n)``
(columns ``v_i = z_i x (p - o_i)``, ``w_i = z_i``) in ``q_k`` is a cross product of its own columns:

* ``d w_i / d q_k = w_k x w_i`` for ``k < i``, else 0;
* ``d v_i / d q_k = w_k x v_i`` for ``k <= i``, and ``w_i x v_k`` for ``k > i``.

So a criterion of ``J`` gets its gradient from one compiled ``fk_and_jacobian``
(:class:`~torch_manifold.kinematics.NumbaChain`, or the :class:`~torch_manifold.kinematics.NumpyChain` twin) and a
few array products, instead of an autograd pass through the torch chain (tens of times slower on small batches).
:class:`ChainJacobian` is offered only where the formulas hold: the position, orientation and pose kinds, every joint
revolute, one variable per joint; tests hold it to the torch path and to finite differences.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.autograd.forward_ad as _forward_ad

from ..arrays import plain_float64
from ..kinematics import NumbaChain, NumpyChain, numba_available

Tensor = torch.Tensor

_ROWS = {"x": 0, "y": 1, "z": 2, "rx": 3, "ry": 4, "rz": 5}


class ChainJacobian:
    """Geometric Jacobian rows of a ChainTask and their derivatives, on float64 arrays.

    ``rows``: the task's residual rows (``task.components``) as rows of ``[v; w]``, optionally sub-selected.
    """

    def __init__(self, task, rows: tuple[int, ...] | None) -> None:
        spec = task.chain.spec
        self.chain = NumbaChain(spec) if numba_available() else NumpyChain(spec)
        own = [_ROWS[c] for c in task.components]
        self.rows = own if rows is None else [own[i] for i in rows]

    @staticmethod
    def supports(task) -> bool:
        """Whether ``task`` is a ChainTask the formulas hold for (module docstring)."""
        from ..tasks import ChainTask

        if not isinstance(task, ChainTask) or task.kind not in ("position", "orientation", "pose"):
            return False
        spec = task.chain.spec
        n = spec.n
        return (len(spec.joint_types) == n and all(t == "revolute" for t in spec.joint_types)
                and list(spec.variable) == list(range(n)) and bool(np.all(np.asarray(spec.multiplier) == 1.0)))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J (B, r, n)``: the selected rows at ``q: (B, n)``."""
        return self.chain.fk_and_jacobian(np.ascontiguousarray(q))[1][:, self.rows, :]

    def jacobian_and_derivative(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``J (B, r, n)`` and ``H (B, n, r, n)``, ``H[b, k] = dJ / dq_k``."""
        J6 = self.chain.fk_and_jacobian(np.ascontiguousarray(q))[1]
        v, w = np.swapaxes(J6[:, :3, :], 1, 2), np.swapaxes(J6[:, 3:, :], 1, 2)  # (B, n, 3)
        wk, wi, vk, vi = w[:, :, None, :], w[:, None, :, :], v[:, :, None, :], v[:, None, :, :]
        n = J6.shape[-1]
        k_idx, i_idx = np.arange(n)[:, None], np.arange(n)[None, :]
        ang = np.where((k_idx < i_idx)[None, :, :, None], _cross(wk, wi), 0.0)
        lin = np.where((k_idx <= i_idx)[None, :, :, None], _cross(wk, vi), _cross(wi, vk))
        H = np.concatenate((lin, ang), -1)  # (B, k, i, 6)
        return J6[:, self.rows, :], np.swapaxes(H, 2, 3)[:, :, self.rows, :]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (3), broadcast (``np.cross`` costs several times more on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), -1)


def plain(q: Tensor) -> bool:
    """A CPU float64 tensor without autograd history, ``torch.func`` wrapper or open forward-AD level (the fast
    path's input: :func:`~torch_manifold.arrays.plain_float64`)."""
    return plain_float64(q) and _forward_ad._current_level < 0


def manipulability_and_gradient(J: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sqrt(det(J J^T)) (B,)`` and its gradient ``(B, n)`` from ``J (B, r, n)`` and ``H (B, n, r, n)``."""
    A = J @ np.swapaxes(J, 1, 2)
    det = np.linalg.det(A)
    w = np.sqrt(np.clip(det, 0.0, None))
    AinvJ = np.linalg.solve(A, J)
    return w, w[:, None] * np.einsum("bai,bkai->bk", AinvJ, H)


def inverse_condition_and_gradient(J: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sigma_min / sigma_max (B,)`` and its gradient ``(B, n)`` (``d sigma_j = u_j^T dJ v_j``)."""
    U, S, Vh = np.linalg.svd(J, full_matrices=False)
    lo, hi = S[:, -1], S[:, 0]
    d_lo = np.einsum("ba,bkai,bi->bk", U[:, :, -1], H, Vh[:, -1, :])
    d_hi = np.einsum("ba,bkai,bi->bk", U[:, :, 0], H, Vh[:, 0, :])
    return lo / hi, (d_lo * hi[:, None] - lo[:, None] * d_hi) / (hi * hi)[:, None]
