"""Solvers for task equations ``f(q) = p*``: the one least-squares loop and its linear-algebra kernels.

* :func:`solve` - batched damped Gauss-Newton / Levenberg-Marquardt with a pluggable acceptance rule
  (``"freeze"``, ``"halving"``, ``"crossing"``), used by the initial search, random IK, refinement, the
  frontier projection and the tracer's corrector;
* :class:`DampedStep` - the displacement of one iteration (damping, damping floor, step cap, gain);
* :class:`LimitAware` (:mod:`.limits`) - a task's ``linearize`` with joints held at an enforced limit dropped from
  the step (projected Gauss-Newton, with ``wrap=space.constrain``);
* :mod:`.linalg` - damped steps, null-space bases and the tracer's sign-continuous null direction.
"""
from .least_squares import RULES, DampedStep, FinishedInGroups, SolveResult, solve
from .limits import LimitAware, limit_aware
from .linalg import canonical_null_direction, clamp_norm, damped_step, null_basis, null_direction

__all__ = [
    "solve",
    "DampedStep",
    "LimitAware",
    "limit_aware",
    "FinishedInGroups",
    "SolveResult",
    "RULES",
    "damped_step",
    "clamp_norm",
    "null_basis",
    "null_direction",
    "canonical_null_direction",
]
