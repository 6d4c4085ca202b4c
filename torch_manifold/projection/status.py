"""Per-row outcome of a projection: why a row is or is not a solution, and whether it is collision-free.

Every projected row gets exactly one status (a code into :data:`STATUSES`), the first that applies in this
order:

* ``"converged"``: the stated criterion holds (with a task: the task residual meets its tolerance at a row inside
  the task's enforced joint limits; without one: the field's own criterion) and the row is free (when a
  collision test was given);
* ``"in_collision"``: the criterion holds but the collision test says the row is not free;
* ``"out_of_limits"``: the task residual meets its tolerance at a row outside the task's enforced joint limits
  (only an unrefined row can be: refinement keeps every iterate inside them), so it is no solution;
* ``"field_only"``: the field's criterion holds, but the task residual (or the refinement) did not meet
  its tolerance: a point the field believes is on the manifold and the task says is not;
* ``"far"``: the field cannot locate the manifold from the row: its distance is at the field's cap
  (``phi`` below the floor) or undefined (``phi <= 0``);
* ``"flat"``: the field's gradient is zero at the row (no direction to move in) and the row is not on
  the manifold by the field's measure;
* ``"stalled"``: a step made no progress by the field's own measure, so the row stopped early (for
  float16/bfloat16 ``q`` also: the caller's precision cannot hold the point to the tolerance);
* ``"max_steps"``: the step budget ran out before the field's criterion was met.

A far or flat row never meets the field's criterion, so only a task (or refinement) can make it converged.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from ..errors import ManifoldError, ManifoldTypeError

Tensor = torch.Tensor

STATUSES = ("converged", "field_only", "far", "flat", "stalled", "max_steps", "in_collision", "out_of_limits")
CONVERGED, FIELD_ONLY, FAR, FLAT, STALLED, MAX_STEPS, IN_COLLISION, OUT_OF_LIMITS = range(len(STATUSES))

#: a collision test: ``q: (B, n) -> (B,)`` bool, ``True`` where the configuration is free.
CollisionTest = Callable[[Tensor], Tensor]


def status_code(name: str) -> int:
    """The code of a status name (:class:`ManifoldError` for an unknown one)."""
    if name not in STATUSES:
        raise ManifoldError(f"status must be one of {STATUSES}, got {name!r}")
    return STATUSES.index(name)


def status_names(codes: Tensor) -> list[str] | str:
    """Names of status codes: a list for ``(B,)`` codes, one string for a 0-d code."""
    if codes.dim() == 0:
        return STATUSES[int(codes)]
    return [STATUSES[c] for c in codes.tolist()]


@dataclass
class RowVerdict:
    """The masks behind the statuses of final rows (each ``(B,)`` bool), turned into codes on first use.

    ``field_converged``, ``near`` (not beyond the field's reach), ``on`` (distance ``<= tol``), ``moving`` (a
    non-zero gradient) and ``stalled`` come from :func:`field_outcome`; ``met`` (the stated criterion), ``free``
    (the collision test) and ``inside`` (within the enforced joint limits; each ``None`` without one) from
    :func:`final_status`. ``index`` selects one row
    (a single query). The codes cost a few tensor ops, so they are built only when asked for.
    """

    field_converged: Tensor
    near: Tensor
    on: Tensor
    moving: Tensor
    stalled: Tensor
    met: Tensor | None = None
    free: Tensor | None = None
    index: int | None = None
    inside: Tensor | None = None
    _codes: Tensor | None = field(default=None, repr=False)

    def codes(self) -> Tensor:
        """``(B,)`` long codes into :data:`STATUSES` (0-d for a selected row)."""
        if self._codes is None:
            met = self.field_converged if self.met is None else self.met
            valid = met if self.inside is None else met & self.inside
            converged = valid if self.free is None else valid & self.free
            code = torch.full(self.near.shape, MAX_STEPS, dtype=torch.long, device=self.near.device)
            code.masked_fill_(self.stalled, STALLED).masked_fill_(~(self.moving | self.on), FLAT)
            code.masked_fill_(~self.near, FAR).masked_fill_(self.field_converged, FIELD_ONLY)
            if self.inside is not None:
                code.masked_fill_(met & ~self.inside, OUT_OF_LIMITS)
            if self.free is not None:
                code.masked_fill_(valid, IN_COLLISION)
            self._codes = code.masked_fill_(converged, CONVERGED)
        return self._codes if self.index is None else self._codes[self.index]

    def row(self, i: int) -> RowVerdict:
        """The verdict of row ``i`` alone (shares the lazily built codes' inputs)."""
        return RowVerdict(self.field_converged, self.near, self.on, self.moving, self.stalled, self.met, self.free, i,
                          self.inside)


def field_outcome(
    distance: Tensor, gradient: Tensor, measure: Tensor, tol: float, cap: float | None, stalled: Tensor
) -> RowVerdict:
    """The field's own verdict on final rows (its ``field_converged`` is the field's criterion).

    ``distance (B,)``, ``gradient (B, n)`` of ``phi`` and ``measure (B,)`` (distance, or mean-shift step
    length) at the final rows, from :func:`~torch_manifold.field.query_finite` (NaN-free, inf where the field
    cannot answer); ``cap`` the field's distance cap if it has one; ``stalled (B,)`` rows that stopped on a
    step without progress.
    """
    limit = float("inf") if cap is None else cap * (1.0 - 8.0 * torch.finfo(distance.dtype).eps)
    near = distance < limit  # not at the cap (as the query's dtype rounds it) and not inf
    on = distance <= tol
    moving = gradient.any(dim=-1)  # False: an exactly zero gradient, no direction to move in
    converged = (on | ((measure <= tol) & moving)) & near
    return RowVerdict(converged, near, on, moving, stalled)


def final_status(met: Tensor, free: Tensor | None, verdict: RowVerdict, inside: Tensor | None = None
                 ) -> tuple[Tensor, RowVerdict]:
    """``(converged (B,) bool, verdict)``: the criterion ``met``, the free mask and the within-limits mask
    ``inside`` joined to the field's verdict (``converged = met & inside & free``, each where given).

    ``met`` is the stated criterion (the task's, or ``verdict.field_converged`` without a task).
    """
    verdict.met, verdict.free, verdict.inside = met, free, inside
    valid = met if inside is None else met & inside
    return (valid if free is None else valid & free), verdict


def check_free(collision: CollisionTest | None, q: Tensor) -> Tensor | None:
    """``collision(q)`` validated as a ``(B,)`` bool mask on ``q``'s device (``None`` without a test).

    ``q: (B, n)`` is passed detached. The test must return one bool per row (``True`` = free).
    """
    if collision is None:
        return None
    if not callable(collision):
        raise ManifoldTypeError(f"collision must be a callable q (B, n) -> (B,) bool, got {type(collision).__name__}")
    if q.shape[0] == 0:
        return torch.zeros(0, dtype=torch.bool, device=q.device)
    with torch.no_grad():
        free = collision(q.detach())
    if not isinstance(free, torch.Tensor):
        raise ManifoldTypeError(f"collision(q) must return a torch.Tensor of bools, got {type(free).__name__}")
    if free.dtype != torch.bool:
        raise ManifoldTypeError(f"collision(q) must return a bool tensor (True = free), got dtype {free.dtype}")
    if free.shape != (q.shape[0],):
        raise ManifoldError(f"collision(q) must return shape ({q.shape[0]},) for q of shape {tuple(q.shape)}, "
                            f"got {tuple(free.shape)}")
    return free.to(q.device)
