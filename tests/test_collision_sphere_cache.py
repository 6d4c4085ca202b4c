"""The disk cache of fitted sphere covers (collision/cache.py, issue 27): keyed by the mesh file's content, the
vertices, scale, tolerance and ``max_spheres``; read by a second build instead of fitting; a corrupt or foreign file
is fitted again with a warning."""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from _third_party import robot

from torch_manifold.collision import CollisionModel
from torch_manifold.collision import robot as robot_module
from torch_manifold.collision.cache import CACHE_ENV, cache_root, cover_key, cover_path, load_cover, store_cover
from torch_manifold.collision.spheres import SphereFit, fit_convex
from torch_manifold.collision.urdf_geometry import collision_shapes
from torch_manifold.errors import ManifoldWarning

URDF = """<robot name="blob">
  <link name="base"><collision><geometry><mesh filename="blob.stl" scale="1 1 2"/></geometry></collision></link>
  <link name="l1"><collision><origin xyz="0 0 0.4"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache folder, this process's covers forgotten, and every fit counted."""
    folder = tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, str(folder))
    monkeypatch.setattr(robot_module, "_MESH_FITS", {})
    calls: list[tuple] = []

    def counted(vertices, tol, max_spheres=64, support=None):
        calls.append((len(vertices), tol, max_spheres))
        return fit_convex(vertices, tol, max_spheres, support)

    monkeypatch.setattr(robot_module, "fit_convex", counted)
    return folder, calls


def _blob(folder: Path, subdivisions: int = 2, stretch: float = 1.0) -> Path:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.1)
    mesh.vertices[:, 0] *= stretch
    mesh.vertices[:, 1] += 0.02 * np.sin(7 * mesh.vertices[:, 2] / 0.1)  # not a sphere: a few spheres to fit
    mesh.export(folder / "blob.stl")
    (folder / "blob.urdf").write_text(URDF)
    return folder / "blob.urdf"


def _mesh_shape(urdf: Path):
    (shape,) = collision_shapes(urdf.read_text(), urdf.parent, None, ["base"])["base"]
    assert shape.kind == "mesh"
    return shape


def _forget(monkeypatch) -> None:
    monkeypatch.setattr(robot_module, "_MESH_FITS", {})  # a new process: nothing in memory


def test_the_conftest_points_the_whole_cache_at_a_temporary_folder():
    root = cache_root()
    assert os.environ[CACHE_ENV] and root == Path(os.environ[CACHE_ENV]) and Path.home() not in root.parents
    assert cover_path("ab" * 32).parent == root / "spheres"


def test_the_cache_root_falls_back_to_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.delenv(CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_root() == tmp_path / "torch_manifold"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_root() == Path.home() / ".cache" / "torch_manifold"


def test_a_second_build_reads_the_cover_and_equals_a_fresh_fit(cache, tmp_path, monkeypatch):
    folder, calls = cache
    urdf = _blob(tmp_path)
    first = CollisionModel.from_urdf(urdf, end_link="l1", max_overshoot=0.01, srdf=None)
    assert len(calls) == 1 and len(list((folder / "spheres").glob("*.npz"))) == 1
    _forget(monkeypatch)
    second = CollisionModel.from_urdf(urdf, end_link="l1", max_overshoot=0.01, srdf=None)
    assert len(calls) == 1  # read, not fitted
    q = torch.tensor([[0.3]], dtype=torch.float64)
    assert np.array_equal(first.radii.numpy(), second.radii.numpy())
    assert torch.equal(first.sphere_centres(q), second.sphere_centres(q))
    shape = _mesh_shape(urdf)
    fresh = fit_convex(shape.vertices, 0.01, 64)
    cached = load_cover(cover_key(shape.path, shape.scale, shape.vertices, 0.01, 64))
    assert cached is not None and len(fresh) > 1
    assert np.array_equal(cached.centres, fresh.centres) and np.array_equal(cached.radii, fresh.radii)
    assert cached.overshoot == fresh.overshoot and second.overshoot == first.overshoot


def test_a_changed_mesh_tolerance_or_max_spheres_misses(cache, tmp_path, monkeypatch):
    folder, calls = cache
    urdf = _blob(tmp_path)
    shape = _mesh_shape(urdf)
    robot_module.fit_shape(shape, 0.01, 64)
    for tol, max_spheres in ((0.01, 64), (0.02, 64), (0.01, 32)):
        _forget(monkeypatch)
        robot_module.fit_shape(shape, tol, max_spheres)
    assert len(calls) == 3  # the first again is read; the other tolerance and max_spheres are fitted
    _blob(tmp_path, stretch=1.3)  # the same file name, other content
    _forget(monkeypatch)
    changed = _mesh_shape(urdf)
    robot_module.fit_shape(changed, 0.01, 64)
    assert len(calls) == 4 and len(list((folder / "spheres").glob("*.npz"))) == 4
    key = cover_key(shape.path, shape.scale, shape.vertices, 0.01, 64)
    assert key != cover_key(changed.path, changed.scale, changed.vertices, 0.01, 64)
    assert key != cover_key(shape.path, np.array([1.0, 1.0, 2.5]), shape.vertices, 0.01, 64)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign"])
def test_a_corrupt_or_foreign_cache_file_is_refitted_with_a_warning(cache, tmp_path, monkeypatch, damage):
    folder, calls = cache
    shape = _mesh_shape(_blob(tmp_path))
    good = robot_module.fit_shape(shape, 0.01, 64)
    key = cover_key(shape.path, shape.scale, shape.vertices, 0.01, 64)
    path = cover_path(key)
    if damage == "garbage":
        path.write_bytes(b"not a cover")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    else:  # a whole cover stored under another key, copied over this one
        store_cover("0" * 64, SphereFit(np.zeros((1, 3)), np.ones(1), 0.0))
        path.write_bytes(cover_path("0" * 64).read_bytes())
    _forget(monkeypatch)
    with pytest.warns(ManifoldWarning, match="unreadable or foreign"):
        again = robot_module.fit_shape(shape, 0.01, 64)
    assert len(calls) == 2 and np.array_equal(again.centres, good.centres) and np.array_equal(again.radii, good.radii)
    _forget(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ManifoldWarning)
        robot_module.fit_shape(shape, 0.01, 64)  # the refit was written over it
    assert len(calls) == 2


def test_an_unwritable_cache_folder_still_builds(cache, tmp_path, monkeypatch, caplog):
    _, calls = cache
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_ENV, str(blocker))  # its spheres/ folder cannot be made
    shape = _mesh_shape(_blob(tmp_path))
    fit = robot_module.fit_shape(shape, 0.01, 64)
    assert len(calls) == 1 and len(fit) > 1 and "cannot write the sphere cover cache" in caplog.text


def test_a_third_party_robot_built_again_fits_nothing(cache, monkeypatch):
    _, calls = cache
    r = robot("xarm7")
    kwargs = {"end_link": r.end, "base_link": r.base, "max_overshoot": 0.1, "max_spheres": 8}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ManifoldWarning)
        first = CollisionModel.from_urdf(r.urdf_path, **kwargs)
        fitted = len(calls)
        _forget(monkeypatch)
        second = CollisionModel.from_urdf(r.urdf_path, **kwargs)
    assert fitted >= 7 and len(calls) == fitted
    assert np.array_equal(first.radii.numpy(), second.radii.numpy()) and first.overshoot == second.overshoot
