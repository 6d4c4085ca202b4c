"""The compiled walk (numba) against its plain twin, the tracer's batched step.

References: whole traversals with the compiled walk switched off (``CompiledWalk.for_run`` -> None: every step runs
the plain masked solve loop, closure bank and advance), compared on samples (1e-9), components, residuals and every
per-walk diagnostic, on the Panda (its own URDF and example-robot-data's), a component subset on a third-party UR5,
a chain with prismatic and mimic joints, planar arms, families of targets, several starts per target, budgets,
enforced limits and the hand-over to the plain step at a singular bordered system.
"""
import numpy as np
import pytest
import torch
from _kinematics_urdfs import BRANCHED, third_party

import torch_manifold as tm
from torch_manifold import ChainTask, robots
from torch_manifold.arrays import NumpyOps, kernel_for
from torch_manifold.jit import numba_available
from torch_manifold.sampling import tracer
from torch_manifold.sampling.compiled_walk import CompiledWalk
from torch_manifold.space import resolve_space

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed or switched off")

PANDA = robots.load("panda", kind="pose")
Q0 = torch.tensor([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6], dtype=torch.float64)
DIAGNOSTICS = ("closed", "budget_hit", "failed_walks", "limit_stops", "steps")


def _plain(m):
    m.setattr(tracer.CompiledWalk, "for_run", classmethod(lambda cls, *a, **k: None))


def _spy(m, calls):
    """Record the compiled walk's calls: ``"steps"`` (a stretch of steps) or ``"trace"`` (a whole traversal of one
    start per group: ``"trace"`` when it finished, ``"bailed"`` when it handed the run to the plain trace)."""
    steps, trace = CompiledWalk.steps, CompiledWalk.trace

    def traced(self, *a):
        out = trace(self, *a)
        calls.append("trace" if out is not None else "bailed")
        return out

    m.setattr(CompiledWalk, "steps", lambda self, *a: calls.append("steps") or steps(self, *a))
    m.setattr(CompiledWalk, "trace", traced)


def _assert_same(fast, slow):
    assert fast.q.shape == slow.q.shape
    torch.testing.assert_close(fast.q, slow.q, rtol=0, atol=1e-9)
    torch.testing.assert_close(fast.residual_norm, slow.residual_norm, rtol=0, atol=1e-12)
    assert torch.equal(fast.component, slow.component) and torch.equal(fast.task_index, slow.task_index)
    for a, b in zip(fast.settings["traversals"], slow.settings["traversals"], strict=True):
        for key in DIAGNOSTICS:
            assert torch.equal(torch.as_tensor(a[key]), torch.as_tensor(b[key])), key


def _traversals(monkeypatch, task, target, min_samples=10, **kw):
    calls: list = []
    with monkeypatch.context() as m:
        _spy(m, calls)
        fast = tm.sample_manifold(task, target, seed=0, **kw)
    assert calls and calls[-1] in ("steps", "trace")  # the compiled walk took the steps
    if kw.get("n_walk_starts", 1) == 1:
        assert calls[0] == "trace"  # one start per target: setup, steps and assembly compiled
    with monkeypatch.context() as m:
        _plain(m)
        slow = tm.sample_manifold(task, target, seed=0, **kw)
    assert len(fast) >= min_samples
    _assert_same(fast, slow)
    if kw.get("method", "newton") == "newton":  # zigzag samples stop at the crossing, not at tol
        assert float(fast.residual_norm.max()) <= 1e-6
    return fast


@pytest.mark.parametrize("kw", [dict(step=0.5, periodic=True), dict(step=0.2, periodic=True),
                                dict(step=0.3, method="zigzag", periodic=True),
                                dict(step=0.3, predictor="tangent", periodic=True),
                                dict(step=0.3, periodic=False),
                                dict(step=0.3, n_walk_starts=3, periodic=True),
                                dict(step=0.3, closure_skip=8, periodic=True),
                                dict(step=0.4, periodic=torch.tensor([True, False, True, False, True, False, True]))],
                         ids=["beta0.5", "beta0.2", "zigzag", "tangent", "limits", "starts3", "skip8", "mask"])
def test_traversals_give_the_plain_samples_on_the_panda(monkeypatch, kw):
    s = _traversals(monkeypatch, PANDA, PANDA(Q0[None]), **kw)
    if kw.get("n_walk_starts", 1) > 1:
        assert int(s.settings["traversals"][0]["closed"].sum()) == 1  # walks from different starts met


def test_enforced_limits_stop_walkers_as_the_plain_step_does(monkeypatch):
    s = _traversals(monkeypatch, PANDA, PANDA(Q0[None]), min_samples=3, step=0.3, periodic=False,
                    respect_limits=True)
    assert int(s.settings["traversals"][0]["limit_stops"].sum()) >= 1  # the case exercises the limit stop


def test_budgets_and_families_of_targets(monkeypatch):
    s = _traversals(monkeypatch, PANDA, PANDA(Q0[None]), min_samples=5, step=0.2, periodic=True, max_steps=7,
                    on_budget="ignore")
    assert bool(s.settings["traversals"][0]["budget_hit"].all()) and s.settings["traversals"][0]["steps"] == 7
    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    targets = torch.tensor([[0.3, 0.4], [0.2, 0.3], [0.1, 0.35], [0.4, 0.1]], dtype=torch.float64)
    s = _traversals(monkeypatch, arm, targets, step=0.3)
    assert sorted(set(s.task_index.tolist())) == [0, 1, 2, 3]
    long = _traversals(monkeypatch, arm, targets[:1], step=0.01)  # > 64 steps: the walk runs in growing chunks
    assert long.settings["traversals"][0]["steps"] > 200


def test_third_party_urdfs_a_component_subset_and_mimic_joints(monkeypatch):
    erd = third_party("erd_panda")
    if erd is not None:
        other = ChainTask.from_urdf(erd[0], end_link=erd[2], kind="pose")
        _traversals(monkeypatch, other, other(Q0[None]), step=0.4, periodic=True)
    ur5 = third_party("ur5")
    if ur5 is not None:  # six joints, five residual rows (yaw about z free): a 1-D manifold
        arm = ChainTask.from_urdf(ur5[0], base_link=ur5[1], end_link=ur5[2], kind="pose",
                                  components=("x", "y", "z", "rx", "ry"))
        q = torch.tensor([[0.4, -1.2, 1.4, -0.8, 1.1, 0.3]], dtype=torch.float64)
        _traversals(monkeypatch, arm, arm(q), step=0.3, periodic=True)
    branched = ChainTask.from_urdf(BRANCHED, end_link="finger_b", kind="pose",  # prismatic and mimic joints
                                   components=("x", "y", "z", "rz"))
    assert branched.n == 5
    q = (0.6 * branched.lower.clamp(min=-3.0) + 0.4 * branched.upper.clamp(max=3.0))[None]
    _traversals(monkeypatch, branched, branched(q), step=0.1, respect_limits=False, max_steps=200, on_budget="ignore")


@pytest.mark.parametrize("links,components,target", [((0.3, 0.25, 0.2), ("x", "y"), (0.3, 0.4)),
                                                      ((0.5, 0.4), ("x",), (0.3,)),
                                                      ((0.3, 0.25, 0.2), ("y", "x"), (0.2, 0.35))])
def test_planar_arm_traversals_take_the_compiled_walk(monkeypatch, links, components, target):
    arm = tm.PlanarArm(links, components=components)
    for step in (1.0, 0.1):
        _traversals(monkeypatch, arm, torch.tensor(target, dtype=torch.float64), step=step)


def test_an_overshooting_zigzag_correction_is_refused_as_the_plain_step_does(monkeypatch):
    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    s = _traversals(monkeypatch, arm, torch.tensor([0.3, 0.4], dtype=torch.float64), min_samples=4, step=0.6,
                    method="zigzag", gamma=1.9, on_budget="ignore")
    assert int(s.settings["traversals"][0]["failed_walks"].sum()) >= 1  # a crossing that grew the residual


@pytest.mark.parametrize("where", ["tangent", "correction"])
def test_a_singular_bordered_system_hands_that_step_to_the_plain_step(monkeypatch, where):
    """Walker 1 (the second direction from the start) gets a zero tangent, so its next tangent's bordered system
    ``[J; 0]`` is exactly singular: with a zero previous tangent too its prediction is the start itself (no
    correction, J at the sample); with the previous tangent kept (secant) the prediction is off the manifold (J of
    the last correction, the plain loop's look-ahead). The compiled walk stops before step 1, the plain step takes
    it (the SVD fallback) and the compiled walk goes on from step 2."""
    init = tracer._Walkers.__init__

    def zero_tangent(self, *a):
        init(self, *a)
        self.v_prev = self.v.copy()
        self.v = self.v.copy()
        self.v[1] = 0.0
        if where == "tangent":
            self.v_prev = self.v

    monkeypatch.setattr(tracer._Walkers, "__init__", zero_tangent)
    monkeypatch.setattr(tracer, "_trace_compiled", lambda *a: None)  # the walkers are set up in Python
    plain_steps, compiled_calls, step = [], [], tracer.step
    with monkeypatch.context() as m:
        m.setattr(tracer, "step", lambda *a: plain_steps.append(a[4]) or step(*a))
        _spy(m, compiled_calls)
        fast = tm.sample_manifold(PANDA, PANDA(Q0[None]), seed=0, step=0.4, periodic=True)
    assert plain_steps == [1] and compiled_calls == ["steps", "steps"]
    with monkeypatch.context() as m:
        _plain(m)
        slow = tm.sample_manifold(PANDA, PANDA(Q0[None]), seed=0, step=0.4, periodic=True)
    assert len(fast) > 10
    _assert_same(fast, slow)


def test_a_traversal_the_compiled_trace_cannot_finish_runs_plainly(monkeypatch):
    """Zero start directions make every walker's first bordered system ``[J; 0]`` singular: the compiled trace gives
    the run up (nothing of it is kept), the plain trace runs it (its compiled walk hands step 1 to the plain
    step's SVD fallback) and the samples are those of the plain loop."""
    direction = tracer.start_direction
    monkeypatch.setattr(tracer, "start_direction", lambda J: (0.0 * direction(J)[0], direction(J)[1]))
    calls, plain_steps, step = [], [], tracer.step
    with monkeypatch.context() as m:
        m.setattr(tracer, "step", lambda *a: plain_steps.append(a[4]) or step(*a))
        _spy(m, calls)
        fast = tm.sample_manifold(PANDA, PANDA(Q0[None]), seed=0, step=0.4, periodic=True)
    assert calls == ["bailed", "steps", "steps"] and plain_steps == [1]
    with monkeypatch.context() as m:
        _plain(m)
        slow = tm.sample_manifold(PANDA, PANDA(Q0[None]), seed=0, step=0.4, periodic=True)
    assert len(fast) > 10
    _assert_same(fast, slow)


@pytest.mark.parametrize("case", ["planar", "family", "limits", "budget"])
def test_the_compiled_trace_gives_the_trace_of_python_walkers_and_compiled_steps(monkeypatch, case):
    """Every field of the tracer's output (values and dtypes) from the compiled trace equals the one from the
    walkers set up in Python and the compiled walk called per stretch of steps."""
    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    task, target, kw = {
        "planar": (arm, torch.tensor([[0.3, 0.4]]), dict(step=0.05)),
        "family": (arm, torch.tensor([[0.3, 0.4], [0.2, 0.3], [0.45, 0.1]]), dict(step=0.2)),
        "limits": (PANDA, PANDA(Q0[None]), dict(step=0.3, periodic=False, respect_limits=True)),
        "budget": (PANDA, PANDA(Q0[None]), dict(step=0.2, periodic=True, max_steps=7)),
    }[case]
    target = target.to(torch.float64)
    run = tm.sample_manifold(task, target, seed=0, on_budget="ignore", **kw)
    kernel = kernel_for(task)
    space = resolve_space(task, kw.pop("periodic", None), kw.pop("respect_limits", None)).for_arrays(NumpyOps)
    opts = tracer.TraceOptions(respect_limits=space.enforces_limits, **kw)
    t, starts = kernel.array(task.check_target(target)), kernel.array(run.settings["starts"][:, 0])
    one = tracer.trace_curves(kernel, starts, t, opts, space)
    monkeypatch.setattr(tracer, "_trace_compiled", lambda *a: None)
    steps = tracer.trace_curves(kernel, starts, t, opts, space)
    for name in ("q", "residual_norm", "start", "piece", "n_pieces", "closed", "budget_hit", "failed", "at_limit",
                 "conditioning"):
        a, b = getattr(one, name), getattr(steps, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert one.steps == steps.steps
    assert (case == "budget") == bool(one.budget_hit.all()) and (case != "limits" or int(one.at_limit.sum()) >= 1)


def test_the_compiled_traces_bank_and_histories_grow_keeping_what_they_hold():
    """The closure bank widens and the histories lengthen between chunks of steps: what they held stays, the new
    room is zero (so a history's validity is False there), at least doubling and never past the budget."""
    from torch_manifold.sampling.compiled_walk import extended

    rng = np.random.default_rng(0)
    bank = rng.standard_normal((2, 5, 8))
    np.testing.assert_array_equal(extended(bank, 13, -1, 100), np.concatenate((bank, np.zeros((2, 5, 8))), -1))
    np.testing.assert_array_equal(extended(bank, 20, -1, 100), np.concatenate((bank, np.zeros((2, 5, 12))), -1))
    assert extended(bank, 13, -1, 14).shape == (2, 5, 14) and extended(bank, 6, -1, 14) is bank
    valid = rng.random((4, 2)) > 0.5
    longer = extended(valid, 5, 0, 100)
    assert longer.dtype == np.bool_ and longer.shape == (8, 2)
    np.testing.assert_array_equal(longer[:4], valid)
    assert not longer[4:].any()


def _paths(rng, steps, G, P, n, beta):
    """Walkers along smooth loops of different radii and phases (consecutive samples about ``beta / 2`` apart),
    so the compiled closure test's search along the path passes over most stored samples."""
    t = np.arange(steps + 1)[:, None, None, None] * (beta / 2)
    radius = rng.uniform(0.5, 1.5, (1, G, P, 1))
    phase = rng.uniform(0, 2 * np.pi, (1, G, P, 1)) + np.arange(n) * 0.7
    return radius * np.sin(t / radius + phase) + np.array([3.0, 0.0, -3.0])


@pytest.mark.parametrize("periodic", ["all", "some"])
@pytest.mark.parametrize("layout, skip", [("clusters", 0), ("clusters", 1), ("clusters", 3), ("paths", 3),
                                          ("paths", 5)])  # on a path a skip under 3 makes every sample close
def test_the_compiled_closure_test_equals_the_banks(periodic, skip, layout):
    """``closure_row`` against :meth:`ClosureBank.hits`: on clustered random samples (hits near the threshold,
    invalid stored samples, every step and walker), so the eligibility rules and both distance forms are held,
    and on long smooth paths (walkers that stop, loops that meet), where its search passes over most samples."""
    from torch_manifold.compiled.walk import closure_row, embed_row, path_lengths
    from torch_manifold.sampling.closure import ClosureBank

    rng = np.random.default_rng(skip)
    G, P, n, beta = 2, 4, 3, 0.5
    steps = 7 if layout == "clusters" else 120
    per = np.array([True, True, True]) if periodic == "all" else np.array([True, False, True])
    bank = ClosureBank(NumpyOps, per, G, P, steps, skip, np.zeros(1))
    if layout == "clusters":
        qs = 0.3 * rng.standard_normal((steps + 1, G, P, n)) + np.array([3.0, 0.0, -3.0])  # around the seam
        valid = rng.random((steps + 1, G, P)) > 0.2
    else:
        qs = _paths(rng, steps, G, P, n, beta)
        valid = np.arange(steps + 1)[:, None, None] < rng.integers(steps // 2, steps + 2, (G, P))  # some stop
    path, last = np.empty((G, bank.embT.shape[-1])), np.empty((G, P), dtype=np.int64)
    seen, asked = 0, 0
    for k in range(steps + 1):
        e = bank.embed(qs[k])
        if k >= 1:
            hits = bank.hits(e, k, beta).any(2)
            path_lengths(bank.embT, k, P, path, last)
            for g in range(G):
                for p in range(P):
                    e_row, pair = np.empty(bank.E), np.zeros(P, dtype=np.bool_)
                    embed_row(qs[k, g, p], bank.per_idx, bank.lin_idx, e_row)
                    np.testing.assert_allclose(e_row, e[g, p], rtol=0, atol=1e-15)
                    sq = bank.sq if bank.sq is not None else np.zeros((1, 1, 0))
                    hit = closure_row(e_row, g, p, k, P, skip, bank.embT, sq, bank.sq is None,
                                      2 * len(bank.per_idx), bank.const, beta, pair, path, last)
                    np.testing.assert_array_equal(pair, hits[g, p])
                    assert hit == bool(hits[g, p].any())
                    seen, asked = seen + int(hit), asked + 1
        bank.store(k, e, valid[k])
        if bank.embT.shape[-1] > path.shape[-1]:
            path = np.empty((G, bank.embT.shape[-1]))
    assert 0 < seen < asked  # the draw tests both answers


def test_it_stays_off_where_it_cannot_serve(monkeypatch):
    space = resolve_space(PANDA, periodic=True).for_arrays(NumpyOps)
    target = PANDA(Q0[None]).numpy()
    opts = tracer.TraceOptions(step=0.3)
    assert CompiledWalk.for_run(kernel_for(PANDA), target, opts, space, 2) is not None
    assert CompiledWalk.for_run(kernel_for(PANDA, "torch"), PANDA(Q0[None]), opts, space, 2) is None
    fn = tm.FunctionTask(lambda q: q[..., :1] ** 2 + q[..., 1:2] ** 2, n=2, m=1)
    assert CompiledWalk.for_run(kernel_for(fn), np.ones((1, 1)), opts, space, 2) is None
    monkeypatch.setenv("TORCH_MANIFOLD_NUMBA", "0")
    assert CompiledWalk.for_run(kernel_for(PANDA), target, opts, space, 2) is None


def test_the_planar_arms_chain_description_is_checked_against_its_arrays(monkeypatch):
    from torch_manifold.compiled import task_error
    from torch_manifold.tasks import planar

    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    kernel = arm.numpy_kernel()
    desc = kernel.compiled_error(np.array([[0.3, 0.4]]))
    assert desc is not None and desc.p_star.tolist() == [[0.3, 0.4, 0.0]] and desc.rows.tolist() == [0, 1]
    q = np.random.default_rng(3).uniform(-3, 3, size=(20, 3))
    r, J = kernel(q, np.array([[0.3, 0.4]]))
    r_c, J_c = task_error.end_error_rows(q, *desc.chain, True, False, desc.readers, desc.p_star)
    np.testing.assert_allclose(r_c[:, :2], r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(J_c[:, :2], J, rtol=0, atol=1e-14)
    wrong = planar.PlanarArrays(np.array([0.3, 0.25, 0.2]), np.array([0, 1]))
    chain = wrong._chain_arrays()
    monkeypatch.setattr(wrong, "_chain_arrays", lambda: (chain[0], chain[1], chain[2], chain[3], chain[4],
                                                         np.eye(4)))  # the tip link dropped
    assert wrong.compiled_error(np.array([[0.3, 0.4]])) is None
