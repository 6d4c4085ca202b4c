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
        path: ``(T, n)`` waypoints from the start (row 0) to the end, continuous: row 0 has its periodic
            (continuous) joints wrapped to ``[-pi, pi)`` and every later row is the one before plus the step
            the short way round, so a periodic joint is unwrapped along the path (it may leave ``[-pi, pi)``
            and never jumps by ``2 pi``): what a controller tracks. :attr:`wrapped_path` is the same
            configurations with the periodic joints wrapped in every row. On success consecutive waypoints are
            at most the planner's ``max_gap`` apart and the straight segments between them were checked for
            collision. On failure it is the last attempt (possibly ``(0, n)``): never execute a path whose
            ``success`` is False.
        success: every check passed (on the manifold where constrained, free, inside the enforced limits).
        reason: ``""`` on success, else one sentence saying what failed.
        max_residual: largest task residual norm over the constrained waypoints (``nan`` without a task).
        min_clearance: smallest signed distance (m) over the waypoints and the sampled segment points (``inf``
            without a collision checker, ``nan`` when the checker only answers free / not free); segments a
            ``CollisionModel``'s motion bound certifies free are not sampled. It is the checker's own distance:
            for a ``CollisionModel`` the sphere clearance, which its narrow phase (``decide_free``) may overrule
            within the spheres' overshoot band, so a successful plan's ``min_clearance`` can lie a few
            millimetres below the margin where the exact geometry is free.
        timings: seconds per stage (``"total"`` included).
        targets: ``(T, value_dim)`` the task value each waypoint holds (rows of unconstrained waypoints repeat
            the goal target; see ``constrained``), ``None`` without a task.
        constrained: ``(T,)`` bool, the waypoints that must lie on their target's manifold.
        max_gap: largest joint-space distance between consecutive waypoints.
        max_between_residual: largest residual at the midpoints of consecutive constrained waypoints, against
            the midpoint target (``nan`` when not measured).
        planner: which planner made it.
        info: planner-specific details (components, route, iterations, retries, ...).
        periodic: ``(n,)`` bool, the joints the planner treated as periodic (``None``: none).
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
    periodic: Tensor | None = None

    def __len__(self) -> int:
        return int(self.path.shape[0])

    @property
    def wrapped_path(self) -> Tensor:
        """``(T, n)``: :attr:`path` with the periodic joints wrapped to ``[-pi, pi)`` in every row (the same
        configurations, each as the library's other results write it; consecutive rows may differ by ``2 pi``)."""
        if self.periodic is None or not bool(self.periodic.any()):
            return self.path
        wrapped = torch.remainder(self.path + math.pi, 2 * math.pi) - math.pi
        return torch.where(self.periodic.to(self.path.device), wrapped, self.path)

    @property
    def length(self) -> float:
        """Joint-space length of the path (sum of the Euclidean steps of the continuous :attr:`path`)."""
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


def unwrap_path(path: Tensor, periodic: Tensor | None) -> Tensor:
    """``path: (T, n)`` made continuous: row 0 wrapped to ``[-pi, pi)`` on the ``periodic (n,)`` joints, every later
    row the one before plus the wrapped step (the short way round), so those joints never jump by ``2 pi``.

    Each row moves by a whole number of turns (``path[t] + 2 pi k``), not by a running sum of steps, so the
    configurations are the given ones to the rounding of one addition."""
    if periodic is None or path.shape[0] == 0 or not bool(periodic.any()):
        return path
    per = periodic.to(path.device)
    turn = 2 * math.pi
    raw = torch.cat((path[:1], torch.diff(path, dim=0)))  # row 0 against 0, then the steps
    short = torch.remainder(raw + math.pi, turn) - math.pi
    turns = torch.cumsum(torch.round((raw - short) / turn), 0)
    return torch.where(per, path - turn * turns, path)


def failed_plan(planner: str, reason: str, clock: StageClock, n: int, like: Tensor, path: Tensor | None = None,
                **extra: Any) -> ManifoldPlan:
    """A :class:`ManifoldPlan` with ``success=False``, ``reason`` and the attempt ``path`` (default ``(0, n)``; made
    continuous on the joints of a ``periodic=`` mask among ``extra``, :func:`unwrap_path`)."""
    path = like.new_zeros(0, n) if path is None else unwrap_path(path, extra.get("periodic"))
    return ManifoldPlan(path=path, success=False, reason=reason, timings=clock.timings, planner=planner, **extra)
