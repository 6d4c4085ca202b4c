"""Analytic n-link planar arm: the paper's 3-DoF benchmark robot."""
from __future__ import annotations

from typing import Sequence

import torch

from ..errors import ManifoldError
from .base import TaskMap

Tensor = torch.Tensor

_AXES = {"x": 0, "y": 1}


class PlanarArm(TaskMap):
    """Planar serial arm with revolute joints; the task is the end-point position.

    ``x = sum_i l_i cos(q_1 + ... + q_i)``, ``y = sum_i l_i sin(q_1 + ... + q_i)``.

    Args:
        link_lengths: ``(n,)`` link lengths in metres.
        components: which position components form the task, e.g. ``("x", "y")`` (2-D task,
            1-D manifold for 3 links) or ``("x",)`` (the paper's 1-D task, 2-D manifold).
        lower, upper: joint limits (default ``[-pi, pi]``, all joints periodic).

    ``forward(q): (B, n) -> (B, len(components))``.
    """

    def __init__(
        self,
        link_lengths: Sequence[float] | Tensor = (1.0, 1.0, 1.0),
        components: Sequence[str] = ("x", "y"),
        lower: Tensor | None = None,
        upper: Tensor | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        lengths = torch.as_tensor(link_lengths, dtype=dtype).reshape(-1)
        if lengths.numel() < 1 or not bool((lengths > 0).all()) or not bool(torch.isfinite(lengths).all()):
            raise ManifoldError(f"link_lengths must be finite and positive, got {lengths.tolist()}")
        comps = tuple(components)
        if not comps or any(c not in _AXES for c in comps) or len(set(comps)) != len(comps):
            raise ManifoldError(f"components must be distinct names from {tuple(_AXES)}, got {comps}")
        super().__init__(lengths.numel(), len(comps), lower=lower, upper=upper, dtype=dtype)
        self.components = comps
        self.register_buffer("link_lengths", lengths)
        self.register_buffer("_rows", torch.tensor([_AXES[c] for c in comps]))

    def _xy_and_jacobian(self, q: Tensor) -> tuple[Tensor, Tensor]:
        phi = torch.cumsum(q, dim=-1)  # absolute link angles (B, n)
        lc, ls = self.link_lengths * torch.cos(phi), self.link_lengths * torch.sin(phi)
        xy = torch.stack((lc.sum(-1), ls.sum(-1)), -1)  # (B, 2)
        # d x / d q_j = -sum_{i >= j} l_i sin(phi_i): reverse cumulative sums
        tail_c = lc.flip(-1).cumsum(-1).flip(-1)
        tail_s = ls.flip(-1).cumsum(-1).flip(-1)
        J = torch.stack((-tail_s, tail_c), -2)  # (B, 2, n)
        return xy, J

    def _value(self, q: Tensor) -> Tensor:
        phi = torch.cumsum(q, dim=-1)
        xy = torch.stack(((self.link_lengths * torch.cos(phi)).sum(-1), (self.link_lengths * torch.sin(phi)).sum(-1)), -1)
        return xy.index_select(-1, self._rows)

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        xy, J = self._xy_and_jacobian(q)
        return xy.index_select(-1, self._rows) - target, J.index_select(-2, self._rows)

    def numpy_kernel(self):
        """The same ``linearize`` on numpy arrays (the samplers' small-batch fast path, see
        :mod:`torch_manifold.arrays`): ``(q (B, n), target (1 or B, m)) -> (r (B, m), J (B, m, n))``."""
        import numpy as np

        lengths = self.link_lengths.detach().cpu().numpy()
        rows = self._rows.cpu().numpy()

        def linearize(q, target):
            phi = np.cumsum(q, -1)
            lc, ls = lengths * np.cos(phi), lengths * np.sin(phi)
            xy = np.stack((lc.sum(-1), ls.sum(-1)), -1)
            tail_c = np.cumsum(lc[..., ::-1], -1)[..., ::-1]
            tail_s = np.cumsum(ls[..., ::-1], -1)[..., ::-1]
            J = np.stack((-tail_s, tail_c), -2)
            return xy[..., rows] - target, J[:, rows]

        return linearize

    def joint_positions(self, q: Tensor) -> Tensor:
        """Base, joint and tip positions ``(B, n + 1, 2)`` for drawing the arm."""
        q, _ = self._batch(q)
        phi = torch.cumsum(q, dim=-1)
        seg = torch.stack((self.link_lengths * torch.cos(phi), self.link_lengths * torch.sin(phi)), -1)
        pts = torch.cumsum(seg, dim=-2)
        return torch.cat((torch.zeros_like(pts[:, :1]), pts), dim=-2)

    def extra_repr(self) -> str:
        return f"link_lengths={self.link_lengths.tolist()}, components={self.components}"
