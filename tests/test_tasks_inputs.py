"""What a task map does with unusual input: rotations that are not rotations, joints without finite
limits (seed bounds), inverted limits, integer and half-precision dtypes, and the default end link."""
import math
import warnings

import numpy as np
import pytest
import torch
from _kinematics_urdfs import BRANCHED, INVERTED, ONE_TIP, UNLIMITED, quaternion_wxyz, rotation_matrix

from torch_manifold import ChainTask, FunctionTask, PlanarArm, robots
from torch_manifold.errors import ManifoldError
from torch_manifold.kinematics import CompiledChain, joint_limits
from torch_manifold.tasks.base import SEED_RANGE_PRISMATIC, SEED_RANGE_REVOLUTE
from torch_manifold.tasks.targets import ROTATION_TOLERANCE

PANDA = robots.urdf_path("panda")


# ---------------------------------------------------------------------------- rotations
REFLECTION = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
SCALED = torch.diag(torch.tensor([1.0, 2.0, 1.0], dtype=torch.float64))
SHEARED = torch.tensor([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


@pytest.mark.parametrize("kind", ["orientation", "pose", "axis", "position+axis"])
@pytest.mark.parametrize("bad", [REFLECTION, SCALED, SHEARED, -torch.eye(3, dtype=torch.float64)],
                         ids=["reflection", "scaled", "sheared", "minus_identity"])
def test_pose_target_refuses_matrices_that_are_not_rotations(kind, bad):
    task = robots.load("panda", kind=kind)
    with pytest.raises(ManifoldError, match="rotation is not a rotation"):
        task.pose_target(torch.zeros(3), bad)
    with pytest.raises(ManifoldError, match="not a rotation"):  # one bad matrix in a batch
        task.pose_target(torch.zeros(3), torch.stack((torch.eye(3, dtype=torch.float64), bad)))
    H = torch.eye(4, dtype=torch.float64)
    H[:3, :3] = bad
    with pytest.raises(ManifoldError, match="rotation block of the target matrix is not a rotation"):
        task.check_target(H.unsqueeze(0))


def test_the_reflection_that_became_the_identity_is_refused_and_the_message_says_why():
    task = robots.load("panda", kind="pose")
    with pytest.raises(ManifoldError) as err:
        task.pose_target(torch.zeros(3), -torch.eye(3, dtype=torch.float64))
    assert "det R = -1" in str(err.value) and "reflection" in str(err.value)


def test_rotation_tolerance_follows_the_dtype_the_caller_passed():
    task = robots.load("panda", kind="orientation")  # float64 task
    R = rotation_matrix(torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64))
    expected = task.pose_target(None, R)
    # a rotation rounded to float32 (|R^T R - I| ~ 1e-7) is a rotation at float32 tolerance ...
    torch.testing.assert_close(task.pose_target(None, R.float()), expected, atol=1e-6, rtol=0)
    # ... a float64 rotation off by 1e-5 is not one (tolerance 1e-6 for float64 input)
    off = R + 1e-5 * torch.tensor([[1.0, 0, 0], [0, 0, 0], [0, 0, 0]], dtype=torch.float64)
    assert ROTATION_TOLERANCE[torch.float64] < 1e-5 < ROTATION_TOLERANCE[torch.float32]
    with pytest.raises(ManifoldError, match="tolerance 1e-06"):
        task.pose_target(None, off)
    task.pose_target(None, off.float())  # within float32's tolerance
    task.pose_target(None, off.numpy().astype(np.float32))  # numpy arrays keep their dtype's tolerance
    with pytest.raises(ManifoldError, match="not a rotation"):
        task.pose_target(None, off.numpy())


def test_quaternions_must_be_finite_and_nonzero():
    task = robots.load("panda", kind="pose")
    with pytest.raises(ManifoldError, match="quaternion must be nonzero"):
        task.pose_target(torch.zeros(3), torch.zeros(4))
    with pytest.raises(ManifoldError, match="quaternion contains NaN"):
        task.pose_target(torch.zeros(3), torch.tensor([1.0, float("nan"), 0.0, 0.0]))
    quat = quaternion_wxyz(rotation_matrix(torch.tensor([0.1, 0.2, 0.3])))
    torch.testing.assert_close(task.pose_target(torch.zeros(3), 5 * quat)[3:], quat, atol=1e-15, rtol=0)


# ---------------------------------------------------------------------------- joint limits and seeds
def test_unlimited_joints_get_finite_seed_bounds():
    task = ChainTask.from_urdf(UNLIMITED, "d", kind="position")
    assert task.joint_names == ["slide", "lift", "turn"]
    assert task.lower.tolist()[:2] == [-math.inf, -math.inf] and task.upper.tolist()[:2] == [math.inf, math.inf]
    lower, upper = task.seed_bounds()
    assert lower.tolist() == [-SEED_RANGE_PRISMATIC, -SEED_RANGE_PRISMATIC, -math.pi]
    assert upper.tolist() == [SEED_RANGE_PRISMATIC, SEED_RANGE_PRISMATIC, math.pi]
    assert lower.dtype == task.dtype and bool(torch.isfinite(lower).all() and torch.isfinite(upper).all())


def test_seed_bounds_keep_finite_limits_and_extend_one_sided_ones():
    panda = robots.load("panda")
    lower, upper = panda.seed_bounds()
    assert torch.equal(lower, panda.lower) and torch.equal(upper, panda.upper)
    inf = math.inf
    task = FunctionTask(lambda x: x[:1], n=4, m=1, lower=torch.tensor([-1.0, -inf, 2.0, -inf]),
                        upper=torch.tensor([1.0, inf, inf, 0.5]))
    lower, upper = task.seed_bounds()
    w = SEED_RANGE_REVOLUTE
    torch.testing.assert_close(lower, torch.tensor([-1.0, -w, 2.0, 0.5 - 2 * w], dtype=torch.float64))
    torch.testing.assert_close(upper, torch.tensor([1.0, w, 2.0 + 2 * w, 0.5], dtype=torch.float64))
    assert bool((lower < upper).all())


@pytest.mark.parametrize("jtype,lower,upper",
                         [("revolute", 1.0, -1.0), ("prismatic", 0.2, 0.1), ("revolute", 0.5, 0.5)])
def test_inverted_or_empty_limits_are_refused_naming_the_joint(jtype, lower, upper):
    with pytest.raises(ManifoldError, match="joint 'elbow' has inverted or empty limits"):
        ChainTask.from_urdf(INVERTED.format(type=jtype, lower=lower, upper=upper), "c", kind="position")
    with pytest.raises(ManifoldError, match="joint 'knee'"):
        joint_limits(jtype, lower, upper, "knee")


def test_zero_zero_limits_still_mean_no_range():
    # pytorch-kinematics encodes a continuous joint as (0, 0): unlimited and periodic, as documented
    assert joint_limits("revolute", 0.0, 0.0, "j") == (-math.pi, math.pi, True)
    assert joint_limits("prismatic", 0.0, 0.0, "j") == (-math.inf, math.inf, False)
    assert joint_limits("continuous", None, None, "j") == (-math.pi, math.pi, True)
    ok = ChainTask.from_urdf(INVERTED.format(type="revolute", lower=-1.0, upper=1.0), "c", kind="position")
    assert ok.lower.tolist() == [-1.0, -1.0] and not bool(ok.periodic.any())


# ---------------------------------------------------------------------------- dtypes
@pytest.mark.parametrize("make", [lambda: robots.load("panda"), lambda: PlanarArm((0.3, 0.25, 0.2))],
                         ids=["panda", "planar"])
def test_integer_and_bool_q_are_converted_to_the_task_dtype(make):
    task = make()
    n = task.n
    q_int = torch.tensor([[0, 1, -1, -2, 0, 1, 2][:n]], dtype=torch.int64)
    value = task(q_int)
    assert value.dtype == task.dtype
    torch.testing.assert_close(value, task(q_int.to(task.dtype)), atol=0, rtol=0)
    target = task(torch.zeros(n, dtype=torch.float64))
    r, J = task.residual_and_jacobian(q_int, target)
    r_ref, J_ref = task.residual_and_jacobian(q_int.double(), target)
    assert r.dtype == J.dtype == task.dtype
    torch.testing.assert_close(J, J_ref, atol=0, rtol=0)
    assert task(torch.zeros(n, dtype=torch.bool)).dtype == task.dtype


@pytest.mark.parametrize("half", [torch.float16, torch.bfloat16])
@pytest.mark.parametrize("make", [lambda: robots.load("panda"), lambda: PlanarArm((0.3, 0.25, 0.2)),
                                  lambda: FunctionTask(lambda x: x[:2], n=3, m=2)], ids=["panda", "planar", "function"])
def test_a_half_precision_task_is_refused_at_use(make, half):
    task = make().to(half)
    n = task.n
    q = torch.zeros(2, n)
    for call in (lambda: task(q), lambda: task.jacobian(q), lambda: task.check_target(torch.zeros(task.value_dim)),
                 lambda: task.residual_and_jacobian(q, torch.zeros(task.value_dim))):
        with pytest.raises(ManifoldError, match=f"is {half}.*call .float\\(\\) or .double\\(\\)"):
            call()
    task.float()  # back to a working precision
    assert task(q).dtype == torch.float32


def test_half_precision_q_on_a_float64_task_is_computed_in_float64():
    task = robots.load("panda")
    q = torch.tensor([[0.5, -0.25, 0.125, -1.5, 0.0, 1.0, 0.75]], dtype=torch.float16)  # exact in float16
    torch.testing.assert_close(task(q), task(q.double()), atol=0, rtol=0)


# ---------------------------------------------------------------------------- default end link
def test_end_link_defaults_to_the_unique_tip():
    task = ChainTask.from_urdf(ONE_TIP, kind="position")
    assert task.end_link == "flange" and task.n == 2  # 'mount' hangs by a fixed joint only: not a tip


def test_several_tips_are_an_error_listing_them():
    tips = r"\['finger_a', 'finger_b', 'tool', 'camera'\]"
    with pytest.raises(ManifoldError, match=rf"4 candidate end links {tips}; pass end_link="):
        ChainTask.from_urdf(BRANCHED, kind="position")
    with pytest.raises(ManifoldError, match=r"candidate end links \['finger_a', 'finger_b'\]"):  # below the palm
        ChainTask.from_urdf(BRANCHED, base_link="palm", kind="position")


def test_panda_without_end_link_keeps_the_old_default_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="panda_link8"):
        task = ChainTask.from_urdf(PANDA, kind="pose")
    assert task.end_link == "panda_link8"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an explicit end link does not warn
        assert ChainTask.from_urdf(PANDA, "panda_hand", kind="pose").end_link == "panda_hand"
        assert robots.load("panda").end_link == "panda_link8"


def test_compiled_chain_keeps_its_urdf_text():
    chain = CompiledChain.from_urdf(ONE_TIP, "flange")
    assert chain.urdf_text == ONE_TIP and chain.urdf_path is None
    assert CompiledChain.from_urdf(PANDA, "panda_link8").urdf_text == PANDA.read_text()


def test_a_missing_urdf_file_is_the_library_error_and_a_file_not_found_error():
    calls = (lambda: ChainTask.from_urdf("/no/such/robot.urdf", "a"),
             lambda: CompiledChain.from_urdf("/no/such.urdf", "a"))
    for call in calls:
        with pytest.raises(ManifoldError, match="URDF file not found") as err:
            call()
        assert isinstance(err.value, FileNotFoundError)


def test_q_on_another_device_is_refused_naming_both():
    task = robots.load("panda")
    with pytest.raises(ManifoldError, match="q is on meta but the ChainTask is on cpu; move one with .to()"):
        task(torch.zeros(1, 7, device="meta"))
    with pytest.raises(ManifoldError, match="q is on meta but the PlanarArm is on cpu"):
        PlanarArm((0.3, 0.25, 0.2)).jacobian(torch.zeros(3, device="meta"))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.float16])
def test_the_largest_finite_values_are_accepted_and_a_single_nan_or_inf_is_not(dtype):
    # the finiteness check must look at every entry, and no arithmetic on them may overflow into inf
    from torch_manifold.validation import check_finite

    big = torch.finfo(dtype).max
    check_finite(torch.full((3, 7), big, dtype=dtype), "q")
    check_finite(torch.tensor([big, -big, big], dtype=dtype), "q")
    for bad in (float("nan"), float("inf"), -float("inf")):
        x = torch.zeros(4, 7, dtype=dtype)
        x[2, 5] = bad
        with pytest.raises(ManifoldError, match="q contains NaN or inf"):
            check_finite(x, "q")
        y = torch.full((4, 7), big, dtype=dtype)
        y[3, 0] = bad
        with pytest.raises(ManifoldError, match="q contains NaN or inf"):
            check_finite(y, "q")
    task = PlanarArm((0.3, 0.25, 0.2))
    assert torch.isfinite(task(torch.full((2, 3), 1e300, dtype=torch.float64))).all()
