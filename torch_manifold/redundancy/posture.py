"""Posture distance: stay near a reference configuration (minus the joint-space distance to it)."""
from __future__ import annotations

import torch

from ..errors import ManifoldError
from ..space import wrap_difference
from ..tasks.base import TaskMap
from ..validation import check_finite
from .criterion import Criterion

Tensor = torch.Tensor

NORMS = ("l2", "linf")


class PostureDistance(Criterion):
    """``-||wrap(q - q_ref)||`` (``norm="l2"``) or ``-max_j |wrap(q_j - q_ref_j)|`` (``"linf"``): ``(B, n) -> (B,)``.

    Args:
        q_ref: ``(n,)`` the reference posture (e.g. the current one).
        norm: ``"l2"`` or ``"linf"``.
        periodic: joints whose difference wraps to ``[-pi, pi)``: a ``(n,)`` bool mask, ``True`` / ``False`` for all /
            none, or a :class:`~torch_manifold.TaskMap` (its ``periodic`` buffer). Default none.
        weights: optional ``(n,)`` positive per-joint weights of the difference.
    """

    q_ref: Tensor
    periodic: Tensor
    weights: Tensor

    def __init__(self, q_ref: Tensor, norm: str = "l2", *, periodic: Tensor | bool | TaskMap | None = None,
                 weights: Tensor | None = None) -> None:
        super().__init__()
        ref = torch.as_tensor(q_ref)
        if ref.dim() != 1 or not ref.is_floating_point():
            raise ManifoldError(f"q_ref must be a floating (n,) configuration, got shape {tuple(ref.shape)}")
        check_finite(ref, "q_ref")
        if norm not in NORMS:
            raise ManifoldError(f"norm must be one of {NORMS}, got {norm!r}")
        n = ref.shape[0]
        self.norm = norm
        self.register_buffer("q_ref", ref.clone())
        self.register_buffer("periodic", _mask(periodic, n))
        w = torch.ones(n, dtype=ref.dtype) if weights is None else torch.as_tensor(weights, dtype=ref.dtype)
        if w.shape != (n,) or not bool((w > 0).all()) or not bool(torch.isfinite(w).all()):
            raise ManifoldError(f"weights must be ({n},) finite and positive")
        self.register_buffer("weights", w)

    def forward(self, q: Tensor) -> Tensor:
        if q.shape[-1] != self.q_ref.shape[0]:
            raise ManifoldError(f"PostureDistance: q has {q.shape[-1]} joints, q_ref {self.q_ref.shape[0]}")
        d = wrap_difference(q - self.q_ref.to(q.dtype), self.periodic) * self.weights.to(q.dtype)
        if self.norm == "linf":
            return -d.abs().amax(-1)
        return -torch.linalg.vector_norm(d, dim=-1)


def _mask(periodic: Tensor | bool | TaskMap | None, n: int) -> Tensor:
    if isinstance(periodic, TaskMap):
        periodic = periodic.periodic
    if periodic is None or isinstance(periodic, bool):
        return torch.full((n,), bool(periodic), dtype=torch.bool)
    mask = torch.as_tensor(periodic, dtype=torch.bool).cpu()
    if mask.shape != (n,):
        raise ManifoldError(f"periodic must be a bool or have shape ({n},), got {tuple(mask.shape)}")
    return mask.clone()
