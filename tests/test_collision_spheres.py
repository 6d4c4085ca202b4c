"""Sphere covers: they CONTAIN the shape, and their stated overshoot bounds how far they reach past it.

Independent references: points sampled inside/on each shape (analytic, or trimesh for a mesh hull) must lie
in some ball; points sampled on the ball surfaces must be within the stated overshoot of the shape, by the
analytic SDF or trimesh's exact point-mesh distance.
"""
import math

import numpy as np
import pytest
import trimesh

from torch_manifold.collision.spheres import (
    ball_overshoot,
    fibonacci_directions,
    fit_box,
    fit_capsule,
    fit_convex,
    fit_cylinder,
    fit_sphere,
    support_box,
)

RNG = np.random.default_rng(0)


def _box_sdf(x, h):
    e = np.abs(x) - h
    return np.linalg.norm(np.maximum(e, 0), axis=1) + np.minimum(e.max(1), 0)


def _cylinder_sdf(x, r, L):
    d = np.stack((np.hypot(x[:, 0], x[:, 1]) - r, np.abs(x[:, 2]) - L / 2), 1)
    return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(1), 0)


def _capsule_sdf(x, r, L):
    z = np.clip(x[:, 2], -L / 2, L / 2)
    return np.linalg.norm(x - np.stack((0 * z, 0 * z, z), 1), axis=1) - r


def _inside_some_ball(points, fit):
    d = np.linalg.norm(points[:, None] - fit.centres[None], axis=-1) - fit.radii[None]
    return d.min(1)


def _ball_surface_points(fit, n=1500):
    U = fibonacci_directions(n)
    return (fit.centres[:, None] + fit.radii[:, None, None] * U[None]).reshape(-1, 3)


def _check(fit, sdf, inside_points, tol):
    assert _inside_some_ball(inside_points, fit).max() <= 1e-9  # conservative: the union contains the shape
    over = sdf(_ball_surface_points(fit)).max()
    assert over <= fit.overshoot + 1e-6  # the stated bound holds ...
    assert over >= 0.9 * fit.overshoot  # ... and is tight, not vacuous
    assert fit.overshoot <= tol + 1e-9


def _box_points(h, n=4000):
    inner = (RNG.random((n, 3)) * 2 - 1) * h
    corners = np.array(np.meshgrid(*[[-v, v] for v in h], indexing="ij")).reshape(3, -1).T
    face = inner.copy()
    face[: n // 2, 0] = np.sign(face[: n // 2, 0]) * h[0]
    return np.concatenate((inner, face, corners))


def _cylinder_points(r, L, n=4000):
    t, rho = RNG.random(n) * 2 * math.pi, np.sqrt(RNG.random(n)) * r
    rho[: n // 2] = r  # the mantle
    z = (RNG.random(n) * 2 - 1) * L / 2
    z[::3] = np.sign(z[::3]) * L / 2  # the end faces and their rims
    return np.stack((rho * np.cos(t), rho * np.sin(t), z), 1)


@pytest.mark.parametrize("half, tol", [((0.03, 0.1, 0.03), 0.03), ((0.01, 0.01, 0.025), 0.02),
                                       ((0.2, 0.15, 0.01), 0.02)])
def test_box_cover(half, tol):
    h = np.array(half)
    fit = fit_box(h, tol)
    _check(fit, lambda x: _box_sdf(x, h), _box_points(h), tol)


@pytest.mark.parametrize("r, L, tol", [(0.06, 0.2, 0.03), (0.07, 0.2, 0.03), (0.05, 0.1, 0.03), (0.055, 0.22, 0.025)])
def test_cylinder_cover_on_axis(r, L, tol):
    fit = fit_cylinder(r, L, tol)
    assert np.allclose(fit.centres[:, :2], 0) and len(fit) <= 3
    assert fit.overshoot >= (math.sqrt(2) - 1) * r - 1e-9  # the floor of any on-axis cover
    _check(fit, lambda x: _cylinder_sdf(x, r, L), _cylinder_points(r, L), tol)


def test_cylinder_below_the_axis_floor_is_still_contained():
    r, L, tol = 0.055, 0.1, 0.02  # below (sqrt 2 - 1) r = 0.0228 the cover needs off-axis balls
    fit = fit_cylinder(r, L, tol, max_spheres=20)
    assert len(fit) > 3 and fit.overshoot <= tol
    _check(fit, lambda x: _cylinder_sdf(x, r, L), _cylinder_points(r, L), tol)
    short = fit_cylinder(0.05, 0.1, 0.019, max_spheres=8)  # out of reach: the best axis cover, not a worse split
    assert len(short) == 1 and abs(short.overshoot - (math.sqrt(2) - 1) * 0.05) < 1e-6


@pytest.mark.parametrize("r, L, tol", [(0.04, 0.3, 0.01), (0.05, 0.0, 0.01)])
def test_capsule_and_sphere_covers(r, L, tol):
    fit = fit_capsule(r, L, tol)
    z = (RNG.random(3000) * 2 - 1) * L / 2
    u = fibonacci_directions(3000) * (np.sqrt(RNG.random(3000))[:, None] ** 0 * r)
    pts = u + np.stack((0 * z, 0 * z, z), 1)
    _check(fit, lambda x: _capsule_sdf(x, r, L), pts, tol)
    ball = fit_sphere(r)
    assert ball.overshoot == 0.0 and np.allclose(ball.radii, r)


def test_convex_hull_cover_against_trimesh():
    mesh = trimesh.creation.cylinder(radius=0.05, height=0.25, sections=12)
    mesh.vertices[:, 0] *= 1.6  # an elliptic prism, off the axes
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 1, 0]))
    hull = mesh.convex_hull
    fit = fit_convex(hull.vertices, 0.03)
    pts = np.concatenate((hull.vertices, trimesh.sample.sample_surface(hull, 3000, seed=1)[0],
                          trimesh.sample.volume_mesh(hull, 3000)))
    assert _inside_some_ball(pts, fit).max() <= 1e-9
    surf = _ball_surface_points(fit, 400)
    dist = -trimesh.proximity.signed_distance(hull, surf)  # > 0 outside
    assert dist.max() <= fit.overshoot + 1e-6 and dist.max() >= 0.8 * fit.overshoot
    assert fit.overshoot <= 0.03


def test_overshoot_formula_on_a_cube_ball():
    # ball circumscribing the cube [-1, 1]^3: the farthest ball points lie on the face normals, sqrt(3) - 1 out
    got = ball_overshoot(np.zeros((1, 3)), np.array([math.sqrt(3)]), support_box(np.ones(3)))
    assert abs(got[0] - (math.sqrt(3) - 1)) < 2e-6
