"""Projection onto a field's manifold as an ``nn.Module`` layer."""
from __future__ import annotations

import torch
from torch import nn

from ..errors import ManifoldError
from ..field import Field, check_field
from ..tasks.base import TaskMap
from ..validation import check_positive
from .compat import renamed_argument, renamed_attribute
from .iterate import ProjectionResult, project
from .status import CollisionTest
from .step import check_method

Tensor = torch.Tensor


class ManifoldProjection(nn.Module):
    """Projection onto a field's manifold as a layer: ``forward(q: (B, n)) -> (B, n)``.

    Holds the field (as a submodule when it is an ``nn.Module``, so ``.to()`` moves it) and the
    projection settings of :func:`~torch_manifold.projection.project`. Without refinement the output is
    differentiable in ``q`` (and in the field's parameters), so it can sit inside a torch optimiser or
    planner; :meth:`result` returns the whole :class:`ProjectionResult` (flags and statuses).

    Args:
        field: a fitted field.
        max_steps, method, tol, max_step_length, task_tol, collision: as in :func:`project` (``steps=`` and
            ``max_step=`` are deprecated names).
        task, target, refine: optional exact refinement (not differentiable; ``forward`` then returns
            exact solutions with gradients cut).
    """

    def __init__(
        self,
        field: Field,
        max_steps: int = 1,
        method: str = "auto",
        tol: float = 1e-6,
        max_step_length: float | None = None,
        task: TaskMap | None = None,
        target: Tensor | None = None,
        refine: bool = False,
        task_tol: float = 1e-6,
        collision: CollisionTest | None = None,
        *,
        steps: int | None = None,
        max_step: float | None = None,
    ) -> None:
        super().__init__()
        self.n = check_field(field)
        self.field = field
        self.max_steps = int(renamed_argument(steps, max_steps, 1, "steps", "max_steps", "ManifoldProjection"))
        self.method = check_method(method)
        self.tol = check_positive(tol, "tol")
        self.task_tol = check_positive(task_tol, "task_tol")
        self.max_step_length = renamed_argument(max_step, max_step_length, None, "max_step", "max_step_length",
                                                "ManifoldProjection")
        if (task is None) != (target is None):
            raise ManifoldError("task and target must be given together")
        if refine and task is None:
            raise ManifoldError("refine=True needs task=... and target=...")
        self.task = task
        self.refine = bool(refine)
        self.collision = collision
        self.target: Tensor | None
        if task is not None and target is not None:
            self.register_buffer("target", task.check_target(target))
        else:
            self.target = None

    @property
    def steps(self) -> int:
        """Deprecated name of :attr:`max_steps`."""
        renamed_attribute("ManifoldProjection", "steps", "max_steps")
        return self.max_steps

    def result(self, q: Tensor) -> ProjectionResult:
        """The full :class:`ProjectionResult` of projecting ``q: (B, n)`` with this layer's settings."""
        return project(
            self.field, q, max_steps=self.max_steps, task=self.task, target=self.target, refine=self.refine,
            method=self.method, tol=self.tol, max_step_length=self.max_step_length, task_tol=self.task_tol,
            collision=self.collision,
        )

    def forward(self, q: Tensor) -> Tensor:
        return self.result(q).q

    def extra_repr(self) -> str:
        return f"n={self.n}, max_steps={self.max_steps}, method={self.method!r}, refine={self.refine}"
