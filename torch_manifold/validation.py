"""Argument checks shared by every public entry point.

Each check raises :class:`~torch_manifold.errors.ManifoldError` (a ``ValueError``) or
:class:`~torch_manifold.errors.ManifoldTypeError` (also a ``TypeError``) with a message that names the
argument and the problem, so that bad input never turns into a silent NaN later.
"""
from __future__ import annotations

import math
from itertools import chain

import numpy as np
import torch

from .errors import ManifoldError, ManifoldTypeError

Tensor = torch.Tensor


def as_batch(q: Tensor, n: int, name: str = "q") -> tuple[Tensor, bool]:
    """Return ``q`` as ``(B, n)`` and whether the caller passed a single ``(n,)`` vector.

    Raises if ``q`` is not a tensor, has the wrong trailing size or holds NaN/inf.
    """
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() == 1:
        single = True
        q = q.unsqueeze(0)
    elif q.dim() == 2:
        single = False
    else:
        raise ManifoldError(f"{name} must have shape (B, {n}) or ({n},), got {tuple(q.shape)}")
    if q.shape[-1] != n:
        raise ManifoldError(f"{name} must have {n} columns (configuration dimension), got shape {tuple(q.shape)}")
    check_finite(q, name)
    return q, single


def check_finite(x: Tensor, name: str) -> None:
    """Raise ``ManifoldError`` if ``x`` holds NaN or inf (skipped while tracing under vmap).

    A small CPU tensor is checked through a numpy view (a few times cheaper than torch's reduction, which
    matters on the validated batch-1 calls); anything else, and anything numpy cannot view, through torch.
    """
    bad = None
    if x.is_cpu and not x.requires_grad and x.dtype in _NUMPY_VIEWABLE and x.numel() <= 4096:
        try:
            if x.numel() <= _LISTED and x.dim() == 2:  # a few rows: Python floats beat numpy's reduction (~1 us)
                bad = not all(map(math.isfinite, chain.from_iterable(x.tolist())))
            else:
                bad = not bool(np.isfinite(x.numpy()).all())
        except (RuntimeError, TypeError):  # a functorch-wrapped tensor has no numpy view
            bad = None
    if bad is None:
        try:
            bad = not bool(torch.isfinite(x).all())
        except RuntimeError:  # functorch transforms cannot call bool() on a batched tensor
            return
    if bad:
        raise ManifoldError(f"{name} contains NaN or inf")


#: tensors of at most this many entries (2-D: the validated batch-1 calls) are checked as a Python list.
_LISTED = 64
_NUMPY_VIEWABLE = (torch.float64, torch.float32, torch.float16, torch.int64, torch.int32, torch.bool)


def check_positive(value: float, name: str) -> float:
    """Return ``float(value)`` after checking that it is a finite number > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ManifoldTypeError(f"{name} must be a finite positive number, got {type(value).__name__} "
                                f"{value!r}") from None
    if not (v > 0.0) or v != v or v == float("inf"):
        raise ManifoldError(f"{name} must be a finite positive number, got {value!r}")
    return v
