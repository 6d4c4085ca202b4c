"""Every configuration the solvers and the projection return is inside the enforced joint limits and wrapped on
continuous joints (issue 27 item 3), on two third-party robots of example-robot-data: PR2's right arm with its
torso (a wrist flex joint limited to [-2.094, 0], two continuous roll joints) and Baxter's left arm.

References: the joint limits and types are read from the URDF by yourdfpy, by joint name; a row counts as a
solution when yourdfpy's forward kinematics puts its end link where yourdfpy puts it at the configuration the
target was made from.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
import yourdfpy
from _third_party import robot

import torch_manifold as tm
from torch_manifold.projection import manifold_solutions, path_to_manifold, refine_to_task
from torch_manifold.sampling.seeds import random_configurations


class Reference:
    """The URDF read by yourdfpy: limits ``lower, upper (n,)`` of the task's joints (``-inf, inf`` for continuous
    ones), which of them are continuous, and end-link poses."""

    def __init__(self, name: str, joints: list[str]) -> None:
        entry = robot(name)
        self.urdf = yourdfpy.URDF.load(str(entry.urdf_path), load_meshes=False, build_collision_scene_graph=False,
                                       load_collision_meshes=False)
        self.base, self.end, self.joints = entry.base, entry.end, joints
        types = [self.urdf.joint_map[j].type for j in joints]
        self.continuous = torch.tensor([t == "continuous" for t in types])
        lim = [self.urdf.joint_map[j].limit for j in joints]
        self.lower = torch.tensor([-math.inf if c else float(x.lower) for c, x in zip(self.continuous, lim)],
                                  dtype=torch.float64)
        self.upper = torch.tensor([math.inf if c else float(x.upper) for c, x in zip(self.continuous, lim)],
                                  dtype=torch.float64)

    def pose(self, q: torch.Tensor) -> np.ndarray:
        """``(B, 4, 4)`` base-to-end transforms at ``q: (B, n)``."""
        out = []
        for row in q.double().tolist():
            self.urdf.update_cfg(dict(zip(self.joints, row)))
            out.append(self.urdf.get_transform(self.end, self.base))
        return np.stack(out)

    def inside(self, q: torch.Tensor) -> torch.Tensor:
        """``(B,)``: within the URDF's limits (exactly, no tolerance)."""
        q = q.double()
        return ((q >= self.lower) & (q <= self.upper)).all(-1)

    def wrapped(self, q: torch.Tensor) -> torch.Tensor:
        """``(B,)``: every continuous joint in ``[-pi, pi)``."""
        q = q.double()
        return (~self.continuous | ((q >= -math.pi) & (q < math.pi))).all(-1)


class Case:
    """A robot's pose task, a target made at ``q_star``, a field fitted on its manifold and starts in a wide box."""

    def __init__(self, name: str) -> None:
        entry = robot(name)
        self.task = tm.ChainTask.from_urdf(str(entry.urdf_path), end_link=entry.end, base_link=entry.base,
                                           kind="pose")
        self.ref = Reference(name, self.task.joint_names)
        gen = torch.Generator().manual_seed(0)
        self.q_star = random_configurations(self.task, 1, gen)
        self.target = self.task(self.q_star)[0]
        self.pose_star = self.ref.pose(self.q_star)[0]
        self.samples = tm.sample_manifold(self.task, self.target, step=0.3, seed=0, periodic=True)
        self.gp = tm.ManifoldGP.fit(self.samples)
        lo, hi = self.task.lower.clamp(min=-math.pi), self.task.upper.clamp(max=math.pi)
        self.starts = lo + (hi - lo) * torch.rand(256, self.task.n, generator=gen, dtype=torch.float64)

    def on_target(self, q: torch.Tensor, tol: float = 1e-6) -> torch.Tensor:
        """``(B,)``: yourdfpy's end-link pose at ``q`` is the target's (position and rotation within ``tol``)."""
        err = np.abs(self.ref.pose(q) - self.pose_star).reshape(len(q), -1).max(-1)
        return torch.from_numpy(err <= tol)


@pytest.fixture(scope="module", params=["pr2", "baxter"])
def case(request) -> Case:
    return Case(request.param)


def test_the_reference_agrees_with_the_task(case):
    """The task's joints, limits and continuous joints are the URDF's (so the checks below test the solvers)."""
    assert torch.equal(case.task.periodic[case.ref.continuous], torch.ones(int(case.ref.continuous.sum()),
                                                                             dtype=torch.bool))
    limited = ~case.ref.continuous
    assert torch.allclose(case.task.lower[limited], case.ref.lower[limited], atol=1e-12)
    assert case.on_target(case.q_star).all()


@pytest.mark.parametrize("max_steps", [1, 10])
def test_refined_projection_returns_solutions_inside_the_limits_and_wrapped(case, max_steps):
    """The issue's run: project(..., refine=True) had marked converged 243 of 512 PR2 rows outside the limits and
    left continuous joints at 3.5 and 5.49 rad."""
    sol = tm.project(case.gp, case.starts, max_steps=max_steps, task=case.task, target=case.target, refine=True)
    assert case.ref.inside(sol.q).all() and case.ref.wrapped(sol.q).all()  # every row, converged or not
    ok = sol.converged
    assert int(ok.sum()) >= len(ok) // 2  # the limits did not make refinement give up
    assert case.on_target(sol.q[ok]).all()
    status = np.array(sol.status)
    assert set(status[ok.numpy()]) == {"converged"} and "out_of_limits" not in status


def test_refinement_from_outside_the_limits_and_unwrapped(case):
    """Starts pushed past the limits and by whole turns on continuous joints come back inside and wrapped."""
    gen = torch.Generator().manual_seed(1)
    near = case.q_star + 0.05 * torch.randn(64, case.task.n, generator=gen, dtype=torch.float64)
    span = (case.task.upper - case.task.lower).clamp(max=4.0)
    push = torch.where(torch.rand(near.shape, generator=gen) < 0.3, span, 0.0)  # some joints past their upper limit
    q0 = torch.where(case.ref.continuous, near + 2 * math.pi * torch.randint(-2, 3, near.shape, generator=gen),
                     near + push)
    assert not case.ref.inside(q0).all() and not (case.ref.wrapped(q0).all() and case.ref.continuous.any())
    ref = refine_to_task(case.task, case.target, q0)
    assert case.ref.inside(ref.q).all() and case.ref.wrapped(ref.q).all()
    assert case.on_target(ref.q[ref.converged]).all() and int(ref.converged.sum()) >= 32
    on_but_out = case.samples.q[~case.ref.inside(case.samples.q)]  # solutions already, but outside the limits
    moved = refine_to_task(case.task, case.target, on_but_out)
    assert case.ref.inside(moved.q).all() and case.on_target(moved.q[moved.converged]).all()
    free = refine_to_task(case.task, case.target, q0, respect_limits=False, periodic=False)  # the caller's choice
    assert not case.ref.inside(free.q).all()


def test_float32_refinement_stays_inside_when_read_back(case):
    """Rows held on a limit and near +pi keep inside after rounding to float32 (the caller's dtype)."""
    ref = refine_to_task(case.task, case.target, case.starts.float())
    assert ref.q.dtype == torch.float32
    gap = torch.minimum((ref.q.double() - case.task.lower).abs(), (ref.q.double() - case.task.upper).abs())
    at_limit = gap < 1e-6
    assert case.ref.inside(ref.q).all() and case.ref.wrapped(ref.q).all()
    assert bool(at_limit.any())  # rows ended on a limit: the rounding case is exercised


def test_unrefined_projection_calls_rows_outside_the_limits_out_of_limits(case):
    """The field's own samples (sampled with periodic=True, limits not enforced) that lie outside the URDF limits
    are on the manifold but no solution: not converged, status out_of_limits; the others converge, wrapped."""
    q = case.samples.q
    outside = ~case.ref.inside(q)
    assert bool(outside.any()) and bool((~outside).any())
    sol = tm.project(case.gp, q, max_steps=1, task=case.task, target=case.target, task_tol=0.05)
    assert case.ref.wrapped(sol.q).all()
    on = sol.residual_norm <= 0.05  # the field's step moves a sample off the exact manifold a little
    out = ~case.ref.inside(sol.q)
    assert torch.equal(sol.converged, on & ~out)
    status = np.array(sol.status)
    assert set(status[(on & out).numpy()]) == {"out_of_limits"} and bool((on & out).any())
    turned = tm.project(case.gp, q + 2 * math.pi * case.ref.continuous, max_steps=1, task=case.task,
                        target=case.target, task_tol=0.05)  # whole turns away on the continuous joints
    assert case.ref.wrapped(turned.q).all() and torch.equal(turned.converged, sol.converged)
    path = path_to_manifold(case.gp, q[outside][:8], task=case.task, target=case.target, task_tol=0.05)
    met = path.residual_norm <= 0.05
    assert torch.equal(path.converged, met & case.ref.inside(path.end)) and bool((met & ~path.converged).any())
    assert set(np.array(path.status)[(met & ~path.converged).numpy()]) == {"out_of_limits"}


def test_every_ik_entry_point_answers_inside_and_wrapped(case):
    """solve_ik, random IK and manifold_solutions (refined) give configurations inside the URDF's limits and
    wrapped, each a solution by the reference."""
    ik = tm.solve_ik(case.task, case.target, case.starts[:64] + 3.0)
    assert case.ref.inside(ik.q).all() and case.ref.wrapped(ik.q).all()
    assert case.on_target(ik.q[ik.converged], tol=1e-5).all()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", tm.errors.ManifoldWarning)
        rik = tm.random_ik_samples(case.task, case.target, 16, seed=0)
    assert case.ref.inside(rik.q).all() and case.ref.wrapped(rik.q).all() and case.on_target(rik.q, 1e-5).all()
    sols = manifold_solutions(case.gp, 8, task=case.task, target=case.target,
                              generator=torch.Generator().manual_seed(2))
    assert case.ref.inside(sols.q).all() and case.ref.wrapped(sols.q).all() and case.on_target(sols.q).all()


def test_statuses_order_limits_before_collision_and_the_wrap_keeps_in_range_bits():
    """A row on the manifold outside the limits is out_of_limits whether or not it is free (it is no solution, so
    in_collision does not apply); wrap_outside moves only the stray angles and leaves in-range ones bit for bit."""
    from torch_manifold.projection.status import field_outcome, final_status, status_names
    from torch_manifold.space import JointSpace

    B = 4
    verdict = field_outcome(torch.zeros(B), torch.ones(B, 2), torch.zeros(B), 1e-6, None, torch.zeros(B, dtype=bool))
    met = torch.tensor([True, True, True, False])
    inside = torch.tensor([True, False, False, True])
    free = torch.tensor([False, True, False, True])
    converged, verdict = final_status(met, free, verdict, inside)
    assert converged.tolist() == [False, False, False, False]
    assert status_names(verdict.codes()) == ["in_collision", "out_of_limits", "out_of_limits", "field_only"]
    space = JointSpace(torch.tensor([True, False, True]))
    for dtype in (torch.float64, torch.float32, torch.float16):
        q = torch.tensor([[1.0, 7.0, -3.0], [3.5, -9.0, math.pi], [-4.0, 0.0, -2.0]], dtype=torch.float64).to(dtype)
        out = space.wrap_outside(q)
        stray = torch.tensor([[False, False, False], [True, False, True], [True, False, False]])
        assert torch.equal(out[~stray], q[~stray])
        assert bool(((out[:, [0, 2]] >= -math.pi) & (out[:, [0, 2]] < math.pi)).all())
        ref = torch.remainder(q.double() + math.pi, 2 * math.pi) - math.pi  # the wrapped angle, to the dtype's eps
        assert torch.allclose(out[stray].double(), ref[stray], atol=4 * torch.finfo(dtype).eps * 4)
