"""Random-IK baseline, the batched solver and the coverage metric."""
import math

import pytest
import torch

from torch_manifold import PlanarArm
from torch_manifold.sampling import coverage_volume, random_ik_samples, sample_manifold, solve_ik
from torch_manifold.solvers.linalg import canonical_null_direction, damped_step, null_direction

ARM = PlanarArm((0.3, 0.25, 0.2))
TARGET = torch.tensor([0.3, 0.4])


def test_solve_ik_batched_reaches_the_target():
    q0 = torch.rand(64, 3, dtype=torch.float64) * 6 - 3
    res = solve_ik(ARM, TARGET, q0, tol=1e-10)
    assert bool(res.converged.all())
    assert float((ARM(res.q) - TARGET).abs().max()) <= 1e-10
    single = solve_ik(ARM, TARGET, q0[0], tol=1e-10)
    assert single.q.shape == (3,) and bool(single.converged)


@pytest.mark.parametrize("as_numpy", [False, True])
def test_linear_algebra_kernels_match_the_pseudo_inverse(as_numpy):
    J = torch.randn(5, 2, 3, dtype=torch.float64)
    r = torch.randn(5, 2, dtype=torch.float64)
    v_ref = torch.randn(5, 3, dtype=torch.float64)
    pinv_step = -(torch.linalg.pinv(J) @ r.unsqueeze(-1)).squeeze(-1)
    arr = (lambda t: t.numpy()) if as_numpy else (lambda t: t)
    back = torch.as_tensor
    v = back(null_direction(arr(J), arr(v_ref)))
    assert torch.allclose((J @ v.unsqueeze(-1)).squeeze(-1), torch.zeros(5, 2, dtype=torch.float64), atol=1e-12)
    assert bool(((v * v_ref).sum(-1) > 0).all()) and torch.allclose(v.norm(dim=-1), torch.ones(5, dtype=torch.float64))
    # the null direction is the last right singular vector up to sign (an independent SVD in the test)
    ref = torch.linalg.svd(J, full_matrices=True)[2][:, -1]
    assert torch.allclose((v * ref).sum(-1).abs(), torch.ones(5, dtype=torch.float64), atol=1e-12)
    c = back(canonical_null_direction(arr(J)))
    assert torch.allclose(c.abs().max(-1).values, c.max(-1).values)  # largest entry positive
    step = back(damped_step(arr(J), arr(r), damping=0.0, damping_floor=0.0))
    assert torch.allclose(step, pinv_step, atol=1e-10)
    # a rank-deficient row (J's rows parallel) falls back to the SVD and stays a unit null direction
    Js = J.clone()
    Js[0, 1] = 2.0 * Js[0, 0]
    vs = back(null_direction(arr(Js), arr(v_ref)))
    assert torch.isfinite(vs).all() and torch.allclose(vs.norm(dim=-1), torch.ones(5, dtype=torch.float64))


@pytest.mark.parametrize("sequential", [False, True])
def test_random_ik_gives_n_solutions(sequential):
    s = random_ik_samples(ARM, TARGET, 12, seed=0, sequential=sequential)
    assert len(s) == 12 and s.method == "random_ik"
    assert float(ARM.residual(s.q, TARGET).norm(dim=-1).max()) <= 1e-6
    fam = random_ik_samples(ARM, torch.tensor([[0.3, 0.4], [0.5, 0.1]]), 7, seed=0)
    assert torch.bincount(fam.task_index).tolist() == [7, 7]
    res = ARM.residual(fam.q, fam.targets[fam.task_index]).norm(dim=-1)
    assert float(res.max()) <= 1e-6


def test_coverage_of_one_ball_is_its_volume():
    q = torch.tensor([[0.013, -0.21, 0.4]], dtype=torch.float64)
    v = coverage_volume(q, spacing=0.05, eps=0.5)
    ball = 4.0 / 3.0 * math.pi * 0.5**3
    assert abs(v - ball) / ball < 0.02
    # far apart: volumes add; a duplicate adds nothing; small chunks give the same count
    far = q + torch.tensor([0.0, 2.0, 0.0], dtype=torch.float64)
    two = torch.cat((q, far))
    assert abs(coverage_volume(two, 0.05, 0.5) - v - coverage_volume(far, 0.05, 0.5)) < 1e-12
    assert coverage_volume(torch.cat((q, q)), 0.05, 0.5) == v
    assert coverage_volume(two, 0.05, 0.5, chunk=1000) == coverage_volume(two, 0.05, 0.5)
    assert coverage_volume(two, 0.05, 0.5, dense_limit=0) == coverage_volume(two, 0.05, 0.5)  # unique path


def test_coverage_wraps_periodic_joints():
    a = torch.tensor([[math.pi - 0.05, 0.0, 0.0]], dtype=torch.float64)
    b = torch.tensor([[-math.pi + 0.05, 0.0, 0.0]], dtype=torch.float64)  # 0.1 apart across +-pi
    single = coverage_volume(a, 0.05, 0.5)
    union = coverage_volume(torch.cat((a, b)), 0.05, 0.5)
    assert union < 1.4 * single  # heavily overlapping balls, not two
    # without wrapping the two balls are far apart and each is clipped at the box face
    flat = coverage_volume(torch.cat((a, b)), 0.05, 0.5, periodic=torch.zeros(3, dtype=torch.bool))
    assert flat < 2 * single and flat > union


def test_coverage_grows_with_finer_sampling():
    coarse = sample_manifold(ARM, TARGET, step=1.0, seed=0)
    fine = sample_manifold(ARM, TARGET, step=0.1, seed=0)
    assert coverage_volume(fine, eps=0.05, spacing=0.01) > 5 * coverage_volume(coarse, eps=0.05, spacing=0.01)
    mid = sample_manifold(ARM, TARGET, step=0.5, seed=0)
    assert coverage_volume(mid, task=ARM) > coverage_volume(coarse, task=ARM)


def test_float32_task_and_samples_to():
    arm32 = PlanarArm((0.3, 0.25, 0.2)).to(torch.float32)
    s = sample_manifold(arm32, TARGET, step=0.2, tol=1e-5, seed=0)
    assert s.q.dtype == torch.float32 and bool(s.settings["traversals"][0]["closed"].all())
    assert float(arm32.residual(s.q, TARGET).norm(dim=-1).max()) <= 1e-5
    s64 = s.to(torch.float64)
    assert s64.q.dtype == torch.float64 and s64.component.dtype == torch.long and len(s64) == len(s)
    part = s64.select(s64.residual_norm < 1e-6)
    assert len(part) == int((s.residual_norm < 1e-6).sum()) and len(s64.for_target(0)) == len(s)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_random_ik_names_the_best_residual_of_an_unreachable_target(backend):
    """Beyond the arm's reach (0.75 m) the nearest any guess gets is the reach itself: residual 2.0 - 0.75."""
    from torch_manifold.errors import UnreachableTargetError

    targets = torch.tensor([[0.3, 0.4], [2.0, 0.0]], dtype=torch.float64)
    with pytest.raises(UnreachableTargetError, match=r"target 1 looks unreachable.*best residual 1\.25 "):
        random_ik_samples(ARM, targets, 4, seed=0, max_rounds=2, backend=backend)
