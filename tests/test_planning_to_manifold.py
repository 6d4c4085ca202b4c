"""plan_to_manifold: from an arbitrary start onto the manifold around an obstacle; the cost's algebra; failures.

Independent references: autograd for the Gauss-Newton gradient; the task's validated ``residual`` for the
polished end; the collision model at a finer resolution than the planner's check; joint limits from the path.
"""
import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold.collision import CollisionModel, Sphere
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.planning import Clearance, ReachCost, plan_to_manifold
from torch_manifold.planning.trajectory_lm import normal_equations
from torch_manifold.space import resolve_space

PANDA = tm.robots.load("panda", kind="pose")
TARGET = PANDA.pose_target(torch.tensor([0.5, 0.0, 0.4]), torch.diag(torch.tensor([1.0, -1.0, -1.0])))
MODEL = CollisionModel.from_task(PANDA, obstacles=[Sphere([0.3, 0.3, 0.6], 0.1)])


@pytest.fixture(scope="module")
def field():
    s = tm.sample_manifold(PANDA, TARGET, step=0.1, seed=0, max_components=4, collision=MODEL)
    return tm.ManifoldGP.fit(s.free_samples())


def _free_start(seed):
    g = torch.Generator().manual_seed(seed)
    while True:
        q = PANDA.lower + (PANDA.upper - PANDA.lower) * torch.rand(7, generator=g, dtype=torch.float64)
        if bool(MODEL.is_free(q[None], 0.02)):
            return q


def dense(path, per=10):
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)[:-1]
    return (path[:-1, None] + u[None, :, None] * torch.diff(path, dim=0)[:, None]).reshape(-1, path.shape[1])


@pytest.mark.parametrize("seed", [1, 2])
def test_reaches_the_exact_manifold_around_the_obstacle_inside_the_limits(field, seed):
    start = _free_start(seed)
    plan = plan_to_manifold(field, start, collision=MODEL, task=PANDA, target=TARGET)
    assert plan.success, plan.reason
    assert torch.equal(plan.path[0], start)
    assert float(PANDA.residual(plan.path[-1:], TARGET).norm()) <= 1e-6
    assert bool(plan.constrained[-1]) and not bool(plan.constrained[:-1].any())
    fine = dense(plan.path)
    assert float(MODEL(fine).min()) > 0  # 2x finer than the planner's own segment check
    assert bool(((fine >= PANDA.lower) & (fine <= PANDA.upper)).all())
    assert float(torch.diff(plan.path, dim=0).norm(dim=-1).max()) <= 0.05 + 1e-12


def test_the_torch_optim_and_mppi_adapters_plan_too(field):
    pytest.importorskip("pytorch_mppi")
    start = _free_start(1)
    plan = plan_to_manifold(field, start, collision=MODEL, task=PANDA, target=TARGET, method="optim",
                            iterations=2, n_candidates=2, escalations=0)
    assert plan.info["method"] == "optim"
    if plan.success:
        assert float(PANDA.residual(plan.path[-1:], TARGET).norm()) <= 1e-6 and float(MODEL(dense(plan.path)).min()) > 0
    torch.manual_seed(0)
    mppi = plan_to_manifold(field, start, task=PANDA, target=TARGET, method="mppi", iterations=1, n_candidates=1,
                            mppi_options={"num_samples": 16})
    assert mppi.info["method"] == "mppi"
    assert mppi.success or mppi.reason  # a failure always says why


def test_without_a_task_the_field_distance_decides(field):
    start = _free_start(2)
    goals = tm.sample_manifold(PANDA, TARGET, step=0.1, seed=0, max_components=4).q
    plan = plan_to_manifold(field, start, collision=MODEL, goals=goals)
    assert plan.success and math.isnan(plan.max_residual) and plan.targets is None
    assert float(field.query(plan.path[-1:]).distance[0]) <= 1e-2


class _Recording:
    """A field that answers through a GP and records its query batch sizes; no ``samples`` member."""

    def __init__(self, gp):
        self.gp, self.n, self.lengthscale, self.max_distance = gp, gp.n, gp.lengthscale, float(gp.max_distance)
        self.batches = []

    def query(self, q):
        self.batches.append(q.shape[0])
        return self.gp.query(q)


class _WithSamples(_Recording):
    def __init__(self, gp, samples):
        super().__init__(gp)
        self.samples = samples


def _gap(a, b):
    """The largest distance from a row of ``a`` to its nearest row of ``b`` (exact differences, no cdist)."""
    return float((a[:, None] - b[None]).square().sum(-1).min(-1).values.max().sqrt())


@pytest.fixture
def aims(monkeypatch):
    """The goals each optimisation starts toward (step 1's output), recorded."""
    from torch_manifold.planning import to_manifold

    seen, lines = [], to_manifold._straight_lines
    monkeypatch.setattr(to_manifold, "_straight_lines", lambda start, goals, *a: seen.append(goals) or lines(
        start, goals, *a))
    return seen


def test_the_goals_are_the_fields_nearest_roomy_samples_without_random_projections(field, aims):
    start = _free_start(1)
    known = _WithSamples(field, field.samples)
    plan = plan_to_manifold(known, start, collision=MODEL, task=PANDA, target=TARGET)
    assert plan.success, plan.reason
    assert max(known.batches) < 256  # no batch of random starts was projected
    samples = field.samples
    inside = ((samples >= PANDA.lower) & (samples <= PANDA.upper)).all(-1)
    roomy = samples[inside & (MODEL(samples) > 0.03)]  # the default safety: clear of the collision hinge
    nearest = torch.sort((roomy - start).square().sum(-1)).values[3 * 8 - 1]  # 3 n_candidates nearest
    goals = aims[0]
    assert goals.shape[0] >= 2
    assert bool(((goals - start).square().sum(-1) <= nearest + 1e-12).all())
    assert _gap(goals, roomy) <= 1e-12  # each goal is one of them
    drawn = _Recording(field)
    plan = plan_to_manifold(drawn, start, collision=MODEL, task=PANDA, target=TARGET)
    assert plan.success and max(drawn.batches) >= 256  # without samples: drawn by projecting random starts


def test_samples_in_collision_or_outside_the_limits_are_never_aimed_at(field, aims):
    start = _free_start(1)
    wall = float(start[0]) + 0.2
    in_wall = start + torch.tensor([0.25, 0, 0, 0, 0, 0, 0], dtype=torch.float64)  # beyond the joint-space wall
    j = int(torch.argmin(PANDA.upper - start))
    outside = start.clone()
    outside[j] = PANDA.upper[j] + 0.01  # the nearest sample of all, but outside the limits
    known = _WithSamples(field, torch.cat((in_wall[None], outside[None], field.samples)))
    plan_to_manifold(known, start, collision=lambda q: wall - q[:, 0], task=PANDA, target=TARGET, escalations=0)
    goals = aims[0]
    assert bool((goals[:, 0] < wall).all())
    assert bool(((goals >= PANDA.lower) & (goals <= PANDA.upper)).all())
    assert _gap(goals, field.samples) <= 1e-12


def test_a_field_whose_samples_are_all_in_collision_falls_back_to_drawn_goals(field, aims):
    start = _free_start(1)
    blocked = field.samples[:3]
    cage = lambda q: (q[:, None] - blocked[None]).square().sum(-1).min(-1).values - 1e-6  # noqa: E731
    known = _WithSamples(field, blocked)
    plan = plan_to_manifold(known, start, collision=cage, task=PANDA, target=TARGET, escalations=0)
    assert max(known.batches) >= 256 and len(aims) >= 1
    assert float(torch.cdist(aims[0], blocked).min()) > 1e-6
    assert plan.success or plan.reason


def test_the_gauss_newton_gradient_is_the_cost_gradient(field):
    space = resolve_space(PANDA)
    start = _free_start(3)
    cost = ReachCost(field, start, Clearance(MODEL), space, 100.0, 1.0, 1e4, 0.05, 0.01)
    g = torch.Generator().manual_seed(0)
    traj = start + 0.4 * torch.randn(3, 5, 7, generator=g, dtype=torch.float64)
    traj[0, 2, 3] = 0.4  # outside joint 4's limit: the limit hinge is active
    x = traj.clone().requires_grad_(True)
    cost(x).sum().backward()
    A, grad = normal_equations(cost, traj)
    assert torch.allclose(grad.reshape(traj.shape), x.grad, rtol=1e-9, atol=1e-9)
    assert bool((torch.linalg.eigvalsh(A) > -1e-9).all())  # J^T J is positive semi-definite


def test_the_gauss_newton_matrix_is_j_transpose_j(field):
    """``A`` against ``J^T J`` of the residual vector written out here and differentiated by autograd."""
    space = resolve_space(PANDA)
    start = _free_start(3)
    cost = ReachCost(field, start, Clearance(MODEL), space, 100.0, 1.0, 1e4, 0.5, 0.01)  # every hinge active
    g = torch.Generator().manual_seed(1)
    traj = start + 0.3 * torch.randn(1, 4, 7, generator=g, dtype=torch.float64)
    traj[0, 1, 3] = 0.3  # a limit residual too

    def residuals(x):
        x = x.reshape(1, 4, 7)
        full = torch.cat((start[None, None], x), 1)
        q_end = x[0, -1:]
        res = field.query(q_end.detach())
        d = res.distance + (res.distance_gradient * (q_end - q_end.detach())).sum(-1)
        pts = torch.cat((x[0], 0.5 * (full[0, 1:] + full[0, :-1])))
        hinge = torch.relu(0.5 - MODEL(pts, smooth=0.01))
        over = torch.relu(x - space.upper) + torch.relu(space.lower - x)
        return torch.cat((math.sqrt(100.0) * d, math.sqrt(2.0) * torch.diff(full, dim=1).reshape(-1),
                          math.sqrt(2e4) * hinge, math.sqrt(2e3) * over.reshape(-1)))

    assert bool((0.5 - MODEL(torch.cat((traj[0], 0.5 * (traj[0, 1:] + traj[0, :-1])))) > 0).all())
    J = torch.autograd.functional.jacobian(residuals, traj.reshape(-1))
    A, _ = normal_equations(cost, traj)
    assert torch.allclose(A[0], J.T @ J, rtol=1e-8, atol=1e-8)


def test_levenberg_marquardt_candidates_are_independent(field):
    """Each candidate has its own damping and accepted steps: optimising three together gives what each gives alone."""
    from torch_manifold.planning.trajectory_lm import gauss_newton_trajectory

    space = resolve_space(PANDA)
    start = _free_start(4)
    cost = ReachCost(field, start, Clearance(MODEL), space, 100.0, 1.0, 1e4, 0.05, 0.01)
    g = torch.Generator().manual_seed(2)
    init = start + torch.tensor([0.05, 0.3, 0.8], dtype=torch.float64)[:, None, None] * torch.randn(
        3, 5, 7, generator=g, dtype=torch.float64)
    together = gauss_newton_trajectory(cost, init, 6, rtol=0.0)
    alone = torch.cat([gauss_newton_trajectory(cost, init[b:b + 1], 6, rtol=0.0) for b in range(3)])
    assert not torch.allclose(together, init)
    torch.testing.assert_close(together, alone, rtol=0, atol=1e-9)
    assert bool((cost(together) < cost(init)).all())


def test_levenberg_marquardt_stops_at_the_first_iterate_some_candidate_is_ready(field):
    """Stopping from the accepted evaluations gives the first k-iteration result that cost.ready() accepts."""
    from torch_manifold.planning.trajectory_lm import gauss_newton_trajectory as plain

    start, iterations = _free_start(2), 8
    g = torch.Generator().manual_seed(2)
    near = field.samples[torch.argsort((field.samples - start).norm(dim=-1))[:4]]
    aims = near + 0.05 * torch.randn(4, 7, generator=g, dtype=torch.float64)  # off the manifold: work to do
    init = start + (torch.arange(1, 13, dtype=torch.float64) / 12)[None, :, None] * (aims - start)[:, None]
    cost = ReachCost(field, start, Clearance(MODEL), resolve_space(PANDA), 1e4, 1.0, 1e4, 0.03, 0.01)
    with torch.no_grad():  # reach: the field distance of the best hinge-free candidate after 4 iterations
        mid = plain(cost, init, 4)
        clear = (cost.collision(mid) == 0) & (cost.limits(mid) == 0)
        cost.reach = float(cost._terminal(mid[:, -1])[1][clear].min())
    ready = [cost.ready(plain(cost, init, k)) for k in range(iterations + 1)]
    k = ready.index(True)
    assert 0 < k <= 4 and not ready[0]
    torch.testing.assert_close(plain(cost, init, iterations, stop_when_ready=True), plain(cost, init, k),
                               rtol=0, atol=0)
    cost.reach = 0.0  # never ready: the whole run
    torch.testing.assert_close(plain(cost, init, iterations, stop_when_ready=True), plain(cost, init, iterations),
                               rtol=0, atol=0)


def test_a_wall_every_path_must_cross_is_a_clear_failure(field):
    s = tm.sample_manifold(PANDA, TARGET, step=0.1, seed=0, max_components=4)
    goals = s.q[s.q[:, 0] > -0.9]
    wall = lambda q: torch.maximum(-1.5 - q[:, 0], q[:, 0] + 1.0)  # noqa: E731  (slab -1.5 < q1 < -1.0, rad)
    start = goals[0].clone()
    start[0] = -2.0
    plan = plan_to_manifold(field, start, collision=wall, task=PANDA, target=TARGET, goals=goals)
    assert not plan.success and "collides" in plan.reason


def test_failures_say_why(field):
    inside = tm.sample_manifold(PANDA, TARGET, step=0.2, seed=0).q[0]
    blocker = CollisionModel.from_task(PANDA, obstacles=[Sphere(PANDA(inside[None])[0, :3].tolist(), 0.1)])
    plan = plan_to_manifold(field, inside, collision=blocker, task=PANDA, target=TARGET)
    assert not plan.success and plan.reason.startswith("q_start is in collision")
    walls = CollisionModel.from_task(PANDA, obstacles=[Sphere([0.5, 0.0, 0.4], 0.12)])  # around the target pose
    start = _free_start(1)
    if bool(walls.is_free(start[None])):
        plan = plan_to_manifold(field, start, collision=walls, task=PANDA, target=TARGET)
        assert not plan.success and "goal" in plan.reason


def test_bad_input_is_refused_with_a_named_error(field):
    start = _free_start(1)
    with pytest.raises(ManifoldTypeError, match="query"):
        plan_to_manifold("gp", start)
    with pytest.raises(ManifoldError, match="together"):
        plan_to_manifold(field, start, task=PANDA)
    with pytest.raises(ManifoldError, match="method"):
        plan_to_manifold(field, start, method="rrt")
    with pytest.raises(ManifoldError, match="q_start"):
        plan_to_manifold(field, start[:3])
    with pytest.raises(ManifoldError, match="horizon"):
        plan_to_manifold(field, start, horizon=0)
    with pytest.raises(ManifoldTypeError, match="signed distances"):
        plan_to_manifold(field, start, collision=lambda q: torch.ones(q.shape[0], dtype=torch.bool), task=PANDA,
                         target=TARGET)
