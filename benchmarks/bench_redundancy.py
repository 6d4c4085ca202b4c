"""Redundancy resolution on the Panda: ours (the whole manifold) against the truth and against the peers.

Problems (seeded): random reachable flange poses with the gripper within 30 degrees of pointing down (the pose of a
random self-collision-free configuration); a quarter of them get a sphere obstacle (radius 0.08-0.12 m) whose
surface is 10-16 cm from an elbow or forearm link origin of that configuration (in a random direction), so part of
the manifold is blocked. Every method keeps the same collision model (self-collision and the obstacle; ``is_free``,
the spheres with the exact narrow phase) and the joint limits. Criteria: manipulability, inverse condition, joint-
limit margin, clearance, posture distance (to the Panda's ready posture).

Methods, per (target, criterion):

* ``ours``: :func:`torch_manifold.redundancy.optimize_on_manifold` at its defaults (trace at step 0.2, every
  component, local maxima refined by projected gradient ascent); its time includes the trace;
* ``truth``: a dense trace (step 0.01 or finer, up to 16 components from 256 guesses, collision-marked) whose
  local maxima (up to 8 per component) are refined by the same ascent; the best of truth and ours is the reference
  value (a truth that misses what ours found would otherwise count ours as wrong);
* ``restarts``: TRAC-IK's way with our own solver: batches of 8 random configurations solved by
  ``refine_to_task``, the valid ones (exact, in limits, free) scored, the best kept, until a time budget: the same
  time as ours on that target (``x1``) and ten times it (``x10``);
* ``drake K``: Drake's ``InverseKinematics`` (pose to 1e-6, ``MinimumDistanceLowerBoundConstraint`` 0 on the same
  self pairs and obstacle, SNOPT) with minus the criterion as a cost (our criterion and its gradient through
  Drake's AutoDiffXd), from ``K`` random seeds, the best valid solution kept; each solution is first made exact
  with ``refine_to_task`` (Drake holds the pose to 1e-6 per component, slack a criterion can exploit by 1e-4).

Reported per criterion and method: the share of targets within 1e-3 (relative to the reference's magnitude) of the
reference, over the targets where some method found a valid answer (the others are blocked or unreachable for all),
the gap's median / 90th percentile / largest, the share of exact (residual <= 1e-6), in-limit, free answers, and the
median and 90th-percentile time per target. Then Table III's line (30 targets) optimised in one call, against
tracing the same family alone.

Usage: ``python benchmarks/bench_redundancy.py [--quick] [--targets N] [--peers N] [--drake N]``
"""
from __future__ import annotations

import argparse
import contextlib
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_manifold import robots, sample_manifold  # noqa: E402
from torch_manifold.collision import CollisionModel, Sphere  # noqa: E402
from torch_manifold.projection import refine_to_task  # noqa: E402
from torch_manifold.redundancy import (  # noqa: E402
    Clearance,
    InverseCondition,
    JointLimitMargin,
    Manipulability,
    PostureDistance,
    optimize_on_manifold,
    value_and_gradient,
)
from torch_manifold.sampling import paper_line_targets  # noqa: E402

CRITERIA = ("manipulability", "inverse_condition", "joint_limit_margin", "clearance", "posture_distance")
READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
AT_OPTIMUM = 1e-3
EXACT = 1e-6
ELBOW_LINKS = ("panda_link3", "panda_link4", "panda_link5", "panda_link6")


# ---------------------------------------------------------------------------- problems
class Bench:
    """The Panda, one collision model whose obstacles change per problem, and the criteria."""

    def __init__(self) -> None:
        self.task = robots.load("panda", kind="pose")
        self.model = CollisionModel.from_task(self.task)
        self.free = lambda q: self.model.is_free(q, 0.0)

    def criterion(self, name: str):
        t = self.task
        return {"manipulability": lambda: Manipulability(t), "inverse_condition": lambda: InverseCondition(t),
                "joint_limit_margin": lambda: JointLimitMargin(t), "clearance": lambda: Clearance(self.model),
                "posture_distance": lambda: PostureDistance(torch.tensor(READY, dtype=torch.float64))}[name]()

    def problems(self, count: int, rng: np.random.Generator) -> list[dict]:
        out: list[dict] = []
        lo, hi = self.task.lower, self.task.upper
        cos30 = math.cos(math.radians(30))
        while len(out) < count:
            self.model.set_obstacles(None)
            q = lo + (hi - lo) * torch.as_tensor(rng.uniform(size=(256, 7)))
            T = self.task.end_pose(q)
            q = q[(-T[:, 2, 2] >= cos30) & self.model.is_free(q, 0.02)]
            for row in q:
                if len(out) == count:
                    break
                obstacles = self._obstacle(row, rng) if len(out) % 4 == 3 else []
                out.append(dict(q=row, target=self.task(row), obstacles=obstacles))
        return out

    def _obstacle(self, q: torch.Tensor, rng: np.random.Generator) -> list:
        poses = self.model.link_poses(q[None])[0]
        link = ELBOW_LINKS[int(rng.integers(len(ELBOW_LINKS)))]
        radius = float(rng.uniform(0.08, 0.12))
        away = torch.as_tensor(rng.normal(size=3))
        centre = poses[self.model.link_names.index(link), :3, 3] + away / away.norm() * (
            radius + float(rng.uniform(0.10, 0.16)))
        flange = self.task.end_pose(q)[:3, 3]
        if float((centre - flange).norm()) < radius + 0.1:  # keep the gripper's own pose reachable
            return []
        return [Sphere(centre.tolist(), radius)]


# ---------------------------------------------------------------------------- methods
def _valid(bench: Bench, target, q: torch.Tensor, tol: float) -> torch.Tensor:
    if not bool(torch.isfinite(q).all()):
        return torch.zeros(q.shape[0], dtype=torch.bool)
    r = bench.task.residual(q, target).norm(dim=-1)
    inside = ((q >= bench.task.lower) & (q <= bench.task.upper)).all(-1)
    return (r <= tol) & inside & bench.free(q)


def ours(bench: Bench, target, crit) -> dict:
    t0 = time.perf_counter()
    opt = optimize_on_manifold(bench.task, target, crit, collision=bench.model)
    seconds = time.perf_counter() - t0
    ok = bool(opt.success) and bool(_valid(bench, target, opt.q[None], EXACT)[0])  # checked again here
    return dict(value=float(opt.value) if ok else -math.inf, seconds=seconds, valid=ok, q=opt.q)


def truth(bench: Bench, target, crit, dense) -> dict:
    opt = optimize_on_manifold(bench.task, target, crit, collision=bench.model, samples=dense,
                               candidates_per_component=8)
    ok = bool(opt.success)
    return dict(value=float(opt.value) if ok else -math.inf, valid=ok)


def restarts(bench: Bench, target, crit, budget: float, rng: np.random.Generator) -> dict:
    lo, hi = bench.task.lower, bench.task.upper
    best, t0 = -math.inf, time.perf_counter()
    while True:
        q = lo + (hi - lo) * torch.as_tensor(rng.uniform(size=(8, 7)))
        ref = refine_to_task(bench.task, target, q, tol=1e-10)
        ok = ref.converged & bench.free(ref.q)
        if bool(ok.any()):
            best = max(best, float(crit(ref.q[ok]).max()))
        if time.perf_counter() - t0 >= budget:
            break
    return dict(value=best, seconds=time.perf_counter() - t0, valid=best > -math.inf)


def _drake_cost(crit):
    from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

    def cost(x):
        if x.dtype == object:
            v, dv = ExtractValue(x).reshape(-1), ExtractGradient(x)
            val, grad = value_and_gradient(crit, torch.as_tensor(v, dtype=torch.float64)[None])
            return AutoDiffXd(-float(val[0]), -(grad[0].numpy() @ dv))
        return -float(crit(torch.as_tensor(np.asarray(x, dtype=np.float64))[None])[0])

    return cost


def drake(bench: Bench, scene, target, crit, seeds: int, rng: np.random.Generator) -> dict:
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import SnoptSolver

    from benchmarks.planning_peer import pose_from_target

    p, R = pose_from_target(target.numpy())
    cost, solver = _drake_cost(crit), SnoptSolver()
    lo, hi = bench.task.lower.numpy(), bench.task.upper.numpy()
    best, t0 = -math.inf, time.perf_counter()
    for _ in range(seeds):
        ik = InverseKinematics(scene.plant, scene.plant_context)
        ik.AddPositionConstraint(scene.end, np.zeros(3), scene.world, p - 1e-6, p + 1e-6)
        ik.AddOrientationConstraint(scene.world, RotationMatrix(R), scene.end, RotationMatrix(), 1e-6)
        ik.AddMinimumDistanceLowerBoundConstraint(0.0, 0.01)
        prog = ik.get_mutable_prog()
        prog.AddCost(cost, ik.q())
        prog.SetInitialGuess(ik.q(), lo + (hi - lo) * rng.uniform(size=7))
        result = solver.Solve(prog)
        if not result.is_success():
            continue
        q = torch.as_tensor(np.asarray(result.GetSolution(ik.q())), dtype=torch.float64)[None]
        q = refine_to_task(bench.task, target, q, tol=1e-10).q  # scored exact, like every other method
        if bool(_valid(bench, target, q, EXACT)[0]):
            best = max(best, float(crit(q)[0]))
    return dict(value=best, seconds=time.perf_counter() - t0, valid=best > -math.inf)


# ---------------------------------------------------------------------------- the run
def _dense(bench: Bench, target, step: float):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sample_manifold(bench.task, target, step=step, max_components=16, n_component_guesses=256, seed=1,
                               collision=bench.model, max_steps=int(40 / step))


def _gap(reference: float, value: float) -> float:
    """``(reference - value) / |reference|``; NaN where the reference has no answer (the target is blocked for
    every method), ``inf`` where only ``value`` has none."""
    if reference == -math.inf:
        return math.nan
    if value == -math.inf:
        return math.inf
    return (reference - value) / max(abs(reference), 1e-9)


def _summary(criterion: str, method: str, results: list[dict], refs: list[float]) -> dict:
    gaps = sorted(g for g in (_gap(ref, r["value"]) for r, ref in zip(results, refs)) if not math.isnan(g))
    times = sorted(r["seconds"] * 1e3 for r in results if "seconds" in r)
    q90 = lambda xs: xs[min(len(xs) - 1, int(math.ceil(0.9 * len(xs))) - 1)] if xs else float("nan")  # noqa: E731
    return {"table": "redundancy", "criterion": criterion, "method": method, "targets": len(results),
            "answerable": len(gaps),
            "at optimum": sum(g <= AT_OPTIMUM for g in gaps) / max(1, len(gaps)),
            "gap median": statistics.median(gaps) if gaps else float("nan"), "gap p90": q90(gaps),
            "gap max": gaps[-1] if gaps else float("nan"),
            "valid": sum(r["valid"] for r in results) / max(1, len(results)),
            "ms median": statistics.median(times) if times else float("nan"), "ms p90": q90(times)}


def _criterion_rows(bench, problems, dense, name, peers: int, drake_targets: dict[int, int], scenes,
                    rng) -> list[dict]:
    """The rows of one criterion: ours and the truth on every problem, restarts on the first ``peers``, Drake with
    ``K`` seeds on the first ``drake_targets[K]``."""
    ours_r, truth_r, refs = [], [], []
    for prob, d in zip(problems, dense):
        bench.model.set_obstacles(prob["obstacles"])
        crit = bench.criterion(name)
        ours_r.append(ours(bench, prob["target"], crit))
        truth_r.append(truth(bench, prob["target"], crit, d))
        refs.append(max(truth_r[-1]["value"], ours_r[-1]["value"]))
    rows = [_summary(name, "ours", ours_r, refs), _summary(name, "truth (dense trace, refined)", truth_r, refs),
            _summary(name, f"ours on the first {peers}", ours_r[:peers], refs[:peers])]
    for factor in (1, 10) if peers else ():
        peer = []
        for prob, mine in zip(problems[:peers], ours_r[:peers]):
            bench.model.set_obstacles(prob["obstacles"])
            peer.append(restarts(bench, prob["target"], bench.criterion(name), factor * mine["seconds"], rng))
        rows.append(_summary(name, f"restarts, x{factor} our time", peer, refs[:peers]))
    for k, count in drake_targets.items():
        if count == 0:
            continue
        peer = []
        for i, prob in enumerate(problems[:count]):
            bench.model.set_obstacles(prob["obstacles"])
            peer.append(drake(bench, scenes[i], prob["target"], bench.criterion(name), k, rng))
        rows.append(_summary(name, f"drake IK + cost, K = {k}", peer, refs[:count]))
    return rows


def _trace_alone(bench: Bench, problems: list[dict]) -> dict:
    """The baseline of our time: the trace ours starts from (its settings, collision-marked), per target."""
    runs = []
    for prob in problems:
        bench.model.set_obstacles(prob["obstacles"])
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with contextlib.suppress(ValueError):  # unreachable from these guesses: its time counts all the same
                sample_manifold(bench.task, prob["target"], step=0.2, max_components=16, n_component_guesses=256,
                                seed=0, collision=bench.model)
        runs.append(dict(value=0.0, seconds=time.perf_counter() - t0, valid=True))
    return _summary("-", "trace alone (ours' settings)", runs, [0.0] * len(runs))


def table_iii_line(bench: Bench, repeats: int) -> dict:
    """Table III's line (30 targets), manipulability, one call; against tracing the same family alone."""
    targets = paper_line_targets(30)
    crit = Manipulability(bench.task)
    one, trace = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        opt = optimize_on_manifold(bench.task, targets, crit)
        one.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sample_manifold(bench.task, targets, step=0.2, max_components=8, n_component_guesses=64, seed=0,
                            on_unreachable="skip")
        trace.append(time.perf_counter() - t0)
    ms, base = statistics.median(one) * 1e3, statistics.median(trace) * 1e3
    return {"table": "table_iii", "case": "line, 30 targets, manipulability, one call", "ms": ms,
            "trace alone ms": base, "ratio": ms / base, "success": int(opt.success.sum()), "targets": 30}


def run(quick: bool = False, targets: int | None = None, seed: int = 0, peers: int | None = None,
        drake_targets: int | None = None, log=lambda message: print(message, file=sys.stderr, flush=True)
        ) -> list[dict]:
    """The rows: ``targets`` problems (quick 2, full 200); restarts on the first ``peers`` (quick 1, full 20); Drake
    K = 1 and 10 on the first ``drake_targets`` (quick 1, full 8), K = 100 on at most 3 of them (none in quick)."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    bench = Bench()
    count = targets or (2 if quick else 200)
    peers = min(count, peers if peers is not None else (1 if quick else 20))
    d = min(count, drake_targets if drake_targets is not None else (1 if quick else 8))
    drake_targets = {1: d} if quick else {1: d, 10: d, 100: min(d, 3)}
    problems = bench.problems(count, rng)
    log(f"[redundancy] {count} problems; dense traces ...")
    dense = []
    for prob in problems:
        bench.model.set_obstacles(prob["obstacles"])
        dense.append(_dense(bench, prob["target"], 0.05 if quick else 0.01))
    from benchmarks.planning_peer import build_planning_scene

    scenes = []
    for prob in problems[:max(drake_targets.values())]:
        bench.model.set_obstacles(prob["obstacles"])
        scenes.append(build_planning_scene(bench.model))
    rows = [_trace_alone(bench, problems)]
    for name in (CRITERIA[:1] if quick else CRITERIA):
        log(f"[redundancy] {name} ...")
        rows += _criterion_rows(bench, problems, dense, name, peers, drake_targets, scenes, rng)
    rows.append(table_iii_line(bench, 1 if quick else 5))
    return rows


def table(rows: list[dict]) -> str:
    head = ["criterion", "method", "targets (with an answer)", "at optimum (1e-3)", "gap median", "gap p90",
            "gap max", "valid", "ms median", "ms p90"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in (r for r in rows if r["table"] == "redundancy"):
        lines.append(f"| {r['criterion']} | {r['method']} | {r['targets']} ({r['answerable']}) | "
                     f"{r['at optimum']:.1%} | "
                     f"{r['gap median']:.2e} | {r['gap p90']:.2e} | {r['gap max']:.2e} | {r['valid']:.0%} | "
                     f"{r['ms median']:.2f} | {r['ms p90']:.2f} |")
    for r in (r for r in rows if r["table"] == "table_iii"):
        lines += ["", "| Table III | ms (one call) | tracing the family alone, ms | ratio | successes |",
                  "|---|---|---|---|---|",
                  f"| {r['case']} | {r['ms']:.1f} | {r['trace alone ms']:.1f} | {r['ratio']:.2f} | "
                  f"{r['success']} / {r['targets']} |"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--targets", type=int, default=None)
    parser.add_argument("--peers", type=int, default=None, help="targets the restarts run on")
    parser.add_argument("--drake", type=int, default=None, help="targets Drake runs on (K = 100: at most 3)")
    args = parser.parse_args(argv)
    print(table(run(quick=args.quick, targets=args.targets, peers=args.peers, drake_targets=args.drake)))


if __name__ == "__main__":
    main()
