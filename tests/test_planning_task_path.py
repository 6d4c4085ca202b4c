"""plan_task_path: the gripper along a line, the redundancy chosen around an obstacle, unreachable targets.

Independent references: the task's validated ``residual``; the held values recomputed here from the
plan's path parameters (our own lerp + quaternion normalisation); a brute-force search for the layer
dynamic programme; the collision model re-run at a finer resolution than the planner's check.
"""
import itertools
import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold.collision import CollisionModel, Sphere
from torch_manifold.errors import ManifoldError, ManifoldWarning, UnreachableTargetError
from torch_manifold.planning import plan_task_path
from torch_manifold.planning.task_path import path_energy, shortest_through_layers, smooth_on_manifolds
from torch_manifold.sampling import paper_line_targets
from torch_manifold.space import JointSpace, resolve_space

PANDA = tm.robots.load("panda", kind="pose")
LINE = paper_line_targets(8)[2:6]  # 4 poses, 0.43 m of the paper's line, gripper down


def held_values(targets, s):
    """The value held at parameters ``s``: position lerp, quaternion normalised lerp (the test's own code)."""
    k = s.floor().long().clamp(max=targets.shape[0] - 2)
    u = (s - k.to(s.dtype))[:, None]
    v = (1 - u) * targets[k] + u * targets[k + 1]
    v[:, 3:] = v[:, 3:] / v[:, 3:].norm(dim=-1, keepdim=True)
    return v


def dense(path, per=10):
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)[:-1]
    return (path[:-1, None] + u[None, :, None] * torch.diff(path, dim=0)[:, None]).reshape(-1, path.shape[1])


@pytest.fixture(scope="module")
def start():
    s = tm.sample_manifold(PANDA, LINE[0], step=0.2, seed=0)
    return s.q[len(s) // 2]


@pytest.fixture(scope="module")
def obstacle_model():
    return CollisionModel.from_task(PANDA, obstacles=[Sphere([0.0, 0.3, 0.7], 0.1)])


def test_every_waypoint_holds_its_value_of_the_task_path(start):
    plan = plan_task_path(PANDA, LINE, start)
    assert plan.success and torch.equal(plan.path[0], start)
    held = held_values(PANDA.check_target(LINE), plan.info["s"])
    assert torch.allclose(plan.targets, held, atol=1e-12)  # what the plan says it holds is the interpolation
    r = PANDA.residual(plan.path, held).norm(dim=-1)
    assert float(r.max()) <= 1e-6
    assert float(torch.diff(plan.path, dim=0).norm(dim=-1).max()) <= 0.05 + 1e-12
    s = plan.info["s"]
    mid = PANDA.residual(0.5 * (plan.path[1:] + plan.path[:-1]), held_values(PANDA.check_target(LINE),
                                                                             0.5 * (s[1:] + s[:-1])))
    assert float(mid.norm(dim=-1).max()) <= 1e-4
    # every layer pose is visited exactly
    layers = torch.isin(s, torch.arange(LINE.shape[0], dtype=s.dtype))
    assert int(layers.sum()) == LINE.shape[0]


def test_the_redundancy_is_chosen_around_an_obstacle_and_limits_hold(start, obstacle_model):
    plan = plan_task_path(PANDA, LINE, start, collision=obstacle_model)
    assert plan.success and bool(obstacle_model.is_free(plan.path).all())  # spheres + narrow phase
    fine = dense(plan.path)
    assert bool(obstacle_model.is_free(fine).all())  # 2x finer than the planner's own segment check
    assert bool(((fine >= PANDA.lower) & (fine <= PANDA.upper)).all())
    assert float(PANDA.residual(plan.path, plan.targets).norm(dim=-1).max()) <= 1e-6


def test_a_family_with_an_unreachable_target_fails_clearly(start):
    far = LINE.clone()
    far[2, :3] = torch.tensor([2.0, 0.0, 0.3], dtype=far.dtype)  # 2 m away: out of reach
    with pytest.raises(UnreachableTargetError, match=r"targets \[2\]"):
        plan_task_path(PANDA, far, start)
    plan = plan_task_path(PANDA, far, start, on_unreachable="fail")
    assert not plan.success and "[2]" in plan.reason and plan.path.shape[0] == 0
    with pytest.warns(ManifoldWarning, match=r"\[2\]"):
        skipped = plan_task_path(PANDA, far, start, on_unreachable="skip")
    assert skipped.info["skipped_targets"] == [2]
    if skipped.success:  # held: the interpolation of the kept neighbours
        kept = PANDA.check_target(far)[[0, 1, 3]]
        r = PANDA.residual(skipped.path, held_values(kept, skipped.info["s"])).norm(dim=-1)
        assert float(r.max()) <= 1e-6


def test_the_layer_programme_finds_the_brute_force_optimum():
    g = torch.Generator().manual_seed(3)
    space = JointSpace(torch.zeros(2, dtype=torch.bool))
    layers = [torch.rand(1, 2, generator=g, dtype=torch.float64)] + [
        torch.rand(4, 2, generator=g, dtype=torch.float64) for _ in range(4)]
    route, dead = shortest_through_layers(layers, space)
    cost = lambda r: sum(float((layers[t + 1][r[t + 1]] - layers[t][r[t]]).norm()) for t in range(4))  # noqa: E731
    best = min(itertools.product([0], *[range(4)] * 4), key=cost)
    assert dead == -1 and cost(route) == pytest.approx(cost(best), abs=1e-12)
    # a forbidden transition and a jump limit are honoured; nothing allowed -> the dead layer is named
    route2, _ = shortest_through_layers(layers, space, {(2, route[1], route[2])})
    assert (route2[1], route2[2]) != (route[1], route[2])
    assert shortest_through_layers(layers, space, max_jump=1e-3) == (None, 1)


def test_smoothing_lowers_the_path_energy_and_stays_on_the_manifolds(start):
    fam = PANDA.check_target(LINE)
    s = tm.sample_manifold(PANDA, fam, step=0.2, seed=0, q0=start[None])
    space = resolve_space(PANDA)
    rough = torch.stack([start] + [s.q[s.task_index == t][0] for t in range(1, 4)])
    from torch_manifold.planning import Clearance

    smooth, its = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(None), 1e-8, 20)
    assert its >= 1 and float(path_energy(smooth, space)) < float(path_energy(rough, space))
    assert torch.equal(smooth[0], rough[0])  # the start never moves
    assert float(PANDA.residual(smooth[1:], fam[1:]).norm(dim=-1).max()) <= 1e-8


def test_smoothing_keeps_every_waypoint_free(start):
    fam = PANDA.check_target(LINE)
    s = tm.sample_manifold(PANDA, fam, step=0.2, seed=0, q0=start[None])
    space = resolve_space(PANDA)
    rough = torch.stack([start] + [s.q[s.task_index == t][0] for t in range(1, 4)])
    from torch_manifold.planning import Clearance

    free_run, _ = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(None), 1e-8, 20)
    moved = int(torch.argmax((free_run - rough).norm(dim=-1)))
    centre = free_run[moved]
    radius = 0.9 * float((rough - centre).norm(dim=-1).min())  # the layer samples stay outside
    ball = lambda q: (q - centre).norm(dim=-1) - radius  # noqa: E731  (where the free smoothing put it)
    assert float(ball(rough).min()) > 0
    guarded, _ = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(ball), 1e-8, 20)
    assert float(ball(guarded).min()) > 0
    flags, _ = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(lambda q: ball(q) > 0), 1e-8, 20)
    assert float(ball(flags).min()) > 0  # a free / not-free checker is obeyed too


def test_bad_input_is_refused_with_a_named_error(start):
    with pytest.raises(ManifoldError, match="at least 2"):
        plan_task_path(PANDA, LINE[:1], start)
    with pytest.raises(ManifoldError, match="on_unreachable"):
        plan_task_path(PANDA, LINE, start, on_unreachable="ignore")
    with pytest.raises(ManifoldError, match="smooth_iterations"):
        plan_task_path(PANDA, LINE, start, smooth_iterations=-1)
    with pytest.raises(ManifoldError, match="max_jump"):
        plan_task_path(PANDA, LINE, start, max_jump=0.0)
    with pytest.raises(ManifoldError, match="target"):
        plan_task_path(PANDA, LINE[:, :3], start)
    bad = start.clone()
    bad[3] = 0.5  # joint 4's upper limit is -0.07
    with pytest.raises(ManifoldError, match="outside the joint limits"):
        plan_task_path(PANDA, LINE, bad)


def test_a_start_in_collision_is_a_clear_failure(start):
    model = CollisionModel.from_task(PANDA, obstacles=[Sphere(PANDA(start[None])[0, :3].tolist(), 0.05)])
    plan = plan_task_path(PANDA, LINE, start, collision=model)
    assert not plan.success and plan.reason.startswith("q_start is in collision")
    assert math.isinf(plan.min_clearance) or plan.path.shape[0] == 0


def test_the_plain_tracking_is_the_plan_only_while_its_waypoints_are_free(start):
    from torch_manifold.planning.task_path import track_family

    free = plan_task_path(PANDA, LINE, start)
    assert free.success and free.info["route"] == "tracked"  # nothing in the way: no sampling at all
    seeds = track_family(PANDA, PANDA.check_target(LINE), start, 1e-6, resolve_space(PANDA))
    assert seeds.shape[0] == LINE.shape[0]
    centre = seeds[2]  # a ball in joint space around the tracking's third waypoint
    ball = lambda q: (q - centre).norm(dim=-1) - 0.05  # noqa: E731
    blocked = plan_task_path(PANDA, LINE, start, collision=ball)
    assert blocked.info.get("route") != "tracked"
    if blocked.success:  # the redundancy went around the ball
        assert float(ball(dense(blocked.path)).min()) > 0


def test_smoothing_stops_when_the_energy_stalls_or_every_move_is_refused(start, monkeypatch):
    import torch_manifold.planning.smoothing as tp
    from torch_manifold.planning import Clearance

    fam = PANDA.check_target(LINE)
    s = tm.sample_manifold(PANDA, fam, step=0.2, seed=0, q0=start[None])
    space = resolve_space(PANDA)
    rough = torch.stack([start] + [s.q[s.task_index == t][-1] for t in range(1, 4)])
    _, its = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(None), 1e-8, 20, rtol=0.0)
    assert its >= 2  # the rough path keeps improving for a while
    _, its = smooth_on_manifolds(PANDA, rough, fam, space, Clearance(None), 1e-8, 20, rtol=1.0)
    assert its == 1  # any gain is below 100% of the energy: one step
    calls = []
    real = tp._pinned_step
    monkeypatch.setattr(tp, "_pinned_step", lambda *a, **k: calls.append(1) or real(*a, **k))
    at_rough = lambda q: (q[:, None] - rough[None]).norm(dim=-1).min(dim=-1).values < 1e-9  # noqa: E731
    blocked = Clearance(lambda q: torch.where(at_rough(q), 1.0, -1.0).to(q.dtype))  # free only where it is now
    out, its = smooth_on_manifolds(PANDA, rough, fam, space, blocked, 1e-8, 20)
    assert torch.equal(out, rough) and its == 1 and len(calls) == 1  # refused everywhere: no halving


def test_each_layer_is_sampled_from_its_own_tracked_solution(start, monkeypatch):
    import torch_manifold.planning.layers as layers
    import torch_manifold.planning.task_path as tp

    seeds = tp.track_family(PANDA, PANDA.check_target(LINE), start, 1e-6, resolve_space(PANDA))
    seen = {}
    real = layers.sample_manifold
    monkeypatch.setattr(layers, "sample_manifold", lambda *a, **k: seen.update(q0=k["q0"]) or real(*a, **k))
    ball = lambda q: (q - seeds[2]).norm(dim=-1) - 0.05  # noqa: E731  (the tracking alone is not the plan)
    plan_task_path(PANDA, LINE, start, collision=ball)
    assert seen["q0"].shape == (LINE.shape[0], 1, 7) and torch.equal(seen["q0"][:, 0], seeds)


def test_the_energy_step_minimises_the_linearised_path_energy_for_each_pinned_set(start):
    from torch_manifold.planning.task_path import _EnergyStep

    fam = PANDA.check_target(LINE)
    s = tm.sample_manifold(PANDA, fam, step=0.2, seed=0, q0=start[None])
    space = resolve_space(PANDA)
    rough = torch.stack([start] + [s.q[s.task_index == t][-1] for t in range(1, 4)])
    J = PANDA.jacobian(rough[1:])  # (3, 6, 7): the tangent spaces, from the public Jacobian
    tangent = torch.eye(7, dtype=J.dtype) - torch.linalg.pinv(J) @ J  # projectors onto Null(J)
    step = _EnergyStep(PANDA, rough, fam, space)
    for held in ([False, False, False], [False, True, False], [True, False, True], [False, False, False]):
        pinned = torch.tensor(held)
        d = step(pinned)
        assert torch.equal(d[pinned], torch.zeros_like(d[pinned]))  # pinned waypoints stay
        assert float((J @ d[..., None]).abs().max()) < 1e-10  # every move is tangent to its manifold
        moved = torch.cat((rough[:1], rough[1:] + d)).requires_grad_()
        (grad,) = torch.autograd.grad(path_energy(moved, space), moved)
        free = ~pinned
        # optimal: no tangent direction of a free waypoint lowers the energy (up to the 1e-9 regulariser)
        assert float((tangent[free] @ grad[1:][free][..., None]).abs().max()) < 1e-7
