"""Collision elements of a URDF: primitives and meshes per link, in float64, with mesh files found on disk.

Read straight from the XML (so ``<capsule radius= length=>`` and ``<drake:capsule>`` work as well as
``box``, ``cylinder``, ``sphere`` and ``mesh``). Each element becomes a :class:`CollisionShape` in its
link's frame (``origin`` is the element's ``<origin xyz rpy>``, rpy as URDF fixed-axis ``Rz Ry Rx``).

Mesh file names are resolved like ROS / yourdfpy do (:func:`resolve_mesh_path`): ``package://pkg/rest``
is searched in ``package_dirs``, in every folder above the URDF file (a folder named ``pkg``, or one
holding ``pkg/``), in ``ROS_PACKAGE_PATH``, and finally as ``rest`` below any folder above the URDF;
``file://`` and absolute paths are used as they are; relative paths are relative to the URDF file.
A mesh is loaded with trimesh, scaled by its ``scale`` attribute and kept as its convex hull's vertices
(a sphere cover of the hull also covers the mesh; Drake also checks meshes by their convex hull).
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import numpy as np

from .errors import CollisionError

PackageDirs = Union[Mapping[str, Union[str, os.PathLike]], Sequence[Union[str, os.PathLike]], None]


@dataclass
class CollisionShape:
    """One collision element: ``kind`` in ``box, cylinder, sphere, capsule, mesh``, pose ``origin (4, 4)``
    in the link frame, and its size: ``half (3,)`` (box), ``radius``/``length`` (cylinder, capsule,
    sphere), or hull ``vertices (V, 3)`` in the shape frame with the mesh ``path`` (mesh)."""

    link: str
    kind: str
    origin: np.ndarray
    half: np.ndarray | None = None
    radius: float = 0.0
    length: float = 0.0
    vertices: np.ndarray | None = None
    path: Path | None = None
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))


def rpy_matrix(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    """URDF rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` of ``rpy = (roll, pitch, yaw)`` -> ``(3, 3)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _floats(text: str | None, count: int, default: Sequence[float], what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=np.float64)
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        raise CollisionError(f"{what}: expected {count} numbers, got {text!r}") from None
    if values.shape != (count,) or not np.isfinite(values).all():
        raise CollisionError(f"{what}: expected {count} finite numbers, got {text!r}")
    return values


def origin_matrix(el: ET.Element | None, what: str) -> np.ndarray:
    """The ``(4, 4)`` transform of an ``<origin xyz= rpy=>`` element (identity when absent)."""
    T = np.eye(4)
    if el is not None:
        T[:3, :3] = rpy_matrix(_floats(el.get("rpy"), 3, (0, 0, 0), f"{what} origin rpy"))
        T[:3, 3] = _floats(el.get("xyz"), 3, (0, 0, 0), f"{what} origin xyz")
    return T


def _positive(el: ET.Element, attr: str, what: str) -> float:
    try:
        v = float(el.get(attr, "nan"))
    except ValueError:
        v = float("nan")
    if not (0.0 <= v < math.inf):
        raise CollisionError(f"{what}: {attr} must be a finite number >= 0, got {el.get(attr)!r}")
    return v


def _package_roots(package: str, urdf_dir: Path | None, package_dirs: PackageDirs) -> list[Path]:
    roots: list[Path] = []
    if isinstance(package_dirs, Mapping):
        if package in package_dirs:
            roots.append(Path(package_dirs[package]))
    elif package_dirs is not None:
        for d in package_dirs:
            roots += [Path(d) / package, Path(d)]
    if urdf_dir is not None:
        for d in (urdf_dir, *urdf_dir.parents):
            roots += [d] if d.name == package else []
            roots += [d / package]
    for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if d:
            roots += [Path(d) / package, Path(d)]
    return roots


def resolve_mesh_path(filename: str, urdf_dir: Path | None, package_dirs: PackageDirs = None) -> Path:
    """The file a URDF mesh ``filename`` names (see the module docstring); raises naming the places tried."""
    tried: list[Path] = []
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        tried = [root / rest for root in _package_roots(package, urdf_dir, package_dirs)]
        if urdf_dir is not None:  # yourdfpy's fallback: drop the package name, search upwards
            tried += [d / rest for d in (urdf_dir, *urdf_dir.parents)]
    elif filename.startswith("file://"):
        tried = [Path(filename[len("file://"):])]
    elif os.path.isabs(filename):
        tried = [Path(filename)]
    else:
        tried = [(urdf_dir or Path.cwd()) / filename]
    for path in tried:
        if path.is_file():
            return path
    hint = "" if urdf_dir is not None else " (the URDF was given as text: pass its folder or package_dirs=)"
    raise CollisionError(
        f"mesh {filename!r} not found{hint}; tried {[str(p) for p in tried[:6]]}"
        f"{' ...' if len(tried) > 6 else ''}; pass package_dirs={{'pkg': '/path/to/pkg'}}"
    )


def load_hull_vertices(path: Path, scale: np.ndarray) -> np.ndarray:
    """Vertices ``(V, 3)`` of the convex hull of the (scaled) mesh in ``path``."""
    import trimesh

    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise CollisionError(f"cannot read mesh {str(path)!r}: {err}") from None
    V = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64) * scale
    if len(V) == 0:
        raise CollisionError(f"mesh {str(path)!r} has no vertices")
    try:
        from scipy.spatial import ConvexHull

        return V[ConvexHull(V).vertices]
    except ImportError as err:
        raise CollisionError("mesh collision geometry needs scipy (pip install scipy)") from err
    except Exception:  # flat mesh: every vertex
        return np.unique(V, axis=0)


def _shape(link: str, el: ET.Element, urdf_dir: Path | None, package_dirs: PackageDirs) -> CollisionShape | None:
    what = f"link {link!r} collision"
    geom = el.find("geometry")
    if geom is None or len(geom) == 0:
        return None
    g = geom[0]
    tag = g.tag.rsplit("}", 1)[-1].rsplit(":", 1)[-1]
    origin = origin_matrix(el.find("origin"), what)
    if tag == "box":
        size = _floats(g.get("size"), 3, (), f"{what} box size")
        if (size < 0).any():
            raise CollisionError(f"{what}: box size must be >= 0, got {size.tolist()}")
        return CollisionShape(link, "box", origin, half=size / 2)
    if tag in ("cylinder", "capsule"):
        radius, length = _positive(g, "radius", what), _positive(g, "length", what)
        return CollisionShape(link, tag, origin, radius=radius, length=length)
    if tag == "sphere":
        return CollisionShape(link, "sphere", origin, radius=_positive(g, "radius", what))
    if tag == "mesh":
        name = g.get("filename")
        if not name:
            raise CollisionError(f"{what}: mesh without a filename")
        scale = _floats(g.get("scale"), 3, (1, 1, 1), f"{what} mesh scale")
        path = resolve_mesh_path(name, urdf_dir, package_dirs)
        return CollisionShape(link, "mesh", origin, vertices=load_hull_vertices(path, scale), path=path, scale=scale)
    raise CollisionError(f"{what}: unsupported geometry <{tag}>; supported: box, cylinder, sphere, capsule, mesh")


def collision_shapes(text: str, urdf_dir: Path | None, package_dirs: PackageDirs = None,
                     links: Sequence[str] | None = None) -> dict[str, list[CollisionShape]]:
    """``{link name: [CollisionShape, ...]}`` for every link (or those in ``links``) of URDF ``text``."""
    root = ET.fromstring(text)
    wanted = None if links is None else set(links)
    out: dict[str, list[CollisionShape]] = {}
    for link_el in root.findall("link"):
        name = link_el.get("name", "")
        if wanted is not None and name not in wanted:
            continue
        shapes = [_shape(name, el, urdf_dir, package_dirs) for el in link_el.findall("collision")]
        out[name] = [s for s in shapes if s is not None]
    return out


__all__ = ["CollisionShape", "collision_shapes", "resolve_mesh_path", "rpy_matrix", "origin_matrix",
           "load_hull_vertices"]
