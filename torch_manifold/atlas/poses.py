"""From an atlas pose (a position and an orientation) to the task's target, and a task's fingerprint.

* A :class:`~torch_manifold.ChainTask` of a kind with an orientation (``pose``, ``orientation``, ``axis``,
  ``position+axis``) takes ``task.pose_target(position (3,), R (3, 3))``; its positions are 3-D.
* Any other task (``ChainTask`` of kind ``position``, :class:`~torch_manifold.PlanarArm`, a ``FunctionTask``) is a
  position task: the target *is* the position, ``D = task.value_dim`` (2 for the planar arm), one orientation.
* :func:`task_fingerprint`: a JSON-able description of the task (class, ``repr``, sizes and a SHA-256 of its
  buffers and parameters), what a resumed build compares.
"""
from __future__ import annotations

import hashlib

import numpy as np
import torch

from ..errors import ManifoldTypeError
from ..tasks.base import TaskMap

Tensor = torch.Tensor


def needs_orientation(task: TaskMap) -> bool:
    """Whether the task's target includes an orientation (see the module docstring)."""
    return hasattr(task, "pose_target") and getattr(task, "kind", "position") != "position"


def position_dim(task: TaskMap) -> int:
    """``D``, the length of an atlas position for this task (3 with an orientation, else ``task.value_dim``)."""
    return 3 if needs_orientation(task) else int(task.value_dim)


def targets_of(task: TaskMap, positions: np.ndarray, orientations: np.ndarray) -> Tensor:
    """``(P, O, value_dim)`` targets, in the task's dtype, of ``positions (P, D)`` x ``orientations (O, 3, 3)``."""
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    P, O = positions.shape[0], orientations.shape[0]
    pos = torch.as_tensor(positions, dtype=task.dtype)
    if not needs_orientation(task):
        return pos[:, None, :].expand(P, O, pos.shape[-1]).clone()
    rot = torch.as_tensor(orientations, dtype=task.dtype)
    p = pos[:, None, :].expand(P, O, 3).reshape(-1, 3)
    R = rot[None].expand(P, O, 3, 3).reshape(-1, 3, 3)
    return task.pose_target(p, R).reshape(P, O, -1).cpu()  # type: ignore[operator]


def task_fingerprint(task: TaskMap) -> dict:
    """JSON-able identity of a task: class, ``repr``, ``n``, ``m``, ``value_dim`` and a hash of its tensors."""
    digest = hashlib.sha256()
    for name, tensor in sorted(task.state_dict().items()):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(tensor.detach().cpu().double().numpy()).tobytes())
    for name in ("lower", "upper", "periodic"):
        value = getattr(task, name, None)
        if isinstance(value, Tensor):
            digest.update(np.ascontiguousarray(value.detach().cpu().double().numpy()).tobytes())
    return {"class": type(task).__name__, "repr": " ".join(repr(task).split()), "n": int(task.n),
            "m": int(task.m), "value_dim": int(task.value_dim), "tensors_sha256": digest.hexdigest()}


def rotation_to_quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """``(..., 3, 3) -> (..., 4)`` unit quaternions ``(x, y, z, w)``, ``w >= 0`` (ROS order, for the HDF5 export)."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, M in enumerate(flat):
        t = np.trace(M)
        if t > 0:
            s = 2.0 * np.sqrt(1.0 + t)
            out[k] = [(M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s, 0.25 * s]
        else:
            i = int(np.argmax(np.diag(M)))
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(max(1.0 + M[i, i] - M[j, j] - M[l, l], 1e-300))
            v = np.empty(4)
            v[i] = 0.25 * s
            v[j] = (M[j, i] + M[i, j]) / s
            v[l] = (M[l, i] + M[i, l]) / s
            v[3] = (M[l, j] - M[j, l]) / s
            out[k] = v
    out *= np.where(out[:, 3:4] < 0, -1.0, 1.0)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out.reshape(R.shape[:-2] + (4,))


__all__ = ["needs_orientation", "position_dim", "targets_of", "task_fingerprint", "rotation_to_quaternion_xyzw"]
