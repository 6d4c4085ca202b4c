"""The planners' parts: routes (against scipy's Dijkstra), densification, limit-aware projection, segment checks,
held values between targets."""
import math

import pytest
import torch
from _line_rows import rows_near_the_line_family

import torch_manifold as tm
from torch_manifold import PlanarArm
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.planning import Clearance, ManifoldPlan, check_segments
from torch_manifold.planning.densify import LimitAware, densify_path, project_rows
from torch_manifold.planning.graph import Graph, radius_edges
from torch_manifold.planning.targets import align_family, family_interpolator
from torch_manifold.sampling import paper_line_targets
from torch_manifold.solvers import DampedStep, solve
from torch_manifold.space import JointSpace, resolve_space

PANDA = tm.robots.load("panda", kind="pose")


def test_shortest_routes_match_scipy():
    csgraph = pytest.importorskip("scipy.sparse.csgraph")
    import numpy as np
    from scipy.sparse import coo_matrix

    g = torch.Generator().manual_seed(0)
    pts = torch.rand(60, 2, generator=g, dtype=torch.float64)
    space = JointSpace(torch.zeros(2, dtype=torch.bool))
    i, j, w = radius_edges(pts, pts, 0.25, space)
    graph = Graph(60)
    graph.add_edges(i, j, w)
    keep = i != j
    M = coo_matrix((w[keep].numpy(), (i[keep].numpy(), j[keep].numpy())), shape=(60, 60)).tocsr()
    dist = csgraph.dijkstra(M, directed=False, indices=0)
    for goal in range(1, 60):
        route = graph.shortest_route(0, goal)
        if not np.isfinite(dist[goal]):
            assert route is None
            continue
        length = sum(float((pts[a] - pts[b]).norm()) for a, b in zip(route[:-1], route[1:]))
        assert length == pytest.approx(dist[goal], rel=1e-12)
    graph.remove_edge(int(i[keep][0]), int(j[keep][0]))
    assert graph.num_edges == int(keep.sum()) // 2 - 1


def test_densify_meets_the_gap_and_the_residual_and_keeps_the_order():
    arm = PlanarArm((0.3, 0.25, 0.2))
    target = arm.check_target(torch.tensor([0.3, 0.4], dtype=torch.float64))
    s = tm.sample_manifold(arm, target[0], step=0.5, seed=0, tol=1e-10)
    coarse = s.q[:6]
    space = resolve_space(arm)
    out = densify_path(arm, lambda u: target, coarse, torch.arange(6, dtype=torch.float64), space, 0.05, 1e-9)
    d = torch.remainder(torch.diff(out.q, dim=0) + math.pi, 2 * math.pi) - math.pi
    assert out.bad_segments == [] and float(d.norm(dim=-1).max()) <= 0.05 + 1e-12
    assert float(arm.residual(out.q, target).norm(dim=-1).max()) <= 1e-9
    assert bool((torch.diff(out.s) > 0).all())
    assert torch.equal(out.q[torch.isin(out.s, torch.arange(6.0, dtype=torch.float64))], coarse)


def test_densify_reports_the_residual_at_the_final_chord_midpoints():
    arm = PlanarArm((0.3, 0.25, 0.2))
    target = arm.check_target(torch.tensor([0.3, 0.4], dtype=torch.float64))
    s = tm.sample_manifold(arm, target[0], step=0.5, seed=0, tol=1e-10)
    coarse, space = s.q[:6], resolve_space(arm)
    for between in (None, 1e-5):  # with between_tol the loop's own midpoint residuals are reused
        out = densify_path(arm, lambda u: target, coarse, torch.arange(6, dtype=torch.float64), space, 0.2, 1e-9,
                           between_tol=between)
        d = torch.remainder(torch.diff(out.q, dim=0) + math.pi, 2 * math.pi) - math.pi
        mid = out.q[:-1] + 0.5 * d  # the test's own chord midpoints of the final waypoints
        want = float(arm.residual(mid, target).norm(dim=-1).max())
        assert out.max_between_residual == pytest.approx(want, rel=1e-12)
        assert between is None or want <= between


def test_projection_at_a_joint_limit_moves_the_other_joints():
    q, fam, space = rows_near_the_line_family(PANDA)
    plain = solve(PANDA, q, fam, 1e-8, 25, DampedStep(damping=0.0), rule="freeze", wrap=space.constrain)
    stuck = ~plain.converged  # clipped Newton crawls along a bound (row 23: joint 2 on its upper limit)
    assert bool(stuck.any())
    aware = solve(LimitAware(PANDA, space), q, fam, 1e-8, 25, DampedStep(damping=0.0), rule="freeze",
                  wrap=space.constrain)
    p, rn, ok = project_rows(PANDA, q, fam, 1e-8, space)
    assert bool(aware.converged.all()) and bool(ok.all()) and float(rn.max()) <= 1e-8
    assert bool(space.inside(p).all())
    assert float(PANDA.residual(p, fam).norm(dim=-1).max()) <= 1e-8  # the validated residual agrees
    # the projection runs on the task's numpy kernel here; the torch loop on the torch backend gives the same rows
    torch_panda = tm.robots.load("panda", kind=PANDA.kind, backend="torch")
    p_t, rn_t, ok_t = project_rows(torch_panda, q, fam, 1e-8, space)
    assert p.dtype == p_t.dtype and ok.dtype == ok_t.dtype == torch.bool and torch.equal(ok, ok_t)
    torch.testing.assert_close(p, p_t, rtol=0, atol=1e-10)


def test_segment_checks_find_an_obstacle_between_free_waypoints():
    space = JointSpace(torch.zeros(2, dtype=torch.bool))
    wall = lambda q: (q[:, 0] - 0.5).abs() - 0.01  # noqa: E731  (a thin wall at x = 0.5)
    path = torch.tensor([[0.0, 0.0], [0.48, 0.0], [0.52, 0.0], [1.0, 0.0]], dtype=torch.float64)
    c = Clearance(wall)
    assert bool(c.free(path).all())
    bad, low = check_segments(path, c, space, resolution=0.005)
    assert bad.tolist() == [False, True, False] and low < 0
    flags = Clearance(lambda q: wall(q) > 0)
    assert math.isnan(check_segments(path, flags, space, 0.005)[1])
    with pytest.raises(ManifoldTypeError):
        Clearance(3.0)
    with pytest.raises(ManifoldError, match="collision_margin"):
        Clearance(wall, margin=float("nan"))


def test_held_values_stay_on_the_short_arc_when_a_quaternion_flips_sign():
    R = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
    fam = PANDA.check_target(PANDA.pose_target(torch.tensor([[0.4, 0.0, 0.4], [0.5, 0.0, 0.4]]), R.expand(2, 3, 3)))
    fam[1, 3:] = -fam[1, 3:]  # the same rotation
    at = family_interpolator(PANDA, align_family(PANDA, fam))
    mid = at(torch.tensor([0.5], dtype=torch.float64))
    assert torch.allclose(mid[0, :3], torch.tensor([0.45, 0.0, 0.4], dtype=torch.float64))
    assert torch.allclose(mid[0, 3:].abs(), fam[0, 3:].abs(), atol=1e-12)  # not through a zero quaternion


def test_the_plan_reports_its_length_and_status():
    plan = ManifoldPlan(path=torch.tensor([[0.0, 0.0], [3.0, 4.0]]), success=False, reason="blocked", planner="x")
    assert plan.length == pytest.approx(5.0) and len(plan) == 2 and "blocked" in repr(plan)


def test_the_numpy_lerp_is_the_torch_lerp_bit_for_bit():
    from torch_manifold.planning.targets import lerp_rows, lerp_rows_torch

    g = torch.Generator().manual_seed(3)
    for T in (2, 3, 15):
        table = torch.randn(T, 7, generator=g, dtype=torch.float64)
        s = torch.cat((torch.rand(300, generator=g, dtype=torch.float64) * (T + 1) - 1,  # outside [0, T-1] too
                       torch.arange(T, dtype=torch.float64), torch.tensor([T - 1 - 1e-12, 1e-300, -0.0])))
        ours = lerp_rows(table.numpy(), s.numpy())
        assert torch.equal(torch.from_numpy(ours), lerp_rows_torch(table, s))
        inner = (s >= 0) & (s <= T - 1)  # and both are the lerp of the neighbouring rows (computed here)
        k = s[inner].floor().long().clamp(max=T - 2)
        u = (s[inner] - k)[:, None]
        assert torch.allclose(torch.from_numpy(ours)[inner], table[k] + u * (table[k + 1] - table[k]), atol=1e-14)


def test_the_held_values_are_the_same_on_both_interpolation_paths():
    fam = align_family(PANDA, PANDA.check_target(paper_line_targets(6)))
    at = family_interpolator(PANDA, fam)
    s = torch.linspace(0, 5, 23, dtype=torch.float64)
    fast = at(s)  # plain CPU parameters: the numpy lerp
    general = at(s.clone().requires_grad_())  # a parameter that wants a gradient: the torch lerp
    assert torch.equal(fast, general.detach())
    assert torch.equal(fast[::22], fam[[0, 5]])  # the family itself at its own parameters


def test_tracking_on_arrays_is_its_torch_twin_and_stops_before_an_unreachable_target(monkeypatch):
    import torch_manifold.planning.densify as densify
    from torch_manifold.arrays import kernel_for

    space = resolve_space(PANDA)
    fam = PANDA.check_target(paper_line_targets(30)[:8])  # 0.1 m apart along the paper's line
    s0 = tm.sample_manifold(PANDA, fam[0], step=0.2, seed=0)
    start = densify.project_rows(PANDA, s0.q[len(s0) // 2][None], fam[:1], 1e-10, space)[0][0]
    fast = densify.track_rows(PANDA, start, fam, 1e-10, space)
    assert fast.shape == (8, 7) and torch.equal(fast[0], start)
    rn = PANDA.residual(fast, fam).norm(dim=-1)
    assert float(rn.max()) <= 1e-10  # every row on its own target (the validated public residual)
    assert float((fast[1:] - fast[:-1]).norm(dim=-1).max()) < 0.3  # the branch continued, no jump
    monkeypatch.setattr(densify, "kernel_for", lambda task: kernel_for(task, "torch"))
    general = densify.track_rows(PANDA, start, fam, 1e-10, space)
    assert torch.allclose(fast, general, atol=1e-12, rtol=0)
    far = fam.clone()
    far[4, :3] = torch.tensor([3.0, 0.0, 0.4], dtype=torch.float64)  # 3 m away: out of reach
    monkeypatch.undo()
    cut = densify.track_rows(PANDA, start, far, 1e-10, space)
    assert torch.equal(cut, fast[:4])
