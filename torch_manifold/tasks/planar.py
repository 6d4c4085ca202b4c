"""Analytic n-link planar arm: the paper's 3-DoF benchmark robot."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..errors import ManifoldError
from .base import TaskMap, _version
from .small_batch import small_batch_eligible

Tensor = torch.Tensor

_AXES = {"x": 0, "y": 1}
_FLIP = np.array([1.0, -1.0])
PLANAR_MAX_BATCH = 512
"""Largest batch that ``PlanarArm(backend="auto")`` sends through its numpy kernel in ``linearize`` (above
it the torch path is faster; measured in ``benchmarks/bench_kinematics.py``)."""
BACKENDS = ("auto", "torch")


class PlanarArm(TaskMap):
    """Planar serial arm with revolute joints; the task is the end-point position.

    ``x = sum_i l_i cos(q_1 + ... + q_i)``, ``y = sum_i l_i sin(q_1 + ... + q_i)``.

    Args:
        link_lengths: ``(n,)`` link lengths in metres.
        components: which position components form the task, e.g. ``("x", "y")`` (2-D task,
            1-D manifold for 3 links) or ``("x",)`` (the paper's 1-D task, 2-D manifold).
        lower, upper: joint limits (default ``[-pi, pi]``, all joints periodic).
        backend: ``"auto"`` (default: :meth:`linearize` of a plain CPU float64 batch of at most
            :data:`PLANAR_MAX_BATCH` rows runs on numpy, the same numbers to round-off) or
            ``"torch"`` (always the batched torch path, the reference).

    ``forward(q): (B, n) -> (B, len(components))``.
    """

    link_lengths: Tensor
    _rows: Tensor

    def __init__(
        self,
        link_lengths: Sequence[float] | Tensor = (1.0, 1.0, 1.0),
        components: Sequence[str] = ("x", "y"),
        lower: Tensor | None = None,
        upper: Tensor | None = None,
        dtype: torch.dtype = torch.float64,
        backend: str = "auto",
    ) -> None:
        if backend not in BACKENDS:
            raise ManifoldError(f"unknown backend {backend!r}; choose from {BACKENDS}")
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
        self.backend = backend
        self._numpy_memo: tuple | None = None  # (link_lengths buffer, its version, numpy kernel)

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
        lengths = self.link_lengths
        xy = torch.stack(((lengths * torch.cos(phi)).sum(-1), (lengths * torch.sin(phi)).sum(-1)), -1)
        return xy.index_select(-1, self._rows)

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Residual ``(B, m)`` and Jacobian ``(B, m, n)``, unchecked (see :meth:`TaskMap.linearize`).

        ``backend="auto"``: a plain CPU float64 batch of at most :data:`PLANAR_MAX_BATCH` rows goes
        through :meth:`numpy_kernel` (the same numbers to round-off), everything else through torch.
        """
        if self.backend == "auto" and small_batch_eligible(q, target, PLANAR_MAX_BATCH):
            r, J = self._numpy_linearize()(q.numpy(), target.numpy())
            return torch.from_numpy(r), torch.from_numpy(J)
        xy, J = self._xy_and_jacobian(q)
        return xy.index_select(-1, self._rows) - target, J.index_select(-2, self._rows)

    def _numpy_linearize(self):
        """:meth:`numpy_kernel`, rebuilt when the link lengths change (``load_state_dict``, ``.to``)."""
        lengths = self.link_lengths
        version = _version(lengths)
        memo = self._numpy_memo
        if memo is None or memo[0] is not lengths or memo[1] != version or version is None:
            memo = self._numpy_memo = (lengths, version, self.numpy_kernel())
        return memo[2]

    def numpy_kernel(self):
        """The same ``linearize`` on numpy arrays (the samplers' small-batch fast path, see
        :mod:`torch_manifold.arrays`): ``(q (B, n), target (1 or B, m)) -> (r (B, m), J (B, m, n))``."""
        lengths = self.link_lengths.detach().cpu().numpy()[::-1].copy()  # tip first: tails are cumulative sums
        rows = self._rows.cpu().numpy()
        both = rows.tolist() == [0, 1]
        add = np.add

        def linearize(q, target):
            phi = add.accumulate(q, -1)[:, ::-1]  # absolute link angles, tip first
            sc = np.empty((q.shape[0], 2, q.shape[1]))
            sc[:, 0], sc[:, 1] = np.sin(phi), np.cos(phi)
            sc *= lengths
            # tails: d x / d q_j = -sum_{i >= j} l_i sin(phi_i), d y / d q_j = sum_{i >= j} l_i cos(phi_i)
            J = np.empty_like(sc)
            J[:, :, ::-1] = add.accumulate(sc, -1)
            J[:, 0] *= -1.0
            xy = J[:, ::-1, 0] * _FLIP  # the full tails are the tip position (x, y) = (J[1, 0], -J[0, 0])
            if both:
                return xy - target, J
            return xy[:, rows] - target, J[:, rows]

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
