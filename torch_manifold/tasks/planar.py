"""Analytic n-link planar arm: the paper's 3-DoF benchmark robot."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..errors import ManifoldError
from ..jit import lazy_loop, numba_available
from .base import TaskMap, _version
from .fused_kernel import CompiledError
from .small_batch import small_batch_eligible

Tensor = torch.Tensor

_AXES = {"x": 0, "y": 1}
_FLIP = np.array([1.0, -1.0])
PLANAR_MAX_BATCH = 512
"""Largest batch that ``PlanarArm(backend="auto")`` sends through its numpy kernel in ``linearize`` (above
it the torch path is faster; measured in ``benchmarks/bench_kinematics.py``)."""
BACKENDS = ("auto", "torch")
_NO_READERS = np.zeros((0, 4, 4))
_CHECK_TOL = 1e-12  # the compiled chain's rows against the arrays' (round-off only)
_error_loop = lazy_loop("torch_manifold.compiled.task_error", "end_error_rows")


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
            r_np, J_np = self._numpy_linearize()(q.numpy(), target.numpy())
            return torch.from_numpy(r_np), torch.from_numpy(J_np)
        xy, J = self._xy_and_jacobian(q)
        return xy.index_select(-1, self._rows) - target, J.index_select(-2, self._rows)

    def _numpy_linearize(self) -> PlanarArrays:
        """:meth:`numpy_kernel`, rebuilt when the link lengths change (``load_state_dict``, ``.to``)."""
        lengths = self.link_lengths
        version = _version(lengths)
        memo = self._numpy_memo
        if memo is None or memo[0] is not lengths or memo[1] != version or version is None:
            memo = self._numpy_memo = (lengths, version, PlanarArrays(lengths.detach().cpu().numpy(),
                                                                      self._rows.cpu().numpy()))
        return memo[2]

    def numpy_kernel(self) -> PlanarArrays:
        """The same ``linearize`` on numpy arrays (the samplers' small-batch fast path, see
        :mod:`torch_manifold.arrays`): ``(q (B, n), target (1 or B, m)) -> (r (B, m), J (B, m, n))``, with the
        compiled loops' arguments (:meth:`PlanarArrays.compiled_error`)."""
        return self._numpy_linearize()

    def joint_positions(self, q: Tensor) -> Tensor:
        """Base, joint and tip positions ``(B, n + 1, 2)`` for drawing the arm."""
        q, _ = self._batch(q)
        phi = torch.cumsum(q, dim=-1)
        seg = torch.stack((self.link_lengths * torch.cos(phi), self.link_lengths * torch.sin(phi)), -1)
        pts = torch.cumsum(seg, dim=-2)
        return torch.cat((torch.zeros_like(pts[:, :1]), pts), dim=-2)

    def extra_repr(self) -> str:
        return f"link_lengths={self.link_lengths.tolist()}, components={self.components}"


class PlanarArrays:
    """:meth:`PlanarArm.numpy_kernel`: ``r (B, m)``, ``J (B, m, n)`` of float64 arrays from cumulative angle sums.

    :meth:`compiled_error` describes the same arm to the compiled loops (numba) as a serial chain: revolute
    joints about ``z``, joint ``j`` at ``x = l_{j-1}`` in the previous link's frame, the tip at ``x = l_n``; the
    position error's rows of the task's components. It is checked against these arrays once (None if they
    differ, or without numba).
    """

    def __init__(self, link_lengths: np.ndarray, rows: np.ndarray) -> None:
        self._lengths = np.asarray(link_lengths, dtype=np.float64)
        self._tip_first = self._lengths[::-1].copy()  # tails are cumulative sums from the tip
        self._rows = np.asarray(rows, dtype=np.int64)
        self._both = self._rows.tolist() == [0, 1]
        self._chain: tuple | None = None
        self._checked = False

    def __call__(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        add = np.add
        phi = add.accumulate(q, -1)[:, ::-1]  # absolute link angles, tip first
        sc = np.empty((q.shape[0], 2, q.shape[1]))
        sc[:, 0], sc[:, 1] = np.sin(phi), np.cos(phi)
        sc *= self._tip_first
        # tails: d x / d q_j = -sum_{i >= j} l_i sin(phi_i), d y / d q_j = sum_{i >= j} l_i cos(phi_i)
        J = np.empty_like(sc)
        J[:, :, ::-1] = add.accumulate(sc, -1)
        J[:, 0] *= -1.0
        xy = J[:, ::-1, 0] * _FLIP  # the full tails are the tip position (x, y) = (J[1, 0], -J[0, 0])
        if self._both:
            return xy - target, J
        return xy[:, self._rows] - target, J[:, self._rows]

    def _chain_arrays(self) -> tuple:
        n = self._lengths.shape[0]
        origins = np.tile(np.eye(4), (n, 1, 1))
        origins[1:, 0, 3] = self._lengths[:-1]
        tail = np.eye(4)
        tail[0, 3] = self._lengths[-1]
        return (origins, np.ones(n, dtype=np.bool_), np.arange(n, dtype=np.int64), np.ones(n), np.zeros(n), tail)

    def compiled_error(self, target: np.ndarray) -> CompiledError | None:
        """The compiled loops' description of this arm for float64 ``target (1 or B, m)`` (class docstring)."""
        if not numba_available():
            return None
        if not self._checked:
            self._checked = True
            chain = self._chain_arrays()
            q = np.random.default_rng(0).uniform(-3.0, 3.0, size=(3, self._lengths.shape[0]))
            zero = np.zeros((1, self._rows.shape[0]))
            r, J = self(q, zero)
            probe = CompiledError(chain, True, False, _NO_READERS, np.zeros((1, 3)), self._rows)
            r_c, J_c = _error_loop()(q, *chain, True, False, probe.readers, probe.p_star)
            if max(np.abs(r_c[:, self._rows] - r).max(), np.abs(J_c[:, self._rows] - J).max()) <= _CHECK_TOL:
                self._chain = chain
        if self._chain is None:
            return None
        p_star = np.zeros((target.shape[0], 3))
        p_star[:, self._rows] = target
        return CompiledError(self._chain, True, False, _NO_READERS, p_star, self._rows)
