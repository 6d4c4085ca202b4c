"""The README's planning example plans a real motion (issue 27, item 5).

The example's code block is read from README.md and run as it is; its rule for picking start and goal on a free
arc is also applied to a closed planar loop whose free arc runs across the loop's first sample, where the arc's
first and last rows are neighbours. References: arc lengths measured here along the samples in path order.
"""
import math
import re
from pathlib import Path

import pytest
import torch

from torch_manifold import PlanarArm, sample_manifold
from torch_manifold.planning import plan_self_motion

README = Path(__file__).resolve().parent.parent / "README.md"


def wrap(x):
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def example() -> str:
    text = README.read_text()
    section = text.split("## Ten lines of planning", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def _pick_rule(example: str) -> str:
    """The example's line that picks start and goal from ``arc``."""
    (line,) = [ln for ln in example.splitlines() if ln.startswith("start, goal =")]
    return line.split("#")[0]


def _arc_length(q):
    return float(wrap(torch.diff(q, dim=0)).norm(dim=-1).sum())


def test_the_readme_example_plans_far_along_its_free_arc(example, capsys):
    scope: dict = {}
    exec(compile(example, str(README), "exec"), scope)  # noqa: S102  (the README's own code)
    plan, arc, samples = scope["plan"], scope["arc"], scope["samples"]
    assert plan.success, plan.reason
    assert str(plan.success) in capsys.readouterr().out
    rows = (samples.free_component == 1).nonzero().reshape(-1)
    assert bool((torch.diff(rows) == 1).all())  # this arc does not wrap: its rows are its path order
    assert plan.length >= 0.4 * _arc_length(arc)  # about half the arc, not two neighbouring samples
    assert len(plan) > 20
    assert float(samples.free_component.eq(1).sum()) == arc.shape[0]


def test_the_readme_rule_spans_half_an_arc_that_runs_across_the_start_of_a_closed_loop(example):
    arm, target = PlanarArm((0.3, 0.25, 0.2)), torch.tensor([0.3, 0.4], dtype=torch.float64)
    loop = sample_manifold(arm, target, step=0.1, seed=0).q
    centre = loop[loop.shape[0] // 2]
    block = lambda q: wrap(q - centre).norm(dim=-1) - 0.4  # noqa: E731  (blocks the middle of the loop)
    s = sample_manifold(arm, target, step=0.1, seed=0, collision=block)
    assert bool(s.settings["closed"][0]) and int(s.settings["free_components_per_target"][0]) == 1
    free = s.free_component == 0
    rows = free.nonzero().reshape(-1)
    assert bool(free[0]) and bool(free[-1]) and bool((torch.diff(rows) > 1).any())  # the arc wraps across row 0
    arc = s.q[free]
    assert float(wrap(arc[-1] - arc[0]).norm()) < 0.15  # arc[0] and arc[-1] are neighbours on the loop
    scope = {"arc": arc}
    exec(_pick_rule(example), scope)  # noqa: S102  (the README's rule)
    start, goal = scope["start"], scope["goal"]
    cut = int(torch.argmax(torch.diff(rows)))  # the arc in path order: after the blocked stretch, then from row 0
    in_order = torch.cat((s.q[rows[cut + 1:]], s.q[rows[:cut + 1]]))
    i, j = [int(wrap(in_order - x).norm(dim=-1).argmin()) for x in (start, goal)]
    assert abs(i - j) >= in_order.shape[0] // 2 - 1  # half the arc apart along it
    plan = plan_self_motion(arm, target, start, goal, collision=block)
    assert plan.success and plan.length >= 0.4 * _arc_length(in_order)
    assert float(block(plan.wrapped_path).min()) > 0
