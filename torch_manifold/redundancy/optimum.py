"""The result of :func:`~torch_manifold.redundancy.optimize_on_manifold`."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from ..sampling import ManifoldSamples

Tensor = torch.Tensor


@dataclass
class ManifoldOptimum:
    """The best configuration of a criterion over a manifold (or one per target of a family), with the evidence.

    For one target (a ``(value_dim,)`` target) the shapes are as written; for a family of ``T`` targets every field
    gains a leading ``T`` (``q (T, n)``, ``component_q (T, C, n)``, ``reason`` a list), with ``C`` the most
    components of any target and missing components padded (``component_q`` NaN, ``component_value`` ``-inf``,
    ``component_success`` False). :meth:`for_target` takes one target's result out of a family's.

    Attributes:
        q: ``(n,)`` the optimum (exact, in limits, free) where ``success``; else the best row found, or NaN.
        value: ``()`` the criterion there (``-inf`` without one).
        residual: ``()`` the task residual norm at ``q``.
        success: ``()`` bool: ``q`` is on the manifold (residual at most ``tol``), inside the enforced limits and
            free (with a collision model).
        reason: ``""`` on success, else why not (``"unreachable: ..."``, ``"blocked: ..."``, ``"not refined: ..."``).
        component_q: ``(C, n)`` the best configuration of each component.
        component_value: ``(C,)`` its value.
        component_success: ``(C,)`` bool, as ``success`` for each component's best.
        step: the sample spacing of the manifold's trace (rad).
        n_samples: ``()`` long, samples of the manifold the criterion was evaluated at.
        n_candidates: ``()`` long, local maxima refined.
        iterations: ascent iterations run (for the slowest row of the call).
        accepted_steps: ``()`` long, ascent steps kept by the optimum's row.
        samples: the :class:`~torch_manifold.ManifoldSamples` (all targets) the search started from.
        elapsed: wall-clock seconds of the call (tracing included).
        timings: seconds per stage (``trace``, ``evaluate``, ``candidates``, ``ascent``).
    """

    q: Tensor
    value: Tensor
    residual: Tensor
    success: Tensor
    reason: Any
    component_q: Tensor
    component_value: Tensor
    component_success: Tensor
    step: float
    n_samples: Tensor
    n_candidates: Tensor
    iterations: int
    accepted_steps: Tensor
    samples: ManifoldSamples | None = None
    elapsed: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def is_family(self) -> bool:
        """Whether this holds one optimum per target of a family (a leading ``T`` on every field)."""
        return isinstance(self.reason, list)

    def for_target(self, index: int) -> ManifoldOptimum:
        """The result of target ``index`` of a family (components trimmed to those it has)."""
        if not self.is_family:
            raise IndexError("for_target: this optimum is of a single target")
        i = int(index)
        C = int(torch.isfinite(self.component_q[i]).all(-1).sum())
        return ManifoldOptimum(self.q[i], self.value[i], self.residual[i], self.success[i], self.reason[i],
                               self.component_q[i, :C], self.component_value[i, :C], self.component_success[i, :C],
                               self.step, self.n_samples[i], self.n_candidates[i], self.iterations,
                               self.accepted_steps[i], self.samples, self.elapsed, dict(self.timings))

    def __repr__(self) -> str:
        if self.is_family:
            return (f"ManifoldOptimum(targets={self.q.shape[0]}, success={int(self.success.sum())}/"
                    f"{self.q.shape[0]}, elapsed={self.elapsed:.4g}s)")
        return (f"ManifoldOptimum(value={float(self.value):.6g}, success={bool(self.success)}, "
                f"residual={float(self.residual):.2e}, components={self.component_q.shape[0]}, "
                f"elapsed={self.elapsed:.4g}s)")
