"""Small batched linear-algebra kernels of the solvers and the tracer: damped steps and null spaces.

Damping has two parts, named apart: ``damping`` scales the squared residual (``lam = damping ||r||^2``,
Levenberg-Marquardt damping that vanishes at a solution, so the step becomes ``-J^+ r`` and converges
quadratically) and ``damping_floor`` is a constant added to ``lam`` that keeps ``J J^T + lam I`` solvable
at singular configurations.

All functions take already-validated tensors and are written to use few torch ops, because the
traversal calls them once per step on small batches where op overhead dominates.
"""
from __future__ import annotations

import torch

Tensor = torch.Tensor


def damped_step(J: Tensor, r: Tensor, damping: float = 1e-3, damping_floor: float = 1e-12) -> Tensor:
    """Levenberg-Marquardt step ``dq = -J^T (J J^T + lam I)^{-1} r`` with ``lam = damping ||r||^2 + damping_floor``.

    ``J: (B, m, n)``, ``r: (B, m)`` -> ``dq: (B, n)``. The damping vanishes as ``r -> 0`` (so the
    step becomes the minimum-norm Gauss-Newton step ``-J^+ r`` and converges quadratically) and
    keeps the system solvable near singular configurations.
    """
    m = J.shape[-2]
    lam = damping * (r * r).sum(-1) + damping_floor  # (B,)
    A = J @ J.mT + lam[:, None, None] * torch.eye(m, dtype=J.dtype, device=J.device)
    x = torch.linalg.solve_ex(A, r.unsqueeze(-1))[0]
    return -(J.mT @ x).squeeze(-1)


def clamp_norm(dq: Tensor, max_norm: float) -> Tensor:
    """Scale rows of ``dq: (B, n)`` down to norm at most ``max_norm``."""
    norm = torch.linalg.vector_norm(dq, dim=-1, keepdim=True)
    return dq * torch.clamp(max_norm / (norm + 1e-300), max=1.0)


def null_basis(J: Tensor, k: int) -> Tensor:
    """Orthonormal basis of ``Null(J)``: ``J: (B, m, n)`` -> ``(B, n, k)`` (last ``k`` right singular vectors)."""
    Vh = torch.linalg.svd(J, full_matrices=True)[2]
    return Vh[:, -k:, :].mT


def step_and_null_direction(J: Tensor, r: Tensor, v_ref: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Minimum-norm correction and sign-continuous null direction for a 1-D null space (``m = n - 1``).

    Solves the bordered system ``[J; v_ref^T] [x, y] = [[-r, 0], [0, 1]]`` (one batched ``(n, n)``
    inverse: ``y`` is its last column). Then ``y`` spans ``Null(J)`` with ``v_ref . y = 1 > 0``, so
    ``v = y / ||y||`` keeps the sign of the previous direction, and ``d = x - (x . v) v`` is the
    minimum-norm solution ``-J^+ r`` of ``J d = -r``.

    Args:
        J: ``(B, n - 1, n)``; r: ``(B, n - 1)``; v_ref: ``(B, n)`` previous unit direction.

    Returns:
        ``d: (B, n)``, ``v: (B, n)`` unit, ``ok: (B,)`` bool (False where the bordered matrix was
        singular, i.e. ``J`` lost rank or ``v_ref`` is orthogonal to the null space).
    """
    A = torch.cat((J, v_ref.unsqueeze(-2)), -2)  # (B, n, n)
    Ainv, info = torch.linalg.inv_ex(A)
    y = Ainv[..., -1]  # A^{-1} e_n
    x = (Ainv[..., :-1] @ r.unsqueeze(-1)).squeeze(-1)  # A^{-1} [r; 0]
    v = y / torch.linalg.vector_norm(y, dim=-1, keepdim=True)
    d = ((x * v).sum(-1, keepdim=True) * v).sub_(x)  # -(x - (x . v) v)
    return d, v, info == 0


def step_and_null_direction_svd(
    J: Tensor, r: Tensor, v_ref: Tensor, damping: float = 1e-3
) -> tuple[Tensor, Tensor]:
    """Robust (slower) version of :func:`step_and_null_direction` for rows near a singularity:
    null direction from the SVD (the right singular vector of the smallest singular value, sign
    aligned with ``v_ref``) and a damped Gauss-Newton correction."""
    Vh = torch.linalg.svd(J, full_matrices=True)[2]
    v = Vh[:, -1, :]
    v = v * torch.where((v * v_ref).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    return damped_step(J, r, damping), v
