"""Joint-limit margin: how far the nearest joint is from its limit, each joint measured in its own range."""
from __future__ import annotations

import torch

from ..errors import ManifoldError
from ..space import resolve_space
from ..tasks.base import TaskMap
from ..validation import check_positive
from .criterion import Criterion
from .jacobian import check_task

Tensor = torch.Tensor


class JointLimitMargin(Criterion):
    """``min_j min(q_j - lower_j, upper_j - q_j) / (upper_j - lower_j)`` over the limited joints: ``(B, n) -> (B,)``.

    0 at a limit, 0.5 at the middle of every range. Joints without limits are ignored: those whose limits are not
    finite, and periodic joints whose range is a full turn (the rule of :mod:`torch_manifold.space` with
    ``respect_limits=True``).

    Args:
        task: whose ``lower`` / ``upper`` / ``periodic`` define the limits (read at construction).
        smooth: ``None`` the hard minimum; a temperature ``t > 0`` the soft minimum ``-t log sum exp(-m_j / t)``
            (smooth everywhere, at most the hard minimum; for gradient ascent on manifolds of more than one dimension,
            where the hard minimum has ridges).

    Raises:
        ManifoldError: the task has no limited joint.
    """

    index: Tensor
    lower: Tensor
    upper: Tensor

    def __init__(self, task: TaskMap, smooth: float | None = None) -> None:
        super().__init__()
        check_task(task, "JointLimitMargin")
        space = resolve_space(task, None, True)
        if space.limited is None:
            raise ManifoldError("JointLimitMargin: the task has no limited joint (every joint is unlimited or a "
                                "full-turn periodic joint)")
        idx = space.limited.nonzero()[:, 0]
        self.register_buffer("index", idx)
        self.register_buffer("lower", task.lower[idx].clone())
        self.register_buffer("upper", task.upper[idx].clone())
        self.smooth = None if smooth is None else check_positive(smooth, "smooth")

    def margins(self, q: Tensor) -> Tensor:
        """``(B, L)`` scaled margins of the limited joints."""
        x = q[:, self.index].to(self.lower.dtype)
        span = self.upper - self.lower
        return torch.minimum(x - self.lower, self.upper - x) / span

    def forward(self, q: Tensor) -> Tensor:
        m = self.margins(q)
        if self.smooth is None:
            return m.amin(-1)
        t = self.smooth
        return -t * torch.logsumexp(-m / t, -1)
