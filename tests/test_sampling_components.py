"""Disconnected solution sets: reseeding finds every component."""
import math

import torch

from torch_manifold import FunctionTask, PlanarArm
from torch_manifold.sampling import sample_manifold

from _sampling_truth import LINKS, nearest_distance, self_motion_loop


def _two_circles() -> FunctionTask:
    # zero set: circles of radius 0.5 around (-1, 0) and (1, 0)
    def f(q):
        a = ((q - torch.tensor([-1.0, 0.0], dtype=q.dtype)) ** 2).sum(-1) - 0.25
        b = ((q - torch.tensor([1.0, 0.0], dtype=q.dtype)) ** 2).sum(-1) - 0.25
        return (a * b).unsqueeze(-1)

    return FunctionTask(f, n=2, m=1, lower=torch.tensor([-2.0, -1.0]), upper=torch.tensor([2.0, 1.0]),
                        periodic=torch.zeros(2, dtype=torch.bool))


def test_two_circles_give_two_components():
    task = _two_circles()
    s = sample_manifold(task, torch.tensor([0.0]), step=0.2, max_components=4, n_component_guesses=16, init_iter=40, seed=0)
    assert s.n_components == 2
    assert int(s.components_per_target[0]) == 2
    centres = torch.tensor([[-1.0, 0.0], [1.0, 0.0]], dtype=torch.float64)
    for c in range(2):
        q = s.q[s.component == c]
        side = (q[:, 0] > 0).long()
        assert bool((side == side[0]).all())  # a component lies on one circle only
        radius = (q - centres[side[0]]).norm(dim=-1)
        assert torch.allclose(radius, torch.full_like(radius, 0.5), atol=1e-5)
        assert abs(len(q) - math.pi / 0.2) <= 3  # circumference / beta
    assert all(bool(t["closed"].all()) for t in s.settings["traversals"])


def test_single_component_by_default():
    s = sample_manifold(_two_circles(), torch.tensor([0.0]), step=0.2, seed=0)
    assert s.n_components == 1 and bool((s.component == 0).all())


def test_joint_limits_split_the_loop_into_two_arcs():
    # q3 swings over about [-2.25, 2.25] twice along the loop at |p| = 0.5, so the limit
    # |q3| <= 1.5 cuts it into two arcs (counted on the analytic loop).
    lower = torch.tensor([-math.pi, -math.pi, -1.5])
    upper = torch.tensor([math.pi, math.pi, 1.5])
    truth = self_motion_loop((0.3, 0.4))
    inside = ((truth >= lower) & (truth <= upper)).all(-1)
    runs = int((inside & ~torch.roll(inside, 1)).sum())  # circular runs of inside points
    arm = PlanarArm(LINKS, lower=lower, upper=upper)
    s = sample_manifold(arm, torch.tensor([0.3, 0.4]), step=0.1, respect_limits=True, max_components=6,
                        n_component_guesses=64, seed=0)
    assert runs == 2
    assert s.n_components == runs
    assert float(nearest_distance(truth[inside], s.q).max()) <= 0.1
    assert float(s.residual_norm.max()) <= 1e-6


def test_several_starts_find_both_circles_without_restarts():
    s = sample_manifold(_two_circles(), torch.tensor([0.0]), step=0.2, n_walk_starts=6, n_guesses=32, seed=0)
    assert s.n_components == 2
    for c in range(2):
        q = s.q[s.component == c]
        assert bool(((q[:, 0] > 0) == (q[0, 0] > 0)).all())  # one circle per component


def test_one_start_per_group_joins_its_two_walks_as_the_general_closure_does():
    """``join_components``'s shortcut for one start per group (P = 2) against its transitive closure."""
    from types import SimpleNamespace

    import numpy as np

    from torch_manifold.arrays import NumpyOps, TorchOps
    from torch_manifold.sampling import tracer

    def closure_only(w):  # the general path on the same walkers, seen as P = 2 without the shortcut
        wide = SimpleNamespace(xp=w.xp, G=w.G, P=4, q=w.q, used=w.xp.concat((w.used.reshape(-1, 2),
                               w.xp.flags((w.G, 2), w.q)), -1).reshape(-1), met=w.xp.zeros((w.G, 4, 4), w.met))
        piece, count = tracer.join_components(wide)
        return piece[:, :2], count

    for xp, mk in ((NumpyOps, np.array), (TorchOps, torch.tensor)):
        used = mk([True, True, False, False, True, True])
        w = SimpleNamespace(xp=xp, G=3, P=2, q=mk(np.zeros((6, 3))), used=used, met=mk(np.zeros((3, 2, 2), bool)))
        fast, slow = tracer.join_components(w), closure_only(w)
        assert (fast[0] == slow[0]).all() and (fast[1] == slow[1]).all()
        assert fast[1].tolist() == [1, 0, 1]
