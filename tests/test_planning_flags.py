"""What the planners report: every ``success``, ``reason`` and ``info`` field held by a case in which it is the only
thing that differs, and the silent answers of the planning census refused (issues 27 item 6 and 32 items 3-4).

Each test changes one input (an option, the target, the checker) between two calls and checks the field that
must follow it against something the test computes itself: the task's validated ``residual``, the sampler run
directly, the checker evaluated on the returned path at a finer resolution, distances between configurations.
"""
import math

import pytest
import torch

import torch_manifold as tm
import torch_manifold.planning.task_path as tp
from torch_manifold import PlanarArm, sample_manifold
from torch_manifold.collision.errors import CollisionError
from torch_manifold.errors import ManifoldError, ManifoldTypeError, ManifoldWarning
from torch_manifold.planning import plan_self_motion, plan_task_path, plan_to_manifold
from torch_manifold.space import resolve_space

ARM = PlanarArm((0.3, 0.25, 0.2))
TARGET = torch.tensor([0.3, 0.4], dtype=torch.float64)
OUT_OF_REACH = torch.tensor([0.6, 0.8], dtype=torch.float64)  # 1 m from the base, the arm reaches 0.75 m
START = torch.tensor([-1.0, 0.5, 0.3], dtype=torch.float64)  # off the manifold, for plan_to_manifold


def wrap(x):
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def dense(path, per=20):
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)[:-1]
    return (path[:-1, None] + u[None, :, None] * torch.diff(path, dim=0)[:, None]).reshape(-1, path.shape[1])


def ball(centre, radius):
    """Joint-space obstacle: signed distance (rad) to a ball around ``centre``."""
    return lambda q: wrap(q - centre).norm(dim=-1) - radius


@pytest.fixture(scope="module")
def loop():
    return sample_manifold(ARM, TARGET, step=0.1, seed=0).q


@pytest.fixture(scope="module")
def field(loop):
    return tm.ManifoldGP.fit(sample_manifold(ARM, TARGET, step=0.1, seed=0))


# ---------------------------------------------------------------- plan_to_manifold


def test_a_polished_end_that_stays_off_the_manifold_is_never_a_success(field):
    reach = plan_to_manifold(field, START, task=ARM, target=TARGET)
    assert reach.success and float(ARM.residual(reach.path[-1:], TARGET).norm()) <= 1e-6
    off = plan_to_manifold(field, START, task=ARM, target=OUT_OF_REACH, escalations=0)  # only the target differs
    assert not off.success and "did not reach the manifold" in off.reason
    assert float(ARM.residual(off.path[-1:], OUT_OF_REACH).norm()) > 0.2  # the attempt's end really is off it
    assert len(off.info["rejected"]) == off.info["candidates"]  # every candidate was tried and refused


def test_escalations_candidates_and_the_chosen_candidate_are_what_ran(field):
    one = plan_to_manifold(field, START, task=ARM, target=OUT_OF_REACH, escalations=0)
    two = plan_to_manifold(field, START, task=ARM, target=OUT_OF_REACH, escalations=1)
    assert (one.info["escalations"], two.info["escalations"]) == (0, 1)
    few = plan_to_manifold(field, START, task=ARM, target=TARGET, n_candidates=1)
    assert few.success and few.info["candidates"] == 1 and few.info["candidate"] == 0 and few.info["rejected"] == []
    assert few.info["method"] == "gauss_newton"


def test_goals_of_the_wrong_shape_or_not_finite_are_refused_by_name(field, loop):
    with pytest.raises(ManifoldError, match=r"goals must be configurations of shape \(K, 3\).*\(4, 2\)"):
        plan_to_manifold(field, START, goals=loop[:8].reshape(-1)[:8].reshape(4, 2))
    with pytest.raises(ManifoldError, match=r"goals must be configurations of shape \(K, 3\).*\(2, 4\)"):
        plan_to_manifold(field, START, goals=torch.zeros(2, 4, dtype=torch.float64))  # 8 numbers, not 3 per row
    nan = loop[:3].clone()
    nan[1, 2] = math.nan
    with pytest.raises(ManifoldError, match="1 of 3 rows"):
        plan_to_manifold(field, START, goals=nan)
    with pytest.raises(ManifoldTypeError, match="goals must be a torch.Tensor"):
        plan_to_manifold(field, START, goals=loop[:3].tolist())
    one = plan_to_manifold(field, START, task=ARM, target=TARGET, goals=loop[5])  # one (n,) goal is K = 1
    assert one.success and one.info["candidates"] == 1


def test_given_goals_that_are_all_in_collision_are_a_failure_saying_so(field, loop):
    goals = loop[:4]
    near_goals = lambda q: wrap(q[:, None] - goals[None]).norm(dim=-1).min(-1).values - 0.05  # noqa: E731
    assert float(near_goals(START[None])[0]) > 0
    plan = plan_to_manifold(field, START, collision=near_goals, task=ARM, target=TARGET, goals=goals)
    assert not plan.success and plan.reason == "none of the given goals is free and inside the joint limits"
    ok = plan_to_manifold(field, START, task=ARM, target=TARGET, goals=goals)  # only the checker differs
    assert ok.success


class _NoSamples:
    """The field's queries without its ``samples``: the planner must draw its goals from the field."""

    def __init__(self, gp):
        self.gp, self.n, self.lengthscale, self.max_distance = gp, gp.n, gp.lengthscale, float(gp.max_distance)

    def query(self, q):
        return self.gp.query(q)


def test_no_free_drawn_goal_is_a_failure_naming_n_candidates_and_goals(field):
    bare = _NoSamples(field)
    only_near_start = lambda q: 0.05 - (q - START).norm(dim=-1)  # noqa: E731  (everything else is in collision)
    plan = plan_to_manifold(bare, START, collision=only_near_start, task=ARM, target=TARGET)
    assert not plan.success and plan.reason.startswith("no free goal configuration on the manifold was found")
    assert "n_candidates" in plan.reason and "goals=" in plan.reason
    assert plan_to_manifold(bare, START, task=ARM, target=TARGET).success  # only the checker differs


@pytest.mark.parametrize("option, value", [("escalations", -1), ("iterations", -1), ("n_candidates", 1.5),
                                           ("horizon", True)])
def test_counts_are_checked_before_any_work(field, option, value):
    with pytest.raises(ManifoldError, match=f"{option} must be an integer"):
        plan_to_manifold(field, START, **{option: value})


@pytest.mark.parametrize("option, value, match", [
    ("smoothness_weight", math.nan, "smoothness_weight must be a finite number >= 0"),
    ("collision_weight", -1.0, "collision_weight must be a finite number >= 0"),
    ("temperature", -0.01, "temperature must be a finite positive number"),
    ("mppi_options", {"nope": 1}, r"mppi_options has unknown keywords \['nope'\]"),
])
def test_cost_options_are_checked_before_any_work(field, option, value, match):
    method = "mppi" if option == "mppi_options" else "gauss_newton"
    with pytest.raises(ManifoldError, match=match):
        plan_to_manifold(field, START, method=method, **{option: value})


def test_a_nan_from_the_checker_is_refused_not_taken_for_a_collision(field, loop):
    nan_far = lambda q: torch.where(q[:, 0] > 1.5, math.nan, 1.0).to(q.dtype)  # noqa: E731
    with pytest.raises(CollisionError, match="NaN signed distances"):
        plan_to_manifold(field, START, collision=nan_far, task=ARM, target=TARGET)


# ---------------------------------------------------------------- plan_self_motion


def test_a_goal_off_the_manifold_fails_naming_the_knob_unless_it_is_allowed(loop):
    far = loop[40] + torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)
    plan = plan_self_motion(ARM, TARGET, loop[10], far)
    assert not plan.success and plan.reason.startswith("q_goal is off the manifold")
    assert "max_endpoint_move=0.1" in plan.reason
    allowed = plan_self_motion(ARM, TARGET, loop[10], far, max_endpoint_move=None)  # only the option differs
    assert allowed.success
    moved = float(wrap(allowed.path[-1] - far).norm())
    assert allowed.info["goal_moved"] == pytest.approx(moved, abs=1e-9) and moved > 0.1
    assert allowed.info["start_moved"] == 0.0
    near = plan_self_motion(ARM, TARGET, loop[10], loop[40] + 0.01)  # a small correction stays a success
    assert near.success and 0 < near.info["goal_moved"] <= 0.1


def test_an_unreachable_target_and_an_endpoint_in_collision_are_failures_naming_the_endpoint(loop):
    out = plan_self_motion(ARM, OUT_OF_REACH, loop[10], loop[40])  # only the target differs from a success
    assert not out.success and out.reason.startswith("q_start could not be brought onto the manifold")
    assert float(ARM.residual(loop[10:11], OUT_OF_REACH).norm()) > 0.2
    hit = plan_self_motion(ARM, TARGET, loop[10], loop[40], collision=ball(loop[10], 0.05))
    assert not hit.success and hit.reason.startswith("q_start is in collision (signed distance -0.05")


def test_samples_blocked_stretches_and_closure_are_the_samplers(loop):
    block = ball(loop[25], 0.3)
    plan = plan_self_motion(ARM, TARGET, loop[10], loop[40], collision=block)
    ref = sample_manifold(ARM, TARGET, step=0.1, seed=0, q0=loop[10][None], n_walk_starts=1, max_components=1,
                          collision=block, on_budget="ignore")
    assert plan.info["samples"] == len(ref) and plan.info["blocked"] == ref.settings["blocked"]
    assert plan.info["blocked"] and plan.info["closed"] is True
    clear = plan_self_motion(ARM, TARGET, loop[10], loop[40])
    assert clear.info["blocked"] == []


def test_closed_says_whether_the_trace_closed_its_loop(loop):
    lower = torch.tensor([-math.pi, 0.0, -math.pi], dtype=torch.float64)
    elbow_up = PlanarArm((0.3, 0.25, 0.2), lower=lower, upper=torch.full((3,), math.pi, dtype=torch.float64))
    a, b = [int(i) for i in (loop[:, 1] > 0.3).nonzero().reshape(-1)[[0, 3]]]
    looped = plan_self_motion(elbow_up, TARGET, loop[a], loop[b])
    cut = plan_self_motion(elbow_up, TARGET, loop[a], loop[b], respect_limits=True)  # only the limits differ
    assert looped.success and cut.success
    assert looped.info["closed"] is True and cut.info["closed"] is False
    assert float(cut.wrapped_path[:, 1].min()) >= 0.0  # the arc it traced stops at the elbow's limit


def test_route_nodes_and_rounds_count_the_coarse_route_and_its_densification(loop):
    coarse = plan_self_motion(ARM, TARGET, loop[10], loop[20], max_gap=10.0, between_tol=None)
    assert coarse.info["rounds"] == 1 and len(coarse) == coarse.info["route_nodes"]  # nothing inserted
    traced = sample_manifold(ARM, TARGET, step=0.1, seed=0, q0=loop[10][None], n_walk_starts=1, max_components=1,
                             on_budget="ignore").q  # what the planner traces
    nodes = torch.cat((loop[[10, 20]], traced))
    nearest = wrap(coarse.wrapped_path[:, None] - nodes[None]).norm(dim=-1).min(-1).values
    assert float(nearest.max()) < 1e-12  # every row is the start, the goal or a traced sample
    assert coarse.info["route_nodes"] >= 10  # the arc from sample 10 to sample 20 is 1 rad long, steps of 0.1
    fine = plan_self_motion(ARM, TARGET, loop[10], loop[20], between_tol=None)  # only max_gap differs
    assert fine.info["rounds"] > 1 and len(fine) > fine.info["route_nodes"]
    assert fine.info["route_nodes"] == coarse.info["route_nodes"]


def test_repairs_are_counted_and_running_out_of_them_names_the_knob(loop):
    mid = wrap(loop[25] + 0.5 * wrap(loop[26] - loop[25]))
    thin = ball(mid, 0.2 * float(wrap(loop[26] - loop[25]).norm()))  # only the chord 25-26 is blocked
    ok = plan_self_motion(ARM, TARGET, loop[10], loop[40], collision=thin)
    assert ok.success and ok.info["repairs"] == 1 and float(thin(dense(ok.path)).min()) > 0
    out = plan_self_motion(ARM, TARGET, loop[10], loop[40], collision=thin, max_repairs=0)
    assert not out.success and "max_repairs" in out.reason and out.info["repairs"] == 0
    assert "1 route edges failed the dense collision check" in out.reason


def test_a_trace_cut_by_its_budget_names_max_steps_not_another_component(loop):
    short = plan_self_motion(ARM, TARGET, loop[10], loop[40], max_steps=1)  # only max_steps differs from a success
    assert not short.success and "stopped at its budget (max_steps=1" in short.reason
    assert not short.reason.endswith(": start and goal lie on different components")  # not claimed as certain
    assert plan_self_motion(ARM, TARGET, loop[10], loop[40]).success


def test_edges_that_cannot_be_densified_are_named_as_such_not_as_blocked(loop):
    strict = plan_self_motion(ARM, TARGET, loop[10], loop[11], between_tol=1e-14)  # no checker: nothing is blocked
    assert not strict.success and strict.reason.startswith("no route could be densified")
    assert "between_tol=1e-14" in strict.reason and "blocked" not in strict.reason
    once = plan_self_motion(ARM, TARGET, loop[10], loop[11], between_tol=1e-14, max_repairs=0)
    assert not once.success and "max_repairs" in once.reason and "could not be densified" in once.reason


@pytest.mark.parametrize("option, value", [("between_tol", 0.0), ("between_tol", math.nan)])
def test_between_tol_is_checked(loop, family_start, option, value):
    with pytest.raises(ManifoldError, match="between_tol must be a finite positive number"):
        plan_self_motion(ARM, TARGET, loop[10], loop[40], **{option: value})
    with pytest.raises(ManifoldError, match="between_tol must be a finite positive number"):
        plan_task_path(ARM, FAMILY, family_start, **{option: value})


@pytest.mark.parametrize("option, value", [("max_repairs", -1), ("max_steps", 0), ("max_samples", 2.5)])
def test_self_motion_counts_are_checked(loop, option, value):
    with pytest.raises(ManifoldError, match=f"{option} must be an integer"):
        plan_self_motion(ARM, TARGET, loop[10], loop[40], **{option: value})


def test_a_nan_from_the_checker_along_the_trace_is_refused(loop):
    nan_beyond = lambda q: torch.where(q[:, 1] > 1.5, math.nan, 1.0).to(q.dtype)  # noqa: E731  (start, goal fine)
    assert not bool(torch.isnan(nan_beyond(loop[[10, 40]])).any())
    with pytest.raises(CollisionError, match="NaN signed distances"):
        plan_self_motion(ARM, TARGET, loop[10], loop[40], collision=nan_beyond)


# ---------------------------------------------------------------- plan_task_path

FAMILY = torch.stack([torch.tensor([0.35, 0.1 * k], dtype=torch.float64) for k in range(4)])


@pytest.fixture(scope="module")
def family_start():
    return sample_manifold(ARM, FAMILY[0], step=0.1, seed=0).q[10]


@pytest.fixture(scope="module")
def first_layer_route(family_start):
    """The layer route the planner takes when the tracking is blocked (by a ball on its chord 2-3) and nothing
    else is in the way: its layer samples, seen through the public dynamic programme the planner calls."""
    seeds = tp.track_family(ARM, FAMILY, family_start, 1e-6, resolve_space(ARM))
    mid = wrap(seeds[2] + 0.5 * wrap(seeds[3] - seeds[2]))
    block_tracking = ball(mid, 0.2 * float(wrap(seeds[3] - seeds[2]).norm()))
    seen = []
    real = tp.shortest_through_layers

    def spy(layers, space, forbidden=None, max_jump=math.inf, costs=None):
        route, dead = real(layers, space, forbidden, max_jump, costs)
        seen.append((route, None if route is None else [layers[t][i] for t, i in enumerate(route)]))
        return route, dead

    tp.shortest_through_layers = spy
    try:
        plan = plan_task_path(ARM, FAMILY, family_start, collision=block_tracking, smooth_iterations=0)
    finally:
        tp.shortest_through_layers = real
    assert plan.success and plan.info["route"] == "layers" and plan.info["repairs"] == 0
    route, rows = seen[-1]
    return block_tracking, plan, route, torch.stack(rows)


def test_a_failed_layer_transition_is_forbidden_and_reported_not_its_neighbours(family_start, first_layer_route):
    block_tracking, first, route, rows = first_layer_route
    s = first.info["s"]
    k = int(torch.argmin((s - 1.5).abs()))  # a waypoint of the first route between layers 1 and 2
    gap = float(wrap(rows[2] - rows[1]).norm())
    block_12 = ball(first.path[k], 0.2 * gap)
    assert float(block_12(rows).min()) > 0  # the layer samples of the route stay free: only the transition fails
    both = lambda q: torch.minimum(block_tracking(q), block_12(q))  # noqa: E731
    plan = plan_task_path(ARM, FAMILY, family_start, collision=both, smooth_iterations=0)
    assert plan.success and plan.info["repairs"] >= 1
    assert (2, route[1], route[2]) in plan.info["forbidden"]  # layer 1's sample to layer 2's: the one that failed
    assert all(t == 2 for t, _, _ in plan.info["forbidden"])  # no transition into layer 1 or 3 was blamed
    assert len(plan.info["forbidden"]) == plan.info["repairs"]
    seeds = tp.track_family(ARM, FAMILY, family_start, 1e-6, resolve_space(ARM))
    layers = sample_manifold(ARM, FAMILY, step=0.1, q0=seeds[:, None], max_components=1, on_budget="ignore",
                             on_unreachable="skip", seed=0, collision=both, max_steps=30)  # what the planner samples
    assert plan.info["samples"] == len(layers)
    assert float(both(dense(plan.path)).min()) > 0
    assert float(ARM.residual(plan.path, plan.targets).norm(dim=-1).max()) <= 1e-6


def test_running_out_of_repairs_names_the_knobs(family_start, first_layer_route):
    block_tracking, first, route, rows = first_layer_route
    k = int(torch.argmin((first.info["s"] - 1.5).abs()))
    block_12 = ball(first.path[k], 0.2 * float(wrap(rows[2] - rows[1]).norm()))
    both = lambda q: torch.minimum(block_tracking(q), block_12(q))  # noqa: E731
    plan = plan_task_path(ARM, FAMILY, family_start, collision=both, smooth_iterations=0, max_repairs=0,
                          grow=False)  # the caller's coverage only (growing it finds a route)
    assert not plan.success and "max_repairs=0" in plan.reason and plan.info["repairs"] == 0
    assert plan.info["forbidden"] == [(2, route[1], route[2])]


def test_the_tracked_route_reports_no_repairs_and_no_sampling(family_start, first_layer_route):
    tracked = plan_task_path(ARM, FAMILY, family_start)  # nothing in the way: the plain tracking is the plan
    assert tracked.success and tracked.info["route"] == "tracked"
    assert tracked.info["repairs"] == 0 and tracked.info["forbidden"] == [] and "samples" not in tracked.info
    layered = first_layer_route[1]  # the same family with the tracking blocked
    assert layered.info["route"] == "layers" and layered.info["samples"] > 0


def test_smoothing_flags_say_whether_the_smoothing_ran_and_moved(first_layer_route, family_start):
    block_tracking = first_layer_route[0]
    raw = first_layer_route[1]
    assert raw.info["smooth_iterations"] == 0 and raw.info["smoothed"] is False
    smooth = plan_task_path(ARM, FAMILY, family_start, collision=block_tracking)  # only smooth_iterations differs
    assert smooth.success and smooth.info["smooth_iterations"] >= 1 and smooth.info["smoothed"] is True
    assert smooth.length < raw.length  # it did move the waypoints: the path got shorter


ARM2 = PlanarArm((0.1, 0.3, 0.3))  # two self-motion loops for every target near 0.3 m: elbow up and down
TARGET2 = torch.tensor([0.3, 0.0], dtype=torch.float64)


def test_an_empty_layer_names_max_components_and_more_components_find_free_samples():
    fam = torch.stack([TARGET2, TARGET2 + torch.tensor([0.0, 0.05], dtype=torch.float64)])
    loops = sample_manifold(ARM2, TARGET2, step=0.1, seed=0, max_components=2)
    assert int(loops.component.max()) == 1  # two components
    start = loops.q[loops.component == 0][0]
    sign = float(torch.sign(start[2]))
    own_branch = lambda q: (q[:, 2] * sign > 0) & ((q - start).norm(dim=-1) > 0.05)  # noqa: E731
    free_elsewhere = lambda q: ~own_branch(q)  # noqa: E731  (the start's loop blocked but around the start)
    one = plan_task_path(ARM2, fam, start, collision=free_elsewhere, grow=False)  # the caller's coverage only
    assert not one.success and "are in collision" in one.reason and "max_components (now 1)" in one.reason
    two = plan_task_path(ARM2, fam, start, collision=free_elsewhere, max_components=2, grow=False)  # the knob
    assert "are in collision" not in two.reason  # the other loop has free samples in the layer ...
    assert "no allowed route reaches layer 1" in two.reason and "max_jump=1" in two.reason  # ... too far to jump to
    far = lambda q: wrap(q - start).norm(dim=-1)  # noqa: E731
    other = loops.q[loops.component == 1]
    assert float(far(other).min()) > 1.0  # the other loop is more than max_jump away from the start


def test_a_task_path_start_off_the_manifold_fails_naming_the_knob(family_start):
    off = family_start + torch.tensor([0.0, 0.4, 0.0], dtype=torch.float64)
    plan = plan_task_path(ARM, FAMILY, off)
    assert not plan.success and plan.reason.startswith("q_start is off the manifold")
    assert "max_endpoint_move" in plan.reason
    allowed = plan_task_path(ARM, FAMILY, off, max_endpoint_move=None)
    assert allowed.success and allowed.info["start_moved"] == pytest.approx(float(wrap(allowed.path[0] - off).norm()))


def test_a_task_path_whose_first_target_is_out_of_reach_fails_naming_the_start(family_start):
    fam = torch.stack([OUT_OF_REACH, FAMILY[0]])
    plan = plan_task_path(ARM, fam, family_start)
    assert not plan.success and plan.reason.startswith("q_start could not be brought onto the manifold")


def test_skip_leaves_out_inner_targets_only(family_start):
    inner = torch.stack([FAMILY[0], OUT_OF_REACH, FAMILY[1]])
    with pytest.warns(ManifoldWarning, match=r"unreachable targets \[1\]"):
        skipped = plan_task_path(ARM, inner, family_start, on_unreachable="skip")
    assert skipped.success and skipped.info["skipped_targets"] == [1]
    assert float(ARM.residual(skipped.path[-1:], FAMILY[1]).norm()) <= 1e-6  # it ends on the family's last target
    last = torch.stack([FAMILY[0], FAMILY[1], OUT_OF_REACH])  # only which target is out of reach differs
    ended = plan_task_path(ARM, last, family_start, on_unreachable="skip")
    assert not ended.success and "targets [2]" in ended.reason and "not the family's ends [2]" in ended.reason


@pytest.mark.parametrize("option, value", [("max_repairs", -1), ("max_components", 0), ("smooth_iterations", 0.5)])
def test_task_path_counts_are_checked(family_start, option, value):
    with pytest.raises(ManifoldError, match=f"{option} must be an integer"):
        plan_task_path(ARM, FAMILY, family_start, **{option: value})


def test_a_nan_from_the_checker_on_a_layer_is_refused(family_start):
    nan_on_layers = lambda q: torch.where(q[:, 0] > 0.9, math.nan, 1.0).to(q.dtype)  # noqa: E731
    with pytest.raises(CollisionError, match="NaN signed distances"):
        plan_task_path(ARM, FAMILY, family_start, collision=nan_on_layers)
