"""An independent feasibility truth for the Panda task-path problems of ``bench_planning`` (issue 33, item 2).

Nothing here calls the planners (or the library's samplers, solvers or task maps): the kinematics are pinocchio's
on ``robots/panda.urdf`` (flange ``panda_link8``), the corrections plain (undamped) pseudo-inverse Newton written
here, the self-motion curves traced by a predictor-corrector written here (tangent: the SVD null vector of the
6 x 7 Jacobian, sign kept continuous), and freeness is the problem's own sphere ``CollisionModel`` (``is_free``,
its narrow phase included; the same model the planner is given).

The truth is forward reachability from the start through *layers* at every quarter of a family segment
(``(T - 1) * 4 + 1`` task values: position on the segment, orientation the normalised lerp of the quaternions in
one hemisphere):
every component of a layer's manifold that a reachable configuration of the layer before projects onto is traced
whole (both ways, step ``STEP``, until it closes, leaves the joint limits or runs out of ``MAX_STEPS``); a free
sample ``j`` of layer ``l + 1`` is reached from a reached sample ``i`` of layer ``l`` when they are at most
``MAX_MOVE`` apart (``i`` among the ``TRIES`` reached samples nearest ``j``) and the chord between them, corrected
onto the interpolated task values at ``PIECES`` interior points, stays close (each correction moves less than the
chord is long) and free. A problem is *feasible* when the last layer is reached: the verdict comes with a witness
path (the reached samples and the corrected chord points between them, densified until consecutive points are at
most ``WITNESS_GAP`` apart) for the benchmark's own checker to accept or refuse; *blocked* otherwise, naming the
first layer no reached configuration gets to. The verdict is at this resolution: a passage narrower than ``STEP`` or
a transition longer than ``MAX_MOVE`` per quarter segment can be missed (a ``blocked`` verdict is an upper bound on
what can be solved).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

URDF = Path(__file__).resolve().parents[1] / "robots" / "panda.urdf"
FLANGE = "panda_link8"
LAYERS_PER_SEGMENT = 4
STEP = 0.05  # tracing step (rad)
MAX_STEPS = 400  # tracing steps per direction
MAX_MOVE = 0.5  # longest transition between consecutive layers (rad)
PIECES = 4  # interior correction points per transition
TRIES = 3  # reached samples of the layer before tried per sample (nearest first)
WITNESS_GAP = 0.05
TOL = 1e-9


class PandaKinematics:
    """Flange pose residual and Jacobian from pinocchio (the arm's 7 joints; the fingers fixed at 0)."""

    def __init__(self) -> None:
        import pinocchio as pin

        full = pin.buildModelFromUrdf(str(URDF))
        arm = [full.getJointId(f"panda_joint{k}") for k in range(1, 8)]
        fixed = [j for j in range(1, full.njoints) if j not in arm]
        self.pin = pin
        self.model = pin.buildReducedModel(full, fixed, pin.neutral(full))
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(FLANGE)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def residual_jacobian(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``r (6,)``: position error, world-frame rotation error ``log(R R*^T)``; ``J (6, 7)`` (world-aligned)."""
        pin = self.pin
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        M = self.data.oMf[self.frame]
        w, x, y, z = target[3:]
        R_star = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        r = np.concatenate((M.translation - target[:3], pin.log3(M.rotation @ R_star.T)))
        J = pin.getFrameJacobian(self.model, self.data, self.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return r, J

    def inside(self, q: np.ndarray) -> bool:
        return bool(np.all(q >= self.lower) and np.all(q <= self.upper))


def family_values(targets: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Task values ``(P, 7)`` at family parameters ``s (P,)``: position lerp, quaternion nlerp in one hemisphere."""
    t = targets.copy()
    for k in range(1, len(t)):
        if float(t[k, 3:] @ t[k - 1, 3:]) < 0:
            t[k, 3:] = -t[k, 3:]
    k = np.clip(np.floor(s).astype(int), 0, len(t) - 2)
    u = (s - k)[:, None]
    out = (1 - u) * t[k] + u * t[k + 1]
    out[:, 3:] /= np.linalg.norm(out[:, 3:], axis=-1, keepdims=True)
    return out


def correct(kin: PandaKinematics, q: np.ndarray, target: np.ndarray, iters: int = 20) -> np.ndarray | None:
    """Pseudo-inverse Newton from ``q`` onto ``target``; ``None`` if it does not converge inside the limits."""
    for _ in range(iters):
        r, J = kin.residual_jacobian(q, target)
        if float(np.linalg.norm(r)) <= TOL:
            return q if kin.inside(q) else None
        q = q - np.linalg.pinv(J) @ r
    r, _ = kin.residual_jacobian(q, target)
    return q if float(np.linalg.norm(r)) <= 10 * TOL and kin.inside(q) else None


def trace(kin: PandaKinematics, q0: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The component of ``q0`` (on the manifold of ``target``), both ways: ``(N, 7)`` in path order."""
    sides = []
    _, J = kin.residual_jacobian(q0, target)
    v0 = np.linalg.svd(J)[2][-1]
    for sign in (1.0, -1.0):
        q, v, pts = q0, sign * v0, []
        for k in range(MAX_STEPS):
            nxt = correct(kin, q + STEP * v, target)
            if nxt is None or np.linalg.norm(nxt - q) > 3 * STEP:
                break
            _, J = kin.residual_jacobian(nxt, target)
            w = np.linalg.svd(J)[2][-1]
            v = w if float(w @ v) > 0 else -w
            q = nxt
            pts.append(q)
            if k > 4 and np.linalg.norm(q - q0) < STEP:  # closed the loop: one side covers it
                return np.array([q0] + pts)
        sides.append(pts)
    return np.array(sides[1][::-1] + [q0] + sides[0])


@dataclass
class Layer:
    """The traced samples of one layer ``q (N, 7)``, which are free, and the reached ones with their parents."""

    value: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    free: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    parent: dict = field(default_factory=dict)  # reached sample -> (sample of the layer before, chord points)


def transition(kin: PandaKinematics, a: np.ndarray, b: np.ndarray, values: np.ndarray, free_fn
               ) -> np.ndarray | None:
    """The chord ``a -> b`` corrected onto ``values (PIECES, 7)`` at its interior points, or ``None`` (not close or
    not free)."""
    length = float(np.linalg.norm(b - a))
    pts = []
    for k, value in enumerate(values, 1):
        c = a + (k / (len(values) + 1)) * (b - a)
        p = correct(kin, c, value)
        if p is None or np.linalg.norm(p - c) > length:
            return None
        pts.append(p)
    pts = np.array(pts)
    return pts if bool(free_fn(pts).all()) else None


@dataclass
class Verdict:
    """``feasible``; ``blocked_layer`` (-1 when feasible) and its family parameter; ``witness (P, 7)``."""

    feasible: bool
    blocked_layer: int
    blocked_s: float
    witness: np.ndarray
    layers: int


def task_path_truth(targets: np.ndarray, start: np.ndarray, free_fn, kin: PandaKinematics | None = None) -> Verdict:
    """Forward reachability from ``start`` through the layers of ``targets (T, 7)`` (module docstring).

    ``free_fn(q (B, 7)) -> (B,) bool``: the problem's own freeness test.
    """
    kin = kin or PandaKinematics()
    s = np.linspace(0, len(targets) - 1, (len(targets) - 1) * LAYERS_PER_SEGMENT + 1)
    values = family_values(targets, s)
    prev = Layer(values[0], start[None], np.ones(1, dtype=bool), {0: None})
    chain = [prev]
    for li in range(1, len(s)):
        layer = _reach_layer(kin, prev, values[li], family_values(targets, np.linspace(s[li - 1], s[li],
                                                                                       PIECES + 2)[1:-1]), free_fn)
        chain.append(layer)
        if not layer.parent:
            return Verdict(False, li, float(s[li]), np.zeros((0, 7)), len(s))
        prev = layer
    return Verdict(True, -1, math.nan, _witness(kin, chain, targets, s), len(s))


def _reach_layer(kin: PandaKinematics, prev: Layer, value: np.ndarray, between: np.ndarray, free_fn) -> Layer:
    """Layer ``value``: trace every component a reached sample of ``prev`` projects onto, then reach it."""
    layer = Layer(value)
    traced: list[np.ndarray] = []
    for i in prev.parent:
        if any(np.min(np.linalg.norm(t - prev.q[i], axis=-1)) < 4 * STEP for t in traced):
            continue  # next to a curve already traced: it projects onto that one (checked below for the others)
        p = correct(kin, prev.q[i].copy(), value)
        if p is None or any(np.min(np.linalg.norm(t - p, axis=-1)) < 2 * STEP for t in traced):
            continue
        traced.append(trace(kin, p, value))
    if not traced:
        return layer
    layer.q = np.concatenate(traced)
    layer.free = np.asarray(free_fn(layer.q), dtype=bool)
    reached = np.array(list(prev.parent))
    for j in np.flatnonzero(layer.free):
        d = np.linalg.norm(prev.q[reached] - layer.q[j], axis=-1)
        for k in np.argsort(d)[:TRIES]:  # the nearest reached samples of the layer before
            if d[k] > MAX_MOVE:
                break
            pts = transition(kin, prev.q[reached[k]], layer.q[j], between, free_fn)
            if pts is not None:
                layer.parent[int(j)] = (int(reached[k]), pts)
                break
    return layer


def _witness(kin: PandaKinematics, chain: list[Layer], targets: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The reached route back from the last layer, densified (chord midpoints corrected) to ``WITNESS_GAP``."""
    j = next(iter(chain[-1].parent))
    rows: list[tuple[float, np.ndarray]] = []
    for li in range(len(chain) - 1, 0, -1):
        i, pts = chain[li].parent[j]
        rows.append((s[li], chain[li].q[j]))
        inner = np.linspace(s[li - 1], s[li], len(pts) + 2)[1:-1]
        rows += list(zip(inner[::-1], pts[::-1]))
        j = i
    rows.append((s[0], chain[0].q[0]))
    rows.reverse()
    params = np.array([r[0] for r in rows])
    path = np.array([r[1] for r in rows])
    return densify(kin, path, params, targets)


def densify(kin: PandaKinematics, path: np.ndarray, params: np.ndarray, targets: np.ndarray, rounds: int = 8
            ) -> np.ndarray:
    """Corrected chord midpoints inserted until consecutive rows are at most ``WITNESS_GAP`` apart."""
    for _ in range(rounds):
        gaps = np.linalg.norm(np.diff(path, axis=0), axis=-1)
        if gaps.max(initial=0.0) <= WITNESS_GAP:
            break
        out_q, out_s = [path[0]], [params[0]]
        for k in range(len(path) - 1):
            if gaps[k] > WITNESS_GAP:
                sm = 0.5 * (params[k] + params[k + 1])
                mid = correct(kin, 0.5 * (path[k] + path[k + 1]), family_values(targets, np.array([sm]))[0])
                if mid is not None:
                    out_q.append(mid)
                    out_s.append(sm)
            out_q.append(path[k + 1])
            out_s.append(params[k + 1])
        path, params = np.array(out_q), np.array(out_s)
    return path


def self_motion_truth(target: np.ndarray, start: np.ndarray, goal: np.ndarray, free_fn,
                      kin: PandaKinematics | None = None) -> Verdict:
    """Feasibility of a self-motion from ``start`` to ``goal`` on the manifold of ``target (7,)``: the start's
    component traced (:func:`trace`), and one of the two ways along it to the sample nearest ``goal`` free at every
    sample and chord midpoint (corrected onto the target). Infeasible also when the goal is not on the start's
    component (no sample within ``2 STEP``). ``blocked_s`` is unused (``nan``); the witness ends exactly at ``goal``."""
    kin = kin or PandaKinematics()
    curve = trace(kin, start, target)
    i0 = int(np.argmin(np.linalg.norm(curve - start, axis=-1)))
    d = np.linalg.norm(curve - goal, axis=-1)
    i1 = int(np.argmin(d))
    if d[i1] > 2 * STEP:
        return Verdict(False, 1, math.nan, np.zeros((0, 7)), 1)
    closed = len(curve) > 2 and np.linalg.norm(curve[-1] - curve[0]) < 2 * STEP
    ways = [curve[i0:i1 + 1] if i1 >= i0 else curve[i1:i0 + 1][::-1]]
    if closed and i0 == 0:  # a closed trace starts at the start: the other way round the loop
        ways.append(np.concatenate((curve[:1], curve[:i1 - 1:-1])) if i1 > 0 else curve[:1])
    for way in ways:
        way = np.concatenate((start[None], way[1:-1], goal[None])) if len(way) > 1 else np.stack((start, goal))
        mids = [correct(kin, 0.5 * (a + b), target) for a, b in zip(way[:-1], way[1:])]
        if any(m is None for m in mids) or not bool(free_fn(way).all()) or not bool(free_fn(np.array(mids)).all()):
            continue
        return Verdict(True, -1, math.nan, densify(kin, way, np.zeros(len(way)), np.stack((target, target))), 1)
    return Verdict(False, 1, math.nan, np.zeros((0, 7)), 1)


GOAL_SEEDS = 200  # random configurations corrected onto the pose to find its manifold's components
ROUTE_STEP = 0.2  # the route search's extension step (rad)
ROUTE_CHECK = 0.02  # its collision checks along an edge (rad)
ROUTE_ITERATIONS = 4000


def manifold_components(kin: PandaKinematics, target: np.ndarray, rng: np.random.Generator,
                        seeds: int = GOAL_SEEDS) -> list[np.ndarray]:
    """Every component of the pose's manifold that ``seeds`` random configurations inside the limits reach by
    :func:`seek` then :func:`correct`, each traced whole (:func:`trace`)."""
    curves: list[np.ndarray] = []
    for _ in range(seeds):
        q = correct(kin, seek(kin, rng.uniform(kin.lower, kin.upper), target), target)
        if q is None or any(np.min(np.linalg.norm(c - q, axis=-1)) < 2 * STEP for c in curves):
            continue
        curves.append(trace(kin, q, target))
    return curves


def seek(kin: PandaKinematics, q: np.ndarray, target: np.ndarray, iters: int = 200, damping: float = 1e-2
         ) -> np.ndarray:
    """Damped least squares from ``q`` towards ``target``, clamped to the joint limits after every step (a start
    for :func:`correct` from far away)."""
    for _ in range(iters):
        r, J = kin.residual_jacobian(q, target)
        if float(np.linalg.norm(r)) <= 1e-6:
            break
        q = np.clip(q - J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), r), kin.lower, kin.upper)
    return q


def _edge_free(a: np.ndarray, b: np.ndarray, free_fn) -> bool:
    k = max(1, int(math.ceil(np.linalg.norm(b - a) / ROUTE_CHECK)))
    return bool(free_fn(a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a)).all())


def free_route(start: np.ndarray, goals: np.ndarray, free_fn, lower: np.ndarray, upper: np.ndarray,
               rng: np.random.Generator, iterations: int = ROUTE_ITERATIONS) -> np.ndarray | None:
    """A free joint-space path ``(P, 7)`` from ``start`` to one of ``goals (G, 7)`` (each free), or ``None``: the
    straight line to each goal, nearest first, then a bidirectional RRT (one tree from the start, one rooted at
    every goal; extension ``ROUTE_STEP``, edges checked every ``ROUTE_CHECK``; written here). ``None`` proves
    nothing: the search has a budget."""
    for g in goals[np.argsort(np.linalg.norm(goals - start, axis=-1))]:
        if _edge_free(start, g, free_fn):
            return np.stack((start, g))
    trees = [([start], [-1]), ([g for g in goals], [-1] * len(goals))]
    for it in range(iterations):
        grow, other = trees[it % 2], trees[1 - it % 2]
        x = rng.uniform(lower, upper)
        nodes = np.array(grow[0])
        i = int(np.argmin(np.linalg.norm(nodes - x, axis=-1)))
        d = x - nodes[i]
        new = nodes[i] + d * min(1.0, ROUTE_STEP / max(float(np.linalg.norm(d)), 1e-12))
        if not _edge_free(nodes[i], new, free_fn):
            continue
        grow[0].append(new)
        grow[1].append(i)
        others = np.array(other[0])
        j = int(np.argmin(np.linalg.norm(others - new, axis=-1)))
        if np.linalg.norm(others[j] - new) <= 2 * ROUTE_STEP and _edge_free(new, others[j], free_fn):
            halves = [_branch(grow, len(grow[0]) - 1), _branch(other, j)]
            from_start = halves if it % 2 == 0 else halves[::-1]
            return np.concatenate((from_start[0][::-1], from_start[1]))
    return None


def _branch(tree: tuple[list, list], i: int) -> np.ndarray:
    """The nodes from ``tree``'s node ``i`` back to its root."""
    out = []
    while i >= 0:
        out.append(tree[0][i])
        i = tree[1][i]
    return np.array(out)


def to_manifold_truth(target: np.ndarray, start: np.ndarray, free_fn, kin: PandaKinematics | None = None,
                      seed: int = 0) -> Verdict:
    """Whether a free route from ``start`` reaches a free configuration with the pose ``target (7,)``: the goals are
    the free samples of every component :func:`manifold_components` finds (none: infeasible at this resolution,
    ``blocked_layer`` 1), the route :func:`free_route`. A route not found within its budget gives ``feasible``
    False with ``blocked_layer`` 2 (unknown, not proven infeasible)."""
    kin = kin or PandaKinematics()
    rng = np.random.default_rng(seed)
    curves = manifold_components(kin, target, rng)
    q = np.concatenate(curves) if curves else np.zeros((0, 7))
    goals = q[np.asarray(free_fn(q), dtype=bool)] if len(q) else q
    if len(goals) == 0:
        return Verdict(False, 1, math.nan, np.zeros((0, 7)), len(curves))
    route = free_route(start, goals, free_fn, kin.lower, kin.upper, rng)
    if route is None:
        return Verdict(False, 2, math.nan, np.zeros((0, 7)), len(curves))
    return Verdict(True, -1, math.nan, route, len(curves))
