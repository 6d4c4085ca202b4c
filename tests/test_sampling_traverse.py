"""1-D traversal on the 3-link planar arm against the analytic self-motion loop."""
import math
import warnings

import pytest
import torch

from torch_manifold import FunctionTask, PlanarArm
from torch_manifold.sampling import sample_manifold

from _sampling_truth import LINKS, loop_length, nearest_distance, self_motion_loop, wrap

TARGET = (0.3, 0.4)  # |p| = 0.5: one self-motion loop of length ~14.0 rad (the paper's 140 samples at beta 0.1)


@pytest.fixture(scope="module")
def truth():
    return self_motion_loop(TARGET)


@pytest.mark.parametrize("beta", [1.0, 0.5, 0.1])
def test_newton_loop_closes_on_the_manifold(truth, beta):
    arm = PlanarArm(LINKS)
    s = sample_manifold(arm, torch.tensor(TARGET), step=beta, seed=0)
    tr = s.settings["traversals"][0]
    assert bool(tr["closed"].all()) and not bool(tr["budget_hit"].any())
    # every sample is on the manifold (public, validated residual)
    res = arm.residual(s.q, torch.tensor(TARGET)).norm(dim=-1)
    assert float(res.max()) <= 1e-6
    assert torch.allclose(res, s.residual_norm, atol=1e-12)
    # count ~ length / beta (+ the start and the closing overlap)
    expected = loop_length(truth) / beta
    assert abs(len(s) - expected) <= max(2.0, 0.05 * expected)
    # the samples cover the whole loop: no analytic point farther than ~beta/2 from a sample
    assert float(nearest_distance(truth, s.q).max()) <= 0.65 * beta
    # path order: consecutive samples are one step apart (sign-continuous direction, no jumps back)
    gaps = wrap(s.q.diff(dim=0)).norm(dim=-1)
    assert float(gaps.max()) <= 1.6 * beta
    assert float(gaps.median()) >= 0.8 * beta


def test_tangent_predictor_also_closes(truth):
    arm = PlanarArm(LINKS)
    s = sample_manifold(arm, torch.tensor(TARGET), step=0.5, predictor="tangent", seed=1)
    assert bool(s.settings["traversals"][0]["closed"].all())
    assert float(s.residual_norm.max()) <= 1e-6
    assert float(nearest_distance(truth, s.q).max()) <= 0.65 * 0.5


def test_zigzag_closes_and_stays_near(truth):
    arm = PlanarArm(LINKS)
    s = sample_manifold(arm, torch.tensor(TARGET), method="zigzag", step=0.1, seed=0)
    assert bool(s.settings["traversals"][0]["closed"].all())
    assert abs(len(s) - loop_length(truth) / 0.1) <= 7
    res = arm.residual(s.q, torch.tensor(TARGET)).norm(dim=-1)
    assert 0 < float(res.mean()) < 1e-3
    assert float(nearest_distance(truth, s.q).max()) <= 0.07


def test_zigzag_samples_lie_on_both_sides():
    # unit circle in R^2 (codimension 1): the residual's sign says which side a sample is on
    circle = FunctionTask(lambda q: (q * q).sum(-1, keepdim=True) - 1.0, n=2, m=1,
                          lower=torch.full((2,), -2.0), upper=torch.full((2,), 2.0), periodic=torch.zeros(2, dtype=torch.bool))
    s = sample_manifold(circle, torch.tensor([0.0]), method="zigzag", step=0.3, gamma=1.5, tol=1e-12, seed=0)
    r = circle.residual(s.q, torch.tensor([0.0])).squeeze(-1)
    inside, outside = int((r < 0).sum()), int((r > 0).sum())
    assert inside >= 5 and outside >= 5, (inside, outside)
    # and the samples are near the circle, with the count ~ 2 pi / beta
    assert float(r.abs().max()) < 0.1
    assert abs(len(s) - 2 * math.pi / 0.3) <= 3
    # Newton on the same task puts every sample on the circle
    n = sample_manifold(circle, torch.tensor([0.0]), step=0.3, seed=0)
    assert float(circle.residual(n.q, torch.tensor([0.0])).abs().max()) <= 1e-6


def test_open_arc_with_limits_is_traced_both_ways(truth):
    lower = torch.tensor([-math.pi, -math.pi, 0.3])
    upper = torch.tensor([math.pi, math.pi, math.pi])
    arm = PlanarArm(LINKS, lower=lower, upper=upper)
    s = sample_manifold(arm, torch.tensor(TARGET), step=0.1, respect_limits=True, seed=0)
    tr = s.settings["traversals"][0]
    assert int(tr["limit_stops"].sum()) == 2  # both walks ended at the limit: an open arc
    assert bool(((s.q >= lower) & (s.q <= upper)).all())
    inside = truth[(truth[:, 2] >= 0.3)]
    assert float(nearest_distance(inside, s.q).max()) <= 0.1
    # the arc ends within one step of the limit on both sides
    assert float(s.q[:, 2].min()) <= 0.3 + 0.1


def test_budget_warns_or_raises():
    arm = PlanarArm(LINKS)
    with pytest.warns(RuntimeWarning, match="budget"):
        s = sample_manifold(arm, torch.tensor(TARGET), step=0.1, max_steps=5, seed=0)
    assert len(s) == 11 and bool(s.settings["budget_hit"].all())
    with pytest.raises(RuntimeError, match="budget"):
        sample_manifold(arm, torch.tensor(TARGET), step=0.1, max_steps=5, on_budget="raise", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sample_manifold(arm, torch.tensor(TARGET), step=0.5, seed=0)  # closes: no warning


def test_several_starts_cover_the_loop_as_one_component(truth):
    arm = PlanarArm(LINKS)
    one = sample_manifold(arm, torch.tensor(TARGET), step=0.1, seed=0)
    four = sample_manifold(arm, torch.tensor(TARGET), step=0.1, n_walk_starts=4, seed=0)
    assert four.n_components == 1 and bool((four.component == 0).all())
    assert four.settings["traversals"][0]["steps"] < 0.6 * one.settings["traversals"][0]["steps"]
    assert float(nearest_distance(truth, four.q).max()) <= 0.065
    assert len(one) <= len(four) <= len(one) + 8  # about one extra sample where walks meet
    assert float(four.residual_norm.max()) <= 1e-6
