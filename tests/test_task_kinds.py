"""Every registered end-link kind (torch_manifold.tasks.kinds): its Jacobian equals central finite differences of
its residual on the Panda in float64, on every backend the task picks (the kinds' own classes decide which);
the registry: names and kind objects accepted, unknown kinds refused by name on every tier, the compiled
flags the numba kernels take."""
import copy
import pickle

import numpy as np
import pytest
import torch
from _numeric import central_differences

from torch_manifold import ChainTask, robots
from torch_manifold.errors import ManifoldError
from torch_manifold.tasks.end_error_numpy import NumpyEndError
from torch_manifold.tasks.kinds import KINDS, CompiledFlags, EndKind, resolve_kind

PANDA = robots.urdf_path("panda")


def _q(B, seed):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(B, 7, generator=g, dtype=torch.float64) * 2 - 1) * 2.0



@pytest.mark.parametrize("backend", ["torch", "auto"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kinds_jacobian_matches_central_finite_differences(kind, backend):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind, backend=backend)
    q = _q(6, 0)
    # targets near each row (away from the branch cuts of angles and the antipode of an axis)
    target = task.check_target(task(q + 0.3 * (torch.rand(q.shape, generator=torch.Generator().manual_seed(1),
                                                          dtype=torch.float64) - 0.5)))
    r, J = task.residual_and_jacobian(q, target)
    assert r.shape == (6, task.m) and J.shape == (6, task.m, 7) and J.dtype == torch.float64
    fd = central_differences(lambda x: task.residual(x, target), q)
    torch.testing.assert_close(J, fd, atol=1e-7, rtol=0)
    r_ref, J_ref = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind, backend="torch").residual_and_jacobian(
        q, target)  # every backend on the same inputs
    torch.testing.assert_close(r, r_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(J, J_ref, atol=1e-10, rtol=0)


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_has_zero_residual_at_its_own_value_and_keeps_its_name(kind):
    task = robots.load("panda", kind=kind)
    q = _q(4, 2)
    assert task.kind == kind and task.end_kind is KINDS[kind]
    assert (task.value_dim, task.m) == (KINDS[kind].value_dim, len(KINDS[kind].components))
    r = task.residual(q, task(q))
    torch.testing.assert_close(r, torch.zeros_like(r), atol=1e-12, rtol=0)


def test_a_kind_object_or_class_is_taken_as_its_name():
    by_name = robots.load("panda", kind="pose")
    q = _q(3, 3)
    for kind in (KINDS["pose"], type(KINDS["pose"])):
        task = robots.load("panda", kind=kind)
        assert task.kind == "pose" and task.end_kind is KINDS["pose"]
        torch.testing.assert_close(task(q), by_name(q), atol=0, rtol=0)
    twin = pickle.loads(pickle.dumps(by_name))
    assert copy.deepcopy(by_name).end_kind is KINDS["pose"] and twin.end_kind is KINDS["pose"]
    torch.testing.assert_close(twin(q), by_name(q), atol=0, rtol=0)


def test_an_unknown_kind_is_refused_naming_the_known_ones_on_every_tier():
    for make in (lambda: robots.load("panda", kind="twist"), lambda: NumpyEndError("twist", [0], (0.0, 0.0, 1.0)),
                 lambda: resolve_kind(3)):
        with pytest.raises(ManifoldError, match=r"unknown kind .*choose from \('position', 'orientation', 'pose'"):
            make()


def test_a_kind_without_an_array_form_runs_on_torch_and_refuses_the_pinocchio_backend():
    bare = [k for k in KINDS.values() if k.arrays is None]
    if not bare:
        pytest.skip("every registered kind has an array form")
    kind = bare[0]
    with pytest.raises(ManifoldError, match="no array form"):
        NumpyEndError(kind, [0], (0.0, 0.0, 1.0))
    with pytest.raises(ManifoldError, match="no array form"):
        robots.load("panda", kind=kind.name, backend="pinocchio")
    task = robots.load("panda", kind=kind.name)
    q = _q(2, 4)
    assert task.numpy_kernel() is None and task.backend_for(q, task.check_target(task(q))) == "torch"


def test_the_compiled_kernels_take_the_same_flags_from_the_classes():
    flags = {name: kind.compiled for name, kind in KINDS.items()}
    assert flags["position"] == CompiledFlags(True, False)
    assert flags["orientation"] == CompiledFlags(False, True)
    assert flags["pose"] == CompiledFlags(True, True)
    assert flags["axis"] is None and flags["position+axis"] is None
    for name in ("position", "orientation", "pose"):
        error = NumpyEndError(name, range(len(KINDS[name].components)), (0.0, 0.0, 1.0))
        assert error.batchable
        position, orientation = KINDS[name].compiled
        assert all(type(f) is bool for f in (position, orientation))  # the kernels' compiled variant is unchanged


def test_a_second_kind_of_a_registered_name_is_refused():
    from torch_manifold.tasks.kinds import register_kind

    class Impostor(EndKind):
        name, value_dim, components = "pose", 3, ("x",)

    with pytest.raises(ManifoldError, match="already registered"):
        register_kind(Impostor)
    assert type(KINDS["pose"]).__name__ == "Pose"
    assert np.array_equal(KINDS["pose"].rows(("z", "rx")), [2, 3])
