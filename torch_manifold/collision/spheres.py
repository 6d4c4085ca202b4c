"""Conservative sphere covers of collision shapes, with a computed bound on their overshoot.

Every fit returns balls whose union CONTAINS the shape (each ball encloses one piece of it exactly,
so "free by the spheres" implies "free"), and the **overshoot** ``delta``: the largest distance from
any point of the union to the true shape, ``sup_{x in union} dist(x, shape)``. For a ball ``B(c, R)``
and a convex shape ``K`` with support function ``h_K(u) = max_{y in K} u . y``, that distance is
``max_{|u| = 1} (u . c + R - h_K(u))`` (the smallest ``e`` with ``B`` inside ``K + e B_1``); it is
maximised over the unit sphere by a 2048-direction Fibonacci grid (plus the axes) refined by local
search (to about 1e-6 m; in closed form, ``R - min(r, L/2 - |z|)``, for balls on a cylinder's axis).
Consequences: a sphere model's distance to an obstacle is at most ``delta`` below the true one, and at
most ``2 delta`` below for a pair of robot links.

Layouts (shape frames as in URDF: cylinders and capsules along z, centred):

* sphere: itself (``delta = 0``);
* capsule ``(r, L)``: balls of radius ``R = sqrt(r^2 + (s/2)^2) <= r + tol`` every ``s`` along the
  segment, end points included (``delta = R - r``);
* box ``(half extents h)``: an ``n1 x n2 x n3`` grid of cells, one circumscribed ball per cell
  (``delta <= |h / n| - min(h / n)``), the fewest cells that meet ``tol``;
* cylinder ``(r, L)``: balls on the axis, two end balls at depth ``w`` from the faces (radius
  ``sqrt(r^2 + w^2)``: they hold the face discs) and evenly spaced interior balls; the fewest balls
  that meet ``tol``, the best ``w``. On the axis ``delta >= (sqrt 2 - 1) r``; below that the cylinder
  goes to the convex fitter as a circumscribed 48-gon prism (measured against the true cylinder);
* convex vertex set (a mesh's convex hull, which is also what Drake checks for meshes): recursive
  splitting of the worst piece at the middle of its longest side, one enclosing ball per piece
  (the pieces are clipped exactly, so the balls hold the whole hull), until ``delta <= tol`` or
  ``max_spheres``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import CollisionError

Support = Callable[[np.ndarray], np.ndarray]  # unit directions (N, 3) -> support values (N,)


@dataclass(frozen=True)
class SphereFit:
    """Balls ``centres (m, 3)``, ``radii (m,)`` in the shape frame and their ``overshoot`` (m, see the module)."""

    centres: np.ndarray
    radii: np.ndarray
    overshoot: float

    def __len__(self) -> int:
        return len(self.radii)


# ------------------------------------------------------------------------------ support functions
def support_box(half: np.ndarray) -> Support:
    h = np.asarray(half, dtype=np.float64)
    return lambda U: np.abs(U) @ h


def support_cylinder(radius: float, half_length: float) -> Support:
    return lambda U: radius * np.hypot(U[:, 0], U[:, 1]) + half_length * np.abs(U[:, 2])


def support_capsule(radius: float, half_length: float) -> Support:
    return lambda U: radius + half_length * np.abs(U[:, 2])


def support_points(vertices: np.ndarray) -> Support:
    V = np.asarray(vertices, dtype=np.float64)
    return lambda U: (U @ V.T).max(1)


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors ``(n, 3)``."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5**0.5) * i
    s = np.sqrt(1 - z * z)
    return np.stack((s * np.cos(phi), s * np.sin(phi), z), 1)


def direction_grid(support: Support, n: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Fibonacci directions plus the six axis directions (where box and cylinder supports have their
    kinks) ``(n + 6, 3)``, and the shape's support values on them (reused for every ball of a shape)."""
    U = np.concatenate((fibonacci_directions(n), np.eye(3), -np.eye(3)))
    return U, support(U)


def ball_overshoot(centres: np.ndarray, radii: np.ndarray, support: Support, n: int = 2048,
                   rounds: int = 30, starts: int = 3, grid: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Per ball ``(m,)``: ``max_u (u . c + R - h_K(u))``, clamped at 0 (see the module docstring).

    ``grid``: :func:`direction_grid` of the same ``support`` (saves its evaluation when many balls share a shape).
    """
    c, R = np.asarray(centres, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64).reshape(-1)
    m = len(R)
    if m == 0:
        return np.zeros(0)
    U, hU = grid if grid is not None else direction_grid(support, n)
    gap = c @ U.T + R[:, None] - hU[None]  # (m, n)
    best = np.argsort(-gap, axis=1)[:, :starts]
    u = U[best]  # (m, starts, 3)
    val = np.take_along_axis(gap, best, 1)
    rng = np.random.default_rng(0)
    step = math.sqrt(4 * math.pi / len(U))
    for _ in range(rounds):
        noise = rng.standard_normal((m, starts, 24, 3)) * step
        cand = np.concatenate((u[:, :, None], u[:, :, None] + noise), 2)
        cand /= np.linalg.norm(cand, axis=-1, keepdims=True)
        flat = cand.reshape(-1, 3)
        g = (cand * c[:, None, None]).sum(-1) + R[:, None, None] - support(flat).reshape(m, starts, -1)
        k = g.argmax(-1)
        u = np.take_along_axis(cand, k[..., None, None].repeat(3, -1), 2)[:, :, 0]
        val = np.take_along_axis(g, k[..., None], 2)[..., 0]
        step *= 0.6
    return np.maximum(np.maximum(val.max(1), gap.max(1)), 0.0) + 1e-6


# ------------------------------------------------------------------------------ primitives
def fit_sphere(radius: float) -> SphereFit:
    return SphereFit(np.zeros((1, 3)), np.array([float(radius)]), 0.0)


def fit_capsule(radius: float, length: float, tol: float) -> SphereFit:
    """Capsule along z (segment ``[-L/2, L/2]``), see the module docstring."""
    r, L = float(radius), float(length)
    if L <= 0:
        return fit_sphere(r)
    s_max = 2 * math.sqrt((r + tol) ** 2 - r * r)
    m = int(math.ceil(L / s_max - 1e-12)) + 1
    s = L / (m - 1)
    R = math.sqrt(r * r + s * s / 4) * (1 + 1e-12)
    z = np.linspace(-L / 2, L / 2, m)
    return SphereFit(np.stack((0 * z, 0 * z, z), 1), np.full(m, R), R - r)


def fit_box(half: np.ndarray, tol: float) -> SphereFit:
    """Box of half extents ``half (3,)``: the fewest grid cells whose circumscribed balls meet ``tol``."""
    h = np.asarray(half, dtype=np.float64)
    nmax = np.minimum(np.ceil(h / (0.5 * tol)).astype(int) + 1, 40)
    grids = np.stack(np.meshgrid(*[np.arange(1, k + 1) for k in nmax], indexing="ij"), -1).reshape(-1, 3)
    cell = h / grids
    estimate = np.linalg.norm(cell, axis=1) - cell.min(1)
    order = np.lexsort((estimate, grids.prod(1)))
    support = support_box(h)
    grid = direction_grid(support)
    for idx in order:
        if estimate[idx] > tol:
            continue
        n = grids[idx]
        axes = [(-h[i] + (2 * np.arange(n[i]) + 1) * h[i] / n[i]) for i in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        radii = np.full(len(centres), np.linalg.norm(h / n) * (1 + 1e-12))
        delta = float(ball_overshoot(centres, radii, support, grid=grid).max())
        if delta <= tol + 1e-9:
            return SphereFit(centres, radii, delta)
    raise CollisionError(f"cannot cover the box {h.tolist()} within max_overshoot={tol} (more than 40 cells a side)")


def _axis_overshoot(z: np.ndarray, R: np.ndarray, radius: float, half: float) -> np.ndarray:
    """Exact overshoot ``(..., m)`` of balls on the axis of a cylinder (``z, R: (..., m)``, ``|z| <= half``).

    The support gap ``z cos t + R - r sin t - half |cos t|`` is ``A cos t + B sin t + R`` on each half of
    ``[0, pi]`` with ``A, B <= 0``, so its maximum is at ``t = 0, pi/2`` or ``pi``: ``R - min(r, half - |z|)``.
    """
    return np.maximum(R - np.minimum(radius, half - np.abs(z)), 0.0) + 1e-9


def _axis_layout(m: int, w_end: np.ndarray, radius: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``z (W, m)`` and radii ``(W, m)`` of ``m`` axis balls for each end depth in ``w_end (W,)``."""
    half = length / 2
    if m == 1:
        w = np.full((len(w_end), 1), half)
        return np.zeros_like(w), np.sqrt(radius**2 + w**2)
    ze = half - w_end
    zs = [-ze, ze]
    ws = [w_end, w_end]
    if m > 2:
        gap = np.maximum(length - 4 * w_end, 0.0)  # interior stretch [-(half - 2 w_e), half - 2 w_e]
        wi = gap / (2 * (m - 2))
        for i in range(m - 2):
            zs.append(-gap / 2 + (2 * i + 1) * wi)
            ws.append(wi)
    Z, W = np.stack(zs, 1), np.stack(ws, 1)
    return Z, np.sqrt(radius**2 + W**2) * (1 + 1e-12)


def fit_cylinder(radius: float, length: float, tol: float, max_spheres: int = 64) -> SphereFit:
    """Cylinder along z, see the module docstring (axis balls, else the convex fitter on a prism)."""
    r, L = float(radius), float(length)
    best: SphereFit | None = None
    for m in range(1, max_spheres + 1):
        if m == 1:
            w = np.array([L / 2])
        elif m == 2:
            w = np.linspace(L / 4, L / 2, 200)
        else:
            w = np.linspace(L / 4 / 200, L / 4, 200)
        Z, Rad = _axis_layout(m, w, r, L)
        delta = _axis_overshoot(Z, Rad, r, L / 2).max(1)
        k = int(delta.argmin())
        fit = SphereFit(np.stack((0 * Z[k], 0 * Z[k], Z[k]), 1), Rad[k], float(delta[k]))
        if delta[k] <= tol:
            return fit
        if best is None or fit.overshoot < best.overshoot - 1e-9:
            best = fit
        if m >= 3 and L / (m - 2) < 0.5 * tol:  # interior balls are already thin: more will not help
            break
    sides = 48
    ang = 2 * math.pi * np.arange(sides) / sides
    rho = r / math.cos(math.pi / sides)  # circumscribed polygon: the prism contains the cylinder
    ring = np.stack((rho * np.cos(ang), rho * np.sin(ang)), 1)
    V = np.concatenate([np.c_[ring, np.full(sides, z)] for z in (-L / 2, L / 2)])
    split = fit_convex(V, tol, max_spheres, support=support_cylinder(r, L / 2))
    return split if best is None or split.overshoot <= tol or split.overshoot < best.overshoot else best


# ------------------------------------------------------------------------------ convex sets
def _hull(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Extreme points of ``P`` and the edges ``(E, 2)`` of a triangulation of their hull (2-D/1-D when flat)."""
    P = np.unique(np.round(P, 12), axis=0)
    try:
        from scipy.spatial import ConvexHull, QhullError
    except ImportError as err:
        raise CollisionError("mesh collision geometry needs scipy (pip install scipy)") from err
    mean = P.mean(0)
    _, sv, vt = np.linalg.svd(P - mean, full_matrices=False)
    rank = int((sv > 1e-9 * max(float(sv[0]) if len(sv) else 0.0, 1e-30)).sum()) if len(P) > 1 else 0
    if rank == 3 and len(P) >= 4:
        try:
            hull = ConvexHull(P)
            simp = hull.simplices
            edges = np.concatenate((simp[:, [0, 1]], simp[:, [1, 2]], simp[:, [0, 2]]))
            return _compact(P, edges)
        except (QhullError, ValueError):
            rank = 2
    if rank == 2 and len(P) >= 3:  # flat piece: its 2-D hull in its own plane
        try:
            hull = ConvexHull((P - mean) @ vt[:2].T)
            return _compact(P, hull.simplices)
        except (QhullError, ValueError):
            pass
    if rank >= 1:  # a segment: its two ends
        t = (P - mean) @ vt[0]
        ends = P[[int(t.argmin()), int(t.argmax())]]
        return ends, np.array([[0, 1]])
    return P[:1], np.zeros((0, 2), dtype=int)


def _compact(P: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points ``edges`` touch, with the edges renumbered (unique, sorted)."""
    used = np.unique(edges)
    index = np.full(len(P), -1)
    index[used] = np.arange(len(used))
    e = np.unique(np.sort(index[edges], 1), axis=0)
    return P[used], e


def _clip(P: np.ndarray, axis: int, value: float, below: bool) -> np.ndarray:
    """Points whose hull is ``conv(P)`` cut by the plane ``x[axis] = value``, keeping ``<=`` (``below``) or ``>=``.

    Exact: the cut polytope is the hull of the kept vertices and of the plane's crossings of the hull's
    edges (diagonals of a triangulated facet add points inside the facet, which changes nothing); a flat
    piece uses the edges of its 2-D hull.
    """
    V, edges = _hull(P)
    x = V[:, axis] - value
    keep = x <= 0 if below else x >= 0
    if keep.all():
        return V
    a, b = edges[:, 0], edges[:, 1]
    crossing = keep[a] != keep[b]
    a, b = a[crossing], b[crossing]
    t = (x[a] / (x[a] - x[b]))[:, None]
    cross = V[a] + t * (V[b] - V[a])
    cross[:, axis] = value
    return np.concatenate((V[keep], cross))


def _enclosing_ball(P: np.ndarray) -> tuple[np.ndarray, float]:
    """A small ball holding every point of ``P`` (Badoiu-Clarkson from the box centre; radius exact for its centre)."""
    c = (P.min(0) + P.max(0)) / 2
    best_c, best_r = c, float(np.linalg.norm(P - c, axis=1).max())
    for i in range(1, 60):
        far = P[np.linalg.norm(P - c, axis=1).argmax()]
        c = c + (far - c) / (i + 1)
        r = float(np.linalg.norm(P - c, axis=1).max())
        if r < best_r:
            best_c, best_r = c.copy(), r
    return best_c, best_r * (1 + 1e-12) + 1e-12


def _fast_gap(c: np.ndarray, R: float, support: Support, U: np.ndarray, hU: np.ndarray) -> float:
    return float((U @ c + R - hU).max())


def _best_ball(P: np.ndarray, support: Support, U: np.ndarray, hU: np.ndarray,
               grid: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, float, float]:
    """The ball holding piece ``P`` whose overshoot over the shape is smallest: a pattern search over its centre
    from the smallest enclosing ball (the radius is always the exact farthest-point distance, so the ball holds
    ``P`` whatever the centre). Returns centre, radius and the exact overshoot."""
    c, _ = _enclosing_ball(P)

    def cost(x: np.ndarray) -> float:
        return _fast_gap(x, float(np.linalg.norm(P - x, axis=1).max()), support, U, hU)

    best = cost(c)
    step = 0.25 * float((P.max(0) - P.min(0)).max()) + 1e-9
    moves = np.concatenate((np.eye(3), -np.eye(3)))
    for _ in range(40):
        trial = c + step * moves
        costs = [cost(x) for x in trial]
        k = int(np.argmin(costs))
        if costs[k] < best - 1e-12:
            c, best = trial[k], costs[k]
        else:
            step *= 0.5
            if step < 1e-5:
                break
    R = float(np.linalg.norm(P - c, axis=1).max()) * (1 + 1e-12) + 1e-12
    return c, R, float(ball_overshoot(c[None], np.array([R]), support, grid=grid)[0])


def _split(P: np.ndarray, support: Support, U: np.ndarray, hU: np.ndarray,
           grid: tuple[np.ndarray, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Cut piece ``P`` in two at the middle of the axis that leaves the smaller worst overshoot."""
    lo, hi = P.min(0), P.max(0)
    best: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    best_score = math.inf
    for axis in np.argsort(lo - hi):  # longest side first: it wins ties
        if hi[axis] - lo[axis] < 1e-9:
            continue
        mid = float((lo[axis] + hi[axis]) / 2)
        halves = []
        for below in (True, False):
            piece = _clip(P, int(axis), mid, below)
            c, r, delta = _best_ball(piece, support, U, hU, grid)
            halves.append((piece, c, r, delta))
        score = max(h[3] for h in halves)
        if score < best_score - 1e-9:
            best, best_score = halves, score
    return best


def fit_convex(vertices: np.ndarray, tol: float, max_spheres: int = 64, support: Support | None = None) -> SphereFit:
    """Cover ``conv(vertices (V, 3))`` by splitting it into pieces (see the module docstring).

    ``support`` is the shape the overshoot is measured against (default: the hull itself). Stops at
    ``max_spheres`` with the overshoot reached so far (the model logs it).
    """
    V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(V) == 0 or not np.isfinite(V).all():
        raise CollisionError("a convex collision shape needs finite vertices")
    mean = V.mean(0)
    _, _, vt = np.linalg.svd(V - mean, full_matrices=False)
    axes = vt.T if vt.shape == (3, 3) else np.eye(3)
    local = (V - mean) @ axes
    shape_support = support_points(local) if support is None else (lambda U: support(U @ axes.T) - U @ (axes.T @ mean))
    U, hU = direction_grid(shape_support, 512)
    grid = direction_grid(shape_support)
    P0 = _hull(local)[0]
    pieces = [(P0, *_best_ball(P0, shape_support, U, hU, grid))]
    while max(p[3] for p in pieces) > tol and len(pieces) < max_spheres:
        worst = int(np.argmax([p[3] for p in pieces]))
        halves = _split(pieces[worst][0], shape_support, U, hU, grid)
        if not halves:
            break
        pieces[worst:worst + 1] = halves
    centres = np.array([p[1] for p in pieces]) @ axes.T + mean
    return SphereFit(centres, np.array([p[2] for p in pieces]), float(max(p[3] for p in pieces)))


__all__ = ["SphereFit", "fit_sphere", "fit_capsule", "fit_box", "fit_cylinder", "fit_convex", "ball_overshoot",
           "support_box", "support_cylinder", "support_capsule", "support_points", "fibonacci_directions"]
