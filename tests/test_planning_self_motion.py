"""plan_self_motion: the task value held all along, routes around obstacles, clear failures, bad input.

Every property is checked by code that does not share the planner's own checks: residuals by the task's
validated ``residual``, gaps and limits from the path itself, collisions by the checker at a finer
resolution than the planner's and (one test) by Drake's exact geometry.
"""
import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold import PlanarArm, sample_manifold
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.planning import ManifoldPlan, plan_self_motion

LINKS = (0.3, 0.25, 0.2)
ARM = PlanarArm(LINKS)
TARGET = torch.tensor([0.3, 0.4], dtype=torch.float64)


def wrap(x):
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def gaps(path, periodic=True):
    d = torch.diff(path, dim=0)
    return (wrap(d) if periodic else d).norm(dim=-1)


def dense(path, per=20, periodic=True):
    """Points every 1/per of each segment (the checker's own interpolation)."""
    a, b = path[:-1], path[1:]
    d = wrap(b - a) if periodic else b - a
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)[:-1]
    return (a[:, None] + u[None, :, None] * d[:, None]).reshape(-1, path.shape[1])


@pytest.fixture(scope="module")
def loop():
    return sample_manifold(ARM, TARGET, step=0.1, seed=0)


def _ball(centre, radius):
    """Joint-space obstacle: signed distance (rad) to a ball around ``centre`` (a float checker)."""
    return lambda q: wrap(q - centre).norm(dim=-1) - radius


def test_a_start_already_on_the_manifold_is_used_as_it_is_and_every_waypoint_holds_the_task(loop):
    q = loop.q
    plan = plan_self_motion(ARM, TARGET, q[10], q[40])
    assert isinstance(plan, ManifoldPlan) and plan.success and plan.reason == ""
    assert torch.equal(plan.path[0], q[10]) and plan.info["start_moved"] == 0.0
    assert torch.allclose(plan.path[-1], q[40])
    r = ARM.residual(plan.path, TARGET).norm(dim=-1)
    assert float(r.max()) <= 1e-6 and plan.max_residual == pytest.approx(float(r.max()), abs=1e-12)
    assert float(gaps(plan.path).max()) <= 0.05 + 1e-12
    mid = ARM.residual(wrap(plan.path[:-1] + 0.5 * wrap(torch.diff(plan.path, dim=0))), TARGET).norm(dim=-1)
    assert float(mid.max()) <= 1e-4  # between waypoints too (between_tol default)


def test_start_and_goal_off_the_manifold_are_brought_onto_it(loop):
    q = loop.q
    plan = plan_self_motion(ARM, TARGET, q[10] + 0.01, q[40] - 0.01)
    assert plan.success and plan.info["start_moved"] > 0 and plan.info["goal_moved"] > 0
    assert float(ARM.residual(plan.path[[0, -1]], TARGET).norm(dim=-1).max()) <= 1e-6


def test_the_route_goes_the_other_way_round_the_loop_when_the_short_way_is_blocked(loop):
    q = loop.q
    short = plan_self_motion(ARM, TARGET, q[10], q[40])
    block = _ball(q[25], 0.3)
    plan = plan_self_motion(ARM, TARGET, q[10], q[40], collision=block)
    assert plan.success and plan.info["closed"]
    assert plan.length > 2 * short.length  # went round through the loop's seam
    assert float(block(dense(plan.path)).min()) > 0  # free between waypoints too, checked 4x finer
    assert plan.min_clearance == pytest.approx(float(block(plan.path).min()), abs=0.02)


def test_an_obstacle_between_two_free_samples_is_caught_by_the_segment_check(loop):
    q = loop.q
    mid = wrap(q[25] + 0.5 * wrap(q[26] - q[25]))
    gap = float(wrap(q[26] - q[25]).norm())
    thin = _ball(mid, 0.2 * gap)  # both samples free, the chord between them is not
    assert float(thin(q[[25, 26]]).min()) > 0
    plan = plan_self_motion(ARM, TARGET, q[10], q[40], collision=thin)
    assert plan.success and plan.info["repairs"] >= 1
    assert float(thin(dense(plan.path)).min()) > 0


def test_an_obstacle_that_blocks_every_route_is_a_clear_failure(loop):
    band = lambda q: ~((q[:, 1] > 0.5) & (q[:, 1] < 1.5))  # noqa: E731  (crosses the loop twice)
    q = loop.q
    i, j = int(torch.argmin((q[:, 1] - 0.2).abs())), int(torch.argmin((q[:, 1] - 1.8).abs()))
    plan = plan_self_motion(ARM, TARGET, q[i], q[j], collision=band)
    assert not plan.success and "no free route" in plan.reason and "blocked" in plan.reason
    assert math.isnan(plan.min_clearance) or plan.path.shape[0] == 0  # nothing offered as a path


def test_start_or_goal_in_collision_is_a_clear_failure(loop):
    q = loop.q
    plan = plan_self_motion(ARM, TARGET, q[10], q[40], collision=_ball(q[40], 0.05))
    assert not plan.success and plan.reason.startswith("q_goal is in collision")


@pytest.fixture(scope="module")
def panda():
    return tm.robots.load("panda", kind="pose")


@pytest.fixture(scope="module")
def panda_target(panda):
    return panda.pose_target(torch.tensor([0.5, 0.0, 0.4]), torch.diag(torch.tensor([1.0, -1.0, -1.0])))


@pytest.fixture(scope="module")
def panda_components(panda, panda_target):
    return sample_manifold(panda, panda_target, step=0.1, seed=0, max_components=4)


def test_start_and_goal_on_different_components_is_a_clear_failure(panda, panda_target, panda_components):
    s = panda_components
    assert s.n_components >= 2
    a, b = s.q[s.component == 0][5], s.q[s.component == 1][5]
    plan = plan_self_motion(panda, panda_target, a, b)
    assert not plan.success and "different components" in plan.reason and plan.path.shape[0] == 0


def test_joint_limits_hold_along_every_panda_path(panda, panda_target, panda_components):
    s = panda_components
    arc = s.q[s.component == 0]
    plan = plan_self_motion(panda, panda_target, arc[0], arc[-1])  # the whole open arc: limit to limit
    assert plan.success
    assert bool(((plan.path >= panda.lower) & (plan.path <= panda.upper)).all())
    inside = dense(plan.path, periodic=False)
    assert bool(((inside >= panda.lower) & (inside <= panda.upper)).all())
    assert float(panda.residual(plan.path, panda_target).norm(dim=-1).max()) <= 1e-6
    assert float(gaps(plan.path, periodic=False).max()) <= 0.05 + 1e-12


def test_the_elbow_swings_round_a_real_obstacle_checked_by_drake(panda, panda_target):
    pytest.importorskip("pydrake")
    from torch_manifold.collision import CollisionModel, Sphere

    model = CollisionModel.from_task(panda, obstacles=[Sphere([0.3, 0.3, 0.6], 0.1)])
    s = sample_manifold(panda, panda_target, step=0.1, seed=0, collision=model)
    arc = s.q[s.free_component == 1]
    plan = plan_self_motion(panda, panda_target, arc[0], arc[-1], collision=model)
    assert plan.success and bool(model.is_free(plan.path).all())  # the narrow phase may free sphere contacts
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.collision_reference import build_scene, reference_distance

    scene = build_scene(model)
    exact = reference_distance(scene, dense(plan.path, per=4, periodic=False).numpy())
    assert float(exact.min()) > 0  # Drake's exact geometry: no contact anywhere along the path
    # blocked: start and goal on the two free arcs either side of the obstacle
    other = s.q[s.free_component == 0][0]
    blocked = plan_self_motion(panda, panda_target, arc[0], other, collision=model)
    assert not blocked.success and "no free route" in blocked.reason


def test_a_two_dimensional_manifold_is_routed_through_its_radius_graph():
    task = PlanarArm(LINKS, components=("x",))
    target = torch.tensor([0.05], dtype=torch.float64)
    s = sample_manifold(task, target, step=0.5, seed=0, max_samples=3000)
    assert s.settings["manifold_dim"] == 2
    a, b = s.q[0], s.q[len(s) // 2]
    plan = plan_self_motion(task, target, a, b, step=0.5)
    assert plan.success
    assert float(task.residual(plan.path, target).norm(dim=-1).max()) <= 1e-6
    assert float(gaps(plan.path).max()) <= 0.05 + 1e-12


def test_bad_input_is_refused_with_a_named_error(loop):
    q = loop.q
    with pytest.raises(ManifoldTypeError, match="task"):
        plan_self_motion("arm", TARGET, q[0], q[1])
    with pytest.raises(ManifoldError, match="q_start"):
        plan_self_motion(ARM, TARGET, q[:2], q[1])
    with pytest.raises(ManifoldError, match="q_goal"):
        plan_self_motion(ARM, TARGET, q[0], torch.tensor([0.0, float("nan"), 0.0], dtype=torch.float64))
    with pytest.raises(ManifoldError, match="max_gap"):
        plan_self_motion(ARM, TARGET, q[0], q[1], max_gap=-0.1)
    with pytest.raises(ManifoldError, match="target"):
        plan_self_motion(ARM, TARGET.expand(2, 2), q[0], q[1])
    with pytest.raises(ManifoldTypeError, match="collision"):
        plan_self_motion(ARM, TARGET, q[0], q[1], collision="walls")
    panda = tm.robots.load("panda", kind="pose")
    with pytest.raises(ManifoldError, match="outside the joint limits"):
        plan_self_motion(panda, torch.tensor([0.5, 0, 0.4, 0, 1, 0, 0.0]), torch.zeros(7), torch.zeros(7))
