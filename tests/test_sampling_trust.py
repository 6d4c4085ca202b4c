"""Sampling answers that could be silently wrong: wrapping, limits, zigzag gain, degenerate runs, empty input."""
import math

import pytest
import torch

from torch_manifold import PlanarArm, robots
from torch_manifold.errors import ManifoldError, ManifoldWarning, UnreachableTargetError
from torch_manifold.sampling import random_ik_samples, sample_manifold, solve_ik

from _sampling_truth import LINKS, nearest_distance, self_motion_loop, wrap

ARM = PlanarArm(LINKS)
TARGET = torch.tensor([0.3, 0.4], dtype=torch.float64)


def test_a_loop_across_the_seam_is_traced_in_wrapped_coordinates():
    target = torch.tensor([-0.3, -0.4], dtype=torch.float64)  # behind the base: joint 1 sweeps through +-pi
    s = sample_manifold(ARM, target, step=0.1, seed=0)
    assert float(s.q.min()) >= -math.pi and float(s.q.max()) < math.pi
    # the loop crosses +-pi on some joint: consecutive samples there are 2 pi apart in raw coordinates
    raw_jump = s.q.diff(dim=0).abs().max()
    assert float(raw_jump) > math.pi
    # ... and one step apart in the wrapped space, and every sample lies on the analytic loop
    assert float(wrap(s.q.diff(dim=0)).norm(dim=-1).max()) <= 0.16
    assert float(nearest_distance(s.q, self_motion_loop(target)).max()) <= 0.02  # the dense truth is a polyline
    assert float(ARM.residual(s.q, target).norm(dim=-1).max()) <= 1e-6


def test_the_frontier_respects_joint_limits():
    lower = torch.tensor([-math.pi, -1.0, -0.5], dtype=torch.float64)
    upper = torch.tensor([math.pi, 1.5, 2.0], dtype=torch.float64)
    task = PlanarArm(LINKS, components=("x",), lower=lower, upper=upper)
    s = sample_manifold(task, torch.tensor([0.05]), step=0.3, respect_limits=True, seed=0)
    assert s.settings["manifold_dim"] == 2 and len(s) > 50
    assert bool(((s.q >= lower - 1e-12) & (s.q <= upper + 1e-12)).all())
    # the limits cut the manifold: some sample sits within a step of a limit (the walk went up to it)
    gap = torch.minimum(s.q - lower, upper - s.q)[:, 1:].min()
    assert float(gap) <= 0.3


def test_zigzag_residuals_sit_well_above_newton_and_grow_with_gamma():
    newton = sample_manifold(ARM, TARGET, step=0.5, seed=0)
    low = sample_manifold(ARM, TARGET, method="zigzag", step=0.5, gamma=1.05, seed=0)
    high = sample_manifold(ARM, TARGET, method="zigzag", step=0.5, gamma=1.5, seed=0)
    res = {k: ARM.residual(s.q, TARGET).norm(dim=-1)[1:].mean() for k, s in
           (("newton", newton), ("low", low), ("high", high))}
    assert float(res["low"]) > 100 * float(res["newton"])  # zigzag stops at the crossing, not at tol
    assert float(res["high"]) > 3 * float(res["low"])  # the overshoot leaves |1 - gamma| of the residual
    # zigzag samples lie on both sides of the manifold: the residual's sign along the normal alternates
    J = ARM.jacobian(low.q, TARGET)
    r = ARM.residual(low.q, TARGET)
    normal = torch.linalg.svd(J, full_matrices=False)[0][:, :, 0]
    side = (normal * r).sum(-1)
    big = side.abs() > 1e-6
    assert bool((side[big] > 0).any()) and bool((side[big] < 0).any())


def test_a_diverging_zigzag_gain_is_refused():
    with pytest.raises(ManifoldError, match="gamma must be in"):
        sample_manifold(ARM, TARGET, method="zigzag", step=0.5, gamma=3.0)


def test_a_step_coarse_against_the_manifold_warns():
    with pytest.warns(ManifoldWarning, match="coarse against this manifold"):
        s = sample_manifold(ARM, TARGET, step=4.0, seed=0)
    assert len(s) < 8


def test_a_target_at_a_singular_configuration_warns():
    reach = sum(LINKS) - 1e-7  # the arm almost fully stretched: the manifold shrinks to a point
    with pytest.warns(ManifoldWarning, match="near-singular"):
        sample_manifold(ARM, torch.tensor([reach, 0.0]), step=0.1, tol=1e-6, seed=0, init_iter=300, on_budget="ignore")


def test_an_unattainable_tolerance_warns_and_names_tol():
    panda = robots.load("panda", kind="pose")
    target = panda(torch.tensor([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6], dtype=torch.float64))
    with pytest.warns(ManifoldWarning, match="below the floating-point resolution.*raise tol"):
        with pytest.raises(UnreachableTargetError, match="loosen tol"):
            sample_manifold(panda, target, step=0.5, tol=1e-30, seed=0, init_iter=20, periodic=True)


def test_empty_families_are_refused_clearly():
    with pytest.raises(ManifoldError, match="no rows"):
        sample_manifold(ARM, torch.zeros(0, 2), step=0.5)
    with pytest.raises(ManifoldError, match="no rows"):
        random_ik_samples(ARM, torch.zeros(0, 2), 5)


def test_deprecated_keyword_names_still_work():
    with pytest.warns(DeprecationWarning, match="n_guesses"):
        s = sample_manifold(ARM, TARGET, step=0.5, n_seeds=8, seed=0)
    assert s.settings["n_guesses"] == 8
    with pytest.raises(TypeError, match="unexpected keyword"):
        sample_manifold(ARM, TARGET, step=0.5, n_seedz=8)


@pytest.mark.parametrize("solver", ["random_ik", "solve_ik"])
def test_ik_solutions_stay_inside_the_panda_joint_limits(solver):
    panda = robots.load("panda", kind="pose")
    q_ref = torch.tensor([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6], dtype=torch.float64)
    target = panda(q_ref)
    lo, hi = panda.lower, panda.upper
    if solver == "random_ik":
        s = random_ik_samples(panda, target, 20, seed=0, max_rounds=20)
        q, ok = s.q, torch.ones(len(s), dtype=torch.bool)
    else:
        g = torch.Generator().manual_seed(0)
        q0 = (torch.rand(200, 7, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
        res = solve_ik(panda, target, q0)
        q, ok = res.q, res.converged
        assert int(ok.sum()) > 10
    inside = ((q >= lo - 1e-12) & (q <= hi + 1e-12)).all(-1)
    assert bool(inside[ok].all())
    assert float(panda.residual(q[ok], target).norm(dim=-1).max()) <= 1e-6
    # without the rule the same solver wanders outside: the test would see it
    if solver == "solve_ik":
        free = solve_ik(panda, target, q0, respect_limits=False)
        outside = ~((free.q >= lo) & (free.q <= hi)).all(-1) & free.converged
        assert int(outside.sum()) > 0
