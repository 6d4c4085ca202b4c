"""Sampling on the real Panda (6-D pose task, one redundant DoF) and the paper's task families."""
import warnings

import pytest
import torch

from torch_manifold import robots
from torch_manifold.sampling import paper_line_targets, paper_rectangle_targets, pose_values, sample_manifold

Q_HOME = torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64)


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")  # flange panda_link8, 6-D pose task


def _wrapped_gaps(q):
    d = torch.remainder(q.diff(dim=0) + torch.pi, 2 * torch.pi) - torch.pi
    return d.norm(dim=-1)


def test_panda_single_pose_loop(panda):
    target = panda(Q_HOME)
    s = sample_manifold(panda, target, step=0.5, periodic=True, seed=0)
    tr = s.settings["traversals"][0]
    assert bool(tr["closed"].all()) and not bool(tr["budget_hit"].any())
    res = panda.residual(s.q, target).norm(dim=-1)
    assert float(res.max()) <= 1e-6
    # samples ~ beta apart along the loop, count ~ loop length / beta
    gaps = _wrapped_gaps(s.q)
    length = float(gaps.sum())
    assert abs(len(s) - length / 0.5) <= 3
    assert float(gaps.max()) <= 0.8 and float(gaps.median()) >= 0.4
    # a finer step traces the same loop: same length within a few percent, ~5x the samples
    fine = sample_manifold(panda, target, step=0.1, periodic=True, seed=0)
    fine_length = float(_wrapped_gaps(fine.q).sum())
    assert abs(fine_length - length) / fine_length < 0.1
    assert abs(len(fine) - fine_length / 0.1) <= 3


def test_panda_without_wrapping_warns_when_the_loop_winds(panda):
    # the Panda's revolute joints are not marked periodic (they have limits): with the limits
    # switched off, a self-motion loop that winds around a joint never closes in R^7 and the
    # budget warning says so
    with pytest.warns(RuntimeWarning, match="budget"):
        sample_manifold(panda, panda(Q_HOME), step=0.5, max_steps=40, respect_limits=False, seed=0)


def test_panda_default_respects_its_joint_limits(panda):
    # default respect_limits=None turns the limits on for limited, non-wrapping joints: the walk
    # ends at the limits (both directions from the start) instead of running off, no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = sample_manifold(panda, panda(Q_HOME), step=0.5, max_steps=40, seed=0)
    assert s.settings["respect_limits"] is True
    assert bool(((s.q >= panda.lower) & (s.q <= panda.upper)).all())
    assert float(s.residual_norm.max()) <= 1e-6 and len(s) >= 5


def test_panda_line_family_samples_carry_their_target(panda):
    targets = paper_line_targets(30)[::10]  # 3 of the paper's 30 line points
    s = sample_manifold(panda, targets, step=0.5, periodic=True, seed=0)
    assert s.targets.shape == (3, 7)
    assert sorted(torch.unique(s.task_index).tolist()) == [0, 1, 2]
    own = panda.residual(s.q, targets[s.task_index]).norm(dim=-1)
    assert float(own.max()) <= 1e-6
    other = panda.residual(s.q, targets[(s.task_index + 1) % 3]).norm(dim=-1)
    assert float(other.min()) > 0.1  # the line points are 0.34 m apart
    # end effector pointing down: flange z axis along world -z, position on the line
    T = panda.end_pose(s.q)
    assert torch.allclose(T[:, :3, 2], torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand(len(s), 3), atol=1e-6)
    assert torch.allclose(T[:, 1, 3], torch.full((len(s),), 0.6, dtype=torch.float64), atol=1e-6)
    # the family run equals the per-target runs in count (same traversal, batched)
    for i in range(3):
        single = sample_manifold(panda, targets[i], step=0.5, periodic=True, seed=0)
        assert abs(int((s.task_index == i).sum()) - len(single)) <= 2


def test_family_targets():
    line = paper_line_targets(30)
    assert line.shape == (30, 7)
    assert torch.allclose(line[:, 0], torch.linspace(-0.5, 0.5, 30, dtype=torch.float64))
    assert bool((line[:, 1] == 0.6).all() and (line[:, 2] == 0.3).all())
    assert torch.equal(line[0, 3:], torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64))
    rect = paper_rectangle_targets(5, 17)
    assert rect.shape == (85, 7)
    assert float(rect[:, 0].min()) == 0.4 and float(rect[:, 0].max()) == 0.5
    assert float(rect[:, 1].min()) == -0.4 and float(rect[:, 1].max()) == pytest.approx(0.4)
    assert paper_rectangle_targets().shape == (60, 7)  # the default 4 x 15 grid
    with pytest.raises(ValueError, match="positions"):
        pose_values(torch.zeros(4, 2))
