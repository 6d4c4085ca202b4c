"""CompiledChain: exact FK against yourdfpy, agreement with pytorch-kinematics, exact Jacobians,
torch.func / double backward / dtype support, URDF features (mimic, prismatic, branches) and errors."""
import math

import numpy as np
import pytest
import torch
import yourdfpy
from _kinematics_urdfs import BRANCHED, FLOATING, NO_MOVING_JOINT, NOT_A_ROBOT, TRUNCATED, UNKNOWN_LINK
from torch.autograd import gradcheck

from torch_manifold import robots
from torch_manifold.kinematics import CompiledChain, spec_from_urdf

pk = pytest.importorskip("pytorch_kinematics")

PANDA = robots.urdf_path("panda")


def _yourdfpy(text_or_path):
    import io

    src = io.BytesIO(text_or_path.encode()) if isinstance(text_or_path, str) else str(text_or_path)
    return yourdfpy.URDF.load(src, load_meshes=False, build_collision_scene_graph=False)


def _reference_fk(urdf, chain, q, base, end):
    """yourdfpy FK (float64) of base -> end for each row of q (variables named as in the chain)."""
    out = []
    for row in q.tolist():
        urdf.update_cfg({name: v for name, v in zip(chain.variable_names, row)})
        out.append(urdf.get_transform(end, base))
    return torch.tensor(np.array(out), dtype=torch.float64)


def _random_q(chain, B):
    lo = chain.lower.clamp(min=-math.pi)
    hi = chain.upper.clamp(max=math.pi)
    return lo + (hi - lo) * torch.rand(B, chain.n, dtype=torch.float64)


def _jacobian_by_autograd(chain, q):
    """World geometric Jacobian from autograd of the FK: [dp/dq; vee(dR/dq R^T)] -> (B, 6, n)."""
    def pose(x):
        T = chain.forward_kinematics(x[None])[0]
        return T[:3, 3], T[:3, :3]

    def one(x):
        dp = torch.func.jacrev(lambda y: pose(y)[0])(x)
        dR = torch.func.jacrev(lambda y: pose(y)[1])(x)  # (3, 3, n)
        W = torch.einsum("ikj,lk->ilj", dR, pose(x)[1])
        return torch.cat((dp, torch.stack((W[2, 1], W[0, 2], W[1, 0]))), 0)

    return torch.stack([one(x) for x in q])


@pytest.mark.parametrize("end", ["panda_link8", "panda_hand_tcp", "panda_link4", "panda_rightfinger"])
def test_panda_fk_matches_yourdfpy_to_1e12(end):
    chain = CompiledChain.from_urdf(PANDA, end)
    q = _random_q(chain, 20)
    ref = _reference_fk(_yourdfpy(PANDA), chain, q, "panda_link0", end)
    torch.testing.assert_close(chain.forward_kinematics(q), ref, atol=1e-12, rtol=0)


def test_panda_zero_configuration_flange_pose():
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    T = chain.forward_kinematics(torch.zeros(1, 7, dtype=torch.float64))[0]
    torch.testing.assert_close(T[:3, 3], torch.tensor([0.088, 0.0, 0.926], dtype=torch.float64), atol=1e-15, rtol=0)
    torch.testing.assert_close(T[:3, :3], torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)),
                               atol=1e-15, rtol=0)
    # the hand is the flange turned -pi/4 about z, the TCP 0.1034 m further along the approach axis
    tcp = CompiledChain.from_urdf(PANDA, "panda_hand_tcp").forward_kinematics(torch.zeros(1, 7, dtype=torch.float64))[0]
    torch.testing.assert_close(tcp[:3, 3], torch.tensor([0.088, 0.0, 0.926 - 0.1034], dtype=torch.float64),
                               atol=1e-15, rtol=0)
    c = math.cos(math.pi / 4)
    torch.testing.assert_close(tcp[:3, :3], torch.tensor([[c, c, 0], [c, -c, 0], [0, 0, -1]], dtype=torch.float64),
                               atol=1e-15, rtol=0)


def test_panda_joint_limits_from_urdf():
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    lower = torch.tensor([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973], dtype=torch.float64)
    upper = torch.tensor([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973], dtype=torch.float64)
    assert torch.equal(chain.lower, lower) and torch.equal(chain.upper, upper)
    assert not bool(chain.periodic.any())


def test_panda_matches_pytorch_kinematics():
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    pk_chain = pk.build_serial_chain_from_urdf(PANDA.read_bytes(), "panda_link8").to(dtype=torch.float64)
    q = _random_q(chain, 50)
    T, J = chain.fk_and_jacobian(q)
    # pytorch-kinematics parses origins in float32: agreement to that precision only
    torch.testing.assert_close(T, pk_chain.forward_kinematics(q).get_matrix(), atol=1e-6, rtol=0)
    torch.testing.assert_close(J, pk_chain.jacobian(q), atol=1e-6, rtol=0)
    # compiling the pk chain itself reproduces pk's own numbers exactly
    from_pk = CompiledChain.from_pk(pk_chain)
    T2, J2 = from_pk.fk_and_jacobian(q)
    torch.testing.assert_close(T2, pk_chain.forward_kinematics(q).get_matrix(), atol=1e-12, rtol=0)
    torch.testing.assert_close(J2, pk_chain.jacobian(q), atol=1e-12, rtol=0)
    assert from_pk.variable_names == chain.variable_names
    torch.testing.assert_close(from_pk.lower, chain.lower, atol=1e-6, rtol=0)


def test_pk_chain_with_continuous_joint_is_periodic():
    pk_chain = pk.build_serial_chain_from_urdf(BRANCHED.encode(), "tool")
    compiled = CompiledChain.from_pk(pk_chain)
    i = compiled.variable_names.index("j4")
    assert bool(compiled.periodic[i]) and compiled.lower[i] == -math.pi and compiled.upper[i] == math.pi
    # pk treats the mimic finger as its own joint; on the tool chain there is no finger at all
    assert compiled.variable_names == ["j1", "j2", "j3", "j4"]


@pytest.mark.parametrize("end", ["panda_link8", "panda_leftfinger"])
def test_panda_jacobian_matches_autograd(end):
    chain = CompiledChain.from_urdf(PANDA, end)
    q = _random_q(chain, 3)
    _, J = chain.fk_and_jacobian(q)
    torch.testing.assert_close(J, _jacobian_by_autograd(chain, q), atol=1e-13, rtol=0)


@pytest.mark.parametrize("end,base", [("tool", None), ("finger_b", None), ("finger_a", "l2"), ("camera", "world"),
                                      ("finger_b", "l3")])
def test_branched_urdf_fk_and_jacobian(end, base):
    chain = CompiledChain.from_urdf(BRANCHED, end, base_link=base)
    q = _random_q(chain, 6)
    ref = _reference_fk(_yourdfpy(BRANCHED), chain, q, base or "world", end)
    torch.testing.assert_close(chain.forward_kinematics(q), ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(chain.fk_and_jacobian(q)[1], _jacobian_by_autograd(chain, q), atol=1e-13, rtol=0)


def test_mimic_joint_follows_master():
    # the finger_b chain from l3 has joints j4 and the mimic finger_b_joint, driven by finger_a_joint
    chain = CompiledChain.from_urdf(BRANCHED, "finger_b", base_link="l3")
    assert chain.joint_names == ["j4", "finger_b_joint"]
    assert chain.variable_names == ["j4", "finger_a_joint"]
    q = torch.tensor([[0.0, 0.02]], dtype=torch.float64)
    # finger_b moves 1.5 * 0.02 + 0.01 = 0.04 along -y of the palm
    palm = CompiledChain.from_urdf(BRANCHED, "palm", base_link="l3").forward_kinematics(q[:, :1])
    T = chain.forward_kinematics(q)
    offset = torch.linalg.solve(palm[0], T[0])
    torch.testing.assert_close(offset[:3, 3], torch.tensor([0.0, -0.04, 0.05], dtype=torch.float64), atol=1e-15, rtol=0)
    assert chain.lower[1] == 0.0 and chain.upper[1] == 0.04


def test_joint_limit_rules():
    chain = CompiledChain.from_urdf(BRANCHED, "tool")
    assert chain.periodic.tolist() == [False, True, False, True]  # j2 spans >= 2 pi, j4 continuous
    assert chain.lower.tolist() == [-2.0, -math.pi, -0.1, -math.pi]
    assert chain.upper.tolist() == [2.0, math.pi, 0.3, math.pi]


def test_vmap_double_backward_and_gradcheck():
    chain = CompiledChain.from_urdf(BRANCHED, "finger_b")
    q = _random_q(chain, 4)
    T, J = chain.fk_and_jacobian(q)
    Tv, Jv = torch.func.vmap(lambda x: chain.fk_and_jacobian(x[None]))(q)
    torch.testing.assert_close(Tv[:, 0], T, atol=1e-15, rtol=0)
    torch.testing.assert_close(Jv[:, 0], J, atol=1e-15, rtol=0)
    # the Jacobian itself is differentiable (second order), checked against finite differences
    qg = q.clone().requires_grad_(True)
    assert gradcheck(lambda x: chain.fk_and_jacobian(x)[1], (qg,))
    # double backward through a scalar of the Jacobian
    g, = torch.autograd.grad(chain.fk_and_jacobian(qg)[1].square().sum(), qg, create_graph=True)
    hv, = torch.autograd.grad(g.sum(), qg)
    assert torch.isfinite(hv).all() and hv.abs().sum() > 0


def test_to_float32_and_state():
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    q = _random_q(chain, 5)
    T64, J64 = chain.fk_and_jacobian(q)
    chain32 = chain.to(torch.float32)
    assert chain32.dtype == torch.float32 and chain32.lower.dtype == torch.float32
    T32, J32 = chain32.fk_and_jacobian(q.float())
    assert T32.dtype == torch.float32 and J32.dtype == torch.float32
    torch.testing.assert_close(T32.double(), T64, atol=1e-5, rtol=0)
    torch.testing.assert_close(J32.double(), J64, atol=1e-5, rtol=0)
    assert chain32.periodic.dtype == torch.bool


def test_joint_frames_for_drawing():
    chain = CompiledChain.from_urdf(PANDA, "panda_link8")
    q = _random_q(chain, 2)
    frames = chain.joint_frames(q)
    assert frames.shape == (2, 9, 4, 4)
    torch.testing.assert_close(frames[:, -1], chain.forward_kinematics(q), atol=1e-15, rtol=0)
    # joint 1 sits 0.333 m above the base, whatever q
    torch.testing.assert_close(frames[:, 1, :3, 3], torch.tensor([[0.0, 0.0, 0.333]] * 2, dtype=torch.float64))


def test_urdf_path_and_string_agree():
    a = spec_from_urdf(PANDA, "panda_link8")
    b = spec_from_urdf(PANDA.read_text(), "panda_link8")
    assert np.array_equal(a.origins, b.origins) and a.variable_names == b.variable_names


@pytest.mark.parametrize(
    "source,end,base,error,match",
    [
        (PANDA, "panda_link99", None, ValueError, "unknown end_link 'panda_link99'; available links: .*panda_link8"),
        (PANDA, "panda_link8", "nowhere", ValueError, "unknown base_link 'nowhere'"),
        (PANDA, "panda_link2", "panda_link5", ValueError, "not below base_link"),
        (BRANCHED, "camera", "l1", ValueError, "no moving joint"),
        (NO_MOVING_JOINT, "b", None, ValueError, "no moving joint"),
        (UNKNOWN_LINK, "a", None, ValueError, "unknown link 'ghost'"),
        (NOT_A_ROBOT, "a", None, ValueError, "root element must be <robot>"),
        (TRUNCATED, "b", None, ValueError, "not well-formed XML"),
        (FLOATING, "b", None, ValueError, "unsupported type 'floating'"),
        ("/nonexistent/robot.urdf", "x", None, FileNotFoundError, "URDF file not found"),
        (42, "x", None, TypeError, "URDF path or XML string"),
    ],
)
def test_bad_urdf_inputs(source, end, base, error, match):
    with pytest.raises(error, match=match):
        CompiledChain.from_urdf(source, end, base_link=base)


def test_bad_pk_inputs():
    pk_full = pk.build_chain_from_urdf(PANDA.read_bytes())
    with pytest.raises(ValueError, match="needs end_link"):
        CompiledChain.from_pk(pk_full)
    with pytest.raises(ValueError, match="unknown end_link 'tool0'"):
        CompiledChain.from_pk(pk_full, "tool0")
    with pytest.raises(TypeError, match="pytorch_kinematics Chain"):
        CompiledChain.from_pk("panda")
    chain = CompiledChain.from_pk(pk_full, "panda_hand")
    assert chain.n == 7 and chain.end_link == "panda_hand"


@pytest.mark.parametrize("end", ["panda_link8", "panda_leftfinger", "finger_b"])
def test_batch_last_path_equals_small_batch_path(end):
    source = BRANCHED if end == "finger_b" else PANDA
    chain = CompiledChain.from_urdf(source, end)
    q = _random_q(chain, 40)
    chain.wide_batch = 1  # force the batch-last path
    T_wide, J_wide = chain.fk_and_jacobian(q)
    F_wide = chain.forward_kinematics(q)
    chain.wide_batch = 10**9  # force the small-batch path
    T, J = chain.fk_and_jacobian(q)
    torch.testing.assert_close(T_wide, T, atol=1e-14, rtol=0)
    torch.testing.assert_close(J_wide, J, atol=1e-14, rtol=0)
    torch.testing.assert_close(F_wide, T, atol=1e-14, rtol=0)


def test_batch_last_path_with_prismatic_and_mimic_joints():
    chain = CompiledChain.from_urdf(BRANCHED, "finger_b")
    q = _random_q(chain, 30)
    chain.wide_batch = 1
    T_wide, J_wide = chain.fk_and_jacobian(q)
    ref = _reference_fk(_yourdfpy(BRANCHED), chain, q, "world", "finger_b")
    torch.testing.assert_close(T_wide, ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(J_wide, _jacobian_by_autograd(chain, q), atol=1e-13, rtol=0)
    qg = q[:3].clone().requires_grad_(True)
    assert gradcheck(lambda x: chain.fk_and_jacobian(x)[1], (qg,))
