"""Configurations near the Panda's line-family manifolds, some pushed onto a joint limit (not a test module):
the rows the limit-aware projection tests start from."""
import torch

import torch_manifold as tm
from torch_manifold.sampling import paper_line_targets
from torch_manifold.space import resolve_space


def rows_near_the_line_family(task):
    """``(q (30, n), family (30, value_dim), space)``: one solution per target of the paper's line family, moved
    by 0.01 rad noise (seeded) and constrained to the joint limits (row 23 then sits on joint 2's upper limit)."""
    space = resolve_space(task)
    fam = task.check_target(paper_line_targets(30))
    s = tm.sample_manifold(task, fam, step=0.1, seed=0)
    q = torch.stack([s.q[s.task_index == t][0] for t in range(30)])
    g = torch.Generator().manual_seed(0)
    return space.constrain(q + 0.01 * torch.randn(q.shape, generator=g, dtype=torch.float64)), fam, space
