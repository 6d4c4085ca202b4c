"""Manipulability criteria of the task Jacobian: Yoshikawa's volume and the inverse condition number.

* :class:`Manipulability`: ``sqrt(det(J J^T))`` (TRAC-IK's ``Manip1``), the volume of the velocity ellipsoid;
* :class:`InverseCondition`: ``sigma_min / sigma_max`` (TRAC-IK's ``Manip2``), in ``[0, 1]``, 1 isotropic.

``J`` is the task Jacobian (:func:`~torch_manifold.redundancy.jacobian.task_jacobian`), optionally some of its rows
(``rows=(0, 1, 2)``: the translational part of a pose task), or the geometric Jacobian ``(6, k)`` of another link
of a :class:`~torch_manifold.ChainTask`'s URDF (``link=``, over the ``k`` task joints that move it; with ``k < 6``
the volume is ``sqrt(det(J^T J))``).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..errors import ManifoldError
from ..tasks.base import TaskMap
from .chain_hessian import ChainJacobian, inverse_condition_and_gradient, manipulability_and_gradient, plain
from .criterion import Criterion
from .jacobian import check_rows, check_task, select_rows, task_jacobian

Tensor = torch.Tensor


class _LinkJacobian(torch.nn.Module):
    """Geometric Jacobian ``(B, 6, k)`` of ``link`` over the task joints of its chain (a ChainTask's URDF)."""

    def __init__(self, task: TaskMap, link: str) -> None:
        super().__init__()
        from ..tasks import ChainTask

        path = getattr(task, "urdf_path", None)
        if not isinstance(task, ChainTask) or path is None:
            raise ManifoldError("link= needs a ChainTask built from a URDF file (task.urdf_path)")
        self.link_task = ChainTask.from_urdf(path, end_link=link, kind="pose", base_link=task.base_link,
                                             dtype=task.dtype, backend="torch").to(task.device)
        names = list(task.joint_names)
        missing = [j for j in self.link_task.joint_names if j not in names]
        if missing:
            raise ManifoldError(f"link {link!r} moves joints {missing} that are not the task's")
        self.columns = [names.index(j) for j in self.link_task.joint_names]

    def forward(self, q: Tensor) -> Tensor:
        return task_jacobian(self.link_task, q[:, self.columns])


class _JacobianCriterion(Criterion):
    """Shared setup: the task, the rows or link, and ``J(q)``."""

    def __init__(self, task: TaskMap, rows: Sequence[int] | None = None, link: str | None = None) -> None:
        super().__init__()
        self.task = check_task(task, type(self).__name__)
        if rows is not None and link is not None:
            raise ManifoldError(f"{type(self).__name__}: pass rows= or link=, not both")
        self.rows = check_rows(rows, task.m, type(self).__name__)
        self.link = None if link is None else _LinkJacobian(task, link)
        self.fast = ChainJacobian(task, self.rows) if link is None and ChainJacobian.supports(task) else None

    def _closed_form(self, J, H):  # pragma: no cover - subclasses define it
        raise NotImplementedError

    def _fast_ok(self, q: Tensor) -> bool:
        return self.fast is not None and plain(q) and q.dim() == 2 and q.shape[-1] == self.task.n

    def value_and_gradient(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Value and gradient; on a revolute ChainTask's CPU float64 rows from the closed-form Jacobian
        derivative (:mod:`.chain_hessian`), elsewhere by autograd."""
        if not self._fast_ok(q.detach()):
            return super().value_and_gradient(q)
        assert self.fast is not None
        v, g = self._closed_form(*self.fast.jacobian_and_derivative(q.detach().numpy()))
        return torch.from_numpy(v), torch.from_numpy(g)

    def jacobian(self, q: Tensor) -> Tensor:
        """``J (B, r, c)`` at ``q: (B, n)``, differentiable."""
        q = q.to(self.task.dtype)
        return self.link(q) if self.link is not None else select_rows(task_jacobian(self.task, q), self.rows)


class Manipulability(_JacobianCriterion):
    """Yoshikawa's manipulability ``sqrt(det(J J^T))`` (``sqrt(det(J^T J))`` for a tall ``J``): ``q (B, n) -> (B,)``.

    Args:
        task: the task map whose Jacobian is measured.
        rows: only these residual rows (e.g. ``(0, 1, 2)``, the position rows of a pose task).
        link: instead, the geometric Jacobian of this link of the task's URDF.
    """

    def _closed_form(self, J, H):
        return manipulability_and_gradient(J, H)

    def forward(self, q: Tensor) -> Tensor:
        if self._fast_ok(q):
            assert self.fast is not None
            J_np = self.fast.jacobian(q.numpy())
            return torch.from_numpy(np.sqrt(np.clip(np.linalg.det(J_np @ np.swapaxes(J_np, 1, 2)), 0.0, None)))
        J = self.jacobian(q)
        G = J @ J.mT if J.shape[-2] <= J.shape[-1] else J.mT @ J
        return torch.linalg.det(G).clamp_min(0.0).sqrt()


class InverseCondition(_JacobianCriterion):
    """``sigma_min(J) / sigma_max(J)`` in ``[0, 1]``: ``q (B, n) -> (B,)``. Arguments as :class:`Manipulability`."""

    def _closed_form(self, J, H):
        return inverse_condition_and_gradient(J, H)

    def forward(self, q: Tensor) -> Tensor:
        if self._fast_ok(q):
            assert self.fast is not None
            s_np = np.linalg.svd(self.fast.jacobian(q.numpy()), compute_uv=False)
            return torch.from_numpy(s_np[:, -1] / s_np[:, 0])
        s = torch.linalg.svdvals(self.jacobian(q))
        return s[..., -1] / s[..., 0].clamp_min(torch.finfo(s.dtype).tiny)
