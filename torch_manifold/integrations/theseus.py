"""theseus-ai adapter: the field distance as a ``th.CostFunction`` for Gauss-Newton / LM solvers.

Needs ``theseus-ai`` (``pip install theseus-ai``); importing this module without it raises ImportError.
"""
from __future__ import annotations

from typing import Any, List, Optional, Tuple

import theseus as th
import torch

from ..errors import ManifoldError
from ..field import check_field, query_finite

Tensor = torch.Tensor


class ManifoldDistanceCostFunction(th.CostFunction):
    """Error ``d(q)`` (``(B, 1)``) of a ``th.Vector`` configuration ``q`` of ``dof = n``, with Jacobian
    ``grad d`` (``(B, 1, n)``) from the field's analytic gradient.

    Minimising ``|w d(q)|^2`` pulls ``q`` onto the manifold; add e.g. ``th.Difference(q, q_ref, w_ref)``
    to pick the solution closest to a reference (the distance alone has a rank-1 Gauss-Newton matrix).
    The field is held by reference (not a theseus variable) and is not copied by ``copy()``.
    """

    def __init__(self, q: th.Vector, field: Any, cost_weight: th.CostWeight, name: Optional[str] = None) -> None:
        super().__init__(cost_weight, name=name)
        n = check_field(field)
        if q.dof() != n:
            raise ManifoldError(f"q has dof {q.dof()} but the field is defined on dimension {n}")
        self.q = q
        self.field = field
        self.register_optim_vars(["q"])

    def _query(self):
        return query_finite(self.field, self.q.tensor)

    def error(self) -> Tensor:
        return self._query().distance.unsqueeze(-1)

    def jacobians(self) -> Tuple[List[Tensor], Tensor]:
        res = self._query()
        return [res.distance_gradient.unsqueeze(1)], res.distance.unsqueeze(-1)

    def dim(self) -> int:
        return 1

    def _copy_impl(self, new_name: Optional[str] = None) -> "ManifoldDistanceCostFunction":
        return ManifoldDistanceCostFunction(self.q.copy(), self.field, self.weight.copy(), name=new_name)


def closest_point_layer(
    field: Any,
    optimizer: str = "levenberg_marquardt",
    distance_weight: float = 1.0,
    reference_weight: float = 1e-2,
    max_iterations: int = 20,
    step_size: float = 1.0,
    dtype: torch.dtype = torch.float64,
) -> th.TheseusLayer:
    """A ``TheseusLayer`` solving ``min_q |w_d d(q)|^2 + |w_r (q - q_ref)|^2``.

    Inputs of ``layer.forward``: ``{"q": (B, n) initial guess, "q_ref": (B, n) reference}``.
    ``optimizer`` is ``"gauss_newton"`` or ``"levenberg_marquardt"``.

    Read the answer from ``info.best_solution["q"]`` with ``optimizer_kwargs={"track_best_solution": True}``
    (what :func:`closest_point` does): the field distance is 0 with a zero Jacobian on the whole
    ``phi >= 1`` tube, so a plain Gauss-Newton iterate that lands inside it is pulled fully back to
    ``q_ref`` by the reference term on the next iteration and the last iterate alternates.
    """
    n = check_field(field)
    q = th.Vector(n, name="q", dtype=dtype)
    q_ref = th.Vector(n, name="q_ref", dtype=dtype)
    objective = th.Objective(dtype=dtype)
    objective.add(
        ManifoldDistanceCostFunction(q, field, th.ScaleCostWeight(torch.tensor(distance_weight, dtype=dtype)), "manifold")
    )
    objective.add(th.Difference(q, q_ref, th.ScaleCostWeight(torch.tensor(reference_weight, dtype=dtype)), name="reference"))
    if optimizer == "gauss_newton":
        opt = th.GaussNewton(objective, max_iterations=max_iterations, step_size=step_size)
    elif optimizer == "levenberg_marquardt":
        opt = th.LevenbergMarquardt(objective, max_iterations=max_iterations, step_size=step_size)
    else:
        raise ManifoldError(f"optimizer must be 'gauss_newton' or 'levenberg_marquardt', got {optimizer!r}")
    return th.TheseusLayer(opt)


def closest_point(
    field: Any,
    q0: Tensor,
    q_ref: Tensor | None = None,
    optimizer: str = "levenberg_marquardt",
    reference_weight: float = 1e-2,
    max_iterations: int = 20,
) -> Tensor:
    """Solve :func:`closest_point_layer`'s problem from ``q0: (B, n)`` (reference ``q_ref``, default ``q0``)
    and return the best iterate ``(B, n)``."""
    q0 = q0.detach()
    ref = q0 if q_ref is None else q_ref.detach()
    layer = closest_point_layer(
        field, optimizer=optimizer, reference_weight=reference_weight, max_iterations=max_iterations, dtype=q0.dtype
    )
    _, info = layer.forward({"q": q0.clone(), "q_ref": ref.clone()}, optimizer_kwargs={"track_best_solution": True})
    return info.best_solution["q"].to(q0.device)
