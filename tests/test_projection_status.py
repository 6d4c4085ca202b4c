"""Result flags mean what they say: task-based convergence, per-row statuses, the no-progress safeguard, free rows.

Task residuals are checked against an independent forward kinematics of the planar arm
(``projection_fields.planar_residual``: sums of cosines and sines), not against the library's task map.
"""
import warnings

import pytest
import torch

from torch_manifold import ManifoldGP, ManifoldProjection, manifold_solutions, path_to_manifold, project
from torch_manifold.projection import STATUSES, projection_step, refine_to_task
from torch_manifold.sampling import sample_manifold

from projection_fields import (
    CircleField,
    ConstantField,
    HeavyTailCircleField,
    WobblyCircleField,
    near_manifold_starts,
    planar,
    planar_residual,
)


@pytest.fixture(scope="module")
def coarse_planar():
    """A field fitted on 5 samples traced with step 10: its length-scale covers the whole space."""
    task, target, gp, samples = planar()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coarse = sample_manifold(task, target, step=10, seed=0)
    return task, target, ManifoldGP.fit(coarse)


def test_converged_with_a_task_is_the_task_residual_at_the_returned_rows():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 200, 0.2, seed=11)
    out = project(gp, q0, max_steps=3, task=task, target=target, task_tol=2e-3)
    truth = planar_residual(out.q, target)
    torch.testing.assert_close(out.residual_norm, truth)
    assert torch.equal(out.converged, truth <= 2e-3)
    assert 0 < int(out.converged.sum()) < 200  # both kinds of rows occur: the test can tell them apart
    # field-only success is reported apart, and a field-converged row the task rejects is "field_only"
    field_only = out.field_converged & ~out.converged
    assert bool(field_only.any())
    assert torch.equal(out.has_status("field_only"), field_only)
    assert torch.equal(out.has_status("converged"), out.converged)
    # the default task_tol (1e-6) is beyond the GP's own accuracy: no unrefined row claims it
    strict = project(gp, q0, max_steps=3, task=task, target=target)
    assert not bool(strict.converged.any())
    assert set(strict.status) <= {"field_only", "stalled", "max_steps", "far"}


def test_without_a_task_converged_is_the_field_criterion():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 50, 0.1, seed=12)
    out = project(gp, q0, max_steps=5, method="gauss_newton", tol=1e-4)
    assert out.residual_norm is None
    assert torch.equal(out.converged, out.field_converged)
    assert torch.equal(out.field_converged, gp.distance(out.q) <= 1e-4)
    assert set(out.status) <= set(STATUSES) - {"field_only", "in_collision"}


def test_coarse_step_field_is_not_converged_off_the_manifold(coarse_planar):
    task, target, gp = coarse_planar
    assert gp.num_samples <= 6
    q0 = near_manifold_starts(planar()[3], 50, 0.3, seed=13)
    out = project(gp, q0, max_steps=3, task=task, target=target)
    truth = planar_residual(out.q, target)
    assert float(truth.median()) > 0.1  # the field's answers are far off the manifold ...
    assert not bool(out.converged.any())  # ... and none is reported converged
    assert "converged" not in out.status
    # the field believes many of them are on its manifold: that is what field_only says
    assert bool(out.field_converged.any())
    assert torch.equal(out.has_status("field_only"), out.field_converged)


def test_mean_shift_keeps_stepping_inside_the_phi_above_one_region(coarse_planar):
    # where phi >= 1 the distance is 0, but the mean-shift step still points to the ridge of phi:
    # its own measure (the step length l^2 |g| / phi), not d, decides when a row is done
    task, target, gp = coarse_planar
    q0 = near_manifold_starts(planar()[3], 50, 0.3, seed=13)
    inside = gp.distance(q0) == 0

    def mean_shift_length(q):
        res = gp.query(q)
        return (gp.lengthscale**2 * res.gradient / res.phi.unsqueeze(-1)).norm(dim=-1)

    assert int(inside.sum()) >= 5 and float(mean_shift_length(q0[inside]).min()) > 0.1
    out = project(gp, q0[inside], max_steps=10, method="mean_shift", tol=1e-6)
    assert bool((out.accepted_steps > 0).all())
    shrink = mean_shift_length(out.q) / mean_shift_length(q0[inside])
    assert bool((shrink < 1).all()) and float(shrink.median()) < 0.2


def test_refined_rows_are_converged_only_where_refinement_met_its_tolerance():
    task, target, gp, samples = planar()
    g = torch.Generator().manual_seed(18)
    q0 = (torch.rand(80, 3, generator=g, dtype=torch.float64) * 2 - 1) * 3.1
    out = project(gp, q0, max_steps=1, task=task, target=target, refine=True, refine_iterations=3)
    truth = planar_residual(out.q, target)
    assert torch.equal(out.converged, truth <= 1e-10)
    assert 0 < int(out.converged.sum()) < 80  # the short refinement leaves some rows unfinished
    assert "converged" not in [s for s, c in zip(out.status, out.converged.tolist()) if not c]


def test_step_length_cap_holds():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 40, 0.4, seed=19)
    for method in ("field", "gauss_newton", "mean_shift"):
        moved = (project(gp, q0, max_steps=1, method=method, max_step_length=0.01).q - q0).norm(dim=-1)
        assert float(moved.max()) <= 0.01 + 1e-12
        assert float(moved.max()) >= 0.01 - 1e-12  # the cap is active somewhere: the check can fail
        raw = (projection_step(gp, q0, method, max_step_length=0.01) - q0).norm(dim=-1)
        assert float(raw.max()) <= 0.01 + 1e-12


def test_degenerate_lengthscale_reports_far_rows(coarse_planar):
    task, target, gp, samples = planar()
    tiny = ManifoldGP.fit(samples, lengthscale=1e-3)
    q0 = near_manifold_starts(samples, 30, 0.3, seed=14)
    with_task = project(tiny, q0, max_steps=3, task=task, target=target)
    assert not bool(with_task.converged.any())
    assert float(planar_residual(with_task.q, target).min()) > 1e-2
    field_only = project(tiny, q0, max_steps=3)
    assert field_only.status == ["far"] * 30
    assert not bool(field_only.converged.any()) and not bool(field_only.field_converged.any())


@pytest.mark.parametrize("method", ["field", "gauss_newton", "mean_shift"])
def test_flat_field_reports_flat_and_does_not_move(method):
    q0 = torch.tensor([[2.0, 0.0], [0.1, 0.3]], dtype=torch.float64)
    out = project(ConstantField(), q0, max_steps=4, method=method)
    assert out.status == ["flat", "flat"]
    assert not bool(out.converged.any())
    torch.testing.assert_close(out.q, q0)


@pytest.mark.parametrize("method", ["field", "gauss_newton", "mean_shift"])
def test_no_progress_safeguard_refuses_overshooting_steps(method):
    field = CircleField(distance_scale=5.0)  # every step moves 5x the way to the circle: it overshoots
    q0 = torch.tensor([[2.0, 0.0], [0.0, -1.4], [1.0, 1.5]], dtype=torch.float64)
    d0 = field.query(q0).distance
    raw = projection_step(field, q0, method=method)  # the unguarded step makes every row worse ...
    assert bool((field.query(raw).distance > d0).all())
    out = project(field, q0, max_steps=5, method=method)  # ... and the safeguard refuses it
    assert bool((out.distance <= d0).all())
    torch.testing.assert_close(out.q, q0)
    assert out.accepted_steps.tolist() == [0, 0, 0]
    assert out.status == ["stalled"] * 3


def test_mean_shift_progress_is_phi_up_or_a_shorter_step():
    # far out on a heavy-tailed field the mean-shift steps lengthen while phi grows: still progress
    q0 = torch.tensor([[4.0, 0.0], [0.0, -3.5]], dtype=torch.float64)
    out = project(HeavyTailCircleField(), q0, max_steps=30, method="mean_shift", tol=1e-8)
    assert bool((out.accepted_steps >= 5).all())
    assert float((out.q.norm(dim=-1) - 1).abs().max()) < 0.1  # from 3.0 and 2.5
    # near the circle in float32, phi = 1 - 2e-8 rounds to 1 before and after a step: the shorter step decides
    field = CircleField(distance_scale=0.5)  # each mean-shift step halves the distance
    q1 = torch.tensor([[1.0002, 0.0]], dtype=torch.float32)
    out32 = project(field, q1, max_steps=4, method="mean_shift", tol=1e-9)
    assert int(out32.accepted_steps[0]) == 4
    assert float(out32.q.norm() - 1) < 2e-4 / 8
    # and where phi wobbles at float32 round-off (4e-6 relative, more than a step's true gain) it still converges
    wobbly = WobblyCircleField(distance_scale=0.5)
    q2 = torch.tensor([[1.002, 0.0], [0.0, 1.0015], [-1.003, 0.0], [0.0, -0.998]], dtype=torch.float32)
    out_w = project(wobbly, q2, max_steps=6, method="mean_shift", tol=1e-9)
    assert out_w.accepted_steps.tolist() == [6, 6, 6, 6]
    assert float((out_w.q.norm(dim=-1) - 1).abs().max()) < 1e-4


def test_mean_shift_refuses_a_shorter_step_that_lowers_phi():
    # heavy tail with 4x long steps: from r = 0.5 (s = 0.5) the step (3.2, outwards) lands at s = 2.7, where
    # phi is lower but the next step is shorter (2.6): a shorter step alone must not buy a worse point
    field = HeavyTailCircleField(lengthscale=2.0)
    q0 = torch.tensor([[0.5, 0.0]], dtype=torch.float64)
    raw = projection_step(field, q0, method="mean_shift")
    before, after = field.query(q0), field.query(raw)
    assert float(after.phi) < float(before.phi)
    l2 = field.lengthscale**2
    assert float((l2 * after.gradient / after.phi).norm()) < float((l2 * before.gradient / before.phi).norm())
    out = project(field, q0, max_steps=3, method="mean_shift")
    torch.testing.assert_close(out.q, q0)
    assert out.status == ["stalled"]


def test_safeguard_accepts_overshooting_steps_that_still_make_progress():
    field = CircleField(distance_scale=1.9)  # each step crosses the circle but lands 0.9x as far from it
    q0 = torch.tensor([[2.0, 0.0]], dtype=torch.float64)
    out = project(field, q0, max_steps=8, method="field", tol=1e-12)
    assert int(out.accepted_steps[0]) == 8 and out.status == ["max_steps"]
    torch.testing.assert_close((out.q.norm(dim=-1) - 1).abs(), torch.tensor([0.9**8], dtype=torch.float64))


def test_paths_stop_at_the_stated_criterion_and_never_lose_ground():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 30, 0.4, seed=15)
    p = path_to_manifold(gp, q0, step_size=0.05, task=task, target=target, task_tol=5e-3)
    truth = planar_residual(p.end, target)
    assert torch.equal(p.converged, truth <= 5e-3)
    assert torch.equal(p.field_converged, gp.distance(p.end) <= 1e-4)
    assert set(p.status) <= set(STATUSES)
    # a miscalibrated field whose Gauss-Newton length overshoots 5x: retried steps keep d non-increasing
    field = CircleField(gradient_scale=0.2)
    path = path_to_manifold(field, torch.tensor([[1.2, 0.0], [0.0, 0.7]], dtype=torch.float64), step_size=1.0)
    d = field.query(path.points.reshape(-1, 2)).distance.reshape(path.points.shape[:2])
    assert bool((d[:, 1:] <= d[:, :-1]).all())
    assert bool(path.converged.all())


def _left_half_is_free(q: torch.Tensor) -> torch.Tensor:
    return q[:, 0] > 0.0


def test_rows_in_collision_are_not_converged():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 60, 0.2, seed=16)
    calls = []

    def collision(q):
        calls.append(q.clone())
        return _left_half_is_free(q)

    out = project(gp, q0, max_steps=2, task=task, target=target, refine=True, collision=collision)
    assert len(calls) == 1 and torch.equal(calls[0], out.q)  # tested once, at the returned (refined) rows
    exact = planar_residual(out.q, target) <= 1e-8
    free = out.q[:, 0] > 0.0
    assert torch.equal(out.free, free)
    assert torch.equal(out.converged, exact & free)
    assert torch.equal(out.has_status("in_collision"), exact & ~free)
    assert bool((exact & ~free).any()) and bool((exact & free).any())
    layer = ManifoldProjection(gp, max_steps=2, task=task, target=target, refine=True, collision=_left_half_is_free)
    assert torch.equal(layer.result(q0).converged, out.converged)


def test_collision_answers_are_checked():
    task, target, gp, samples = planar()
    q0 = samples.q[:4]
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        project(gp, q0, collision=lambda q: torch.ones(4, 1, dtype=torch.bool))
    with pytest.raises(TypeError, match="bool"):
        project(gp, q0, collision=lambda q: torch.ones(4))
    with pytest.raises(TypeError, match="callable"):
        project(gp, q0, collision=True)


def test_manifold_solutions_keep_only_free_solutions():
    task, target, gp, samples = planar()
    kwargs = dict(task=task, target=target, n_candidates=300)
    every = manifold_solutions(gp, 10, generator=torch.Generator().manual_seed(3), **kwargs)
    free = manifold_solutions(gp, 10, generator=torch.Generator().manual_seed(3), collision=_left_half_is_free,
                              **kwargs)
    assert bool((free.q[:, 0] > 0).all())
    assert float(planar_residual(free.q, target).max()) <= 1e-8
    assert free.n_in_collision > 0 and every.n_in_collision == 0
    assert free.n_valid + free.n_in_collision == every.n_valid
    with pytest.raises(RuntimeError, match="in collision"):
        manifold_solutions(gp, 2, generator=torch.Generator().manual_seed(3),
                           collision=lambda q: torch.zeros(q.shape[0], dtype=torch.bool), **kwargs)


def test_refinement_judges_the_rows_it_returns():
    task, target, gp, samples = planar()
    q0 = near_manifold_starts(samples, 20, 0.05, seed=17)
    ref64 = refine_to_task(task, target, q0, tol=1e-10)
    assert bool(ref64.converged.all()) and float(planar_residual(ref64.q, target).max()) <= 1e-10
    # float32 rows cannot hold a 1e-10 solution: the flag says so, and the residual is that of the float32 rows
    ref32 = refine_to_task(task, target, q0.float(), tol=1e-10)
    assert ref32.q.dtype == torch.float32
    torch.testing.assert_close(ref32.residual_norm, planar_residual(ref32.q, target), rtol=1e-6, atol=1e-12)
    assert not bool(ref32.converged.any())
    assert bool(refine_to_task(task, target, q0.float(), tol=1e-5).converged.all())
