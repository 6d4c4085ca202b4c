"""NumbaChain, the compiled twin of NumpyChain (numba, the [fast] extra): end poses, Jacobians and joint frames
equal to the numpy chain and the torch chain on the Panda, prismatic and mimic joints, an inner base and
third-party URDFs; the collision model's frames take it only once its frames are checked."""

import numpy as np
import pytest
import torch
from _kinematics_urdfs import chain_cases, random_configurations

from torch_manifold import robots
from torch_manifold.collision import CollisionModel, Sphere
from torch_manifold.kinematics import CompiledChain, NumpyChain
from torch_manifold.kinematics.numba_chain import NumbaChain, numba_available
from torch_manifold.kinematics.numpy_chain import CheckedNumpyChain

if not numba_available():
    pytest.skip("numba (the [fast] extra) is not installed or TORCH_MANIFOLD_NUMBA=0", allow_module_level=True)

CHAINS = chain_cases()
_random_q = random_configurations


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_numba_chain_equals_the_numpy_and_torch_chains(name):
    source, end, base = CHAINS[name]
    chain = CompiledChain.from_urdf(source, end, base)
    compiled, plain = NumbaChain(chain.spec), NumpyChain(chain.spec)
    for B in (1, 7, 300):
        q = _random_q(chain, B, B)
        T, J = compiled.fk_and_jacobian(q)
        F = compiled.joint_frames(q)
        T_ref, J_ref = chain.fk_and_jacobian(torch.from_numpy(q))
        F_ref = chain.joint_frames(torch.from_numpy(q)).numpy()
        assert T.shape == (B, 4, 4) and J.shape == (B, 6, chain.n) and F.shape == F_ref.shape
        for got, want in ((T, T_ref.numpy()), (J, J_ref.numpy()), (F, F_ref), (T, plain.fk_and_jacobian(q)[0]),
                          (J, plain.fk_and_jacobian(q)[1]), (F, plain.joint_frames(q))):
            np.testing.assert_allclose(got, want, atol=1e-14, rtol=0)
    assert compiled.joint_frames(np.zeros((0, chain.n))).shape == (0,) + F.shape[1:]


def test_the_frames_twin_takes_the_compiled_chain_only_once_checked(monkeypatch):
    model = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.5, 0.0, 0.5], 0.1)])
    twin = model._frames_twin
    assert twin.ready() and isinstance(twin.compiled, NumbaChain)
    rounded = CheckedNumpyChain(robots.load("panda").chain.float().double())  # rounded constants: neither twin
    assert not rounded.ready() and rounded.compiled is None
    q = _random_q(robots.load("panda").chain, 5, 0)
    np.testing.assert_allclose(twin.joint_frames(q), twin.kinematics.joint_frames(q), atol=1e-14, rtol=0)
    original = NumbaChain.joint_frames
    monkeypatch.setattr(NumbaChain, "joint_frames", lambda self, q: original(self, q) + 1e-6)
    shifted = CheckedNumpyChain(robots.load("panda").chain)  # the compiled frames differ: the numpy twin serves
    assert shifted.ready() and shifted.compiled is None
    np.testing.assert_array_equal(shifted.joint_frames(q), shifted.kinematics.joint_frames(q))
