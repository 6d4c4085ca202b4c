"""The library's own exceptions and warnings.

Every check that torch-manifold makes on its input raises a :class:`ManifoldError` (a ``ValueError``) or one
of its subclasses, with a message that names the argument and the problem, so callers can catch the
library's refusals apart from errors raised inside torch:

* :class:`ManifoldError` - bad value, shape, dtype or combination of arguments (``ValueError``);
* :class:`ManifoldTypeError` - an argument of the wrong type (also a ``TypeError``);
* :class:`UnreachableTargetError` - no seed reached a target (the message names the best residual);
* :class:`NotFittedError` - a model queried before it was fitted (also a ``RuntimeError``);
* :class:`BudgetExceededError` - a sampling budget ran out with ``on_budget="raise"`` (also a ``RuntimeError``);
* :class:`CollisionError` - bad collision input or a collision checker's bad answer (re-exported by
  :mod:`torch_manifold.collision`);
* :class:`ManifoldWarning` - a run that finished but whose result needs a look (a ``RuntimeWarning``).
"""
from __future__ import annotations


class ManifoldError(ValueError):
    """Base class of the library's own input checks."""


class ManifoldTypeError(ManifoldError, TypeError):
    """An argument of the wrong type (a ``TypeError`` too)."""


class UnreachableTargetError(ManifoldError):
    """No seed reached the target within the tolerance."""


class NotFittedError(ManifoldError, RuntimeError):
    """A model was queried before it was fitted (a ``RuntimeError`` too)."""


class BudgetExceededError(ManifoldError, RuntimeError):
    """A sampling budget ran out and the caller asked for an error (a ``RuntimeError`` too)."""


class CollisionError(ManifoldError):
    """Bad collision input (a shape with a non-positive radius, NaN centres, an unknown link, ...) or a collision
    checker's unusable answer (a NaN signed distance)."""


class ManifoldWarning(RuntimeWarning):
    """A result that finished but deserves a look (degenerate sampling, clipped rows, ...)."""


__all__ = [
    "ManifoldError",
    "ManifoldTypeError",
    "UnreachableTargetError",
    "NotFittedError",
    "BudgetExceededError",
    "CollisionError",
    "ManifoldWarning",
]
