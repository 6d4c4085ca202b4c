"""Planning on the Panda around obstacles: our three planners against Drake on the same random problems.

Problems (seeded; ``robots/panda.urdf``, the flange pose task, our sphere ``CollisionModel`` with
self-collision for our planners, Drake's exact geometry for the peer and for the checks):

* ``self_motion``: a random reachable pose (the flange pose of a random self-collision-free configuration);
  start and goal on one traced arc of its self-motion manifold, 1 to 3 rad apart along it; an obstacle
  (sphere or box, random size) centred near a link (link 3 to the hand) of the configuration halfway along
  the straight joint-space line between them: the direct route is blocked;
* ``task_path``: the gripper pointing down (random yaw) along a random straight line of 0.2-0.4 m starting at
  a random reachable position, ``T`` poses; start on the first pose's manifold; an obstacle near the elbow
  or forearm of the configuration that plain Newton tracking of the line from the start reaches halfway
  (kept off the gripper's line by 0.12 m);
* ``to_manifold``: a random free start and a random reachable pose; an obstacle near a link of the
  configuration halfway between the start and the nearest sample of the pose's manifold. Ours gets a
  field fitted on the free samples of a collision-aware sampling (its time is reported apart).

Every problem also gets a second, random obstacle in the workspace with probability 1/2. Problems whose
start or goal is not free with a 1 cm margin are drawn again.

Checks (by code that shares nothing with the planners): residual ``task.residual`` (the validated public
path) at the waypoints (ours: against ``plan.targets``; Drake: the constrained times) and at three interior
points of every segment against the held value (self-motion and reach: the target; task path: the
distance to the task path, the smallest residual over the family's poses interpolated finely around the
segment); signed distance by Drake's exact geometry (``benchmarks.collision_reference``) at the waypoints
and at interior points every 0.01 rad; joint limits; joint-space length. ``valid`` = reported success,
no penetration by the reference, inside the limits, and (constrained planners) residual <= 1e-4 along the
whole path.

Completeness (``--truth``): each problem's feasibility by an independent tracer (:mod:`benchmarks.planning_truth`:
pinocchio kinematics, its own Newton and predictor-corrector; a task path by forward reachability through layers at
every quarter of a family segment, a self-motion by a free way along the start's traced component to the goal,
reaching a manifold by the free samples of every component 200 random seeds find and a free joint-space route to one
of them, straight or by its own bidirectional RRT). A problem is feasible only when the truth's witness path passes
the checks above; "valid on feasible" is the share of those a planner solved with a valid path, beside the raw rates.
Reaching a manifold, a route the RRT did not find within its budget leaves the problem unjudged (not infeasible).

Usage: ``python benchmarks/bench_planning.py [--quick] [--problems N] [--no-peer] [--kinds task_path] [--truth]
[--rows rows.jsonl] [--truth-cache truth.jsonl]``
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_manifold import ManifoldGP, robots, sample_manifold  # noqa: E402
from torch_manifold.collision import Box, CollisionModel, Sphere  # noqa: E402
from torch_manifold.planning import plan_self_motion, plan_task_path, plan_to_manifold  # noqa: E402
from torch_manifold.projection import refine_to_task  # noqa: E402

KINDS = ("self_motion", "task_path", "to_manifold")
BETWEEN_TOL = 1e-4
CHECK_RESOLUTION = 0.01
LINKS_NEAR = ("panda_link3", "panda_link4", "panda_link5", "panda_link6", "panda_link7", "panda_hand")


# ---------------------------------------------------------------------------- problem generation
class World:
    """The task, a self-collision-only model (problem generation) and a model per problem."""

    _shared: World | None = None

    @classmethod
    def shared(cls) -> World:
        """One world per process (the truth's checker needs the task, not a fresh model)."""
        if cls._shared is None:
            cls._shared = cls()
        return cls._shared

    def __init__(self) -> None:
        self.task = robots.load("panda", kind="pose")
        self.self_model = CollisionModel.from_task(self.task)
        self.lower, self.upper = self.task.lower, self.task.upper

    def random_free(self, rng: np.random.Generator, count: int = 1) -> torch.Tensor:
        while True:
            u = torch.as_tensor(rng.uniform(size=(64, 7)))
            q = self.lower + (self.upper - self.lower) * u
            q = q[self.self_model.is_free(q, 0.02)]
            if q.shape[0] >= count:
                return q[:count]

    def model(self, obstacles) -> CollisionModel:
        return CollisionModel.from_task(self.task, obstacles=obstacles)

    def link_position(self, q: torch.Tensor, name: str) -> np.ndarray:
        T = self.self_model.link_poses(q)
        return T[self.self_model.link_names.index(name), :3, 3].numpy()


def _obstacle(rng: np.random.Generator, centre: np.ndarray):
    c = centre + rng.uniform(-0.03, 0.03, 3)
    if rng.uniform() < 0.5:
        return Sphere(c.tolist(), float(rng.uniform(0.05, 0.1)))
    return Box(c.tolist(), rng.uniform(0.04, 0.08, 3).tolist())


def _extra_obstacle(rng: np.random.Generator):
    if rng.uniform() < 0.5:
        return []
    r, a = rng.uniform(0.3, 0.7), rng.uniform(-np.pi, np.pi)
    return [_obstacle(rng, np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.1, 0.9)]))]


def _blocking_world(world: World, rng: np.random.Generator, q_mid: torch.Tensor, keep_free: torch.Tensor,
                    links=LINKS_NEAR, avoid: np.ndarray | None = None, tries: int = 20):
    """Obstacles (one near a link of ``q_mid``, maybe one more) leaving ``keep_free (k, n)`` free by 1 cm."""
    for _ in range(tries):
        link = links[int(rng.integers(len(links)))]
        obs = [_obstacle(rng, world.link_position(q_mid, link))] + _extra_obstacle(rng)
        if avoid is not None and any(_near_points(ob, avoid, 0.12) for ob in obs):
            continue
        model = world.model(obs)
        if bool(model.is_free(keep_free, 0.01).all()):
            return obs, model
    return None, None


def _near_points(ob, pts: np.ndarray, distance: float) -> bool:
    d = ob.sdf(torch.as_tensor(pts)).reshape(-1)
    return bool((d < distance).any())


def self_motion_problem(world: World, rng: np.random.Generator):
    task = world.task
    while True:
        q_rand = world.random_free(rng)[0]
        target = task(q_rand[None])[0]
        s = sample_manifold(task, target, step=0.1, q0=q_rand[None], seed=int(rng.integers(1 << 30)),
                            on_budget="ignore", collision=world.self_model, collision_margin=0.01)
        arc = torch.cat((torch.zeros(1, dtype=s.q.dtype), torch.diff(s.q, dim=0).norm(dim=-1).cumsum(0)))
        runs = s.free_component
        for _ in range(10):
            i = int(rng.integers(len(s)))
            if runs[i] < 0:
                continue
            same = (runs == runs[i]) & ((arc - arc[i]).abs() >= 1.0) & ((arc - arc[i]).abs() <= 3.0)
            if not bool(same.any()):
                continue
            j = int(same.nonzero()[int(rng.integers(int(same.sum())))])
            start, goal = s.q[i], s.q[j]
            obs, model = _blocking_world(world, rng, 0.5 * (start + goal), torch.stack((start, goal)))
            if model is not None:
                return {"kind": "self_motion", "target": target, "start": start, "goal": goal, "obstacles": obs,
                        "model": model}


def _line_targets(task, p0: np.ndarray, direction: np.ndarray, length: float, yaw: float, count: int):
    c, s = math.cos(yaw), math.sin(yaw)
    R = torch.tensor([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)  # z down, yaw about z
    pts = torch.as_tensor(p0[None] + np.linspace(0.0, length, count)[:, None] * direction[None])
    return task.pose_target(pts, R.expand(count, 3, 3))


def task_path_problem(world: World, rng: np.random.Generator, count: int):
    task = world.task
    while True:
        q_rand = world.random_free(rng)[0]
        p0 = task(q_rand[None])[0, :3].numpy()
        a = rng.uniform(-np.pi, np.pi)
        direction = np.array([np.cos(a), np.sin(a), rng.uniform(-0.3, 0.3)])
        direction /= np.linalg.norm(direction)
        fam = _line_targets(task, p0, direction, float(rng.uniform(0.2, 0.4)), float(rng.uniform(-np.pi, np.pi)),
                            count)
        try:
            s = sample_manifold(task, fam[0], step=0.2, seed=int(rng.integers(1 << 30)), on_budget="ignore",
                                collision=world.self_model, collision_margin=0.01)
        except ValueError:
            continue
        free = s.q[s.free]
        if free.shape[0] == 0:
            continue
        start = free[int(rng.integers(free.shape[0]))]
        track = [start]
        for t in range(1, count):
            track.append(refine_to_task(task, fam[t], track[-1], tol=1e-8).q)
        track = torch.stack(track)
        inside = bool(((track >= world.lower) & (track <= world.upper)).all())
        if not inside or float((task.residual(track, fam).norm(dim=-1)).max()) > 1e-6:
            continue  # plain tracking leaves the reachable set or the joint limits
        obs, model = _blocking_world(world, rng, track[count // 2], start[None], links=LINKS_NEAR[:4],
                                     avoid=fam[:, :3].numpy())
        if model is not None:
            return {"kind": "task_path", "targets": fam, "start": start, "obstacles": obs, "model": model}


def to_manifold_problem(world: World, rng: np.random.Generator):
    task = world.task
    while True:
        q_start, q_rand = world.random_free(rng, 2)
        target = task(q_rand[None])[0]
        s = sample_manifold(task, target, step=0.2, q0=q_rand[None], seed=int(rng.integers(1 << 30)),
                            on_budget="ignore")
        near = s.q[torch.argmin((s.q - q_start).norm(dim=-1))]
        obs, model = _blocking_world(world, rng, 0.5 * (q_start + near), q_start[None])
        if model is not None:
            return {"kind": "to_manifold", "target": target, "start": q_start, "obstacles": obs, "model": model}


# ---------------------------------------------------------------------------- independent checks
class Checker:
    """Drake's exact signed distance of a problem's world and the task's validated residual."""

    def __init__(self, world: World, model: CollisionModel) -> None:
        from benchmarks.collision_reference import build_scene

        self.task = world.task
        self.scene = build_scene(model)
        self.lower, self.upper = world.lower.numpy(), world.upper.numpy()

    def clearance(self, path: np.ndarray) -> float:
        from benchmarks.collision_reference import reference_distance

        pts = _with_interior(path, CHECK_RESOLUTION)
        return float(reference_distance(self.scene, pts).min())

    def limits_ok(self, path: np.ndarray) -> bool:
        return bool(((path >= self.lower - 1e-9) & (path <= self.upper + 1e-9)).all())

    def residual(self, q: np.ndarray, target) -> np.ndarray:
        with torch.no_grad():
            return self.task.residual(torch.as_tensor(q), target).norm(dim=-1).numpy()


def _with_interior(path: np.ndarray, resolution: float) -> np.ndarray:
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / resolution)))
        pts.append(a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a))
    return np.concatenate(pts)


def _interior(path: np.ndarray, fractions=(0.25, 0.5, 0.75)) -> np.ndarray:
    a, b = path[:-1], path[1:]
    return np.concatenate([a + f * (b - a) for f in fractions]) if len(path) > 1 else path[:0]


def _family_at(targets: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """The family at parameters ``s`` in ``[0, T - 1]``: position lerp, quaternion nlerp in one hemisphere
    (the checker's own code)."""
    t = targets.clone()
    for k in range(1, t.shape[0]):
        if float((t[k, 3:] * t[k - 1, 3:]).sum()) < 0:
            t[k, 3:] = -t[k, 3:]
    k = s.floor().long().clamp(0, t.shape[0] - 2)
    u = (s - k.to(s.dtype)).unsqueeze(-1)
    out = (1 - u) * t[k] + u * t[k + 1]
    out[:, 3:] = out[:, 3:] / out[:, 3:].norm(dim=-1, keepdim=True)
    return out


def _distance_to_task_path(checker: Checker, q: np.ndarray, targets: torch.Tensor) -> np.ndarray:
    """Smallest residual of each ``q`` over the task path: a grid over the parameter (40 per segment), then
    two zooms of 41 points around the best (final spacing ~1/1600 of a segment)."""
    T = targets.shape[0]
    qt = torch.as_tensor(q)
    best = torch.zeros(len(q), dtype=torch.float64)
    grid = torch.linspace(0, T - 1, 40 * (T - 1) + 1, dtype=torch.float64)
    cand = grid.expand(len(q), -1)
    width = float(grid[1] - grid[0])
    for _ in range(3):
        G = cand.shape[1]
        r = checker.residual(qt.repeat_interleave(G, 0).numpy(), _family_at(targets, cand.reshape(-1)))
        r = torch.as_tensor(r).reshape(len(q), G)
        value, arg = r.min(1)
        best = cand[torch.arange(len(q)), arg]
        cand = (best[:, None] + torch.linspace(-width, width, 41, dtype=torch.float64)[None]).clamp(0, T - 1)
        width /= 20
    return value.numpy()


def check_plan(checker: Checker, problem: dict, path: np.ndarray, waypoint_targets=None) -> dict:
    """The independent figures of one path (module docstring)."""
    kind = problem["kind"]
    out = {"min_clearance": checker.clearance(path) if len(path) else math.nan,
           "limits_ok": checker.limits_ok(path) if len(path) else False,
           "length": float(np.linalg.norm(np.diff(path, axis=0), axis=-1).sum()) if len(path) > 1 else 0.0}
    if len(path) == 0:
        return {**out, "max_residual": math.nan, "max_between": math.nan}
    if kind == "self_motion":
        out["max_residual"] = float(checker.residual(path, problem["target"]).max())
        out["max_between"] = float(checker.residual(_interior(path), problem["target"]).max())
    elif kind == "task_path":
        if waypoint_targets is not None:
            out["max_residual"] = float(checker.residual(path, waypoint_targets).max())
        else:  # the peer: the constrained times k / (T - 1)
            T = problem["targets"].shape[0]
            idx = np.round(np.linspace(0, len(path) - 1, T)).astype(int)
            out["max_residual"] = float(checker.residual(path[idx], problem["targets"]).max())
        out["max_between"] = float(_distance_to_task_path(checker, _interior(path), problem["targets"]).max())
    else:
        out["max_residual"] = float(checker.residual(path[-1:], problem["target"])[0])
        out["max_between"] = math.nan
    return out


def _valid(kind: str, success: bool, c: dict) -> bool:
    ok = success and c["min_clearance"] >= 0.0 and c["limits_ok"]
    if kind == "to_manifold":
        return ok and c["max_residual"] <= BETWEEN_TOL
    return ok and c["max_residual"] <= BETWEEN_TOL and c["max_between"] <= BETWEEN_TOL


# ---------------------------------------------------------------------------- running
def _ours(world: World, problem: dict) -> tuple[object, float, dict]:
    task, kind, model = world.task, problem["kind"], problem["model"]
    extra: dict = {}
    t0 = time.perf_counter()
    if kind == "self_motion":
        plan = plan_self_motion(task, problem["target"], problem["start"], problem["goal"], collision=model)
    elif kind == "task_path":
        plan = plan_task_path(task, problem["targets"], problem["start"], collision=model)
    else:
        ts = time.perf_counter()
        samples = sample_manifold(task, problem["target"], step=0.1, seed=0, max_components=4, on_budget="ignore",
                                  collision=model)
        free = samples.free_samples()
        gp = ManifoldGP.fit(free) if len(free) else None
        extra["prepare_s"] = time.perf_counter() - ts
        t0 = time.perf_counter()
        if gp is None:  # the obstacles cover every sample: nothing to aim at
            from torch_manifold.planning import ManifoldPlan

            plan = ManifoldPlan(path=problem["start"][None][:0], success=False,
                                reason=f"all {len(samples)} samples of the manifold are in collision")
        else:
            plan = plan_to_manifold(gp, problem["start"], collision=model, task=task, target=problem["target"])
    return plan, time.perf_counter() - t0, extra


def _peer(scene, problem: dict):
    from benchmarks import planning_peer as peer

    kind = problem["kind"]
    if kind == "self_motion":
        return peer.drake_self_motion(scene, problem["target"].numpy(), problem["start"].numpy(),
                                      problem["goal"].numpy())
    if kind == "task_path":
        return peer.drake_task_path(scene, problem["targets"].numpy(), problem["start"].numpy())
    return peer.drake_to_manifold(scene, problem["target"].numpy(), problem["start"].numpy())


def _row(kind: str, planner: str, index: int, success: bool, seconds: float, checks: dict, note: str,
         **extra) -> dict:
    return {"table": "planning", "problem": kind, "planner": planner, "index": index, "success": bool(success),
            "valid": _valid(kind, success, checks), "seconds": seconds, "collision": checks["min_clearance"] < 0.0,
            "note": note, **checks, **extra}


def feasibility(problem: dict) -> dict:
    """The independent truth of a problem (:mod:`benchmarks.planning_truth`): ``feasible`` is True only when its
    witness path passes this module's checker (exact clearance >= 0, limits, residual or distance to the task path
    <= BETWEEN_TOL), False when the truth is blocked (``blocked_s``: for a task path the family parameter of the
    first layer it could not reach; reaching a manifold: no free configuration on any component found); ``None`` for
    a witness the checker refused, or reaching a manifold with free goals but no route found in the search's budget
    (``unknown``)."""
    from benchmarks import planning_truth as truth

    model = problem["model"]
    free = lambda q: model.is_free(torch.as_tensor(q)).numpy()  # noqa: E731
    t0 = time.perf_counter()
    if problem["kind"] == "task_path":
        verdict = truth.task_path_truth(problem["targets"].numpy(), problem["start"].numpy(), free)
    elif problem["kind"] == "self_motion":
        verdict = truth.self_motion_truth(problem["target"].numpy(), problem["start"].numpy(),
                                          problem["goal"].numpy(), free)
    else:
        verdict = truth.to_manifold_truth(problem["target"].numpy(), problem["start"].numpy(), free)
    out = {"truth_s": time.perf_counter() - t0, "blocked_s": verdict.blocked_s}
    if not verdict.feasible:
        unknown = problem["kind"] == "to_manifold" and verdict.blocked_layer == 2
        return {**out, "feasible": None if unknown else False, "unknown": unknown}
    checker = Checker(World.shared(), model)
    w = verdict.witness
    if problem["kind"] == "task_path":
        held = float(_distance_to_task_path(checker, w, problem["targets"]).max())
    elif problem["kind"] == "self_motion":
        held = float(checker.residual(w, problem["target"]).max())
    else:  # only the goal is on the manifold
        held = float(checker.residual(w[-1:], problem["target"])[0])
    ok = checker.clearance(w) >= 0.0 and checker.limits_ok(w) and held <= BETWEEN_TOL
    return {**out, "feasible": True if ok else None}


def problem_rows(world: World, problem: dict, index: int, peer: bool, truth: bool = False,
                 known: dict | None = None) -> list[dict]:
    """Rows of one problem: ours, then the peer's (each with the problem's independent feasibility when ``truth``;
    ``known``: that feasibility already computed, e.g. from a cache)."""
    checker = Checker(world, problem["model"])
    if known is None:
        known = feasibility(problem) if truth else {"feasible": None}
    plan, seconds, extra = _ours(world, problem)
    path = plan.path.detach().numpy()
    targets = plan.targets if problem["kind"] == "task_path" else None
    rows = [_row(problem["kind"], "ours", index, plan.success, seconds, check_plan(checker, problem, path, targets),
                 plan.reason, own_min_clearance=plan.min_clearance, coverage=plan.info.get("coverage"), **extra,
                 **known)]
    if peer:
        from benchmarks.planning_peer import build_planning_scene

        res = _peer(build_planning_scene(problem["model"]), problem)
        rows.append(_row(problem["kind"], "drake", index, res.success, res.seconds,
                         check_plan(checker, problem, res.path), res.status, **known))
    return rows


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def summary_rows(rows: list[dict]) -> list[dict]:
    """One row per (problem kind, planner): rates, time percentiles, worst residuals and clearance."""
    out = []
    for kind in KINDS:
        for planner in ("ours", "drake"):
            mine = [r for r in rows
                    if r.get("table") == "planning" and r["problem"] == kind and r["planner"] == planner]
            if not mine:
                continue
            ok = [r for r in mine if r["success"]]
            times = [r["seconds"] for r in mine]
            judged = [r for r in mine if r.get("feasible") is not None]
            feasible = [r for r in judged if r["feasible"]]
            fin = lambda key, ok=ok: [r[key] for r in ok if not math.isnan(r[key])]  # noqa: E731
            out.append({"table": "planning_summary", "problem": kind, "planner": planner, "problems": len(mine),
                        "success_rate": len(ok) / len(mine), "valid_rate": sum(r["valid"] for r in mine) / len(mine),
                        "median_s": statistics.median(times), "p90_s": _percentile(times, 90),
                        "max_residual": max(fin("max_residual"), default=math.nan),
                        "max_between": max(fin("max_between"), default=math.nan),
                        "min_clearance": min(fin("min_clearance"), default=math.nan),
                        "collisions": sum(r["collision"] for r in ok),
                        "median_length": statistics.median([r["length"] for r in ok]) if ok else math.nan,
                        "median_prepare_s": statistics.median([r["prepare_s"] for r in mine]) if "prepare_s" in mine[0]
                        else math.nan,
                        "judged": len(judged), "feasible": len(feasible),
                        "valid_on_feasible": (sum(r["valid"] for r in feasible) / len(feasible)) if feasible
                        else math.nan})
    return out


def _truth_key(kind: str, seed: int, index: int, count: int) -> str:
    return f"{kind}/seed={seed}/index={index}/points={count}"


def _load_cache(path: str | None) -> dict:
    import json

    if not path or not Path(path).exists():
        return {}
    return {r["key"]: r["truth"] for r in map(json.loads, Path(path).read_text().splitlines()) if r}


def _append_lines(path: str | None, rows: list[dict]) -> None:
    import json

    if path:
        with open(path, "a") as fh:
            fh.writelines(json.dumps({k: _plain(v) for k, v in r.items()}) + "\n" for r in rows)


def run(quick: bool = False, problems: int | None = None, peer: bool = True, seed: int = 0,
        task_path_points: int | None = None, kinds: tuple[str, ...] = KINDS, truth: bool = False,
        truth_cache: str | None = None, rows_file: str | None = None, only: range | None = None) -> list[dict]:
    """Rows ``{table: "planning", ...}`` per problem and planner, ``{table: "planning_summary", ...}`` per kind
    and planner, and one ``{table: "planning_peers", peer, status}`` row on OMPL (module docstring).

    ``problems`` per kind: default 2 quick, 50 full; ``task_path_points``: poses per line (default 8 quick, 15 full).
    ``truth_cache``: a JSON-lines file of feasibility verdicts by problem (kind, seed, index, poses), read and
    extended (the truth does not depend on the planners); ``rows_file``: every problem's rows appended as they come;
    ``only``: the problem indices to run (the others are still drawn, so each index is the same problem).
    """
    cache = _load_cache(truth_cache) if truth else {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # Drake's SNOPT runs on one thread: so do we
    problems = (2 if quick else 50) if problems is None else int(problems)
    count = (8 if quick else 15) if task_path_points is None else int(task_path_points)
    world = World()
    rows: list[dict] = []
    try:
        for k, kind in enumerate(KINDS):
            if kind not in kinds:
                continue
            rng = np.random.default_rng(seed + 1000 * k)
            for i in range(problems):
                if kind == "self_motion":
                    problem = self_motion_problem(world, rng)
                elif kind == "task_path":
                    problem = task_path_problem(world, rng, count)
                else:
                    problem = to_manifold_problem(world, rng)
                if only is not None and i not in only:
                    continue
                key = _truth_key(kind, seed, i, count)
                known = cache.get(key)
                if truth and known is None:
                    known = feasibility(problem)
                    _append_lines(truth_cache, [{"key": key, "truth": known}])
                mine = problem_rows(world, problem, i, peer, truth, known)
                _append_lines(rows_file, mine)
                print(f"{kind} {i}: " + ", ".join(f"{r['planner']} {'valid' if r['valid'] else 'no'}" for r in mine)
                      + f" (feasible {mine[0].get('feasible')})", file=sys.stderr, flush=True)
                rows += mine
    finally:
        torch.set_num_threads(threads)
    rows += summary_rows(rows)
    if peer:
        from benchmarks.planning_peer import ompl_status

        rows.append({"table": "planning_peers", "peer": "ompl", "status": ompl_status()})
    return rows


def table(rows: list[dict]) -> str:
    """Markdown: the summary per kind and planner, ratios of the peer's median time to ours, the OMPL note."""
    summ = [r for r in rows if r.get("table") == "planning_summary"]
    lines = ["| problem | planner | problems | success | valid | feasible (truth) | valid on feasible | median s "
             "| p90 s | max residual (waypoints) | max residual (between) | min clearance (m, Drake) | collisions "
             "| median length (rad) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in summ:
        truth = ((f"{r['feasible']} of {r['judged']}", f"{r['valid_on_feasible']:.0%}") if r.get("judged")
                 else ("-", "-"))
        lines.append(f"| {r['problem']} | {r['planner']} | {r['problems']} | {r['success_rate']:.0%} | "
                     f"{r['valid_rate']:.0%} | {truth[0]} | {truth[1]} | {r['median_s']:.3f} | {r['p90_s']:.3f} | "
                     f"{r['max_residual']:.1e} | "
                     f"{r['max_between']:.1e} | {r['min_clearance']:.4f} | {r['collisions']} | "
                     f"{r['median_length']:.2f} |")
    ratios = []
    for kind in KINDS:
        by = {r["planner"]: r for r in summ if r["problem"] == kind}
        if "ours" in by and "drake" in by:
            prep = by["ours"]["median_prepare_s"]
            note = "" if math.isnan(prep) else f" (ours + sampling and fit, median {prep:.3f} s: " \
                f"{by['drake']['median_s'] / (by['ours']['median_s'] + prep):.1f}x)"
            ratio = by["drake"]["median_s"] / by["ours"]["median_s"]
            ratios.append(f"- {kind}: Drake median / ours median = {ratio:.1f}x{note}")
    if ratios:
        lines += ["", "Median planning time, peer / ours (same problems, same process, one thread):", *ratios]
    peers = [r for r in rows if r.get("table") == "planning_peers"]
    lines += [f"- {r['peer']}: {r['status']}" for r in peers]
    return "\n".join(lines)


def _plain(value):
    """A row's value as JSON takes it (tensors and numpy scalars as numbers, anything else as text)."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (np.generic, torch.Tensor)) and np.ndim(value) == 0:
        return value.item()
    return str(value)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 problems per kind (well under a minute)")
    parser.add_argument("--problems", type=int, default=None, help="problems per kind (default 2 quick, 50 full)")
    parser.add_argument("--no-peer", action="store_true", help="skip Drake")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kinds", default=",".join(KINDS), help="problem kinds to run, comma-separated")
    parser.add_argument("--truth", action="store_true",
                        help="independent feasibility of each problem (benchmarks/planning_truth.py; task path "
                             "10-70 s a problem on a loaded 2-core host)")
    parser.add_argument("--rows", default=None, help="also append every row as JSON lines to this file")
    parser.add_argument("--only", default=None, help="START:STOP, the problem indices to run (e.g. to split a run "
                        "over processes; --rows files concatenate)")
    parser.add_argument("--truth-cache", default=None,
                        help="JSON-lines file of feasibility verdicts, read and extended (with --truth)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows = run(quick=args.quick, problems=args.problems, peer=not args.no_peer, seed=args.seed,
               kinds=tuple(args.kinds.split(",")), truth=args.truth, truth_cache=args.truth_cache,
               rows_file=args.rows, only=range(*map(int, args.only.split(":"))) if args.only else None)
    _append_lines(args.rows, [r for r in rows if r.get("table") != "planning"])
    print(f"Planning on the Panda, torch {torch.__version__}, one thread, {time.perf_counter() - t0:.0f} s")
    print(table(rows))


if __name__ == "__main__":
    main()
