"""The result of manifold sampling: configurations near ``f(q) = p*`` with their bookkeeping."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import torch

Tensor = torch.Tensor


@dataclass
class ManifoldSamples:
    """Samples of one solution manifold or of a family of them.

    Attributes:
        q: ``(N, n)`` configurations (periodic joints wrapped to ``[-pi, pi)``).
        residual_norm: ``(N,)`` task-error norm ``||r(q)||`` of each sample against its own target.
        component: ``(N,)`` long, connected-component id of each sample, counted per target
            (``0 .. components_per_target[t] - 1``).
        task_index: ``(N,)`` long, row of ``targets`` that the sample belongs to.
        targets: ``(T, value_dim)`` the targets (one row for a single target).
        n_components: largest number of components found for any one target.
        method: ``"newton"``, ``"zigzag"`` or ``"random_ik"``.
        settings: the parameters used plus diagnostics (closure, budget, failures).
        elapsed: wall-clock seconds spent sampling.
        components_per_target: ``(T,)`` long, number of components found for each target.
        free: ``(N,)`` bool, the sample touches nothing (only when sampled with ``collision=``).
        clearance: ``(N,)`` signed distance to the nearest obstacle or self contact in metres (negative:
            penetration), when the collision checker reports distances.
        free_component: ``(N,)`` long, free arc / free region of the sample within its target (``-1`` in
            collision); ``settings["free_components_per_target"]`` counts them and ``settings["blocked"]``
            lists the blocked stretches.
    """

    q: Tensor
    residual_norm: Tensor
    component: Tensor
    task_index: Tensor
    targets: Tensor
    n_components: int
    method: str
    settings: dict[str, Any] = field(default_factory=dict)
    elapsed: float = 0.0
    components_per_target: Tensor | None = None
    free: Tensor | None = None
    clearance: Tensor | None = None
    free_component: Tensor | None = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def n(self) -> int:
        """Configuration dimension."""
        return int(self.q.shape[-1])

    def to(self, *args: Any, **kwargs: Any) -> ManifoldSamples:
        """Move the floating tensors (``q``, ``residual_norm``, ``targets``) like ``Tensor.to``;
        index tensors move device only."""
        q = self.q.to(*args, **kwargs)
        dev = q.device
        move = lambda t: None if t is None else t.to(dev)  # noqa: E731
        return replace(
            self,
            q=q,
            residual_norm=self.residual_norm.to(*args, **kwargs),
            targets=self.targets.to(*args, **kwargs),
            component=self.component.to(dev),
            task_index=self.task_index.to(dev),
            components_per_target=move(self.components_per_target),
            free=move(self.free),
            clearance=None if self.clearance is None else self.clearance.to(*args, **kwargs),
            free_component=move(self.free_component),
        )

    def select(self, mask: Tensor) -> ManifoldSamples:
        """Subset of the samples by a boolean ``(N,)`` mask or an index tensor (targets kept)."""
        pick = lambda t: None if t is None else t[mask]  # noqa: E731
        return replace(
            self,
            q=self.q[mask],
            residual_norm=self.residual_norm[mask],
            component=self.component[mask],
            task_index=self.task_index[mask],
            free=pick(self.free),
            clearance=pick(self.clearance),
            free_component=pick(self.free_component),
        )

    def free_samples(self) -> ManifoldSamples:
        """The samples that touch nothing (all of them when sampled without a collision checker)."""
        return self if self.free is None else self.select(self.free)

    def for_target(self, index: int) -> ManifoldSamples:
        """Samples of target ``index`` only."""
        return self.select(self.task_index == int(index))

    def __repr__(self) -> str:
        return (
            f"ManifoldSamples(N={len(self)}, n={self.n}, targets={self.targets.shape[0]}, "
            f"n_components={self.n_components}, method={self.method!r}, elapsed={self.elapsed:.4g}s)"
        )
