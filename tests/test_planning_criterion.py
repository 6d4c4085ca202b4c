"""Planning with a criterion: ``plan_self_motion(criterion=...)`` and :mod:`torch_manifold.planning.preference`.

The Panda case is a closed self-motion loop with two low-manipulability stretches of different depth; start and goal
sit on either side of the deeper one, so the short way round passes it and the long way round the shallower one.
The references are the criterion's values at the traced samples of each arc (computed here, not by the planner)
and the criterion evaluated on the returned paths.
"""
import math
import warnings

import pytest
import torch

from torch_manifold import PlanarArm, robots, sample_manifold
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.planning import plan_self_motion
from torch_manifold.planning.graph import Graph
from torch_manifold.planning.preference import (
    check_criterion,
    criterion_values,
    edge_costs,
    path_minimum,
    sample_costs,
    value_range,
)
from torch_manifold.redundancy import Manipulability

ARM = PlanarArm((0.3, 0.25, 0.2))
TARGET = torch.tensor([0.3, 0.4], dtype=torch.float64)


@pytest.fixture(scope="module")
def panda_loop():
    """A Panda pose whose self-motion manifold is one closed loop inside the limits (found by a seeded search)."""
    task = robots.load("panda", kind="pose")
    g = torch.Generator().manual_seed(0)
    q0 = task.lower + (task.upper - task.lower) * torch.rand(7, generator=g, dtype=torch.float64)
    target = task(q0[None])[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop = sample_manifold(task, target, step=0.1, q0=q0[None], n_walk_starts=1, max_components=1, seed=0)
    assert bool(loop.settings["closed"][0]) and len(loop) > 40  # the case needs both ways round
    return task, target, loop.q


def _arcs(n: int, i: int, j: int) -> tuple[list[int], list[int]]:
    """Sample indices of the two ways round a closed loop of ``n`` samples from ``i`` to ``j > i``."""
    return list(range(i, j + 1)), [k % n for k in range(j, i + n + 1)]


def test_the_criterion_takes_the_way_round_whose_lowest_value_is_higher(panda_loop):
    task, target, q = panda_loop
    crit = Manipulability(task)
    values = crit(q).detach()
    n, deep = q.shape[0], int(values.argmin())
    i, j = deep - 10, deep + 10
    assert 0 <= i and j < n
    through_deep, other_way = _arcs(n, i, j)
    assert float(values[other_way].min()) > 1.1 * float(values[through_deep].min())  # the two ways differ
    plain = plan_self_motion(task, target, q[i], q[j])
    preferred = plan_self_motion(task, target, q[i], q[j], criterion=crit)
    assert plain.success and preferred.success
    assert "criterion_min" not in plain.info
    plain_min = float(crit(plain.wrapped_path).min())
    mine = float(crit(preferred.wrapped_path).min())
    assert preferred.info["criterion_min"] == pytest.approx(mine, rel=1e-12)
    assert plain_min <= 1.01 * float(values[through_deep].min())  # the short way passes the deep stretch
    assert mine > 1.1 * plain_min
    assert mine >= 0.98 * float(values[other_way].min())  # and the long way is as good as its samples say
    assert float(task.residual(preferred.path, target).norm(dim=-1).max()) <= 1e-6
    assert preferred.max_gap <= 0.05 + 1e-12
    assert preferred.path.shape[0] > plain.path.shape[0]  # longer: it went the other way round


def test_weight_zero_is_the_shortest_route_and_a_constant_criterion_changes_nothing():
    loop = sample_manifold(ARM, TARGET, step=0.1, seed=0)
    q = loop.q
    plain = plan_self_motion(ARM, TARGET, q[10], q[40])
    zero = plan_self_motion(ARM, TARGET, q[10], q[40], criterion=Manipulability(ARM), criterion_weight=0.0)
    flat = plan_self_motion(ARM, TARGET, q[10], q[40], criterion=lambda x: x.new_ones(x.shape[0]))
    assert torch.allclose(zero.path, plain.path) and torch.allclose(flat.path, plain.path)
    assert flat.info["criterion_min"] == 1.0


@pytest.mark.parametrize("bad, words", [
    (lambda q: q, "shape"),
    (lambda q: q[:, 0] * math.nan, "NaN"),
    (lambda q: torch.where(q[:, 0] > 0, math.inf, 1.0).to(q.dtype), "NaN or inf"),
])
def test_a_bad_criterion_is_refused_by_name(bad, words):
    loop = sample_manifold(ARM, TARGET, step=0.1, seed=0)
    with pytest.raises(ManifoldError, match="criterion") as err:
        plan_self_motion(ARM, TARGET, loop.q[10], loop.q[40], criterion=bad)
    assert words in str(err.value)


def test_bad_criterion_options_are_refused_by_name():
    loop = sample_manifold(ARM, TARGET, step=0.1, seed=0)
    with pytest.raises(ManifoldTypeError, match="criterion"):
        plan_self_motion(ARM, TARGET, loop.q[10], loop.q[40], criterion=3.0)
    for w in (-1.0, math.nan, math.inf):
        with pytest.raises(ManifoldError, match="criterion_weight"):
            plan_self_motion(ARM, TARGET, loop.q[10], loop.q[40], criterion=Manipulability(ARM), criterion_weight=w)
    with pytest.raises(ManifoldError, match="path_minimum"):
        path_minimum(Manipulability(ARM), torch.zeros(0, 3, dtype=torch.float64))


def test_edge_costs_against_their_formula_and_a_widest_route_on_a_small_graph():
    lengths = torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64)
    va, vb = torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64), torch.tensor([2.0, 2.0, 1.0], dtype=torch.float64)
    got = edge_costs(lengths, va, vb, 0.0, 2.0, weight=2.0)
    want = [1.0 * math.exp(2.0 * 1.0), 2.0 * math.exp(2.0 * 0.5), 0.5 * math.exp(2.0 * 0.5)]
    assert got.tolist() == pytest.approx(want, rel=1e-12)
    assert torch.equal(edge_costs(lengths, va, vb, 0.0, 2.0, weight=0.0), lengths)
    assert torch.equal(edge_costs(lengths, va, vb, 1.0, 1.0), lengths)  # a constant criterion: no preference
    pair = edge_costs(torch.ones(2, 3), torch.tensor([[0.0], [2.0]]), torch.tensor([[0.0, 1.0, 2.0]]), 0.0, 2.0)
    assert pair.shape == (2, 3) and float(pair[1, 2]) == 1.0  # broadcast between two layers
    # 0 -a- 1 -b- 3 is short through a low node (value 0); 0 - 2 - 4 - 3 is long through high ones (value 1.5)
    values = torch.tensor([2.0, 0.0, 1.5, 2.0, 1.5], dtype=torch.float64)
    i, j = torch.tensor([0, 1, 0, 2, 4]), torch.tensor([1, 3, 2, 4, 3])
    length = torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0], dtype=torch.float64)
    low, high = value_range(values)
    for weight, route in ((0.0, [0, 1, 3]), (8.0, [0, 2, 4, 3])):
        g = Graph(5)
        g.add_edges(i, j, edge_costs(length, values[i], values[j], low, high, weight))
        assert g.shortest_route(0, 3) == route


def test_sample_costs_path_minimum_and_criterion_values():
    v = torch.tensor([3.0, 1.0, 2.0], dtype=torch.float64)
    low, high = value_range(v, v.new_zeros(0))
    assert (low, high) == (1.0, 3.0) and value_range(v.new_zeros(0)) == (0.0, 0.0)
    got = sample_costs(v, low, high, weight=1.0, length_scale=0.5)
    assert got.tolist() == pytest.approx([0.0, 0.5 * (math.e - 1), 0.5 * (math.exp(0.5) - 1)], rel=1e-12)
    q = torch.randn(9000, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    crit = Manipulability(ARM)
    values = criterion_values(crit, q, chunk=4096)  # three chunks
    assert torch.allclose(values, crit(q).detach(), rtol=0, atol=1e-15) and not values.requires_grad
    low_at = path_minimum(crit, q[:50])
    assert low_at.value == float(crit(q[:50]).min()) and low_at.at == int(crit(q[:50]).argmin())
    assert check_criterion(crit) is crit and check_criterion(lambda x: x[:, 0])(q[:2]).shape == (2,)
    last_chunk_nan = lambda x: x[:, 0] * (0.0 if x.shape[0] == 4096 else math.nan)  # noqa: E731
    with pytest.raises(ManifoldError, match="^my criterion: .*rows from 8192"):
        criterion_values(last_chunk_nan, q, name="my criterion")
