"""The numpy kernel without pinocchio (ArrayLinearize): array kinematics with the task error on arrays, equal to the
torch path for every kind that has one, refused where it could differ, and the same samples as the torch loops."""
import copy
import pickle

import numpy as np
import pytest
import torch

from torch_manifold import robots, sample_manifold
from torch_manifold.kinematics import WIDE_BATCH
from torch_manifold.sampling import paper_line_targets
from torch_manifold.tasks import small_batch as small_batch_module
from torch_manifold.tasks.array_kernel import ArrayLinearize

PANDA_Q = torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64)


@pytest.fixture
def no_pinocchio(monkeypatch):
    monkeypatch.setattr(small_batch_module, "pinocchio_available", lambda: False)


@pytest.mark.parametrize("kind", ["position", "orientation", "pose"])
def test_array_kernel_equals_the_torch_path(no_pinocchio, kind):
    task, ref = robots.load("panda", kind=kind), robots.load("panda", kind=kind, backend="torch")
    kernel = task.numpy_kernel()
    assert task._small_batch is None and isinstance(kernel, ArrayLinearize)
    g = torch.Generator().manual_seed(2)
    for B in (1, 5, 300, WIDE_BATCH):  # the last one takes the torch chain's batch-last kinematics
        q = (torch.rand(B, 7, generator=g, dtype=torch.float64) * 2 - 1) * 2.5
        for target in (ref.check_target(ref(q.flip(0))), ref.check_target(ref(q[:1]))):  # per row, shared
            r, J = kernel(q.numpy(), target.numpy())
            r_ref, J_ref = ref.linearize(q, target)
            np.testing.assert_allclose(r, r_ref.numpy(), atol=1e-10, rtol=0)
            np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-10, rtol=0)
    assert kernel(np.zeros((0, 7)), target.numpy())[1].shape == (0, ref.m, 7)


def test_array_kernel_is_offered_only_where_it_equals_the_torch_path(no_pinocchio):
    assert robots.load("panda", kind="axis").numpy_kernel() is None  # no array error for the axis kinds
    assert robots.load("panda", backend="torch").numpy_kernel() is None
    assert robots.load("panda").float().numpy_kernel() is None
    rounded = robots.load("panda").float().double()  # constants rounded to float32: no longer the URDF's values
    assert rounded.numpy_kernel() is None and "differ from the torch path" in rounded._arrays.failure
    fresh = robots.load("panda").to(torch.float64)  # a no-op move keeps it
    assert isinstance(fresh.numpy_kernel(), ArrayLinearize)


def test_copies_and_pickles_keep_the_array_kernel(no_pinocchio):
    task = robots.load("panda")
    q = np.full((3, 7), 0.2)
    target = task.check_target(task(PANDA_Q)).numpy()
    expected = task.numpy_kernel()(q, target)
    for other in (copy.deepcopy(task), pickle.loads(pickle.dumps(task))):
        for a, b in zip(other.numpy_kernel()(q, target), expected):
            np.testing.assert_array_equal(a, b)


def test_sampling_on_the_array_kernel_equals_the_torch_loops(no_pinocchio):
    panda = robots.load("panda", kind="pose")
    for target, step in ((panda(PANDA_Q), 0.5), (paper_line_targets(6), 0.2)):
        a = sample_manifold(panda, target, step=step, periodic=True, seed=0, backend="torch")
        b = sample_manifold(panda, target, step=step, periodic=True, seed=0)
        assert a.settings["backend"] == "torch" and b.settings["backend"] == "numpy"
        assert a.q.shape == b.q.shape and len(b) > 20
        assert float((a.q - b.q).abs().max()) <= 1e-9
        assert torch.equal(a.task_index, b.task_index)
