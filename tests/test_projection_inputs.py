"""Inputs the query layer shares with the rest of the library: empty batches, integer and half-precision q,
device mismatches, and the renamed arguments' deprecated aliases."""
import copy
import math
import warnings

import pytest
import torch

from torch_manifold import (
    ManifoldDistanceCost,
    ManifoldProjection,
    TrajectoryCost,
    manifold_distance,
    manifold_solutions,
    path_to_manifold,
    project,
    smoothness_cost,
)
from torch_manifold.field import field_batch, query_finite
from torch_manifold.integrations import ManifoldMPPICost, optimize_trajectory
from torch_manifold.projection import projection_step, refine_to_task

from projection_fields import CircleField, CountingField, near_manifold_starts, planar, planar_residual

# ---------------------------------------------------------------- empty batches


def test_empty_batches_give_empty_results_without_querying_the_field():
    task, target, gp, samples = planar()
    field = CountingField(gp)
    q = torch.zeros(0, 3, dtype=torch.float64)
    out = project(field, q, max_steps=3, task=task, target=target, refine=True,
                  collision=lambda x: torch.ones(x.shape[0], dtype=torch.bool))
    assert out.q.shape == (0, 3) and out.converged.shape == (0,) and out.status == []
    assert out.residual_norm.shape == (0,) and out.free.shape == (0,)
    assert project(field, q).distance.shape == (0,)
    assert projection_step(field, q).shape == (0, 3)
    p = path_to_manifold(field, q, task=task, target=target)
    assert p.points.shape[0] == 0 and p.lengths.shape == (0,) and p.as_list() == []
    assert manifold_distance(field, q).shape == (0,)
    assert manifold_distance(field, torch.zeros(0, 4, 3)).shape == (0, 4)
    assert ManifoldDistanceCost(field, "all")(torch.zeros(0, 4, 3)).shape == (0,)
    assert TrajectoryCost(field)(torch.zeros(0, 4, 3)).shape == (0,)
    assert smoothness_cost(torch.zeros(0, 4, 3)).shape == (0,)
    opt = optimize_trajectory(field, q, horizon=4)
    assert opt.trajectory.shape == (0, 4, 3) and opt.cost.shape == (0,) and opt.terminal_distance.shape == (0,)
    ref = refine_to_task(task, target, q)
    assert ref.q.shape == (0, 3) and ref.residual.shape == (0, task.m) and ref.converged.shape == (0,)
    assert ManifoldProjection(field)(q).shape == (0, 3)
    assert ManifoldMPPICost(field).running(q, q).shape == (0,)
    assert field.batches == []  # nothing above handed the field an empty batch


# ---------------------------------------------------------------- integer q


def test_integer_q_is_converted_to_the_field_dtype_in_every_layer():
    task, target, gp, samples = planar()
    qi = torch.tensor([[1, -1, 2], [0, 2, -2], [-1, 1, 1]])
    qd = qi.double()
    qb, single, n = field_batch(gp, qi)
    assert qb.dtype == torch.float64 and not single and n == 3
    gp32 = copy.deepcopy(gp).to(torch.float32)
    assert field_batch(gp32, qi)[0].dtype == torch.float32  # the receiving field's own dtype
    assert field_batch(CircleField(), torch.tensor([1, 2]))[0].dtype == torch.float64  # a field without one
    torch.testing.assert_close(project(gp, qi, max_steps=2).q, project(gp, qd, max_steps=2).q)
    torch.testing.assert_close(projection_step(gp, qi), projection_step(gp, qd))
    torch.testing.assert_close(path_to_manifold(gp, qi).points, path_to_manifold(gp, qd).points)
    torch.testing.assert_close(manifold_distance(gp, qi), manifold_distance(gp, qd))
    traj = qi.unsqueeze(0)
    torch.testing.assert_close(ManifoldDistanceCost(gp, "all")(traj), ManifoldDistanceCost(gp, "all")(traj.double()))
    torch.testing.assert_close(smoothness_cost(traj), smoothness_cost(traj.double()))
    torch.testing.assert_close(refine_to_task(task, target, qi).q, refine_to_task(task, target, qd).q)
    assert project(gp, qi.bool()).q.dtype == torch.float64


def test_complex_q_is_refused():
    with pytest.raises(TypeError, match="real"):
        project(planar()[2], torch.zeros(2, 3, dtype=torch.complex64))


# ---------------------------------------------------------------- float16 / bfloat16


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_queries_are_computed_in_float32_and_returned_in_their_dtype(dtype):
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 50, 0.3, seed=21)
    qh = q0.to(dtype)
    ref = project(gp, qh.double(), max_steps=3, task=task, target=target)
    out = project(gp, qh, max_steps=3, task=task, target=target)
    assert out.q.dtype == dtype and out.distance.dtype == dtype
    truth = planar_residual(out.q, target)
    # the answers are as good as the float64 ones up to the dtype's rounding of q ...
    assert float(truth.median()) < 2 * float(ref.residual_norm.median()) + 20 * torch.finfo(dtype).eps
    # ... and the flags describe the rounded rows
    assert torch.equal(out.converged, truth <= 1e-6)
    assert not bool(out.converged.any())
    loose = project(gp, qh, max_steps=3, task=task, target=target, task_tol=5e-2)
    assert torch.equal(loose.converged, planar_residual(loose.q, target) <= 5e-2) and bool(loose.converged.any())
    torch.testing.assert_close(projection_step(gp, qh).double(), projection_step(gp, qh.double()),
                               atol=4 * torch.finfo(dtype).eps * math.pi, rtol=0)
    path = path_to_manifold(gp, qh[:10], step_size=0.05, tol=1e-2)
    assert path.points.dtype == dtype
    assert float(planar_residual(path.end, target).median()) < 2e-2


def test_half_precision_field_flags_describe_the_rounded_rows():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 60, 0.3, seed=24)  # starts where rounding to float16 costs rows
    out = project(gp, q0.half(), max_steps=6, method="gauss_newton", tol=2e-4)
    assert out.q.dtype == torch.float16
    assert torch.equal(out.field_converged, gp.distance(out.q.float()) <= 2e-4)
    # rounding to float16 costs some rows the float32 iterate had: the flags must notice
    full = project(gp, q0.float(), max_steps=6, method="gauss_newton", tol=2e-4)
    assert int(out.field_converged.sum()) < int(full.field_converged.sum())
    assert set(out.has_status("stalled").nonzero().flatten().tolist()) >= set(
        (full.field_converged & ~out.field_converged).nonzero().flatten().tolist())


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_costs_match_float64(dtype):
    task, target, gp, samples = planar()
    traj = near_manifold_starts(samples, 12, 0.3, seed=22).reshape(3, 4, 3)
    th = traj.to(dtype)
    cost = ManifoldDistanceCost(gp, "all")
    c16, c64 = cost(th), cost(th.double())
    assert c16.dtype == dtype and bool((c64 > 1e-3).all())
    torch.testing.assert_close(c16.double(), c64, rtol=3e-2, atol=1e-4)
    torch.testing.assert_close(smoothness_cost(th).double(), smoothness_cost(th.double()), rtol=3e-2, atol=0)
    torch.testing.assert_close(ManifoldMPPICost(gp).distance(th[0]).double(), gp.distance(th[0].double()),
                               rtol=3e-2, atol=1e-4)


def test_half_precision_trajectory_optimisation():
    task, target, gp, samples = planar()
    start = near_manifold_starts(samples, 2, 0.5, seed=23)
    out = optimize_trajectory(gp, start.half(), horizon=4, iterations=5)
    assert out.trajectory.dtype == torch.float16
    assert float(gp.distance(out.trajectory[:, -1].double()).max()) < 0.05


# ---------------------------------------------------------------- devices


def test_device_mismatches_name_both_sides():
    task, target, gp, samples = planar()
    q = samples.q[:3]
    meta_gp = copy.deepcopy(gp).to("meta")
    for call in (
        lambda: project(meta_gp, q),
        lambda: projection_step(meta_gp, q),
        lambda: path_to_manifold(meta_gp, q),
        lambda: manifold_distance(meta_gp, q),
        lambda: ManifoldDistanceCost(meta_gp)(q.unsqueeze(0)),
        lambda: optimize_trajectory(meta_gp, q),
    ):
        with pytest.raises(ValueError, match="is on cpu but the field is on meta"):
            call()
    meta_task = copy.deepcopy(task).to("meta")
    with pytest.raises(ValueError, match="q is on cpu but the task is on meta"):
        project(gp, q, task=meta_task, target=target)
    with pytest.raises(ValueError, match="q is on cpu but the task is on meta"):
        refine_to_task(meta_task, target, q)
    with pytest.raises(ValueError, match="start is on meta but the trajectory is on cpu"):
        smoothness_cost(q.unsqueeze(0), start=torch.zeros(3, device="meta"))


# ---------------------------------------------------------------- renamed arguments


def _deprecated(fn):
    with pytest.warns(DeprecationWarning, match="deprecated"):
        return fn()


def test_renamed_arguments_keep_working_with_a_deprecation_warning():
    task, target, gp, samples = planar()
    q = near_manifold_starts(samples, 8, 0.2, seed=24)
    new = project(gp, q, max_steps=2, max_step_length=0.05)
    old = _deprecated(lambda: project(gp, q, steps=2, max_step=0.05))
    torch.testing.assert_close(old.q, new.q)
    assert torch.equal(_deprecated(lambda: new.steps), new.accepted_steps)
    torch.testing.assert_close(_deprecated(lambda: projection_step(gp, q, max_step=0.01)),
                               projection_step(gp, q, max_step_length=0.01))
    layer = _deprecated(lambda: ManifoldProjection(gp, steps=3))
    assert layer.max_steps == 3 and _deprecated(lambda: layer.steps) == 3
    p = path_to_manifold(gp, q)
    assert torch.equal(_deprecated(lambda: p.steps), p.accepted_steps)
    torch.testing.assert_close(_deprecated(lambda: refine_to_task(task, target, q, damping=1e-6)).q,
                               refine_to_task(task, target, q, damping_floor=1e-6).q)
    g = torch.Generator().manual_seed(0)
    sol = _deprecated(lambda: manifold_solutions(gp, 3, n_candidates=50, steps=2, generator=g))
    torch.testing.assert_close(sol.q, manifold_solutions(gp, 3, n_candidates=50, max_steps=2,
                                                         generator=torch.Generator().manual_seed(0)).q)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ValueError, match="max_steps= only"):
            project(gp, q, steps=2, max_steps=3)


def test_query_finite_answers_an_empty_batch_itself():
    field = CountingField(CircleField())
    res = query_finite(field, torch.zeros(0, 2))
    assert res.phi.shape == (0,) and res.gradient.shape == (0, 2) and field.batches == []
