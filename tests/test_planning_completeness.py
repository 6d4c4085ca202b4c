"""plan_task_path finds routes its first sampling of the layers misses (issue 33, item 4).

Three planar problems built so that the planner's first coverage (one component per layer, step 0.1, targets only)
has no route while a route exists:

* a route only through a second component of a layer: the arm ``(0.1, 0.3, 0.3)`` reaches targets farther than
  0.5 m on one self-motion loop and nearer ones on two (elbow up, elbow down, which meet only beyond 0.5 m); the
  start's own branch is blocked on the near targets;
* a passage narrower than the default step: one layer free only inside a 0.04 rad ball around a point of its
  manifold that lies midway between two samples of the default step's trace;
* a transition through an intermediate target: two targets 0.2 m apart, a ball on the plain tracking between them
  and the last layer free only near the tracking's end, so every straight transition from the start crosses the
  ball and the route must bend on the way.

References, independent of the planner: the task's validated ``residual`` against the held values recomputed here,
the problem's own checker on a path ten times finer than the planner's segment check, the elbow sign of the closed
form (``q3 < 0``: elbow down) and the distance to the passage's centre.
"""
import math

import torch

from torch_manifold import PlanarArm, sample_manifold
from torch_manifold.planning import plan_task_path

ARM = PlanarArm((0.3, 0.25, 0.2))
ARM2 = PlanarArm((0.1, 0.3, 0.3))
F = torch.float64


def dense(path, per=10):
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)
    return (path[:-1, None] + u[None, :, None] * torch.diff(path, dim=0)[:, None]).reshape(-1, path.shape[1])


def held(targets, s):
    """The straight interpolation of the (position) family at parameters ``s`` (the test's own code)."""
    k = s.floor().long().clamp(max=targets.shape[0] - 2)
    u = (s - k.to(s.dtype))[:, None]
    return (1 - u) * targets[k] + u * targets[k + 1]


def newton_track(task, q, targets):
    """Plain pseudo-inverse Newton continuation along ``targets`` (the test's own loop)."""
    out = [q]
    for p in targets[1:]:
        q = out[-1].clone()
        for _ in range(50):
            r = task.residual(q[None], p[None])[0]
            if float(r.norm()) < 1e-12:
                break
            q = q - torch.linalg.pinv(task.jacobian(q[None])[0]) @ r
        out.append(q)
    return torch.stack(out)


def assert_valid(plan, task, targets, collision):
    assert plan.success, plan.reason
    assert float(task.residual(plan.path, held(targets, plan.info["s"])).norm(dim=-1).max()) <= 1e-6
    assert float(collision(dense(plan.path)).min()) > 0  # the problem's checker, 10x finer than the planner's
    assert float(torch.diff(plan.path, dim=0).norm(dim=-1).max()) <= 0.05 + 1e-12


def test_a_route_only_through_a_second_component_of_a_layer():
    fam = torch.tensor([[0.58, 0.0], [0.54, 0.0], [0.46, 0.0], [0.42, 0.0]], dtype=F)
    loop = sample_manifold(ARM2, fam[0], step=0.05, seed=0).q  # one loop beyond 0.5 m
    start = loop[int(torch.argmin((loop[:, 2] - 0.25).abs()))]  # elbow slightly up
    track = newton_track(ARM2, start, fam)
    assert bool((track[2:, 2] > 0.3).all())  # the start's branch bends the elbow up on the near targets ...
    elbow_up_blocked = lambda q: 0.3 - q[:, 2]  # noqa: E731  (... where elbow-up is blocked)
    plan = plan_task_path(ARM2, fam, start, collision=elbow_up_blocked)
    assert_valid(plan, ARM2, fam, elbow_up_blocked)
    at = [int(torch.argmin((plan.info["s"] - t).abs())) for t in (2, 3)]
    assert bool((plan.path[at, 2] < 0).all())  # it got there on the other branch: elbow down
    fixed = plan_task_path(ARM2, fam, start, collision=elbow_up_blocked, grow=False)  # today's single coverage
    assert not fixed.success and "max_components (now 1)" in fixed.reason


def test_a_passage_narrower_than_the_default_step():
    fam = torch.stack([torch.tensor([0.35, 0.1 * k], dtype=F) for k in range(4)])
    start = sample_manifold(ARM, fam[0], step=0.1, seed=0).q[10]
    track = newton_track(ARM, start, fam)
    coarse = sample_manifold(ARM, fam[2], step=0.1, seed=0, q0=track[2][None], max_steps=30,
                            on_budget="ignore").q
    far = (coarse - track[2]).norm(dim=-1)
    k = int(torch.argmin((far - 0.85).abs()))  # a default-step sample 0.85 rad from the tracking ...
    fine = sample_manifold(ARM, fam[2], step=0.005, seed=0, q0=coarse[k][None], on_budget="ignore").q
    gap = torch.minimum((fine - coarse[k]).norm(dim=-1), (fine - coarse[k + 1]).norm(dim=-1))
    near = ((fine - coarse[k]).norm(dim=-1) < 0.12) & ((fine - coarse[k + 1]).norm(dim=-1) < 0.12)
    centre = fine[near][int(torch.argmax(gap[near]))]  # ... and the point of the manifold midway to the next one
    radius = 0.02
    assert float((coarse - centre).norm(dim=-1).min()) > 2 * radius  # no default-step sample inside the passage

    def passage(q):  # near target 2's manifold, free only inside the ball: elsewhere free
        off = (ARM(q) - fam[2]).norm(dim=-1)
        return torch.maximum(off - 2e-3, radius - (q - centre).norm(dim=-1))

    plan = plan_task_path(ARM, fam, start, collision=passage)
    assert_valid(plan, ARM, fam, passage)
    at2 = int(torch.argmin((plan.info["s"] - 2).abs()))
    assert float(plan.info["s"][at2]) == 2.0 and float((plan.path[at2] - centre).norm()) < radius  # through it
    assert plan.info["coverage"] >= 1 and not plan_task_path(ARM, fam, start, collision=passage, grow=False).success


def test_a_transition_through_an_intermediate_target():
    fam = torch.tensor([[0.35, 0.0], [0.35, 0.2]], dtype=F)
    start = sample_manifold(ARM, torch.tensor([0.35, 0.0], dtype=F), step=0.1, seed=0).q[10]
    fine = torch.stack([torch.tensor([0.35, 0.01 * k], dtype=F) for k in range(21)])
    track = newton_track(ARM, start, fine)
    centre, end = track[10], track[-1]
    rho, reach = 0.15, 0.2

    def bend(q):  # a ball on the tracking, and target 1's manifold free only within `reach` of the tracking's end
        off = (ARM(q) - fam[1]).norm(dim=-1)
        return torch.minimum((q - centre).norm(dim=-1) - rho, torch.maximum(off - 2e-3, reach - (q - end).norm(dim=-1)))

    layer1 = sample_manifold(ARM, fam[1], step=0.01, seed=0, q0=end[None]).q
    ok = layer1[(layer1 - end).norm(dim=-1) < reach]  # every free configuration of the last layer ...
    u = torch.linspace(0, 1, 201, dtype=F)[:, None, None]
    chords = start + u * (ok[None] - start)  # ... is reached by a straight chord through the ball
    assert float((chords - centre).norm(dim=-1).min(0).values.max()) < rho
    plan = plan_task_path(ARM, fam, start, collision=bend)
    assert_valid(plan, ARM, fam, bend)
    assert plan.info["coverage"] == 3  # the intermediate layers planned it
    assert float(bend(plan.path[-1:])) > 0  # it ended free: not by a straight chord (all cross the ball), it bent
    assert not plan_task_path(ARM, fam, start, collision=bend, grow=False).success
    assert math.isfinite(plan.min_clearance)
