"""The small-batch fast path of ChainTask.linearize against its reference twin, the torch path.

* the numpy task error (``NumpyEndError``, one pose at a time and batched) equals ``ChainTask._error`` for
  every kind and component selection, from tiny to near-half-turn errors (no pinocchio needed);
* with pinocchio, ``backend="pinocchio"`` equals ``backend="torch"`` to 1e-9 on our Panda, the
  example-robot-data Panda, UR5 and Kinova and a branched URDF, for every kind;
* the dispatch: which calls take pinocchio, which must stay on torch (grad, torch.func, forward AD,
  float32, big batches), and what happens without pinocchio or with a URDF it cannot read.
"""
import copy
import math
import pickle

import numpy as np
import pytest
import torch
import torch.autograd.forward_ad as fwAD
from _kinematics_urdfs import BRANCHED, UNLIMITED, quaternion_wxyz, rotation_matrix, third_party

from torch_manifold import ChainTask, robots
from torch_manifold.errors import ManifoldError
from torch_manifold.kinematics import WIDE_BATCH
from torch_manifold.kinematics.pinocchio_chain import pinocchio_available
from torch_manifold.tasks import small_batch as small_batch_module
from torch_manifold.tasks.array_kernel import ArrayLinearize
from torch_manifold.tasks.end_error_numpy import NumpyEndError
from torch_manifold.tasks.fused_kernel import numba_available
from torch_manifold.tasks.small_batch import BATCHED_ERROR_ROWS, PINOCCHIO_MAX_BATCH

PANDA = robots.urdf_path("panda")
KINDS = ["position", "orientation", "pose", "axis", "position+axis"]
COMPONENTS = {"position": ("z", "x"), "orientation": ("ry",), "pose": ("x", "rz", "ry"), "axis": ("a2",),
              "position+axis": ("y", "a1")}
needs_pinocchio = pytest.mark.skipif(not pinocchio_available(), reason="pinocchio (the [fast] extra) is not installed")
AUTO = "numba" if numba_available() else "pinocchio"  # what backend="auto" reports for the calls it takes


@pytest.fixture
def no_numba(monkeypatch):
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")

ROBOTS = {  # name -> (source, end, base)
    "panda": (PANDA, "panda_link8", None),
    "panda_rightfinger_mimic": (PANDA, "panda_rightfinger", None),
    "branched_from_l3": (BRANCHED, "finger_b", "l3"),
    "branched": (BRANCHED, "tool", None),
}
for _name in ("erd_panda", "ur5", "kinova"):
    if third_party(_name) is not None:
        _path, _base, _end = third_party(_name)
        ROBOTS[_name] = (_path, _end, _base)


def _angle_targets(task, q, angles, seed):
    """Targets whose orientation (or axis) error at ``q`` has the given angles (rad); positions shifted."""
    g = torch.Generator().manual_seed(seed)
    T = task.end_pose(q)
    axis = torch.nn.functional.normalize(torch.randn(q.shape[0], 3, generator=g, dtype=torch.float64), dim=-1)
    if task.kind in ("axis", "position+axis"):  # turn the tool axis by the angle about an axis perpendicular to it
        a = T[:, :3, :3] @ task.tool_axis
        axis = torch.nn.functional.normalize(torch.linalg.cross(a, axis), dim=-1)
        d = (rotation_matrix(-axis * angles.unsqueeze(-1)) @ a.unsqueeze(-1)).squeeze(-1)
        rot_value = d
    else:
        R_star = rotation_matrix(axis * angles.unsqueeze(-1)).transpose(-1, -2) @ T[:, :3, :3]  # R R*^T = exp(w)
        rot_value = quaternion_wxyz(R_star)
    p = T[:, :3, 3] + 0.05 * torch.randn(q.shape[0], 3, generator=g, dtype=torch.float64)
    value = {"position": p, "orientation": rot_value, "pose": torch.cat((p, rot_value), -1),
             "axis": rot_value, "position+axis": torch.cat((p, rot_value), -1)}[task.kind]
    return task.check_target(value)


ANGLES = torch.tensor([0.0, 1e-12, 1e-8, 9.9e-5, 1.01e-4, 1e-3, 0.3, 1.5, 2.6, 2.69, 2.7, 3.0,
                       math.pi - 1e-3, math.pi - 1e-6], dtype=torch.float64)
# The axis error's Jacobian grows like 1 / (pi - angle)^2 towards a = -d (no gradient there, by
# definition), and round-off in the pose grows with it: the axis kinds agree to 1e-9 relative to |J|
# (|J| ~ 2e3 at pi - 1e-3), and near pi - 1e-6 (|J| ~ 1e6, FK round-off amplified ~1e8 times) to 1e-6.
NEAR_ANTIPODAL = ANGLES.shape[0] - 1


def _assert_same(kind, r, J, r_ref, J_ref):
    """r and J equal to 1e-9 (absolute; for the axis kinds relative to each row's |J| when it exceeds 1)."""
    torch.testing.assert_close(r, r_ref, atol=1e-9, rtol=0)
    if kind not in ("axis", "position+axis"):
        torch.testing.assert_close(J, J_ref, atol=1e-9, rtol=0)
        return
    scale = J_ref.abs().amax(dim=(-1, -2), keepdim=True).clamp_min(1.0)
    tol = torch.full_like(scale, 1e-9)
    tol[NEAR_ANTIPODAL:] = 1e-6
    excess = ((J - J_ref).abs() / scale - tol).max()
    assert float(excess) <= 0, f"Jacobians differ by up to {float(excess + tol.max()):.2e} relative to |J|"


def _numpy_error(task, T, target, batched=False):
    """``(r (B, m), A (B, m, 6))`` by ``NumpyEndError.row`` one pose at a time, or by ``batch`` at once (which
    returns ``A J`` for a Jacobian it is given: the identity gives ``A``)."""
    error = NumpyEndError(task.kind, task._rows.tolist(), task.tool_axis.tolist())
    prepared = error.prepare(target.numpy())
    if batched:
        return error.batch(T.numpy(), np.broadcast_to(np.eye(6), (T.shape[0], 6, 6)), prepared)
    const = prepared.rows
    rows, As = [], []
    for i in range(T.shape[0]):
        r, A = error.row(T[i].numpy(), const[0] if len(const) == 1 else const[i])
        rows.append(r)
        As.append(A.copy())  # A is a buffer the next row overwrites
    return np.array(rows), np.stack(As)


BATCHABLE = ["position", "orientation", "pose"]


@pytest.mark.parametrize("kind,batched", [(k, False) for k in KINDS] + [(k, True) for k in BATCHABLE],
                         ids=[f"{k}-row" for k in KINDS] + [f"{k}-batch" for k in BATCHABLE])
@pytest.mark.parametrize("components", [False, True], ids=["all_rows", "some_rows"])
def test_numpy_error_equals_the_torch_error_from_tiny_to_near_half_turn_errors(kind, batched, components):
    task = ChainTask.from_urdf(PANDA, "panda_link8", kind=kind, components=COMPONENTS[kind] if components else None,
                               backend="torch")
    assert NumpyEndError(kind, task._rows.tolist(), task.tool_axis.tolist()).batchable == (kind in BATCHABLE)
    g = torch.Generator().manual_seed(0)
    q = (torch.rand(ANGLES.shape[0], 7, generator=g, dtype=torch.float64) * 2 - 1) * 2
    target = _angle_targets(task, q, ANGLES, seed=1)
    T, J = task.chain.fk_and_jacobian(q)
    r_ref, J_ref = task._error(T, J, target)
    r, A = _numpy_error(task, T, target, batched)
    _assert_same(kind, torch.from_numpy(r), torch.from_numpy(A) @ J, r_ref, J_ref)
    r1, A1 = _numpy_error(task, T, target[:1], batched)  # one target for the whole batch
    r1_ref, J1_ref = task._error(T, J, target[:1])
    torch.testing.assert_close(torch.from_numpy(r1), r1_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.from_numpy(A1) @ J, J1_ref, atol=1e-12, rtol=0)


def test_numpy_axis_error_at_exactly_opposite_axes_reports_pi():
    task = robots.load("panda", kind="axis", backend="torch")
    zero = torch.zeros(1, 7, dtype=torch.float64)  # flange z axis points straight down
    target = task.check_target(torch.tensor([0.0, 0.0, 1.0]))
    r, _ = _numpy_error(task, task.end_pose(zero), target)
    np.testing.assert_allclose(r, task.residual(zero, target).numpy(), atol=1e-15, rtol=0)
    assert abs(np.linalg.norm(r) - math.pi) < 1e-12


def test_numpy_orientation_errors_at_a_half_turn_read_the_axis_from_the_symmetric_part():
    # M = 2 u u^T - I turns by exactly pi: its antisymmetric part vanishes, so only the symmetric part gives u
    from torch_manifold.tasks.end_error_numpy import orientation_error, orientation_errors

    u = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8], [0.48, -0.6, 0.64]])
    M = 2 * u[:, :, None] * u[:, None, :] - np.eye(3)
    M = np.concatenate([M, np.tile(np.eye(3), (5, 1, 1))])  # a batch long enough for the array path
    e, _ = orientation_errors(M)
    for i in range(3):
        np.testing.assert_allclose(np.abs(e[i]), math.pi * np.abs(u[i]), atol=1e-12, rtol=0)
        np.testing.assert_allclose(e[i], orientation_error(M[i].ravel().tolist())[0], atol=1e-15, rtol=0)
    np.testing.assert_allclose(e[3:], 0.0, atol=0)


def _rotate(quat, v):
    """``q v q*`` by quaternion products (an independent reference for the rotation of a unit quaternion)."""
    def mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    w, x, y, z = quat
    return mul(mul(quat, (0.0, *v)), (w, -x, -y, -z))[1:]


def test_numpy_target_rotations_are_the_transposed_rotations_of_the_quaternions():
    from torch_manifold.tasks.end_error_numpy import rotations_transposed

    quat = np.random.default_rng(3).normal(size=(40, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    Rt = rotations_transposed(quat)
    for q, M in zip(quat, Rt):
        R = np.array([_rotate(q, e) for e in np.eye(3)]).T  # columns: the rotated basis vectors
        np.testing.assert_allclose(M, R.T, atol=1e-14, rtol=0)


@pytest.mark.parametrize("theta", [1e-10, 1e-6, 5e-5, 9.9e-5, 1.01e-4, 1e-3, 1.0, 3.0])
def test_numpy_inverse_left_jacobian_has_the_exact_eigenvalues(theta):
    # J_l^{-1}(e) e = e, and v . J_l^{-1}(e) v = (theta / 2) cot(theta / 2) for unit v perpendicular to e
    from torch_manifold.tasks.end_error_numpy import orientation_error

    u = np.array([0.48, -0.6, 0.64])
    v = np.array([0.6, 0.8, 0.3]) / math.sqrt(1.09)  # unit, perpendicular to u
    e_true = theta * u
    e, jl = orientation_error(rotation_matrix(torch.from_numpy(e_true)).numpy().ravel().tolist())
    np.testing.assert_allclose(e, e_true, atol=1e-15 * max(theta, 1.0), rtol=1e-12)
    Jl = np.array(jl).reshape(3, 3)
    np.testing.assert_allclose(Jl @ e_true, e_true, atol=1e-16, rtol=1e-12)
    half = theta / 2
    assert abs(v @ Jl @ v - half / math.tan(half)) < 1e-15


# ---------------------------------------------------------------------------- pinocchio vs torch
@needs_pinocchio
@pytest.mark.parametrize("robot", list(ROBOTS))
@pytest.mark.parametrize("kind", KINDS)
def test_pinocchio_backend_equals_torch_backend(robot, kind):
    source, end, base = ROBOTS[robot]
    for components in (None, COMPONENTS[kind]):
        fast = ChainTask.from_urdf(source, end, kind=kind, base_link=base, components=components, backend="pinocchio")
        ref = ChainTask.from_urdf(source, end, kind=kind, base_link=base, components=components, backend="torch")
        lo, hi = fast.seed_bounds()
        g = torch.Generator().manual_seed(7)
        q = lo + (hi - lo) * torch.rand(ANGLES.shape[0], fast.n, generator=g, dtype=torch.float64)
        for target in (_angle_targets(fast, q, ANGLES, seed=2), fast.check_target(fast(q[:1] * 0.5))):
            assert fast.backend_for(q, target) == "pinocchio" and ref.backend_for(q, target) == "torch"
            r, J = fast.linearize(q, target)
            r_ref, J_ref = ref.linearize(q, target)
            assert r.dtype == J.dtype == torch.float64 and r.shape == r_ref.shape and J.shape == J_ref.shape
            _assert_same(kind, r, J, r_ref, J_ref)
            r1, J1 = fast.linearize(q[3:4], target[3:4] if target.shape[0] > 1 else target)  # batch of one
            torch.testing.assert_close(r1, r_ref[3:4], atol=1e-9, rtol=0)
            torch.testing.assert_close(J1, J_ref[3:4], atol=1e-9, rtol=0)


@needs_pinocchio
def test_public_entry_points_agree_across_backends():
    fast, ref = robots.load("panda"), robots.load("panda", backend="torch")
    q = torch.tensor([0.1, -0.4, 0.3, -2.0, 0.2, 1.9, 0.5], dtype=torch.float64)
    target = fast.pose_target(torch.tensor([0.4, 0.1, 0.5]), torch.diag(torch.tensor([1.0, -1.0, -1.0])))
    for a, b in zip(fast.residual_and_jacobian(q, target), ref.residual_and_jacobian(q, target)):
        assert a.shape == b.shape
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    torch.testing.assert_close(fast.jacobian(q), ref.jacobian(q), atol=1e-12, rtol=0)


@needs_pinocchio
def test_the_validated_single_configuration_call_checks_like_the_batched_one_and_keeps_gradients(monkeypatch):
    fast, ref = robots.load("panda", kind="pose"), robots.load("panda", kind="pose", backend="torch")
    q = torch.tensor([0.1, -0.4, 0.3, -2.0, 0.2, 1.9, 0.5], dtype=torch.float64)
    target = ref(q.flip(0))
    calls = []
    original = fast._small_batch.linearize_checked
    monkeypatch.setattr(fast._small_batch, "linearize_checked", lambda *a: calls.append(1) or original(*a))
    for x in (q, q[None], torch.stack((q, q.flip(0)))):  # a configuration, a batch of one, a batch
        r, J = fast.residual_and_jacobian(x, target)
        r_ref, J_ref = ref.residual_and_jacobian(x, target)
        assert r.shape == r_ref.shape and J.shape == J_ref.shape
        torch.testing.assert_close(r, r_ref, atol=1e-12, rtol=0)
        torch.testing.assert_close(J, J_ref, atol=1e-12, rtol=0)
    assert calls == [1, 1, 1]
    r_ref, J_ref = ref.residual_and_jacobian(q, target)
    nan = q.clone().fill_(float("nan"))
    for bad, match in ((nan, "q contains NaN or inf"), (nan[None], "q contains NaN or inf"),
                       (q[:6], "q must have 7 columns")):
        with pytest.raises(ManifoldError, match=match):
            fast.residual_and_jacobian(bad, target)
    with pytest.raises(ManifoldError, match="target batch 2 does not match q batch 3"):
        fast.residual_and_jacobian(q.expand(3, 7), target.expand(2, -1))
    with pytest.raises(ManifoldError, match="target must have shape"):
        fast.residual_and_jacobian(q, target[:3])
    torch.testing.assert_close(fast.residual_and_jacobian(q.float(), target)[1], J_ref, atol=1e-6, rtol=0)
    for grad_q in (True, False):  # gradients through q, or through the target, reach the caller
        x, t = q.clone().requires_grad_(grad_q), target.clone().requires_grad_(not grad_q)
        x_ref, t_ref = q.clone().requires_grad_(grad_q), target.clone().requires_grad_(not grad_q)
        fast.residual_and_jacobian(x, t)[0].sum().backward()
        ref.residual_and_jacobian(x_ref, t_ref)[0].sum().backward()
        got, want = (x.grad, x_ref.grad) if grad_q else (t.grad, t_ref.grad)
        torch.testing.assert_close(got, want, atol=1e-12, rtol=0)
    assert calls == [1, 1, 1, 1]  # a target with grad reaches linearize_checked, which leaves it to torch


# ---------------------------------------------------------------------------- dispatch
@needs_pinocchio
def test_auto_takes_plain_cpu_float64_calls_up_to_the_batch_limit(no_numba):
    task = robots.load("panda")
    assert task.backend == "auto"
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64)))
    for B in (1, 2, PINOCCHIO_MAX_BATCH):
        assert task.backend_for(torch.zeros(B, 7, dtype=torch.float64), target) == "pinocchio"
    assert task.backend_for(torch.zeros(PINOCCHIO_MAX_BATCH + 1, 7, dtype=torch.float64), target) == "torch"
    assert task.backend_for(torch.zeros(0, 7, dtype=torch.float64), target) == "torch"
    explicit = robots.load("panda", backend="pinocchio")
    assert explicit.backend_for(torch.zeros(10 * PINOCCHIO_MAX_BATCH, 7, dtype=torch.float64), target) == "pinocchio"
    assert robots.load("panda", backend="torch").backend_for(torch.zeros(1, 7, dtype=torch.float64), target) == "torch"


@needs_pinocchio
@pytest.mark.skipif(not numba_available(), reason="numba (the [fast] extra) is not installed")
def test_with_numba_auto_sends_every_plain_batch_of_the_array_kinds_to_the_compiled_kernel():
    task = robots.load("panda")
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64)))
    for B in (1, BATCHED_ERROR_ROWS - 1, PINOCCHIO_MAX_BATCH + 1, 10 * PINOCCHIO_MAX_BATCH):
        assert task.backend_for(torch.zeros(B, 7, dtype=torch.float64), target) == "numba"
    q = torch.full((3, 7), 0.2, dtype=torch.float64)
    assert task.backend_for(q.requires_grad_(), target) == "torch"
    assert task.backend_for(torch.zeros(0, 7, dtype=torch.float64), target) == "torch"
    explicit = robots.load("panda", backend="pinocchio")  # pinocchio asked for: its rows stay pinocchio's
    assert explicit.backend_for(torch.zeros(2, 7, dtype=torch.float64), target) == "pinocchio"
    axis = robots.load("panda", kind="axis")  # no array error: pinocchio rows up to the limit
    axis_target = axis.check_target(axis(torch.zeros(7, dtype=torch.float64)))
    assert axis.backend_for(torch.zeros(2, 7, dtype=torch.float64), axis_target) == "pinocchio"
    big = torch.rand(10 * PINOCCHIO_MAX_BATCH, 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for a, b in zip(task.linearize(big, target), robots.load("panda", backend="torch").linearize(big, target)):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)


@needs_pinocchio
def test_autograd_and_torch_func_stay_on_the_torch_path_and_are_right():
    task, ref = robots.load("panda", kind="pose"), robots.load("panda", kind="pose", backend="torch")
    target = task.check_target(task(torch.full((7,), 0.3, dtype=torch.float64)))
    q = torch.full((2, 7), 0.1, dtype=torch.float64)
    assert task.backend_for(q.clone().requires_grad_(), target) == "torch"
    assert task.backend_for(q, target.clone().requires_grad_()) == "torch"
    seen = []

    def spy(x):
        seen.append(task.backend_for(x, target))
        return task.linearize(x, target)[0]

    torch.func.vmap(lambda x: spy(x[None])[0])(q)
    torch.func.jacrev(lambda x: spy(x[None])[0])(q[0])
    torch.func.jacfwd(lambda x: spy(x[None])[0])(q[0])
    assert seen == ["torch", "torch", "torch"]
    J_fwd = torch.func.jacfwd(lambda x: task.linearize(x[None], target)[0][0])(q[0])
    torch.testing.assert_close(J_fwd, ref.linearize(q[:1], target)[1][0], atol=1e-10, rtol=0)
    with fwAD.dual_level():
        dual = fwAD.make_dual(q, torch.ones_like(q))
        assert task.backend_for(dual, target) == "torch"  # the tangent must not be dropped
        tangent = fwAD.unpack_dual(task.linearize(dual, target)[0]).tangent
    J = ref.linearize(q, target)[1]
    torch.testing.assert_close(tangent, J.sum(-1), atol=1e-12, rtol=0)
    qg = q.clone().requires_grad_()
    r, _ = task.linearize(qg, target)
    assert r.requires_grad and r.grad_fn is not None


@needs_pinocchio
def test_moving_the_task_switches_backends_and_back():
    task = robots.load("panda")
    q = torch.full((1, 7), 0.2, dtype=torch.float64)
    t64 = task.check_target(task(q))
    assert task.backend_for(q, t64) == AUTO
    task.float()
    t32 = task.check_target(task(q))
    assert task.backend_for(q.float(), t32) == "torch" and task.backend_for(q, t64) == "torch"
    task.double()  # buffers rounded to float32 on the way: pinocchio's exact URDF values now differ by ~1e-8
    assert task.backend_for(q, t64) == "torch" and "differ from the torch path" in task._small_batch.failure
    fresh = robots.load("panda").to(torch.float64)  # a no-op move keeps the backend
    assert fresh.backend_for(q, t64) == AUTO


@needs_pinocchio
def test_copies_and_pickles_rebuild_the_backend():
    task = robots.load("panda")
    q = torch.full((3, 7), -0.2, dtype=torch.float64)
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64)))
    expected = task.linearize(q, target)
    for other in (copy.deepcopy(task), pickle.loads(pickle.dumps(task))):
        assert other.backend_for(q, target) == AUTO
        for a, b in zip(other.linearize(q, target), expected):
            torch.testing.assert_close(a, b, atol=0, rtol=0)


@needs_pinocchio
def test_target_cache_follows_in_place_changes():
    task = robots.load("panda")
    q = torch.full((2, 7), 0.3, dtype=torch.float64)
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64)))
    r1, _ = task.linearize(q, target)
    target[0, 0] += 0.25
    r2, _ = task.linearize(q, target)
    torch.testing.assert_close(r2[:, 0], r1[:, 0] - 0.25, atol=1e-14, rtol=0)


@needs_pinocchio
def test_target_constants_are_cached_by_value_so_fresh_views_of_a_family_reuse_them(monkeypatch):
    task = robots.load("panda")
    q = torch.full((3, 7), 0.3, dtype=torch.float64)
    family = task.check_target(task(torch.linspace(0.0, 0.4, 4, dtype=torch.float64)[:, None].expand(4, 7)))
    task.linearize(q, family[1:])
    kernel = task._small_batch
    prepared = []
    original = kernel._error.prepare
    monkeypatch.setattr(kernel._error, "prepare", lambda t: prepared.append(t.shape) or original(t))
    for _ in range(3):  # a new view object every call, the same values
        task.linearize(q, family[1:])
    task.linearize(q, family[1:].clone())
    assert prepared == []
    shifted = family[1:].clone()
    shifted[1, 2] += 0.1  # one number differs: prepared anew, and the answer follows it
    r, _ = task.linearize(q, shifted)
    r_ref, _ = robots.load("panda", backend="torch").linearize(q, shifted)
    assert prepared == [(3, 7)]
    torch.testing.assert_close(r, r_ref, atol=1e-12, rtol=0)


@needs_pinocchio
def test_inference_mode_and_no_grad_calls_take_pinocchio():
    task, ref = robots.load("panda"), robots.load("panda", backend="torch")
    q = torch.full((2, 7), 0.4, dtype=torch.float64)
    expected = ref.linearize(q, ref.check_target(ref(q * 0.5)))
    with torch.inference_mode():
        q_inf = torch.full((2, 7), 0.4, dtype=torch.float64)
        target = task.check_target(task(q_inf * 0.5))
        assert task.backend_for(q_inf, target) == AUTO
        for _ in range(2):  # no version counter on inference tensors: the by-value cache still serves them
            for a, b in zip(task.linearize(q_inf, target), expected):
                torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
        for _ in range(2):  # the validated call too (its last-target memo needs a version counter)
            for a, b in zip(task.residual_and_jacobian(q_inf, target), expected):
                torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    with torch.no_grad():
        target = task.check_target(task(q * 0.5))
        assert task.backend_for(q, target) == AUTO


def test_the_validated_call_sees_a_target_changed_in_place():
    task, ref = robots.load("panda"), robots.load("panda", backend="torch")
    q = torch.full((1, 7), 0.4, dtype=torch.float64)
    target = task(q * 0.5)[0].clone()
    first = task.residual_and_jacobian(q, target)
    target[:3] += 0.05  # the same tensor object, a new version: neither memo may serve the old constants
    for a, b in zip(task.residual_and_jacobian(q, target), ref.linearize(q, ref.check_target(target))):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    assert not torch.allclose(first[0], task.residual_and_jacobian(q, target)[0])


@needs_pinocchio
def test_the_kernel_sees_its_last_checked_target_changed_in_place():
    task = robots.load("panda")
    q = torch.full((1, 7), 0.4, dtype=torch.float64)
    checked, q_np = task.check_target(task(q * 0.5)), q.numpy()  # the kernel's own memo of the last checked target
    assert task._small_batch.ready()
    r1 = task._small_batch.linearize_checked(q_np, checked)[0].copy()
    checked[0, 0] += 0.05
    assert task._small_batch.linearize_checked(q_np, checked)[0][0, 0] == pytest.approx(r1[0, 0] - 0.05, abs=1e-12)


@needs_pinocchio
def test_a_urdf_pinocchio_cannot_read_falls_back_to_torch_in_auto_and_fails_loudly_when_asked_for():
    task = ChainTask.from_urdf(UNLIMITED, "d", kind="position")
    q = torch.zeros(1, 3, dtype=torch.float64)
    target = task.check_target(torch.zeros(3))
    assert task.backend_for(q, target) == "torch"
    assert "joint 'slide' (prismatic) has no <limit>" in task._small_batch.failure
    torch.testing.assert_close(task.linearize(q, target)[0], torch.tensor([[0.0, 0.2, 0.0]], dtype=torch.float64))
    with pytest.raises(ManifoldError, match="pinocchio cannot read this URDF"):
        ChainTask.from_urdf(UNLIMITED, "d", kind="position", backend="pinocchio")


@needs_pinocchio
def test_kinematics_that_disagree_with_the_torch_path_disable_the_backend(monkeypatch):
    task = robots.load("panda")
    reference = task._small_batch._reference
    monkeypatch.setattr(task._small_batch, "_reference", lambda q: (reference(q)[0] * 1.001, reference(q)[1]))
    q = torch.zeros(1, 7, dtype=torch.float64)
    target = task.check_target(task(q))
    assert task.backend_for(q, target) == "torch"
    assert "differ from the torch path" in task._small_batch.failure


@needs_pinocchio
@pytest.mark.parametrize("kind", KINDS)
def test_numpy_kernel_equals_the_torch_path_on_numpy_arrays(kind):
    task, ref = robots.load("panda", kind=kind), robots.load("panda", kind=kind, backend="torch")
    kernel = task.numpy_kernel()
    g = torch.Generator().manual_seed(5)
    for B in (1, 3, PINOCCHIO_MAX_BATCH + 5):  # the last one takes the torch path inside the kernel
        q = (torch.rand(B, 7, generator=g, dtype=torch.float64) * 2 - 1) * 2
        target = ref.check_target(ref(q.flip(0)))
        r, J = kernel(q.numpy(), target.numpy())
        assert isinstance(r, np.ndarray) and isinstance(J, np.ndarray)
        r_ref, J_ref = ref.linearize(q, target)
        np.testing.assert_allclose(r, r_ref.numpy(), atol=1e-9, rtol=0)
        np.testing.assert_allclose(J, J_ref.numpy(), atol=1e-9, rtol=0)
    # pinocchio row by row, pinocchio with the array error, torch kinematics with it; a cached target must not alias
    # the caller's array (each size starts from an equal copy of the target the previous size changed in place)
    for B in (2, 20, PINOCCHIO_MAX_BATCH + 5):
        target = ref.check_target(ref(torch.zeros(7, dtype=torch.float64))).numpy().copy()
        q = np.full((B, 7), 0.3)
        r1, _ = kernel(q, target)
        if kind in ("position", "pose", "position+axis"):
            target[0, 0] += 0.25  # a numpy target changed in place is read again
            r2, _ = kernel(q, target)
            np.testing.assert_allclose(r2[:, 0], r1[:, 0] - 0.25, atol=1e-14, rtol=0)
            r3, _ = kernel(q, target.copy())  # an equal copy: the same answer
            np.testing.assert_allclose(r3, r2, atol=0, rtol=0)
    assert kernel(np.zeros((0, 7)), target)[1].shape == (0, ref.m, 7)


@needs_pinocchio
@pytest.mark.parametrize("kind", ["pose", "position+axis"])
def test_numpy_kernel_sends_each_batch_size_to_its_backend(monkeypatch, kind):
    """pinocchio row by row below BATCHED_ERROR_ROWS; array kinematics up to the torch chain's batch-last size, that
    chain's kinematics beyond (kinds with an array error; with numba, its compiled twin at every size); pinocchio
    rows to the limit, then torch (axis kinds)."""
    task = robots.load("panda", kind=kind)
    rows, calls = task._small_batch, []
    assert rows.ready()  # the model is built (and checked against the torch chain) before the spies

    def spy(name, obj, attr):
        original = getattr(obj, attr)
        monkeypatch.setattr(obj, attr, lambda q, *a: calls.append((name, q.shape[0])) or original(q, *a))

    spy("rows", rows, "_linearize_rows")
    if rows._arrays is not None:
        spy("arrays", rows._arrays.kinematics, "fk_and_jacobian")
        spy("chain", rows._arrays, "_reference")
        if rows._arrays.fused is not None:
            spy("fused", rows._arrays.fused, "rows")
    spy("torch", task, "_torch_linearize")
    kernel = task.numpy_kernel()
    target = task.check_target(task(torch.zeros(7, dtype=torch.float64))).numpy()
    sizes = (1, BATCHED_ERROR_ROWS - 1, BATCHED_ERROR_ROWS, PINOCCHIO_MAX_BATCH + 1, WIDE_BATCH)
    for B in sizes:
        kernel(np.zeros((B, 7)), target)
    if kind == "pose" and rows._arrays.fused is not None:
        expected = ["fused"] * len(sizes)
    elif kind == "pose":
        expected = ["rows", "rows", "arrays", "arrays", "chain"]
    else:
        expected = ["rows", "rows", "rows", "torch", "torch"]
    assert calls == list(zip(expected, sizes))


def test_numpy_kernel_is_none_where_the_backend_cannot_serve():
    assert robots.load("panda", backend="torch").numpy_kernel() is None
    assert robots.load("panda").float().numpy_kernel() is None
    # pinocchio cannot read this URDF: the kinds with an array error keep the array kernel, the others have none
    assert isinstance(ChainTask.from_urdf(UNLIMITED, "d", kind="position").numpy_kernel(), ArrayLinearize)
    assert ChainTask.from_urdf(UNLIMITED, "d", kind="axis").numpy_kernel() is None


def test_without_pinocchio_auto_is_torch_and_pinocchio_is_an_error(monkeypatch):
    monkeypatch.setattr(small_batch_module, "pinocchio_available", lambda: False)
    task = robots.load("panda")
    assert task._small_batch is None and isinstance(task.numpy_kernel(), ArrayLinearize)  # arrays, no pinocchio
    q = torch.zeros(1, 7, dtype=torch.float64)
    assert task.backend_for(q, task.check_target(task(q))) == "torch"
    with pytest.raises(ManifoldError, match=r"needs pinocchio: pip install 'torch-manifold\[fast\]'"):
        robots.load("panda", backend="pinocchio")


def test_backend_choices_are_checked():
    import pytorch_kinematics as pk

    with pytest.raises(ManifoldError, match="unknown backend 'numpy'"):
        robots.load("panda", backend="numpy")
    pk_chain = pk.build_serial_chain_from_urdf(PANDA.read_bytes(), "panda_link8").to(dtype=torch.float64)
    assert ChainTask(pk_chain)._small_batch is None  # no URDF text: torch only
    with pytest.raises(ManifoldError, match="needs a chain read from a URDF"):
        ChainTask(pk_chain, backend="pinocchio")
