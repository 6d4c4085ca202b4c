"""theseus-ai adapter: the field distance as a ``th.CostFunction`` for Gauss-Newton / LM solvers.

Needs ``theseus-ai`` (``pip install theseus-ai``); importing this module without it raises ImportError.
"""
from __future__ import annotations

import theseus as th
import torch

from ..errors import ManifoldError
from ..field import Field, FieldQuery, check_field, field_batch, query_finite, working_dtype
from ..validation import check_positive

Tensor = torch.Tensor

OPTIMIZERS = ("gauss_newton", "levenberg_marquardt")


class ManifoldDistanceCostFunction(th.CostFunction):
    """Error ``d(q)`` (``(B, 1)``) of a ``th.Vector`` configuration ``q`` of ``dof = n``, with Jacobian
    ``grad d`` (``(B, 1, n)``) from the field's analytic gradient.

    Minimising ``|w d(q)|^2`` pulls ``q`` onto the manifold; add e.g. ``th.Difference(q, q_ref, w_ref)``
    to pick the solution closest to a reference (the distance alone has a rank-1 Gauss-Newton matrix).
    The field is held by reference (not a theseus variable) and is not copied by ``copy()``.
    """

    def __init__(self, q: th.Vector, field: Field, cost_weight: th.CostWeight, name: str | None = None) -> None:
        super().__init__(cost_weight, name=name)
        n = check_field(field)
        if q.dof() != n:
            raise ManifoldError(f"q has dof {q.dof()} but the field is defined on dimension {n}")
        self.q = q
        self.field = field
        self.register_optim_vars(["q"])

    def _query(self) -> FieldQuery:
        return query_finite(self.field, self.q.tensor)

    def error(self) -> Tensor:
        return self._query().distance.unsqueeze(-1)

    def jacobians(self) -> tuple[list[Tensor], Tensor]:
        res = self._query()
        return [res.distance_gradient.unsqueeze(1)], res.distance.unsqueeze(-1)

    def dim(self) -> int:
        return 1

    def _copy_impl(self, new_name: str | None = None) -> ManifoldDistanceCostFunction:
        return ManifoldDistanceCostFunction(self.q.copy(), self.field, self.weight.copy(), name=new_name)


def closest_point_layer(
    field: Field,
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
    if optimizer not in OPTIMIZERS:
        raise ManifoldError(f"optimizer must be 'gauss_newton' or 'levenberg_marquardt', got {optimizer!r}")
    q = th.Vector(n, name="q", dtype=dtype)
    q_ref = th.Vector(n, name="q_ref", dtype=dtype)
    w_d = th.ScaleCostWeight(torch.tensor(check_positive(distance_weight, "distance_weight"), dtype=dtype))
    w_r = th.ScaleCostWeight(torch.tensor(check_positive(reference_weight, "reference_weight"), dtype=dtype))
    objective = th.Objective(dtype=dtype)
    objective.add(ManifoldDistanceCostFunction(q, field, w_d, "manifold"))
    objective.add(th.Difference(q, q_ref, w_r, name="reference"))
    solver = th.GaussNewton if optimizer == "gauss_newton" else th.LevenbergMarquardt
    opt = solver(objective, max_iterations=max_iterations, step_size=step_size)
    return th.TheseusLayer(opt)


def closest_point(
    field: Field,
    q0: Tensor,
    q_ref: Tensor | None = None,
    optimizer: str = "levenberg_marquardt",
    reference_weight: float = 1e-2,
    max_iterations: int = 20,
) -> Tensor:
    """Solve :func:`closest_point_layer`'s problem from ``q0: (B, n)`` (reference ``q_ref``, default ``q0``)
    and return the best iterate ``(B, n)`` (``(n,)`` for a single ``q0``).

    ``q0`` is validated like every field query (integer input in the field's dtype, float16/bfloat16 solved
    in float32 and returned in their dtype); ``q_ref`` must match its shape; an empty batch gives an empty result.
    """
    x0, single, n = field_batch(field, q0, "q0")
    ref = x0 if q_ref is None else field_batch(field, q_ref, "q_ref")[0]
    if ref.shape != x0.shape:
        raise ManifoldError(f"q_ref must have the shape of q0 {tuple(x0.shape)}, got {tuple(ref.shape)}")
    out_dtype = x0.dtype
    if x0.shape[0] == 0:
        return x0.detach()[0] if single else x0.detach()
    work = working_dtype(out_dtype)
    x0, ref = x0.detach().to(work), ref.detach().to(device=x0.device, dtype=work)
    layer = closest_point_layer(
        field, optimizer=optimizer, reference_weight=reference_weight, max_iterations=max_iterations, dtype=work
    )
    _, info = layer.forward({"q": x0.clone(), "q_ref": ref.clone()}, optimizer_kwargs={"track_best_solution": True})
    best = info.best_solution
    if best is None:  # theseus fills it whenever track_best_solution=True
        raise RuntimeError("theseus returned no best solution")
    out = best["q"].to(device=x0.device, dtype=out_dtype)
    return out[0] if single else out
