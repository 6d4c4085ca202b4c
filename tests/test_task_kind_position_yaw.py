"""Kind position_yaw (torch_manifold/tasks/kinds/position_yaw.py): sampling its manifold on the Panda gives
configurations whose position and yaw match the target to 1e-6; its Jacobian equals central finite differences;
the yaw wraps; targets from poses and matrices; families turn the short way."""
import math

import pytest
import torch

from torch_manifold import ChainTask, robots, sample_manifold
from torch_manifold.tasks.kinds import KINDS

PANDA = robots.urdf_path("panda")


def _yaw(task, q):
    R = task.end_pose(q)[:, :3, :3]
    return torch.atan2(R[:, 1, 0], R[:, 0, 0])


def _angle_gap(a, b):
    return torch.remainder(a - b + math.pi, 2 * math.pi) - math.pi


def test_is_registered_with_its_rows_and_no_array_form():
    kind = KINDS["position_yaw"]
    assert (kind.value_dim, kind.components, kind.arrays, kind.compiled) == (4, ("x", "y", "z", "yaw"), None, None)
    task = robots.load("panda", kind="position_yaw")
    assert (task.n, task.m, task.value_dim) == (7, 4, 4)


def test_sampled_configurations_hold_the_position_and_the_yaw():
    task = robots.load("panda", kind="position_yaw")
    q_ref = torch.tensor([[0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5]], dtype=torch.float64)
    target = task(q_ref)[0]
    s = sample_manifold(task, target, step=0.4, max_samples=60, seed=0, on_budget="ignore")
    q = s.q
    assert q.shape[0] >= 20
    p = task.end_pose(q)[:, :3, 3]
    assert float((p - target[:3]).abs().max()) <= 1e-6
    assert float(_angle_gap(_yaw(task, q), target[3]).abs().max()) <= 1e-6
    spread = torch.cdist(q, q).max()  # a 3-D manifold: the samples do move (tilt and the redundancy are free)
    assert float(spread) > 0.5


def test_the_jacobian_matches_central_finite_differences_near_the_wrap():
    task = robots.load("panda", kind="position_yaw", backend="torch")
    q = (torch.rand(5, 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 2 - 1) * 2
    target = task(q).clone()
    target[:, 3] = _yaw(task, q) + math.pi - 0.05  # the residual's yaw row near -pi + 0.05
    target = task.check_target(target)
    r, J = task.residual_and_jacobian(q, target)
    torch.testing.assert_close(r[:, 3], torch.full((5,), -math.pi + 0.05, dtype=torch.float64), atol=1e-12, rtol=0)
    eps = 1e-6
    cols = [(task.residual(q + eps * e, target) - task.residual(q - eps * e, target)) / (2 * eps)
            for e in torch.eye(7, dtype=torch.float64)[:, None, :]]
    torch.testing.assert_close(J, torch.stack(cols, -1), atol=1e-7, rtol=0)
    J_ad = torch.func.vmap(torch.func.jacrev(lambda x, t: task.residual(x, t)))(q, target)
    torch.testing.assert_close(J, J_ad, atol=1e-12, rtol=0)


def test_targets_wrap_the_yaw_and_come_from_poses():
    task = robots.load("panda", kind="position_yaw")
    t = task.check_target(torch.tensor([0.4, 0.0, 0.5, 3 * math.pi / 2], dtype=torch.float64))
    torch.testing.assert_close(t[0, 3], torch.tensor(-math.pi / 2, dtype=torch.float64))
    c, s = math.cos(0.7), math.sin(0.7)
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64) @ torch.tensor(
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)  # gripper down, heading 0.7
    p = torch.tensor([0.4, 0.1, 0.5], dtype=torch.float64)
    torch.testing.assert_close(task.pose_target(p, R), torch.tensor([0.4, 0.1, 0.5, 0.7], dtype=torch.float64))
    H = torch.eye(4, dtype=torch.float64)
    H[:3, :3], H[:3, 3] = R, p
    torch.testing.assert_close(task.check_target(H[None])[0], task.pose_target(p, R))
    with pytest.raises(ValueError, match="needs a rotation"):
        task.pose_target(p)


def test_a_family_turns_the_short_way_across_the_wrap():
    from torch_manifold.planning.targets import align_family, family_interpolator

    task = robots.load("panda", kind="position_yaw")
    fam = task.check_target(torch.tensor([[0.4, 0.0, 0.5, 3.0], [0.4, 0.0, 0.5, -3.0]], dtype=torch.float64))
    mid = family_interpolator(task, align_family(task, fam))(torch.tensor([0.5], dtype=torch.float64))
    assert abs(abs(float(mid[0, 3])) - math.pi) < 1e-12  # through pi, not through 0


def test_a_chain_task_takes_the_kind_object_and_selects_components():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=KINDS["position_yaw"], components=("z", "yaw"))
    q = torch.zeros(2, 7, dtype=torch.float64)
    assert task.m == 2 and task.components == ("z", "yaw")
    assert task.residual(q, task(q)).abs().max() == 0
