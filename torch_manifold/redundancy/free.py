"""The collision test the optimiser keeps: ``q (B, n) -> (B,) bool`` free, from a model or a callable."""
from __future__ import annotations

from typing import Any, Callable

import torch

from ..errors import ManifoldError, ManifoldTypeError

Tensor = torch.Tensor


def free_test(collision: Any, margin: float = 0.0) -> Callable[[Tensor], Tensor] | None:
    """``None`` for no collision model; a :class:`~torch_manifold.collision.CollisionModel`'s ``is_free`` at
    ``margin``; or a callable ``q -> (B,)`` read as bools (free) or signed distances (free above ``margin``)."""
    if collision is None:
        return None
    if hasattr(collision, "is_free"):
        return lambda q: collision.is_free(q, margin)
    if not callable(collision):
        raise ManifoldTypeError(f"collision must be a CollisionModel or a callable, got {type(collision).__name__}")

    def test(q: Tensor) -> Tensor:
        with torch.no_grad():
            out = torch.as_tensor(collision(q))
        if out.shape != (q.shape[0],):
            raise ManifoldError(f"collision must map q ({q.shape[0]}, n) to ({q.shape[0]},), got {tuple(out.shape)}")
        if out.dtype == torch.bool:
            return out
        if bool(torch.isnan(out).any()):
            raise ManifoldError("collision returned a NaN signed distance")
        return out > margin

    return test
