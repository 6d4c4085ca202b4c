"""ChainTask: every kind's residual and exact Jacobian on the Panda, component/axis selection,
matrix targets, pose_target, limits, dtype/vmap support and every bad input."""
import math

import pytest
import torch
from _kinematics_urdfs import BRANCHED, quaternion_wxyz, rotation_matrix
from _numeric import central_differences
from torch.autograd import gradcheck

from torch_manifold import ChainTask, PlanarArm, robots
from torch_manifold.kinematics import CompiledChain

KINDS = {"position": (3, 3), "orientation": (4, 3), "pose": (7, 6), "axis": (3, 2), "position+axis": (6, 5)}
PANDA = robots.urdf_path("panda")
LINK8 = "panda_link8"


def _q(B, n=7):
    return (torch.rand(B, n, dtype=torch.float64) * 2 - 1) * 2.0



@pytest.mark.parametrize("kind", list(KINDS))
def test_sizes_and_zero_residual_at_own_value(kind):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind)
    value_dim, m = KINDS[kind]
    assert (task.n, task.m, task.value_dim) == (7, m, value_dim)
    q = _q(5)
    value = task(q)
    assert value.shape == (5, value_dim)
    r, J = task.residual_and_jacobian(q, value)
    assert r.shape == (5, m) and J.shape == (5, m, 7)
    torch.testing.assert_close(r, torch.zeros_like(r), atol=1e-12, rtol=0)
    single = task(q[0])
    assert single.shape == (value_dim,)


@pytest.mark.parametrize("kind", list(KINDS))
def test_jacobian_matches_finite_differences_and_autograd(kind):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind)
    target = task(_q(1))[0]
    q = _q(4)
    J = task.jacobian(q, target)
    torch.testing.assert_close(J, central_differences(lambda x: task.residual(x, target), q), atol=1e-8, rtol=0)
    J_ad = torch.func.vmap(torch.func.jacrev(lambda x: task.residual(x, target)))(q)
    torch.testing.assert_close(J, J_ad, atol=1e-12, rtol=0)
    assert gradcheck(lambda x: task.residual(x, target), (q.clone().requires_grad_(True),))


def test_orientation_jacobian_without_target_is_geometric():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind="orientation")
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    q = _q(3)
    torch.testing.assert_close(task.jacobian(q), chain.fk_and_jacobian(q)[1][:, 3:], atol=1e-14, rtol=0)


def test_pose_residual_is_world_position_error_and_rotation_log():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind="pose")
    q = _q(3)
    T = task.end_pose(q)
    shift = torch.tensor([0.01, -0.02, 0.03], dtype=torch.float64)
    turn = rotation_matrix(torch.tensor([0.1, 0.2, -0.3], dtype=torch.float64))
    target = task.pose_target(T[:, :3, 3] - shift, turn.T @ T[:, :3, :3])
    r = task.residual(q, target)
    torch.testing.assert_close(r[:, :3], shift.expand(3, 3), atol=1e-14, rtol=0)
    # R (R*)^T = R R^T turn = turn
    torch.testing.assert_close(r[:, 3:], torch.tensor([[0.1, 0.2, -0.3]] * 3, dtype=torch.float64), atol=1e-12, rtol=0)


def test_axis_alignment_residual_properties():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind="axis", tool_axis="z")
    q = _q(6)
    a = task(q)  # world tool z axis
    torch.testing.assert_close(a, task.end_pose(q)[:, :3, 2], atol=1e-15, rtol=0)
    down = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
    r = task.residual(q, down)
    angle = torch.acos((a @ down).clamp(-1, 1))
    torch.testing.assert_close(r.norm(dim=-1), angle, atol=1e-10, rtol=0)  # norm = angle to the direction
    # turning the flange about its own z axis (joint 7 at the flange) leaves the error unchanged
    q2 = q.clone()
    q2[:, 6] += 0.7
    torch.testing.assert_close(task.residual(q2, down), r, atol=1e-12, rtol=0)
    # zero configuration: the flange z axis points straight down
    zero = torch.zeros(1, 7, dtype=torch.float64)
    torch.testing.assert_close(task.residual(zero, down), torch.zeros(1, 2, dtype=torch.float64), atol=1e-15, rtol=0)
    # exactly opposite: angle pi, not a spurious zero
    assert abs(float(task.residual(zero, -down).norm()) - math.pi) < 1e-12


def test_position_plus_axis_is_the_5d_downward_task():
    task = robots.load("panda", kind="position+axis")
    assert (task.m, task.value_dim) == (5, 6)
    q = _q(4)
    p = task.end_pose(q)[:, :3, 3]
    down = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand(4, 3)
    r = task.residual(q, torch.cat((p, down), -1))
    torch.testing.assert_close(r[:, :3], torch.zeros(4, 3, dtype=torch.float64), atol=1e-15, rtol=0)
    axis_only = ChainTask.from_urdf(PANDA, "panda_link8", kind="axis").residual(q, down)
    torch.testing.assert_close(r[:, 3:], axis_only, atol=1e-15, rtol=0)
    # the null space of the 5-D task at a solution is 2-D (7 - 5) for a generic configuration
    J = task.jacobian(q)
    assert torch.linalg.matrix_rank(J).tolist() == [5] * 4


@pytest.mark.parametrize("kind,components,rows", [
    ("pose", ("x", "y", "z", "rx", "ry"), [0, 1, 2, 3, 4]),
    ("position", ("z",), [2]),
    ("orientation", (2, 0), [2, 0]),
    ("position+axis", ("x", "a2"), [0, 4]),
])
def test_component_selection(kind, components, rows):
    full = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind)
    part = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind, components=components)
    assert part.m == len(rows) and part.value_dim == full.value_dim
    q, target = _q(3), full(_q(1))[0]
    r_full, J_full = full.residual_and_jacobian(q, target)
    r, J = part.residual_and_jacobian(q, target)
    torch.testing.assert_close(r, r_full[:, rows], atol=0, rtol=0)
    torch.testing.assert_close(J, J_full[:, rows], atol=0, rtol=0)
    torch.testing.assert_close(part.residual(q, target), r, atol=1e-14, rtol=0)  # torch vs pinocchio backend


@pytest.mark.parametrize("kind", list(KINDS))
def test_matrix_targets_equal_value_targets(kind):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind)
    q = _q(3)
    H = task.end_pose(_q(3))
    by_matrix = task.residual(q, H)
    by_value = task.residual(q, task.pose_target(H[:, :3, 3], H[:, :3, :3]))
    torch.testing.assert_close(by_matrix, by_value, atol=1e-14, rtol=0)
    if kind != "orientation":  # a single (4, 4) matrix (for orientation: pass (1, 4, 4))
        torch.testing.assert_close(task.residual(q[:1], H[0]), by_value[:1], atol=1e-14, rtol=0)


def test_pose_target_accepts_quaternions_and_broadcasts():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind="pose")
    R = rotation_matrix(torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64))
    quat = quaternion_wxyz(R)
    p = torch.tensor([0.4, 0.1, 0.5], dtype=torch.float64)
    t1, t2 = task.pose_target(p, R), task.pose_target(p, 3.0 * quat)  # quaternions get normalised
    assert t1.shape == (7,)
    torch.testing.assert_close(t1, t2, atol=1e-15, rtol=0)
    batch = task.pose_target(p.expand(4, 3), R)
    assert batch.shape == (4, 7)
    assert ChainTask.from_urdf(PANDA, "panda_link8", kind="position").pose_target(p).shape == (3,)


def test_unnormalised_target_quaternion_is_normalised():
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind="orientation")
    q = _q(2)
    value = task(q)
    zero = torch.zeros(2, 3, dtype=torch.float64)
    torch.testing.assert_close(task.residual(q, 2.5 * value), zero, atol=1e-12, rtol=0)


def test_chain_task_on_planar3_matches_planar_arm():
    chain_task = ChainTask.from_urdf(robots.urdf_path("planar3"), end_link="tip", kind="position")
    arm = robots.load("planar3")
    assert isinstance(arm, PlanarArm) and arm.link_lengths.tolist() == list(robots.PLANAR3_LINK_LENGTHS)
    q = (torch.rand(8, 3, dtype=torch.float64) * 2 - 1) * math.pi
    torch.testing.assert_close(chain_task(q)[:, :2], arm(q), atol=1e-15, rtol=0)
    torch.testing.assert_close(chain_task.jacobian(q)[:, :2], arm.jacobian(q), atol=1e-15, rtol=0)
    assert bool(chain_task.periodic.all())  # continuous joints
    target = torch.tensor([0.3, 0.2, 0.0], dtype=torch.float64)
    J = chain_task.jacobian(q, target)
    torch.testing.assert_close(J, central_differences(lambda x: chain_task.residual(x, target), q), atol=1e-9, rtol=0)


def test_from_pk_chain_and_branched_urdf():
    import pytorch_kinematics as pk

    pk_chain = pk.build_serial_chain_from_urdf(PANDA.read_bytes(), "panda_link8").to(dtype=torch.float64)
    a, b = ChainTask(pk_chain, kind="pose"), ChainTask.from_urdf(PANDA, "panda_link8", kind="pose")
    q = _q(4)
    torch.testing.assert_close(a(q), b(q), atol=1e-6, rtol=0)
    full = pk.build_chain_from_urdf(PANDA.read_bytes()).to(dtype=torch.float64)
    c = ChainTask(full, kind="position", end_link="panda_hand")
    assert c.end_link == "panda_hand" and c.n == 7
    # a mimic finger on a branched URDF: 5 variables (j1..j4 and the master finger joint)
    finger = ChainTask.from_urdf(BRANCHED, end_link="finger_b", kind="pose")
    assert finger.joint_names == ["j1", "j2", "j3", "j4", "finger_a_joint"]
    qf = torch.rand(3, 5, dtype=torch.float64) * 0.04
    target = finger(torch.rand(1, 5, dtype=torch.float64) * 0.04)[0]
    J = finger.jacobian(qf, target)
    torch.testing.assert_close(J, central_differences(lambda x: finger.residual(x, target), qf), atol=1e-8, rtol=0)


def test_limits_dtype_and_wrap():
    task = robots.load("panda")
    assert task.lower.tolist()[3] == -3.0718 and task.upper.tolist()[5] == 3.7525
    assert not bool(task.periodic.any())
    q = torch.full((1, 7), 4.0, dtype=torch.float64)
    assert torch.equal(task.wrap(q), q)  # Panda joints are limited, not periodic
    t32 = robots.load("panda", kind="pose").to(torch.float32)
    assert t32.dtype == torch.float32 and t32.chain.dtype == torch.float32
    q = _q(3)
    r32, J32 = t32.residual_and_jacobian(q.float(), t32(q.float()[:1])[0])
    assert r32.dtype == torch.float32 and J32.dtype == torch.float32
    torch.testing.assert_close(J32.double(), task.jacobian(q, task(q[:1].double())[0]), atol=1e-4, rtol=0)


def test_vmap_and_double_backward_through_task():
    task = robots.load("panda", kind="pose")
    q = _q(3)
    target = task(_q(1))[0]
    r, J = task.residual_and_jacobian(q, target)
    rv, Jv = torch.func.vmap(lambda x: task.residual_and_jacobian(x, target))(q)
    torch.testing.assert_close(rv, r, atol=1e-15, rtol=0)
    torch.testing.assert_close(Jv, J, atol=1e-15, rtol=0)
    qg = q.clone().requires_grad_(True)
    r, J = task.residual_and_jacobian(qg, target)
    g, = torch.autograd.grad((J.transpose(-1, -2) @ r.unsqueeze(-1)).square().sum(), qg, create_graph=True)
    hv, = torch.autograd.grad(g.sum(), qg)
    assert torch.isfinite(hv).all()


@pytest.mark.parametrize("make,error,match", [
    (lambda: ChainTask.from_urdf(PANDA, "panda_link8", kind="twist"), ValueError, "unknown kind 'twist'"),
    (lambda: ChainTask.from_urdf(PANDA, LINK8, kind="position", components=("rx",)), ValueError, "unknown component"),
    (lambda: ChainTask.from_urdf(PANDA, LINK8, kind="pose", components=("x", "x")), ValueError, "without repeats"),
    (lambda: ChainTask.from_urdf(PANDA, LINK8, kind="axis", tool_axis="w"), ValueError, "tool_axis must be one of"),
    (lambda: ChainTask.from_urdf(PANDA, LINK8, kind="axis", tool_axis=(0.0, 0.0, 0.0)), ValueError, "nonzero 3-vector"),
    (lambda: ChainTask.from_urdf(PANDA, end_link="hand"), ValueError, "unknown end_link 'hand'; available links"),
    (lambda: ChainTask.from_urdf("missing.urdf"), FileNotFoundError, "URDF file not found"),
    (lambda: ChainTask.from_urdf("<robot name='x'><link name='a'/>"), ValueError, "malformed URDF"),
    (lambda: robots.load("atlas"), ValueError, "unknown robot 'atlas'"),
    (lambda: robots.load("planar3", kind="pose"), ValueError, "planar3 loads as a PlanarArm"),
    (lambda: ChainTask(CompiledChain.from_urdf(PANDA, "panda_link8"), end_link="panda_hand"), ValueError, "re-select"),
])
def test_bad_construction(make, error, match):
    with pytest.raises(error, match=match):
        make()


@pytest.mark.parametrize("kind,target,match", [
    ("pose", torch.zeros(6), r"target must have shape \(7,\) or \(B, 7\)"),
    ("position", torch.zeros(2, 4), r"target must have shape \(3,\)"),
    ("position", torch.zeros(5, 3), "target batch 5 does not match q batch 2"),
    ("position", torch.tensor([0.1, float("nan"), 0.2]), "target contains NaN or inf"),
    ("orientation", torch.zeros(4), "target quaternion must be nonzero"),
    ("axis", torch.zeros(3), "target direction must be nonzero"),
    ("pose", torch.eye(4) * 2, r"last row must be \[0, 0, 0, 1\]"),
    ("pose", torch.tensor([[1.0, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "not a rotation"),
    ("pose", torch.diag(torch.tensor([1.0, 1, -1, 1])), "not a rotation"),
])
def test_bad_targets(kind, target, match):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind)
    with pytest.raises(ValueError, match=match):
        task.residual(_q(2), target)


def test_bad_q_and_pose_target_inputs():
    task = robots.load("panda", kind="pose")
    with pytest.raises(ValueError, match="7 columns"):
        task(torch.zeros(2, 6))
    with pytest.raises(ValueError, match="q contains NaN"):
        task(torch.full((7,), float("nan")))
    with pytest.raises(ValueError, match="needs a rotation"):
        task.pose_target(torch.zeros(3))
    with pytest.raises(ValueError, match="needs a position"):
        task.pose_target(rotation=torch.eye(3))
    with pytest.raises(ValueError, match="rotation must be"):
        task.pose_target(torch.zeros(3), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="do not match"):
        task.pose_target(torch.zeros(2, 3), torch.eye(3).expand(3, 3, 3))
