"""PinocchioChain (the optional backend's kinematics): FK against yourdfpy, Jacobians against the compiled
torch chain, on our Panda, third-party URDFs (example-robot-data) and a branched URDF with mimic,
prismatic, continuous and unaligned joints; reduction of joints that are not chain variables."""
import io

import numpy as np
import pytest
import torch
import yourdfpy
from _kinematics_urdfs import BRANCHED, UNLIMITED, third_party

from torch_manifold import robots
from torch_manifold.errors import ManifoldError
from torch_manifold.kinematics import CompiledChain, read_urdf_text, spec_from_urdf

pytest.importorskip("pinocchio")
from torch_manifold.kinematics.pinocchio_chain import PinocchioChain  # noqa: E402

PANDA = robots.urdf_path("panda")
CASES = {  # name -> (source, end, base)
    "panda_link8": (PANDA, "panda_link8", None),
    "panda_rightfinger_mimic": (PANDA, "panda_rightfinger", None),
    "panda_tcp_from_link2": (PANDA, "panda_hand_tcp", "panda_link2"),
    "branched_finger_b": (BRANCHED, "finger_b", None),
    "branched_finger_b_from_l3": (BRANCHED, "finger_b", "l3"),
    "branched_camera": (BRANCHED, "camera", "world"),
    "branched_tool": (BRANCHED, "tool", None),
}
for _name in ("erd_panda", "ur5", "kinova"):
    if third_party(_name) is not None:
        _path, _base, _end = third_party(_name)
        CASES[_name] = (_path, _end, _base)


def _chains(name):
    source, end, base = CASES[name]
    text = read_urdf_text(source if isinstance(source, str) else str(source))
    spec = spec_from_urdf(text, end, base)
    return text, spec, PinocchioChain(text, spec), CompiledChain(spec)


def _random_q(chain, B, seed):
    g = torch.Generator().manual_seed(seed)
    lo, hi = chain.lower.clamp(min=-3.0), chain.upper.clamp(max=3.0)
    return (lo + (hi - lo) * torch.rand(B, chain.n, generator=g, dtype=torch.float64)).numpy()


def _yourdfpy_fk(text, spec, q):
    urdf = yourdfpy.URDF.load(io.BytesIO(text.encode()), load_meshes=False, build_collision_scene_graph=False)
    out = []
    for row in q:
        urdf.update_cfg({name: v for name, v in zip(spec.variable_names, row)})
        out.append(urdf.get_transform(spec.end_link, spec.base_link))
    return np.array(out)


@pytest.mark.parametrize("name", list(CASES))
def test_fk_matches_yourdfpy_and_jacobian_matches_the_torch_chain(name):
    text, spec, pin_chain, torch_chain = _chains(name)
    q = _random_q(torch_chain, 12, seed=len(name))
    T, J = pin_chain.fk_and_jacobian(q)
    np.testing.assert_allclose(T, _yourdfpy_fk(text, spec, q), atol=1e-12, rtol=0)
    T_ref, J_ref = torch_chain.fk_and_jacobian(torch.from_numpy(q))
    np.testing.assert_allclose(T, T_ref.numpy(), atol=1e-12, rtol=0)
    np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-12, rtol=0)


def test_reduction_keeps_exactly_the_chain_joints():
    _, spec, pin_chain, _ = _chains("panda_link8")
    assert pin_chain.model.nq == 7 and list(pin_chain.model.names)[1:] == spec.joint_names  # fingers locked
    _, spec, pin_chain, _ = _chains("branched_finger_b_from_l3")
    assert list(pin_chain.model.names)[1:] == ["j4", "finger_b_joint"]  # joints above l3 and finger_a locked
    assert pin_chain.model.nq == 3  # continuous j4 is (cos, sin)
    assert pin_chain._select is not None  # finger_b follows finger_a with multiplier 1.5


def test_continuous_joints_take_cos_and_sin():
    _, spec, pin_chain, torch_chain = _chains("branched_tool")
    q = np.array([[0.3, -2.0, 0.1, 3.0]])
    q_pin = pin_chain.configurations(q)
    assert q_pin.shape == (1, pin_chain.model.nq) and pin_chain.model.nq == 5
    T, _ = pin_chain.fk_and_jacobian(q + np.array([[0.0, 0.0, 0.0, 2 * np.pi]]))  # the continuous joint wraps
    np.testing.assert_allclose(T, torch_chain.forward_kinematics(torch.from_numpy(q)).numpy(), atol=1e-12, rtol=0)


def test_urdf_pinocchio_cannot_read_is_a_clear_error():
    spec = spec_from_urdf(UNLIMITED, "d")
    message = r"pinocchio cannot read this URDF: joint 'slide' \(prismatic\) has no <limit>"
    with pytest.raises(ManifoldError, match=message):
        PinocchioChain(UNLIMITED, spec)
