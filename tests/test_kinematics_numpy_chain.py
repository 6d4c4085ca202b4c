"""NumpyChain, the array twin of CompiledChain.fk_and_jacobian: equal to the torch chain on the Panda (flange, a mimic
finger), prismatic and mimic joints, a chain from an inner base and third-party URDFs; its Jacobian against central
differences of its own poses."""
import math

import numpy as np
import pytest
import torch
from _kinematics_urdfs import BRANCHED, ONE_TIP, third_party

from torch_manifold import robots
from torch_manifold.kinematics import CompiledChain
from torch_manifold.kinematics import NumpyChain

CHAINS = {  # name -> (source, end, base)
    "panda": (robots.urdf_path("panda"), "panda_link8", None),
    "panda_tcp": (robots.urdf_path("panda"), "panda_hand_tcp", None),
    "panda_rightfinger_mimic": (robots.urdf_path("panda"), "panda_rightfinger", None),
    "branched_prismatic_mimic": (BRANCHED, "finger_b", None),
    "branched_from_l3": (BRANCHED, "finger_b", "l3"),
    "one_tip": (ONE_TIP, "flange", None),
}
for _name in ("erd_panda", "ur5", "kinova"):
    if third_party(_name) is not None:
        _path, _base, _end = third_party(_name)
        CHAINS[_name] = (_path, _end, _base)


def _random_q(chain, B, seed):
    lo = chain.lower.clamp(min=-math.pi).numpy()
    hi = chain.upper.clamp(max=math.pi).numpy()
    return lo + (hi - lo) * np.random.default_rng(seed).random((B, chain.n))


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
