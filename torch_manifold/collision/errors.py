"""The collision package's error class (a :class:`~torch_manifold.errors.ManifoldError`, so a ``ValueError``) and
its refusal of half-precision models (:func:`refuse_half`).

The class is defined with the library's other errors (:mod:`torch_manifold.errors`), so that the samplers, which
know no collision model, raise the same class for a checker's bad answer.
"""
from __future__ import annotations

import torch

from ..errors import CollisionError


def refuse_half(dtype: torch.dtype, what: str) -> torch.dtype:
    """``dtype``, or :class:`CollisionError` for float16 / bfloat16 (millimetre radii and clearances round off there,
    and the kernels would mix dtypes): as half-precision tasks are refused (:mod:`torch_manifold.tasks.base`)."""
    if dtype in (torch.float16, torch.bfloat16):
        raise CollisionError(f"a CollisionModel in {dtype} is refused (half-precision clearances are not accurate "
                             f"answers): build or move {what} in float32 or float64 (.float() or .double())")
    return dtype


__all__ = ["CollisionError", "refuse_half"]
