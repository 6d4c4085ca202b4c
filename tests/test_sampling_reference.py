"""The batched tracer equals a plain per-walker reference, and its numpy fast path equals its torch path."""
import math

import pytest
import torch

from torch_manifold import FunctionTask, PlanarArm, robots
from torch_manifold.sampling import sample_manifold

from _reference_tracer import reference_trace

PANDA_Q = torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64)


def _check(task, target, samples, beta, **kw):
    start = samples.settings["starts"][0, 0]  # where the initial search put the walk
    ref = reference_trace(task, target, start, beta, **kw)
    assert ref.shape == samples.q.shape, f"{tuple(ref.shape)} vs {tuple(samples.q.shape)}"
    assert float((ref - samples.q).abs().max()) <= 1e-9


@pytest.mark.parametrize("beta", [1.0, 0.5, 0.2])
def test_planar_tracer_equals_the_reference(beta):
    arm = PlanarArm((0.3, 0.25, 0.2))
    target = torch.tensor([0.3, 0.4], dtype=torch.float64)
    s = sample_manifold(arm, target, step=beta, seed=0, backend="torch")
    _check(arm, target, s, beta)


def test_planar_tracer_with_limits_equals_the_reference():
    lower = torch.tensor([-math.pi, -math.pi, 0.3], dtype=torch.float64)
    upper = torch.tensor([math.pi, math.pi, math.pi], dtype=torch.float64)
    arm = PlanarArm((0.3, 0.25, 0.2), lower=lower, upper=upper)
    target = torch.tensor([0.3, 0.4], dtype=torch.float64)
    s = sample_manifold(arm, target, step=0.2, respect_limits=True, seed=0, backend="torch")
    assert int(s.settings["traversals"][0]["limit_stops"].sum()) == 2
    _check(arm, target, s, 0.2, lower=lower, upper=upper)


def test_panda_tracer_equals_the_reference():
    panda = robots.load("panda", kind="pose")
    target = panda(PANDA_Q)
    s = sample_manifold(panda, target, step=0.5, periodic=True, seed=0, backend="torch")
    _check(panda, panda.check_target(target)[0], s, 0.5, periodic=torch.ones(7, dtype=torch.bool))


@pytest.mark.parametrize("method", ["newton", "zigzag"])
def test_numpy_fast_path_equals_the_torch_path(method):
    arm = PlanarArm((0.3, 0.25, 0.2))
    target = torch.tensor([[0.3, 0.4], [0.1, -0.45]], dtype=torch.float64)
    a = sample_manifold(arm, target, method=method, step=0.3, seed=3, backend="torch", max_components=2)
    b = sample_manifold(arm, target, method=method, step=0.3, seed=3, backend="numpy", max_components=2)
    assert a.settings["backend"] == "torch" and b.settings["backend"] == "numpy"
    assert a.q.shape == b.q.shape
    assert float((a.q - b.q).abs().max()) <= 1e-12
    assert torch.equal(a.component, b.component) and torch.equal(a.task_index, b.task_index)
    assert torch.equal(a.components_per_target, b.components_per_target)
    # the numpy path converts its bookkeeping to torch once at the end: the same tensors, dtypes and values
    for key in ("closed", "budget_hit", "start_conditioning", "starts"):
        x, y = a.settings[key], b.settings[key]
        assert x.dtype == y.dtype and x.shape == y.shape and torch.allclose(x.double(), y.double(), atol=1e-12)
    for ta, tb in zip(a.settings["traversals"], b.settings["traversals"], strict=True):
        assert ta.keys() == tb.keys()
        for key in ta:
            x, y = ta[key], tb[key]
            if isinstance(x, int):
                assert x == y
            else:
                assert x.dtype == y.dtype and torch.allclose(x.double(), y.double(), atol=1e-12)


def test_predictions_already_on_the_manifold_need_no_correction():
    """A linear task: every prediction along the null direction is already a sample, so the corrector runs no
    iteration (no look-ahead row exists); the trace still advances, closes its loop and equals the reference."""
    task = FunctionTask(lambda q: (q[0] + q[1]).reshape(1), n=2, m=1)
    target = torch.tensor([0.5], dtype=torch.float64)
    beta = 0.3
    s = sample_manifold(task, target, step=beta, seed=0, backend="torch")
    loop = 2 * math.pi * math.sqrt(2)  # q0 + q1 = c on the torus
    assert abs(s.q.shape[0] - loop / beta) <= 3
    r = torch.remainder(s.q.sum(-1) - 0.5 + math.pi, 2 * math.pi) - math.pi
    assert float(r.abs().max()) <= 1e-9
    _check(task, target, s, beta)
