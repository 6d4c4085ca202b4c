"""The end-link task kinds of :class:`~torch_manifold.tasks.ChainTask`, one module per kind (the base and the
registry: :mod:`.base`).

==================  =====================================  ====  ===================================
kind                value                                  m     residual
==================  =====================================  ====  ===================================
``position``        ``p (3)``                              3     ``p(q) - p*``
``orientation``     quaternion ``(w, x, y, z)`` (4)        3     ``log(R(q) R*^T)`` (world frame)
``pose``            ``p`` and quaternion (7)               6     both of the above
``axis``            world tool axis ``a = R(q) u`` (3)     2     axis-alignment error
``position+axis``   ``p`` and ``a`` (6)                    5     position error and axis error
==================  =====================================  ====  ===================================

and any further kind a module of this package registers. Every module here is imported when the package is
(the five above first, the others in name order), so a new kind is one file: a subclass of
:class:`~.base.EndKind` decorated with :func:`~.base.register_kind`. :data:`KINDS` maps every registered name to
its kind; :func:`resolve_kind` turns ``ChainTask(kind=...)`` into one (an unknown name raises
:class:`~torch_manifold.errors.ManifoldError` naming the known ones).
"""
from __future__ import annotations

import importlib
import pkgutil

from .base import (
    REGISTRY,
    TOOL_AXES,
    ArrayForm,
    CompiledFlags,
    EndKind,
    any_true,
    register_kind,
    resolve_kind,
    tool_axis_vector,
)

_BUILT_IN = ("position", "orientation", "pose", "axis", "position_axis")


def _import_kinds() -> None:
    """Import the kind modules of this package: the built-in ones in table order, then the rest by name."""
    others = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _BUILT_IN and m.name != "base")
    for module in (*_BUILT_IN, *others):
        importlib.import_module(f"{__name__}.{module}")


_import_kinds()

KINDS = REGISTRY
"""Every registered kind by name (:data:`.base.REGISTRY`)."""

__all__ = ["KINDS", "TOOL_AXES", "ArrayForm", "CompiledFlags", "EndKind", "any_true", "register_kind",
           "resolve_kind", "tool_axis_vector"]
