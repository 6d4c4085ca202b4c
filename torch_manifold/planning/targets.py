"""Task values between the targets of a family: what a task path holds between its layers.

For a family ``p_0 .. p_{T-1}`` the value at a path parameter ``s`` in ``[k, k + 1]`` is
``normalize((1 - u) p_k + u p_{k+1})`` with ``u = s - k``: the task's own target normalisation
(:meth:`~torch_manifold.TaskMap.check_target`) applied to the straight interpolation. For a
``ChainTask`` of kind ``"pose"`` that is the position on the straight segment and the orientation on
the shortest great-circle arc between the two quaternions (a normalised lerp: the same arc as slerp,
traversed at a slightly uneven speed); the quaternions of the family are first put in one hemisphere
(``q`` and ``-q`` are the same rotation) so the arc is the short one. Kind ``"orientation"`` likewise,
directions (kinds ``"axis"``, ``"position+axis"``) on their great circle; each kind's chart is its
:meth:`~torch_manifold.tasks.kinds.EndKind.align_family`; any other task: the straight interpolation.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

Tensor = torch.Tensor


def align_family(task, targets: Tensor) -> Tensor:
    """``targets: (T, value_dim)`` in one chart of the task's kind (each quaternion in the hemisphere of the one
    before: the same rotations; :meth:`~torch_manifold.tasks.kinds.EndKind.align_family`); unchanged for tasks
    without a kind."""
    kind = getattr(task, "end_kind", None)
    if kind is None or targets.shape[0] < 2 or task.value_dim != kind.value_dim:
        return targets
    return kind.align_family(targets)


def family_interpolator(task, targets: Tensor) -> Callable[[Tensor], Tensor]:
    """``target_at(s: (P,)) -> (P, value_dim)``: the held value at path parameters ``s`` in ``[0, T - 1]``
    (module docstring); ``targets: (T, value_dim)`` already checked and aligned (:func:`align_family`)."""
    T = targets.shape[0]
    table = targets.detach().numpy() if _plain_cpu(targets) else None

    def target_at(s: Tensor) -> Tensor:
        if T == 1:
            return targets.expand(s.shape[0], -1)
        if table is not None and _plain_cpu(s):
            raw = torch.from_numpy(lerp_rows(table, s.numpy()))
        else:
            raw = lerp_rows_torch(targets, s)
        return task.check_target(raw)

    return target_at


def lerp_rows_torch(table: Tensor, s: Tensor) -> Tensor:
    """``(1 - u) table[k] + u table[k + 1]`` with ``k = floor(s)``, ``u = s - k`` (``s`` clamped to ``[0, T - 1]``,
    the last segment ``k = T - 2`` holding ``s = T - 1``): ``(P, value_dim)`` of ``table: (T >= 2, value_dim)``,
    ``s: (P,)``. :func:`lerp_rows` is its numpy twin (bitwise the same: every operation is one correctly rounded
    float operation in both)."""
    T = table.shape[0]
    s = s.to(table.dtype).clamp(0, T - 1)
    k = torch.floor(s).long().clamp(max=T - 2)
    u = (s - k.to(s.dtype)).unsqueeze(-1)
    return (1 - u) * table[k] + u * table[k + 1]


def lerp_rows(table: np.ndarray, s: np.ndarray) -> np.ndarray:
    """:func:`lerp_rows_torch` on float arrays (a fraction of its cost on a few dozen rows: about 15 torch calls at
    several microseconds each, against one microsecond per numpy call)."""
    T = table.shape[0]
    s = np.clip(s.astype(table.dtype, copy=False), 0, T - 1)
    k = np.minimum(np.floor(s), T - 2)
    u = (s - k)[:, None]
    ki = k.astype(np.int64)
    return (1 - u) * table[ki] + u * table[ki + 1]


def _plain_cpu(t: Tensor) -> bool:
    return t.device.type == "cpu" and not t.requires_grad
