"""Deprecated name of :mod:`torch_manifold.gp.evaluation` (renamed: ``torch_manifold.field`` is the public
field contract). Importing a name from here still works for one release and emits a ``DeprecationWarning``."""
from __future__ import annotations

import warnings
from typing import Any

from . import evaluation

_RENAMED = {
    "FieldConstants": "SampleConstants",
    "FieldFunction": "PhiAndGradient",
    "_reference": "reference_phi_and_grad",
    "_reference_hvp": "reference_hessian_vector",
}
_KEPT = ("LeafIndex", "make_constants", "phi_and_grad", "hessian_vector")


def __getattr__(name: str) -> Any:
    if name in _RENAMED or name in _KEPT:
        new = _RENAMED.get(name, name)
        warnings.warn(
            f"torch_manifold.gp.field.{name} is deprecated; use torch_manifold.gp.evaluation.{new}",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(evaluation, new)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
