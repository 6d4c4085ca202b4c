"""The result every planner returns (:class:`ManifoldPlan`) and the stage clock that fills its timings."""
from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import torch

Tensor = torch.Tensor


@dataclass
class ManifoldPlan:
    """A joint-space path and what the planner checked about it.

    Attributes:
        path: ``(T, n)`` waypoints from the start (row 0) to the end. On success consecutive waypoints are at
            most the planner's ``max_gap`` apart (joint-space norm, periodic joints wrapped) and the straight
            segments between them were checked for collision. On failure it is the last attempt (possibly
            ``(0, n)``): never execute a path whose ``success`` is False.
        success: every check passed (on the manifold where constrained, free, inside the enforced limits).
        reason: ``""`` on success, else one sentence saying what failed.
        max_residual: largest task residual norm over the constrained waypoints (``nan`` without a task).
        min_clearance: smallest signed distance (m) over the waypoints and the sampled segment points (``inf``
            without a collision checker, ``nan`` when the checker only answers free / not free); segments a
            ``CollisionModel``'s motion bound certifies free are not sampled.
        timings: seconds per stage (``"total"`` included).
        targets: ``(T, value_dim)`` the task value each waypoint holds (rows of unconstrained waypoints repeat
            the goal target; see ``constrained``), ``None`` without a task.
        constrained: ``(T,)`` bool, the waypoints that must lie on their target's manifold.
        max_gap: largest joint-space distance between consecutive waypoints.
        max_between_residual: largest residual at the midpoints of consecutive constrained waypoints, against
            the midpoint target (``nan`` when not measured).
        planner: which planner made it.
        info: planner-specific details (components, route, iterations, retries, ...).
    """

    path: Tensor
    success: bool
    reason: str = ""
    max_residual: float = math.nan
    min_clearance: float = math.inf
    timings: dict[str, float] = field(default_factory=dict)
    targets: Tensor | None = None
    constrained: Tensor | None = None
    max_gap: float = math.nan
    max_between_residual: float = math.nan
    planner: str = ""
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.path.shape[0])

    @property
    def length(self) -> float:
        """Joint-space length of the path (sum of the Euclidean steps; periodic joints as stored)."""
        if self.path.shape[0] < 2:
            return 0.0
        return float(torch.linalg.vector_norm(torch.diff(self.path, dim=0), dim=-1).sum())

    def __repr__(self) -> str:
        status = "success" if self.success else f"failed: {self.reason}"
        return (f"ManifoldPlan({self.planner}, T={len(self)}, {status}, max_residual={self.max_residual:.2e}, "
                f"min_clearance={self.min_clearance:.4g}, time={self.timings.get('total', math.nan):.3g}s)")


class StageClock:
    """Wall-clock seconds per named stage: ``with clock("trace"): ...``; ``clock.timings`` adds ``"total"``."""

    def __init__(self) -> None:
        self._start = time.perf_counter()
        self._times: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._times[name] = self._times.get(name, 0.0) + time.perf_counter() - t0

    @property
    def timings(self) -> dict[str, float]:
        return {**self._times, "total": time.perf_counter() - self._start}


def failed_plan(planner: str, reason: str, clock: StageClock, n: int, like: Tensor, path: Tensor | None = None,
                **extra: Any) -> ManifoldPlan:
    """A :class:`ManifoldPlan` with ``success=False``, ``reason`` and the attempt ``path`` (default ``(0, n)``)."""
    empty = like.new_zeros(0, n)
    return ManifoldPlan(path=empty if path is None else path, success=False, reason=reason,
                        timings=clock.timings, planner=planner, **extra)
