"""Forward kinematics and the geometric Jacobian of a serial chain in a few batched tensor ops.

Every joint's local transform is built at once (Rodrigues' formula as two fused multiply-adds
on precomputed matrices), then composed by ``k - 1`` batched matmuls; the Jacobian columns
``z_j x (p_e - p_j)`` / ``z_j`` come out of one stacked matmul and one cross product. All ops are
out of place, so ``torch.func.vmap``, double backward and CUDA work, and all constants are
buffers that follow ``.to(device, dtype)``.
"""
from __future__ import annotations

import os

import numpy as np
import torch
from torch import nn

from .spec import ChainSpec

Tensor = torch.Tensor


def _skew(a: np.ndarray) -> np.ndarray:
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _z_to(a: np.ndarray) -> np.ndarray:
    """A rotation ``Q (3, 3)`` with ``Q e_z = a`` for a unit vector ``a`` (identity for ``a = e_z``)."""
    ez = np.array([0.0, 0.0, 1.0])
    c = float(ez @ a)
    if c > 1 - 1e-15:
        return np.eye(3)
    if c < -1 + 1e-15:
        return np.diag([1.0, -1.0, -1.0])
    K = _skew(np.cross(ez, a))
    return np.eye(3) + K + K @ K / (1 + c)


def _homogeneous(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


class CompiledChain(nn.Module):
    """A serial chain ``base_link -> end_link`` compiled into tensors.

    Build it with :meth:`from_urdf` (exact float64 origins) or :meth:`from_pk`
    (a pytorch-kinematics chain), or from a :class:`ChainSpec`.

    Each joint frame is re-expressed with its z axis along the joint axis (``O'_j = Q_{j-1}^T O_j
    Q_j`` with ``Q_j e_z = a_j``), so a joint's motion is ``Rz(t)`` or ``Tz(t)`` and its world
    axis and origin are columns 2 and 3 of its world frame. Then every local transform is
    ``O'_j Rz(t)``, linear in ``(sin t, cos t, t)``: all of them come out of one ``addmm``
    ``(B, 3k) @ (3k, 16k)`` followed by ``k - 1`` batched ``(4, 4)`` matmuls.

    Attributes: ``n`` (variables, the columns of ``q``), ``num_joints`` (moving joints),
    ``joint_names``, ``variable_names``, ``base_link``, ``end_link``, buffers ``lower``,
    ``upper`` ``(n,)`` and ``periodic`` ``(n,)`` bool.
    """

    def __init__(self, spec: ChainSpec, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        self.spec = spec
        self.base_link, self.end_link = spec.base_link, spec.end_link
        self.joint_names = list(spec.joint_names)
        self.variable_names = list(spec.variable_names)
        k = len(spec.joint_names)
        rev = np.array([t == "revolute" for t in spec.joint_types])
        has_prismatic = bool((~rev).any())
        # coefficient rows: sin(t) for joint j is row j, cos(t) row k + j, t row 2k + j
        rows = 3 if has_prismatic else 2
        weight = np.zeros((rows * k, k, 4, 4))
        const = np.zeros((k, 4, 4))
        Q_prev = np.eye(4)
        for j in range(k):
            Q = _homogeneous(_z_to(spec.axes[j]))
            O = Q_prev.T @ spec.origins[j] @ Q  # origin with z along the joint axis
            if rev[j]:
                # O Rz(t) = O diag(0, 0, 1, 1) + cos(t) O [e_x e_x^T + e_y e_y^T] + sin(t) O [e_y e_x^T - e_x e_y^T]
                const[j][:, 2:] = O[:, 2:]
                weight[k + j, j][:, :2] = O[:, :2]
                weight[j, j][:, 0] = O[:, 1]
                weight[j, j][:, 1] = -O[:, 0]
            else:
                const[j] = O
                weight[2 * k + j, j][:, 3] = O[:, 2]
            Q_prev = Q
        tail = Q_prev.T @ spec.tail
        select = np.zeros((k, spec.n))
        select[np.arange(k), spec.variable] = spec.multiplier

        def buf(name: str, value: np.ndarray, as_dtype: torch.dtype = dtype) -> None:
            self.register_buffer(name, torch.as_tensor(np.ascontiguousarray(value), dtype=as_dtype))

        buf("_const", const.reshape(16 * k))
        buf("_weight", weight.reshape(rows * k, 16 * k))
        buf("_tail", tail)
        buf("_revolute", rev[:, None], torch.bool)
        buf("_variable", spec.variable, torch.long)
        buf("_multiplier", spec.multiplier)
        buf("_offset", spec.offset)
        buf("_select", select)  # d theta / d q: (k, n)
        buf("lower", spec.lower)
        buf("upper", spec.upper)
        buf("periodic", spec.periodic, torch.bool)
        self._k = k
        self._has_prismatic = has_prismatic
        self._direct = spec.is_direct
        self._tail_is_identity = bool(np.array_equal(tail, np.eye(4)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, path_or_string: str | os.PathLike, end_link: str, base_link: str | None = None,
                  dtype: torch.dtype = torch.float64) -> "CompiledChain":
        """Compile ``base_link -> end_link`` of a URDF path or XML string (float64-exact origins)."""
        from .urdf_source import spec_from_urdf

        return cls(spec_from_urdf(path_or_string, end_link, base_link), dtype=dtype)

    @classmethod
    def from_pk(cls, chain, end_link: str | None = None, base_link: str | None = None,
                dtype: torch.dtype = torch.float64) -> "CompiledChain":
        """Compile a pytorch-kinematics ``SerialChain`` (or a ``Chain`` plus ``end_link``)."""
        from .pk_source import spec_from_pk

        return cls(spec_from_pk(chain, end_link, base_link), dtype=dtype)

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of independent joint variables (columns of ``q``)."""
        return len(self.variable_names)

    @property
    def num_joints(self) -> int:
        """Number of moving joints along the chain (``> n`` when mimic joints share a variable)."""
        return len(self.joint_names)

    @property
    def dtype(self) -> torch.dtype:
        return self._const.dtype

    # ------------------------------------------------------------------ kinematics
    def _local(self, q: Tensor) -> Tensor:
        """Joint-local transforms ``(B, k, 4, 4)`` of ``q: (B, n)``."""
        if self._direct:
            theta = q
        else:
            theta = torch.addcmul(self._offset, q.index_select(-1, self._variable), self._multiplier)
        parts = (torch.sin(theta), torch.cos(theta), theta) if self._has_prismatic else (torch.sin(theta), torch.cos(theta))
        return torch.addmm(self._const, torch.cat(parts, -1), self._weight).view(-1, self._k, 4, 4)

    def _prefix(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """World transforms of every joint frame after its motion ``(B, k, 4, 4)`` and of the end link ``(B, 4, 4)``."""
        local = self._local(q).unbind(-3)
        frames = [local[0]]
        for L in local[1:]:
            frames.append(frames[-1] @ L)
        end = frames[-1] if self._tail_is_identity else frames[-1] @ self._tail
        return torch.stack(frames, -3), end

    def forward_kinematics(self, q: Tensor) -> Tensor:
        """End-link pose in the base-link frame: ``q: (B, n)`` -> ``(B, 4, 4)``."""
        local = self._local(q).unbind(-3)
        T = local[0]
        for L in local[1:]:
            T = T @ L
        return T if self._tail_is_identity else T @ self._tail

    def forward(self, q: Tensor) -> Tensor:
        """Same as :meth:`forward_kinematics`."""
        return self.forward_kinematics(q)

    def joint_frames(self, q: Tensor) -> Tensor:
        """World transforms ``(B, k + 2, 4, 4)`` of the base, each moving joint (z along its axis) and the end link (for drawing)."""
        frames, end = self._prefix(q)
        base = torch.eye(4, dtype=frames.dtype, device=frames.device).expand(frames.shape[0], 1, 4, 4)
        return torch.cat((base, frames, end.unsqueeze(-3)), -3)

    def fk_and_jacobian(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """End pose ``(B, 4, 4)`` and world-frame geometric Jacobian ``(B, 6, n)`` (rows: linear, angular).

        Columns: revolute ``[z_j x (p_e - p_j); z_j]``, prismatic ``[z_j; 0]``; mimic joints add
        ``multiplier *`` their column to their master variable's column.
        """
        frames, end = self._prefix(q)
        z, p = frames[..., :3, 2], frames[..., :3, 3]  # world joint axes and origins (B, k, 3)
        lin = torch.linalg.cross(z, end[..., None, :3, 3] - p)
        if self._has_prismatic:
            lin = torch.where(self._revolute, lin, z)
            z = z * self._revolute
        J = torch.cat((lin, z), -1).transpose(-1, -2)  # (B, 6, k)
        if not self._direct:
            J = J @ self._select
        return end, J

    def extra_repr(self) -> str:
        return f"{self.base_link!r} -> {self.end_link!r}, n={self.n}, joints={self.joint_names}"
