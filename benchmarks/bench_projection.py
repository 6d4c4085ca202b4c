"""Projection onto a fitted ManifoldGP vs solving IK from scratch, on the planar arm and the Panda pose task.

For each robot, one run:

1. build the representation once: Jacobian-guided samples (``sample_manifold``) + ``ManifoldGP.fit``;
2. draw ``N`` random starts uniform in ``[-pi, pi]^n`` (seeded);
3. project them with 1, 2, 3 field steps (``method`` = the paper's step ``field``, ``gauss_newton`` on
   ``d``, ``mean_shift``), then refine with the task's Gauss-Newton (``project(..., refine=True)``, which
   runs ``refine_to_task``);
4. solve IK from the same starts from scratch: the library's ``solve_ik``, the same Gauss-Newton as the
   refinement (``refine_to_task``) and pytorch-kinematics' ``PseudoInverseIK``.

Success = task residual within 1e-4 m (position rows) and 1e-3 rad (rotation rows); "field-only"
columns describe the projected points before refinement (median of the residual norm). Time per
solution = wall time of the whole batch (median of 7 runs; pytorch-kinematics: one run) / number of
successes. ``speedup`` = time per solution of
``solve_ik`` from scratch / time per solution of the row (> 1: faster than IK from scratch). Every
solver stops at the same criterion (residual norm <= 1e-4), with the same 100-iteration budget.
The one-off build time (sampling + fit) is reported separately: it is what the queries amortise;
"break-even solutions" = build time / time saved per solution against ``solve_ik``. "false converged" counts
the rows ``project`` flags ``converged`` that fail the independent success test above (it must be 0).

Latency: one projection step (``projection_step``: one field query + the step) for a single
configuration (B = 1, median of repeated calls; the paper reports ~0.04 ms) and throughput for B = 10^4.

Runs single-threaded (``torch.set_num_threads(1)``): on the shared 2-core test machine, two intra-op
threads under load stall at random for ~100 ms, which swamps millisecond timings.

Usage: ``python benchmarks/bench_projection.py [--quick]``
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

import torch

import pytorch_kinematics as pk

from torch_manifold import ManifoldGP, PlanarArm, robots
from torch_manifold.projection import project, projection_step, refine_to_task
from torch_manifold.sampling import sample_manifold, solve_ik

POS_TOL, ROT_TOL = 1e-4, 1e-3
IK_TOL = 1e-4  # residual-norm stop of every solver (implies both per-row tolerances)
IK_ITERS = 100
PANDA_REFERENCE = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)


def _success(task, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``(B,)`` bool: position rows within POS_TOL and rotation rows within ROT_TOL."""
    r = task.residual(q.to(task.dtype), target)
    if r.shape[-1] == 6:  # pose: [position (m), rotation vector (rad)]
        return (r[:, :3].norm(dim=-1) <= POS_TOL) & (r[:, 3:].norm(dim=-1) <= ROT_TOL)
    return r.norm(dim=-1) <= POS_TOL


def _timed(fn, repeats: int = 1):
    """``(result, seconds)``: median wall time of ``repeats`` runs (the machine is shared; one run is noisy)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


_SETUPS: dict = {}


def _setup(robot: str, step: float):
    """``(task, target, samples, gp, build seconds)``, built once per run."""
    key = (robot, step)
    if key not in _SETUPS:
        _SETUPS[key] = _build(robot, step)
    return _SETUPS[key]


def _build(robot: str, step: float):
    if robot == "planar":
        task = PlanarArm((0.3, 0.25, 0.2))
        target = torch.tensor([0.35, 0.25], dtype=torch.float64)
        kwargs = {}
    else:
        task = robots.load("panda", kind="pose")
        q_ref = torch.tensor(PANDA_REFERENCE, dtype=torch.float64)
        target = task(q_ref)
        kwargs = {"q0": q_ref, "respect_limits": True}
    t0 = time.perf_counter()
    samples = sample_manifold(task, target, step=step, seed=0, **kwargs)
    t_sample = time.perf_counter() - t0
    gp, t_fit = _timed(lambda: ManifoldGP.fit(samples))
    return task, target, samples, gp, t_sample + t_fit


def _pk_solver(robot: str, starts: torch.Tensor):
    """pytorch-kinematics PseudoInverseIK from the given starts (one problem, N retries)."""
    if robot == "planar":
        chain = pk.build_serial_chain_from_urdf(open(robots.urdf_path("planar3")).read(), "tip")
        weights = {"orientation_weight": 0.0}
        rot_tol = 1e9  # position-only task: orientation free
    else:
        chain = pk.build_serial_chain_from_urdf(open(robots.urdf_path("panda")).read(), "panda_link8")
        weights, rot_tol = {}, ROT_TOL
    chain = chain.to(dtype=torch.float64)
    ik = pk.PseudoInverseIK(
        chain, pos_tolerance=POS_TOL, rot_tolerance=rot_tol, retry_configs=starts, max_iterations=IK_ITERS,
        early_stopping_no_improvement=None, enforce_joint_limits=False, **weights,
    )
    return chain, ik


def _pk_target(robot: str, chain, task, target: torch.Tensor):
    if robot == "planar":
        m = torch.eye(4, dtype=torch.float64)
        m[0, 3], m[1, 3] = target[0], target[1]
        return pk.Transform3d(matrix=m.unsqueeze(0), dtype=torch.float64)
    pos, quat = target[:3], target[3:]
    return pk.Transform3d(pos=pos.unsqueeze(0), rot=quat.unsqueeze(0), dtype=torch.float64)


def _success_rows(robot: str, n_starts: int, step: float, methods, steps_list, repeats: int) -> list[dict]:
    task, target, samples, gp, t_build = _setup(robot, step)
    g = torch.Generator().manual_seed(0)
    starts = (torch.rand(n_starts, task.n, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    rows = []

    def add(name, q, seconds, field_only=None, field_median=None, flagged=None):
        ok = _success(task, q, target)
        k = int(ok.sum())
        rows.append({
            "table": "success", "robot": robot, "method": name, "N": n_starts,
            "field-only success": "" if field_only is None else f"{field_only:.3f}",
            "field-only median residual": "" if field_median is None else f"{field_median:.2e}",
            "success": round(k / n_starts, 3), "ms/solution": (1e3 * seconds / k) if k else float("inf"),
            # rows the result flags as converged that fail the independent success test (must be 0)
            "false converged": "" if flagged is None else int((flagged & ~ok).sum()),
            "seconds": seconds, "successes": k,
        })

    # IK from scratch (baselines), same starts
    res, t = _timed(lambda: solve_ik(task, target, starts, tol=IK_TOL, max_iter=IK_ITERS), repeats)
    add("IK from scratch: solve_ik", res.q, t)
    res, t = _timed(lambda: refine_to_task(task, target, starts, tol=IK_TOL, max_iterations=IK_ITERS), repeats)
    add("IK from scratch: refine_to_task GN", res.q, t)
    chain, ik = _pk_solver(robot, starts)
    tgt = _pk_target(robot, chain, task, target)
    sol, t = _timed(lambda: ik.solve(tgt))  # one run: seconds long, so noise matters less
    add("IK from scratch: pk PseudoInverseIK", sol.solutions[0], t)

    for method in methods:
        for steps in steps_list:
            def run(method=method, steps=steps):
                return project(gp, starts, max_steps=steps, method=method, tol=1e-9, task=task, target=target,
                               refine=True, refine_tol=IK_TOL, refine_iterations=IK_ITERS)
            res, t = _timed(run, repeats)
            pr = project(gp, starts, max_steps=steps, method=method, tol=1e-9)  # the field's answer alone
            field_ok = float(_success(task, pr.q, target).double().mean())
            field_med = float(task.residual(pr.q, target).norm(dim=-1).median())
            add(f"project {method} x{steps} + refine", res.q, t, field_only=field_ok, field_median=field_med,
                flagged=res.converged)
    base = rows[0]["ms/solution"]
    for r in rows:
        r["speedup"] = base / r["ms/solution"] if r["ms/solution"] > 0 else float("nan")
        r["build s"] = round(t_build, 3)
        r["samples"] = len(samples)
        saved_ms = base - r["ms/solution"]
        projected = r["method"].startswith("project")
        r["break-even solutions"] = round(1e3 * t_build / saved_ms) if projected and saved_ms > 0 else ""
    return rows


def _median_call_seconds(fn, repeats: int, inner: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def _latency_rows(robot: str, step: float, batch: int, quick: bool) -> list[dict]:
    task, target, samples, gp, _ = _setup(robot, step)
    g = torch.Generator().manual_seed(1)
    q1 = (torch.rand(1, task.n, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    qb = (torch.rand(batch, task.n, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    reps, inner = (3, 20) if quick else (7, 200)
    rows = []
    with torch.no_grad():
        for name, fn1, fnb in (
            ("gp.query", lambda: gp.query(q1), lambda: gp.query(qb)),
            ("projection_step mean_shift", lambda: projection_step(gp, q1, "mean_shift"),
             lambda: projection_step(gp, qb, "mean_shift")),
            ("projection_step field (paper)", lambda: projection_step(gp, q1, "field"),
             lambda: projection_step(gp, qb, "field")),
            ("project max_steps=1 (safeguarded)", lambda: project(gp, q1, max_steps=1),
             lambda: project(gp, qb, max_steps=1)),
        ):
            single = _median_call_seconds(fn1, reps, inner)
            many = _median_call_seconds(fnb, reps, 1 if quick else 3)
            rows.append({
                "table": "latency", "robot": robot, "op": name, "samples N": len(samples),
                "B=1 ms": 1e3 * single, f"B={batch} ms": 1e3 * many,
                "throughput /s": batch / many, "vs paper 0.04 ms": (1e3 * single) / 0.04,
            })
    return rows


def run(quick: bool = False) -> list[dict]:
    """All rows: success/time per solution (table "success") and latency/throughput (table "latency")."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # on a shared 2-core machine, 2 intra-op threads stall for ~100 ms at random
    try:
        return _run(quick)
    finally:
        torch.set_num_threads(threads)


def _run(quick: bool) -> list[dict]:
    _SETUPS.clear()
    if quick:
        n, methods, steps_list, batch, repeats = 16, ("mean_shift",), (1,), 1000, 1
    else:
        n, methods, steps_list, batch, repeats = 2000, ("field", "gauss_newton", "mean_shift"), (1, 2, 3), 10_000, 7
    rows = []
    for robot, step in (("planar", 0.2), ("panda", 0.2)):
        rows += _success_rows(robot, n, step, methods, steps_list, repeats)
        rows += _latency_rows(robot, step, batch, quick)
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        if v != v or v in (float("inf"), float("-inf")):
            return str(v)
        return f"{v:.4g}"
    return str(v)


def _table(rows: list[dict]) -> str:
    cols = [c for c in rows[0] if c not in ("table", "seconds", "successes")]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (a few seconds)")
    args = parser.parse_args(argv)
    rows = run(quick=args.quick)
    for name in ("success", "latency"):
        sub = [r for r in rows if r["table"] == name]
        if sub:
            print(f"\n### {name}\n")
            print(_table(sub))


if __name__ == "__main__":
    main()
