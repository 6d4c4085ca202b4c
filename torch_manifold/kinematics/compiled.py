"""Forward kinematics and the geometric Jacobian of a serial chain in a few batched tensor ops.

Every joint's local transform is built at once (Rodrigues' formula as two fused multiply-adds
on precomputed matrices), then composed by ``k - 1`` batched matmuls; the Jacobian columns
``z_j x (p_e - p_j)`` / ``z_j`` come out of one stacked matmul and one cross product. All ops are
out of place, so ``torch.func.vmap``, double backward and CUDA work, and all constants are
buffers that follow ``.to(device, dtype)``.
"""
from __future__ import annotations

import os
from pathlib import Path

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


def local_transform_terms(spec: ChainSpec, revolute: np.ndarray) -> tuple[np.ndarray, ...]:
    """``local_j = const_j + [sin t, cos t(, t)] @ weight_j`` for every joint, as arrays.

    Returns ``block (rows k, 16 k)`` (every joint's weights on the block diagonal, ``rows = 2``, or
    3 with a prismatic joint), ``const (k, 4, 4)``, the re-expressed origins ``O'_j (k, 4, 4)`` and
    the tail ``(4, 4)``.
    """
    k = len(spec.joint_names)
    rows = 2 if revolute.all() else 3
    weight = np.zeros((k, rows, 4, 4))
    const = np.zeros((k, 4, 4))
    origins = np.zeros((k, 4, 4))
    Q_prev = np.eye(4)
    for j in range(k):
        Q = _homogeneous(_z_to(spec.axes[j]))
        O = Q_prev.T @ spec.origins[j] @ Q  # origin with z along the joint axis
        origins[j] = O
        if revolute[j]:
            # O Rz(t) = O diag(0, 0, 1, 1) + cos(t) O [e_x e_x^T + e_y e_y^T] + sin(t) O [e_y e_x^T - e_x e_y^T]
            const[j][:, 2:] = O[:, 2:]
            weight[j, 1][:, :2] = O[:, :2]
            weight[j, 0][:, 0] = O[:, 1]
            weight[j, 0][:, 1] = -O[:, 0]
        else:
            const[j] = O
            weight[j, 2][:, 3] = O[:, 2]
        Q_prev = Q
    block = np.zeros((rows, k, k, 16))  # [part, joint, joint', entry]: nonzero for joint == joint'
    block[:, np.arange(k), np.arange(k)] = weight.reshape(k, rows, 16).transpose(1, 0, 2)
    return block.reshape(rows * k, k * 16), const, origins, Q_prev.T @ spec.tail


WIDE_BATCH = 512
"""From this batch size on, :class:`CompiledChain` uses the batch-last path (see its docstring)."""


class CompiledChain(nn.Module):
    """A serial chain ``base_link -> end_link`` compiled into tensors.

    Build it with :meth:`from_urdf` (exact float64 origins) or :meth:`from_pk`
    (a pytorch-kinematics chain), or from a :class:`ChainSpec`.

    Each joint frame is re-expressed with its z axis along the joint axis (``O'_j = Q_{j-1}^T O_j
    Q_j`` with ``Q_j e_z = a_j``), so a joint's motion is ``Rz(t)`` or ``Tz(t)`` and its world
    axis and origin are columns 2 and 3 of its world frame. Then every local transform is
    ``O'_j Rz(t)``, linear in ``(sin t, cos t, t)``: all ``k`` of them come out of one ``addmm``
    of ``[sin t, cos t(, t)] (B, 2k or 3k)`` with a block-diagonal ``(2k or 3k, 16 k)`` matrix,
    followed by ``k - 1`` batched ``(4, 4)`` matmuls. From :data:`WIDE_BATCH` on, a batch-last
    layout (:meth:`_wide`) runs the same recursion as dense GEMMs.

    Attributes: ``n`` (variables, the columns of ``q``), ``num_joints`` (moving joints),
    ``joint_names``, ``variable_names``, ``base_link``, ``end_link``, ``spec``, ``urdf_path`` (the
    file it was compiled from, or None), ``urdf_text`` (the URDF XML, or None for other sources),
    buffers ``lower``, ``upper`` ``(n,)`` and ``periodic`` ``(n,)`` bool.
    """

    _block: Tensor
    _const_flat: Tensor
    _tail: Tensor
    _origin_t: Tensor
    _tail_t: Tensor
    _revolute: Tensor
    _variable: Tensor
    _multiplier: Tensor
    _offset: Tensor
    _select: Tensor
    lower: Tensor
    upper: Tensor
    periodic: Tensor

    def __init__(self, spec: ChainSpec, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        self.spec = spec
        self.urdf_path: Path | None = None  # set by from_urdf when compiled from a file (used for drawing meshes)
        self.urdf_text: str | None = None  # set by from_urdf: the XML the spec was read from
        self.base_link, self.end_link = spec.base_link, spec.end_link
        self.joint_names = list(spec.joint_names)
        self.variable_names = list(spec.variable_names)
        k = len(spec.joint_names)
        rev = np.array([t == "revolute" for t in spec.joint_types])
        block, const, origins, tail = local_transform_terms(spec, rev)
        select = np.zeros((k, spec.n))
        select[np.arange(k), spec.variable] = spec.multiplier

        def buf(name: str, value: np.ndarray, as_dtype: torch.dtype = dtype) -> None:
            self.register_buffer(name, torch.as_tensor(np.ascontiguousarray(value), dtype=as_dtype))

        buf("_block", block)
        buf("_const_flat", const.reshape(k * 16))
        buf("_tail", tail)
        buf("_origin_t", origins.transpose(0, 2, 1))  # O'_j^T, for the batch-last path
        buf("_tail_t", tail.T)
        buf("_revolute", rev[:, None, None], torch.bool)  # broadcasts over (k, B, 3) and (k, 3, B)
        buf("_variable", spec.variable, torch.long)
        buf("_multiplier", spec.multiplier)
        buf("_offset", spec.offset)
        buf("_select", select)  # d theta / d q: (k, n)
        buf("lower", spec.lower)
        buf("upper", spec.upper)
        buf("periodic", spec.periodic, torch.bool)
        self._k = k
        self._prismatic = [not r for r in rev]
        self.wide_batch = WIDE_BATCH
        self._has_prismatic = bool((~rev).any())
        self._direct = spec.is_direct
        self._tail_is_identity = bool(np.array_equal(tail, np.eye(4)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, path_or_string: str | os.PathLike, end_link: str, base_link: str | None = None,
                  dtype: torch.dtype = torch.float64) -> CompiledChain:
        """Compile ``base_link -> end_link`` of a URDF path or XML string (float64-exact origins)."""
        from .urdf_source import read_urdf_text, spec_from_urdf

        text = read_urdf_text(path_or_string)
        chain = cls(spec_from_urdf(text, end_link, base_link), dtype=dtype)
        is_text = isinstance(path_or_string, bytes) or (isinstance(path_or_string, str) and text is path_or_string)
        chain.urdf_path = None if is_text else Path(path_or_string)
        chain.urdf_text = text
        return chain

    @classmethod
    def from_pk(cls, chain, end_link: str | None = None, base_link: str | None = None,
                dtype: torch.dtype = torch.float64) -> CompiledChain:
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
        return self._const_flat.dtype

    # ------------------------------------------------------------------ kinematics
    def _local(self, q: Tensor) -> tuple[Tensor, ...]:
        """Joint-local transforms of ``q: (B, n)``: ``k`` tensors ``(B, 4, 4)`` (one addmm for all of them)."""
        theta = self._theta(q)
        parts: tuple[Tensor, ...] = (torch.sin(theta), torch.cos(theta))
        if self._has_prismatic:
            parts = (*parts, theta)
        flat = torch.addmm(self._const_flat, torch.cat(parts, -1), self._block)  # (B, k 16)
        return flat.view(-1, self._k, 4, 4).unbind(1)

    def _prefix(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """World transforms of every joint frame after its motion ``(k, B, 4, 4)`` and of the end link ``(B, 4, 4)``."""
        local = self._local(q)
        frames = [local[0]]
        for L in local[1:]:
            frames.append(torch.bmm(frames[-1], L))  # bmm: far less dispatch overhead than @ at B = 1
        return torch.stack(frames, 0), self._apply_tail(frames[-1])

    def _apply_tail(self, T: Tensor) -> Tensor:
        if self._tail_is_identity:
            return T
        return torch.mm(T.reshape(-1, 4), self._tail).view(-1, 4, 4)

    def _theta(self, q: Tensor) -> Tensor:
        if self._direct:
            return q
        return torch.addcmul(self._offset, q.index_select(-1, self._variable), self._multiplier)

    def _wide(self, q: Tensor, jacobian: bool) -> tuple[Tensor, Tensor | None]:
        """Batch-last path: end pose ``(B, 4, 4)`` and, if asked, the joint-space Jacobian ``(B, 6, k)``.

        Frames are kept column-major and batch-last, ``C[c, r, b] = P_b[r, c]``, so that
        ``P O'`` is one dense GEMM ``O'^T @ C.view(4, 4B)`` and every column is contiguous.
        """
        theta = self._theta(q).t()  # (k, B)
        cos, sin = torch.cos(theta), torch.sin(theta)
        B = theta.shape[1]
        C = self._origin_t[0].unsqueeze(-1).expand(4, 4, B)  # placeholder until joint 0 sets it
        axes, origins = [], []
        for j in range(self._k):
            if j == 0:  # P_0 O'_0 = O'_0 for every sample
                X = self._origin_t[0].unsqueeze(-1).expand(4, 4, B)
            else:
                X = torch.mm(self._origin_t[j], C.view(4, 4 * B)).view(4, 4, B)
            x0, x1, x2, x3 = X.unbind(0)  # columns of P_{j-1} O'_j, (4, B) each
            if jacobian:
                axes.append(x2[:3])
                origins.append(x3[:3])
            if self._prismatic[j]:
                C = torch.stack((x0, x1, x2, torch.addcmul(x3, theta[j], x2)), 0)
            else:
                c, s = cos[j], sin[j]
                C = torch.stack((torch.addcmul(c * x0, s, x1), torch.addcmul(c * x1, -s, x0), x2, x3), 0)
        if not self._tail_is_identity:
            C = torch.mm(self._tail_t, C.view(4, 4 * B)).view(4, 4, B)
        end = C.permute(2, 1, 0).contiguous()
        if not jacobian:
            return end, None
        z, p = torch.stack(axes, 1), torch.stack(origins, 1)  # (3, k, B)
        d = C[3, :3].unsqueeze(1) - p
        za, zb, zc = z.unbind(0)
        da, db, dc = d.unbind(0)  # cross product by hand: contiguous elementwise ops beat linalg.cross here
        lin = torch.stack((zb * dc - zc * db, zc * da - za * dc, za * db - zb * da), 0)
        if self._has_prismatic:
            rev = self._revolute.view(1, -1, 1)
            lin = torch.where(rev, lin, z)
            z = z * rev
        return end, torch.cat((lin, z), 0).permute(2, 0, 1).contiguous()

    def forward_kinematics(self, q: Tensor) -> Tensor:
        """End-link pose in the base-link frame: ``q: (B, n)`` -> ``(B, 4, 4)``."""
        if q.shape[0] >= self.wide_batch:
            return self._wide(q, jacobian=False)[0]
        local = self._local(q)
        T = local[0]
        for L in local[1:]:
            T = torch.bmm(T, L)
        return self._apply_tail(T)

    def forward(self, q: Tensor) -> Tensor:
        """Same as :meth:`forward_kinematics`."""
        return self.forward_kinematics(q)

    def joint_frames(self, q: Tensor) -> Tensor:
        """World transforms ``(B, k + 2, 4, 4)`` of the base, each moving joint (z along its axis) and the end link.

        For drawing the chain.
        """
        frames, end = self._prefix(q)
        base = torch.eye(4, dtype=frames.dtype, device=frames.device).expand(1, frames.shape[1], 4, 4)
        return torch.cat((base, frames, end.unsqueeze(0)), 0).transpose(0, 1)

    def fk_and_jacobian(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """End pose ``(B, 4, 4)`` and world-frame geometric Jacobian ``(B, 6, n)`` (rows: linear, angular).

        Columns: revolute ``[z_j x (p_e - p_j); z_j]``, prismatic ``[z_j; 0]``; mimic joints add
        ``multiplier *`` their column to their master variable's column.
        """
        if q.shape[0] >= self.wide_batch:
            end, J_wide = self._wide(q, jacobian=True)
            assert J_wide is not None
            J = J_wide
        else:
            frames, end = self._prefix(q)
            z, p = frames[..., :3, 2], frames[..., :3, 3]  # world joint axes and origins (k, B, 3)
            lin = torch.linalg.cross(z, end[:, :3, 3] - p)
            if self._has_prismatic:
                lin = torch.where(self._revolute, lin, z)
                z = z * self._revolute
            J = torch.cat((lin, z), -1).permute(1, 2, 0)  # (B, 6, k)
        if not self._direct:
            J = J @ self._select
        return end, J

    def extra_repr(self) -> str:
        return f"{self.base_link!r} -> {self.end_link!r}, n={self.n}, joints={self.joint_names}"
