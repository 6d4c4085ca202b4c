"""The numpy twin of :meth:`CompiledChain.fk_and_jacobian <torch_manifold.kinematics.CompiledChain.fk_and_jacobian>`.

The samplers' loops run on numpy arrays when a task offers a numpy kernel (:mod:`torch_manifold.arrays`);
beyond pinocchio's batch limit that kernel needs batched kinematics on arrays. The same recursion as the
torch chain (every local transform ``O'_j Rz(t)`` from one matrix product of ``[sin t, cos t(, t)]``
with the block-diagonal weights of :func:`~torch_manifold.kinematics.compiled.local_transform_terms`,
then ``k - 1`` stacked ``(4, 4)`` products) costs about two thirds of the torch call on the CPU at a few
hundred rows, where numpy's stacked matmul launches faster than ``torch.bmm``
(``benchmarks/bench_kinematics.py``). The torch chain stays the reference twin (tests compare them).
"""
from __future__ import annotations

import numpy as np
import torch

from .compiled import local_transform_terms
from .numba_chain import NumbaChain, numba_available
from .spec import ChainSpec


class NumpyChain:
    """End poses and geometric Jacobians of a serial chain on float64 numpy arrays.

    Args:
        spec: the chain (as read by :func:`~torch_manifold.kinematics.spec_from_urdf`).
    """

    def __init__(self, spec: ChainSpec) -> None:
        revolute = np.array([t == "revolute" for t in spec.joint_types])
        block, const, _, tail = local_transform_terms(spec, revolute)
        self.n, self._k = spec.n, len(spec.joint_names)
        self._block, self._const = block, const.reshape(-1)
        self._tail = None if np.array_equal(tail, np.eye(4)) else tail
        self._revolute = revolute
        self._prismatic = bool((~revolute).any())
        self._direct = spec.is_direct
        self._variable, self._multiplier, self._offset = spec.variable, spec.multiplier, spec.offset
        self._select = np.zeros((self._k, spec.n))
        self._select[np.arange(self._k), spec.variable] = spec.multiplier

    def _frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms of every joint frame after its motion ``(k, B, 4, 4)`` of ``q: (B, n)``."""
        theta = q if self._direct else q[:, self._variable] * self._multiplier + self._offset
        parts = (np.sin(theta), np.cos(theta), theta) if self._prismatic else (np.sin(theta), np.cos(theta))
        flat = np.concatenate(parts, 1) @ self._block
        flat += self._const
        local = flat.reshape(q.shape[0], self._k, 4, 4).transpose(1, 0, 2, 3)
        frames = np.empty(local.shape)
        frames[0] = local[0]
        for j in range(1, self._k):
            np.matmul(frames[j - 1], local[j], out=frames[j])
        return frames

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms ``(B, k + 2, 4, 4)`` of the base, each moving joint and the end link of float64
        ``q: (B, n)``, as :meth:`CompiledChain.joint_frames` (a view of a frame-major array)."""
        frames = self._frames(q)
        out = np.empty((frames.shape[0] + 2,) + frames.shape[1:])
        out[0] = np.eye(4)
        out[1:-1] = frames
        out[-1] = frames[-1] if self._tail is None else frames[-1] @ self._tail
        return out.transpose(1, 0, 2, 3)

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End pose ``(B, 4, 4)`` and world-frame geometric Jacobian ``(B, 6, n)`` (rows: linear, angular) of
        float64 ``q: (B, n)``; the columns as :meth:`CompiledChain.fk_and_jacobian`."""
        frames = self._frames(q)
        end = frames[-1] if self._tail is None else frames[-1] @ self._tail
        z = frames[:, :, :3, 2]  # (k, B, 3) world joint axes
        d = end[:, :3, 3] - frames[:, :, :3, 3]  # end origin from each joint origin
        J = np.empty((q.shape[0], 6, self._k))
        za, zb, zc = z[..., 0], z[..., 1], z[..., 2]
        da, db, dc = d[..., 0], d[..., 1], d[..., 2]
        J[:, 0], J[:, 1], J[:, 2] = (zb * dc - zc * db).T, (zc * da - za * dc).T, (za * db - zb * da).T
        J[:, 3:] = z.transpose(1, 2, 0)
        if self._prismatic:  # prismatic columns: [z; 0]
            slide = ~self._revolute
            J[:, :3, slide] = J[:, 3:, slide]
            J[:, 3:, slide] = 0.0
        return end, (J if self._direct else J @ self._select)


class CheckedNumpyChain:
    """A :class:`NumpyChain` that stands in for a ``CompiledChain``'s plain CPU float64 calls once its joint frames
    are checked to equal the chain's (at three configurations, to 1e-9): a float32 chain, or one whose buffers a
    float32 round trip rounded, keeps the torch path. With numba installed, its compiled twin
    (:class:`~torch_manifold.kinematics.numba_chain.NumbaChain`) is checked the same way and then computes
    :meth:`joint_frames`. Call :meth:`reset` after the chain moves (``.to()``)."""

    def __init__(self, chain) -> None:
        self.kinematics = NumpyChain(chain.spec)
        self.compiled: NumbaChain | None = None
        self._chain = chain
        self._ok: bool | None = None

    def _gap(self, joint_frames, q: np.ndarray, ref: np.ndarray) -> float:
        return float(np.abs(joint_frames(q) - ref).max())

    def ready(self) -> bool:
        if self._ok is None:
            chain = self._chain
            self._ok = chain.dtype == torch.float64 and chain.lower.device.type == "cpu"
            if self._ok:
                q = np.random.default_rng(0).uniform(-2.0, 2.0, size=(3, chain.n))
                ref = chain.joint_frames(torch.from_numpy(q)).numpy()
                self._ok = self._gap(self.kinematics.joint_frames, q, ref) <= 1e-9
                if self._ok and numba_available():
                    compiled = NumbaChain(chain.spec)
                    self.compiled = compiled if self._gap(compiled.joint_frames, q, ref) <= 1e-9 else None
        return self._ok

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """``(B, k + 2, 4, 4)`` of float64 ``q (B, n)`` (after :meth:`ready`): compiled when it can be."""
        compiled = self.compiled
        return self.kinematics.joint_frames(q) if compiled is None else compiled.joint_frames(q)

    def reset(self) -> None:
        self._ok, self.compiled = None, None
