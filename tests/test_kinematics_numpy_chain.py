"""NumpyChain, the array twin of CompiledChain.fk_and_jacobian: equal to the torch chain on the Panda (flange, a mimic
finger), prismatic and mimic joints, a chain from an inner base and third-party URDFs; its Jacobian against central
differences of its own poses."""

import numpy as np
import pytest
import torch
from _kinematics_urdfs import chain_cases, random_configurations

from torch_manifold.kinematics import CompiledChain, NumpyChain

CHAINS = chain_cases()
_random_q = random_configurations


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_numpy_chain_equals_the_torch_chain(name):
    source, end, base = CHAINS[name]
    chain = CompiledChain.from_urdf(source, end, base)
    twin = NumpyChain(chain.spec)
    for B in (1, 7, 300):
        q = _random_q(chain, B, B)
        T, J = twin.fk_and_jacobian(q)
        T_ref, J_ref = chain.fk_and_jacobian(torch.from_numpy(q))
        assert T.shape == (B, 4, 4) and J.shape == (B, 6, chain.n)
        np.testing.assert_allclose(T, T_ref.numpy(), atol=1e-14, rtol=0)
        np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-14, rtol=0)


@pytest.mark.parametrize("name", ["panda_rightfinger_mimic", "branched_prismatic_mimic"])
def test_numpy_chain_jacobian_equals_central_differences_of_its_poses(name):
    source, end, base = CHAINS[name]
    chain = CompiledChain.from_urdf(source, end, base)
    twin = NumpyChain(chain.spec)
    q = _random_q(chain, 4, 0)
    T, J = twin.fk_and_jacobian(q)
    h = 1e-6
    for j in range(chain.n):
        dq = np.zeros(chain.n)
        dq[j] = h
        Tp, Tm = twin.fk_and_jacobian(q + dq)[0], twin.fk_and_jacobian(q - dq)[0]
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        W = np.matmul((Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h), np.swapaxes(T[:, :3, :3], 1, 2))  # [omega]x
        omega = np.stack((W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]), -1)
        np.testing.assert_allclose(J[:, :3, j], dp, atol=1e-8, rtol=0)
        np.testing.assert_allclose(J[:, 3:, j], omega, atol=1e-8, rtol=0)
