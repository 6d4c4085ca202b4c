"""Joint limits inside the solver loop: Jacobian columns of joints held at an enforced limit removed.

Projected Gauss-Newton clips every iterate into the enforced limits (``JointSpace.constrain``); a joint that sits
on its limit while the step keeps pushing it outwards would make the loop crawl along the bound, stepping into the
clip again and again. :class:`LimitAware` wraps a task's ``linearize`` so that such a joint drops out of the step
and the other joints correct instead. Every solver entry point that enforces limits (refinement, projection, the
planners' densification) runs :func:`~torch_manifold.solvers.solve` on it with ``wrap=space.constrain``.
"""
from __future__ import annotations

from typing import Any

from ..arrays import Array
from ..space import JointSpace
from .linalg import damped_step
from .rows import NEWTON_FLOOR

Tensor = Array  # torch tensors or numpy arrays (torch_manifold.arrays)


class LimitAware:
    """``linearize`` of a task (or :class:`~torch_manifold.arrays.Kernel`) with the Jacobian columns of joints held at
    an enforced limit removed.

    A joint counts as held when it sits on its limit and the full minimum-norm step would push it further
    out; the solver then corrects with the other joints instead of stepping into the clip again (projected
    Gauss-Newton would otherwise crawl along the bound). ``space`` must enforce limits and be in the arrays
    ``task`` takes (:meth:`JointSpace.for_arrays`).

    ``linearize(q (B, n), target (1 or B, value_dim)) -> (r (B, m), J (B, m, n))``. On a compiled kernel the solve
    loop applies the same rule inside its machine code (:mod:`.compiled_solve`).
    """

    def __init__(self, task: Any, space: JointSpace) -> None:
        self.task, self.space = task, space

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        r, J = self.task.linearize(q, target)
        sp = self.space
        at_lo, at_hi = q <= sp.lower, q >= sp.upper
        if not bool((at_lo | at_hi).any()):
            return r, J
        dq = damped_step(J, r, 0.0, NEWTON_FLOOR)  # the undamped Newton step, DampedStep(damping=0.0)
        held = (at_lo & (dq < 0)) | (at_hi & (dq > 0))
        return r, sp.xp.where(held[:, None, :], 0.0, J)


def limit_aware(task: Any, space: JointSpace) -> Any:
    """``task`` wrapped in :class:`LimitAware` when ``space`` enforces limits, else ``task`` itself."""
    return LimitAware(task, space) if space.enforces_limits else task
