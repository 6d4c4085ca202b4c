"""Solvers for task equations ``f(q) = p*``: the one least-squares loop and its linear-algebra kernels.

* :func:`solve` - batched damped Gauss-Newton / Levenberg-Marquardt with a pluggable acceptance rule
  (``"freeze"``, ``"halving"``, ``"crossing"``), used by the initial search, random IK, refinement, the
  frontier projection and the tracer's corrector;
* :class:`DampedStep` - the displacement of one iteration (damping, damping floor, step cap, gain);
* :mod:`.linalg` - damped steps, null-space bases and the tracer's bordered null-direction solve.
"""
from .least_squares import RULES, DampedStep, SolveResult, solve
from .linalg import clamp_norm, damped_step, null_basis, step_and_null_direction, step_and_null_direction_svd

__all__ = [
    "solve",
    "DampedStep",
    "SolveResult",
    "RULES",
    "damped_step",
    "clamp_norm",
    "null_basis",
    "step_and_null_direction",
    "step_and_null_direction_svd",
]
