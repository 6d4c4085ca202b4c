"""Periodic joints across the seam: densification the short way round, continuous plans, wrapped rows.

A segment that runs from just below ``pi`` to just above ``-pi`` on a continuous joint is short; its midpoint,
the residual check there and the chord points must go that short way (issue 32, item 2), and a plan that crosses
the seam must not jump by ``2 pi`` between waypoints (issue 27, item 4). References: the task's validated
``residual``, the wrap written here, distances measured on the returned rows themselves.
"""
import math
import sys
from pathlib import Path

import pytest
import torch

import torch_manifold as tm
from torch_manifold import PlanarArm, sample_manifold
from torch_manifold.planning import plan_self_motion, plan_task_path, plan_to_manifold
from torch_manifold.planning.densify import densify_path
from torch_manifold.space import resolve_space

sys.path.insert(0, str(Path(__file__).parent))
from _third_party import robot  # noqa: E402

ARM = PlanarArm((0.3, 0.25, 0.2))
BEHIND = torch.tensor([-0.45, 0.02], dtype=torch.float64)  # base joint near +-pi all along the self-motion
TURN = 2 * math.pi


def wrap(x):
    return torch.remainder(x + math.pi, TURN) - math.pi


def crossings(q):
    """Indices ``k`` whose raw step ``q[k] -> q[k + 1]`` exceeds pi on some joint (a seam crossing in wrapped rows)."""
    return (torch.diff(q, dim=0).abs() > math.pi).any(-1).nonzero().reshape(-1)


@pytest.fixture(scope="module")
def behind():
    """The planar loop of BEHIND (wrapped rows in path order) and the index of its first seam crossing."""
    s = sample_manifold(ARM, BEHIND, step=0.1, seed=0)
    cut = crossings(s.q)
    assert cut.numel() > 0  # the loop does cross the seam of joint 0
    return s.q, int(cut[0])


def test_a_segment_across_the_seam_is_densified_the_short_way_round(behind):
    q, k = behind
    coarse = q[[k - 3, k + 3]]  # 0.6 rad apart the short way, ~5.7 rad the long way
    assert float(coarse[:, 0].abs().min()) > 2.5 and float((coarse[1, 0] - coarse[0, 0]).abs()) > math.pi
    space = resolve_space(ARM)
    out = densify_path(ARM, lambda s: BEHIND[None].expand(s.shape[0], -1), coarse,
                       torch.arange(2, dtype=torch.float64), space, max_gap=0.05, tol=1e-6, between_tol=1e-5)
    assert out.bad_segments == []
    steps = wrap(torch.diff(out.q, dim=0))
    assert float(steps.norm(dim=-1).max()) <= 0.05 + 1e-12
    short = float(wrap(coarse[1] - coarse[0]).norm())
    assert float(steps.norm(dim=-1).sum()) < 1.5 * short  # stayed near the chord: the short way
    assert float(out.q[:, 0].abs().min()) > 2.5  # every waypoint behind the base, none swung round through 0
    assert float(ARM.residual(out.q, BEHIND).norm(dim=-1).max()) <= 1e-6
    mids = wrap(out.q[:-1] + 0.5 * steps)  # the chord midpoints, the short way
    mid_res = ARM.residual(mids, BEHIND).norm(dim=-1)
    assert float(mid_res.max()) <= 1e-5 and out.max_between_residual == pytest.approx(float(mid_res.max()), rel=1e-6)


def _continuous(plan, max_gap):
    """The plan's path never jumps: every raw step (no wrap) is within max_gap."""
    return float(torch.diff(plan.path, dim=0).norm(dim=-1).max()) <= max_gap + 1e-9


def test_a_self_motion_across_the_seam_is_continuous_and_its_wrapped_rows_are_the_same_configurations(behind):
    q, k = behind
    plan = plan_self_motion(ARM, BEHIND, q[k - 10], q[k + 10])
    assert plan.success, plan.reason
    assert _continuous(plan, 0.05)
    assert torch.equal(plan.path[0], q[k - 10])  # a wrapped start is kept as it is
    assert float(plan.path[:, 0].abs().max()) > math.pi  # unwrapped along the path: it left [-pi, pi)
    w = plan.wrapped_path
    assert bool(((w >= -math.pi) & (w < math.pi)).all())
    turns = (plan.path - w) / TURN  # the same configurations: whole turns apart
    assert float((turns - turns.round()).abs().max()) < 1e-9
    assert torch.allclose(w[-1], q[k + 10], atol=1e-9)
    assert float(ARM.residual(plan.path, BEHIND).norm(dim=-1).max()) <= 1e-6
    assert float(ARM.residual(w, BEHIND).norm(dim=-1).max()) <= 1e-6
    assert plan.length == pytest.approx(float(wrap(torch.diff(w, dim=0)).norm(dim=-1).sum()), rel=1e-9)


def test_a_task_path_across_the_seam_is_continuous(behind):
    q, k = behind
    fam = torch.stack([BEHIND, BEHIND + torch.tensor([0.0, 0.1], dtype=torch.float64)])
    plan = plan_task_path(ARM, fam, q[k])  # the base joint, just above -pi, crosses the seam as the target moves
    assert plan.success, plan.reason
    assert _continuous(plan, 0.05)
    assert float(ARM.residual(plan.wrapped_path, plan.targets).norm(dim=-1).max()) <= 1e-6
    assert crossings(plan.wrapped_path).numel() > 0  # the case matters: the wrapped rows do cross the seam


def test_a_path_to_the_manifold_across_the_seam_is_continuous(behind):
    q, k = behind
    field = tm.ManifoldGP.fit(sample_manifold(ARM, BEHIND, step=0.1, seed=0))
    start = wrap(q[k] + torch.tensor([0.0, 0.3, -0.3], dtype=torch.float64))  # off the manifold, on the seam
    plan = plan_to_manifold(field, start, task=ARM, target=BEHIND)
    assert plan.success, plan.reason
    assert _continuous(plan, 0.05) and torch.equal(plan.path[0], start)
    assert crossings(plan.wrapped_path).numel() > 0  # the case matters: it crosses the seam on the way
    assert float(ARM.residual(plan.path[-1:], BEHIND).norm()) <= 1e-6
    assert float(ARM.residual(plan.wrapped_path[-1:], BEHIND).norm()) <= 1e-6


@pytest.fixture(scope="module")
def pr2():
    """PR2's right arm from its torso (7 joints, two continuous: forearm and wrist roll), a pose target whose
    self-motion crosses both seams, and its traced samples (wrapped rows in path order)."""
    r = robot("pr2")
    task = tm.ChainTask.from_urdf(r.urdf_path, end_link=r.end, base_link="torso_lift_link", kind="pose")
    g = torch.Generator().manual_seed(0)
    q = task.lower + (task.upper - task.lower) * torch.rand(task.n, generator=g, dtype=torch.float64)
    q[task.periodic] = torch.tensor([3.0, 3.05], dtype=torch.float64)
    q[3] = q[3].clamp(-3.0, 0.7)
    target = task(q[None])[0]
    return task, target, sample_manifold(task, target, step=0.1, seed=0, q0=q[None], max_components=1).q


def test_pr2_plans_are_continuous_on_its_continuous_joints(pr2):
    task, target, q = pr2
    names = [task.joint_names[j] for j in task.periodic.nonzero().reshape(-1).tolist()]
    assert names == ["r_forearm_roll_joint", "r_wrist_roll_joint"]
    cut = crossings(q)
    a, b = max(int(cut[0]) - 6, 0), min(int(cut[-1]) + 8, q.shape[0] - 1)
    plan = plan_self_motion(task, target, q[a], q[b])
    assert plan.success, plan.reason
    assert _continuous(plan, 0.05)
    w = plan.wrapped_path
    assert crossings(w).numel() > 0  # the plan does cross a seam
    per = task.periodic
    assert bool(((w[:, per] >= -math.pi) & (w[:, per] < math.pi)).all())
    assert torch.equal(w[:, ~per], plan.path[:, ~per])  # only the continuous joints differ between the two
    inside = (plan.path[:, ~per] >= task.lower[~per]) & (plan.path[:, ~per] <= task.upper[~per])
    assert bool(inside.all())
    assert float(task.residual(plan.path, target).norm(dim=-1).max()) <= 1e-6
    assert float(task.residual(w, target).norm(dim=-1).max()) <= 1e-6
