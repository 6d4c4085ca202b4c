"""plan_task_path with a criterion (issue 29 item 3): the layer programme prefers high criterion values.

Reference, independent of the planner and of the library's criteria: Yoshikawa's manipulability computed here from
the task's public Jacobian, ``sqrt(det(J J^T))``, at every waypoint of the returned path.
"""
import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.planning import plan_task_path
from torch_manifold.planning.preference import DEFAULT_WEIGHT
from torch_manifold.planning.task_path import shortest_through_layers
from torch_manifold.redundancy import Manipulability
from torch_manifold.sampling import paper_line_targets
from torch_manifold.space import resolve_space

PANDA = tm.robots.load("panda", kind="pose")
LINE = paper_line_targets(8)[2:6]  # 4 poses, 0.43 m of the paper's line, gripper down


def manipulability(q):
    """The test's own closed form."""
    J = PANDA.jacobian(q)
    return torch.linalg.det(J @ J.mT).clamp_min(0.0).sqrt()


def held(targets, s):
    """Position lerp, quaternion nlerp between consecutive targets (the test's own interpolation)."""
    k = s.floor().long().clamp(max=targets.shape[0] - 2)
    u = (s - k.to(s.dtype))[:, None]
    out = (1 - u) * targets[k] + u * targets[k + 1]
    return torch.cat((out[:, :3], out[:, 3:] / out[:, 3:].norm(dim=-1, keepdim=True)), dim=-1)


@pytest.fixture(scope="module")
def start():
    """A configuration of the first pose's manifold at the 60th percentile of its manipulability."""
    s = tm.sample_manifold(PANDA, LINE[0], step=0.1, seed=0, max_components=4)
    v = manipulability(s.q)
    return s.q[int(torch.argsort(v)[int(0.6 * (len(v) - 1))])]


@pytest.fixture(scope="module")
def plans(start):
    plain = plan_task_path(PANDA, LINE, start)
    preferred = plan_task_path(PANDA, LINE, start, criterion=Manipulability(PANDA))
    return plain, preferred


def test_a_manipulability_criterion_keeps_the_minimum_along_the_path_higher(plans):
    plain, preferred = plans
    fam = PANDA.check_target(LINE)
    for plan in plans:
        assert plan.success, plan.reason
        assert float(PANDA.residual(plan.path, held(fam, plan.info["s"])).norm(dim=-1).max()) <= 1e-6
    low_plain = float(manipulability(plain.path).min())
    low_preferred = float(manipulability(preferred.path).min())
    assert low_preferred > 1.05 * low_plain  # 0.0948 against 0.0853 when written
    assert "criterion_min" not in plain.info
    assert preferred.info["criterion_min"] == pytest.approx(low_preferred, rel=1e-9)
    assert preferred.info["criterion_weight"] == DEFAULT_WEIGHT and preferred.info["route"] == "layers"


def test_a_callable_criterion_and_its_weight(start, plans):
    """A plain callable works like the Criterion; weight 0 is the shortest layer route (no preference)."""
    _, preferred = plans
    again = plan_task_path(PANDA, LINE, start, criterion=manipulability)
    assert again.success and again.info["criterion_min"] == pytest.approx(preferred.info["criterion_min"],
                                                                          rel=1e-6)
    flat = plan_task_path(PANDA, LINE, start, criterion=manipulability, criterion_weight=0.0)
    assert flat.success and flat.info["criterion_weight"] == 0.0
    assert flat.info["criterion_min"] < preferred.info["criterion_min"]


def test_the_layer_programme_takes_the_criterion_costs():
    """Two samples on the middle layer: the nearer one is taken by length, the other when the costs say so."""
    space = resolve_space(tm.PlanarArm((0.3, 0.25, 0.2)))
    F = torch.float64
    layers = [torch.zeros(1, 3, dtype=F), torch.tensor([[0.1, 0, 0], [0.0, 0.3, 0]], dtype=F),
              torch.tensor([[0.1, 0.1, 0]], dtype=F)]
    assert shortest_through_layers(layers, space) == ([0, 0, 0], -1)
    penalise_first = lambda t, d: d * torch.tensor([[10.0, 1.0]], dtype=F) if t == 1 else d  # noqa: E731
    assert shortest_through_layers(layers, space, costs=penalise_first) == ([0, 1, 0], -1)
    assert shortest_through_layers(layers, space, max_jump=0.2, costs=penalise_first) == ([0, 0, 0], -1)


@pytest.mark.parametrize("criterion, weight, error, words", [
    (3.0, 3.0, ManifoldTypeError, "criterion must be"),
    (lambda q: torch.full((q.shape[0],), math.nan, dtype=q.dtype), 3.0, ManifoldError, "criterion"),
    (manipulability, -1.0, ManifoldError, "criterion_weight"),
])
def test_bad_criteria_are_refused_by_name(start, criterion, weight, error, words):
    with pytest.raises(error, match=words):
        plan_task_path(PANDA, LINE, start, criterion=criterion, criterion_weight=weight)
