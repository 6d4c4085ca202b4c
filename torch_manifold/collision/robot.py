"""Which links a collision model carries, where they sit relative to the chain's joint frames, and their spheres.

Links: every link of the URDF subtree below the chain's ``base_link`` that has collision geometry: the
chain's own links, the gripper beyond ``end_link`` (hand, fingers, TCP) and anything mounted on a chain
link (or only the names in ``links=``). Joints of that subtree that are not joints of the chain are
**held** at ``joint_values[name]`` (a finite value inside the joint's URDF limits, else ``CollisionError``);
without an entry a joint that mimics another follows it
(``multiplier * value + offset``) and any other joint sits at 0 clipped into its limits (so the Panda's
fingers are closed, at their lower limit 0). A link without collision geometry is skipped and named in
``skipped`` (logged at debug level).

Poses: each link is rigid with one frame of :meth:`CompiledChain.joint_frames` (its *anchor*: the last
chain joint on its path from the base, or the base), so ``T_link(q) = F_anchor(q) C_link`` with a
constant ``C_link`` computed once from the URDF at ``q = 0`` (float64).

Spheres: each element's cover (:mod:`.spheres`); a mesh's is fitted once and kept in this process and on disk
(:mod:`.cache`, ``$TORCH_MANIFOLD_CACHE/spheres``), so a later process reads it instead of fitting again.

Self-collision pairs: two links are never checked when their relative pose is constant (same anchor:
one rigid body), when their rigid bodies are joined by one chain joint (adjacent), when an SRDF
``<disable_collisions>`` names them, or when ``allowed_collisions`` does.
"""
from __future__ import annotations

import copy
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .cache import cover_key, load_cover, store_cover
from .errors import CollisionError
from .spheres import SphereFit, fit_box, fit_capsule, fit_convex, fit_cylinder, fit_sphere
from .urdf_geometry import CollisionShape, PackageDirs, collision_shapes

logger = logging.getLogger(__name__)

_MOVING = ("revolute", "continuous", "prismatic")


@dataclass
class RobotSpheres:
    """The sphere model of a robot (numpy float64), as built by :func:`build_robot_spheres`.

    ``link_names (L)``, ``anchors (L,)`` joint-frame index of each link, ``offsets (L, 4, 4)`` anchor ->
    link frame, ``centres (S, 3)`` sphere centres in their link frames, ``radii (S,)``, ``sphere_link
    (S,)`` link index of each sphere, ``overshoot`` per link (m, see :mod:`.spheres`), ``shapes`` the
    collision elements per link, ``skipped`` links without geometry, ``held`` joint values used outside
    the chain, ``notes`` anything else worth knowing.
    """

    link_names: list[str]
    anchors: np.ndarray
    offsets: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    sphere_link: np.ndarray
    overshoot: dict[str, float]
    shapes: dict[str, list[CollisionShape]]
    skipped: list[str] = field(default_factory=list)
    held: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _motion(joint, value: float) -> np.ndarray:
    T = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64).copy()
    if joint.type == "fixed":
        return T
    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    M = np.eye(4)
    if joint.type == "prismatic":
        M[:3, 3] = axis * value
    else:
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        M[:3, :3] = np.eye(3) + np.sin(value) * K + (1 - np.cos(value)) * K @ K
    return T @ M


def _given_value(name: str, joint: Any, value: object) -> float:
    """``joint_values[name]`` as a float after checking it is a finite number inside the joint's URDF limits
    (a continuous joint has none), else :class:`CollisionError` naming the joint and its limits."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise CollisionError(f"joint_values[{name!r}] must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise CollisionError(f"joint_values[{name!r}] must be finite, got {value!r}")
    lim = getattr(joint, "limit", None)
    lo, hi = getattr(lim, "lower", None), getattr(lim, "upper", None)
    if joint.type != "continuous" and lo is not None and hi is not None and float(lo) < float(hi) \
            and not float(lo) <= v <= float(hi):
        raise CollisionError(f"joint_values[{name!r}] = {v} is outside the joint's limits "
                             f"[{float(lo)}, {float(hi)}] ({joint.type} joint in the URDF)")
    return v


def _held_values(joints: Mapping[str, object], chain_joints: set[str], given: Mapping[str, float]) -> dict[str, float]:
    """Values of the moving joints outside the chain (see the module docstring)."""
    for name in given:
        if name not in joints:
            raise CollisionError(f"joint_values names unknown joint {name!r}; joints: {sorted(joints)}")
        if name in chain_joints:
            raise CollisionError(f"joint_values: {name!r} is a joint of the chain, set it through q")
    out: dict[str, float] = {}

    def value(name: str, depth: int = 0) -> float:
        if name in out:
            return out[name]
        j = joints[name]
        if name in given:
            v = _given_value(name, j, given[name])
        elif j.mimic is not None and j.mimic.joint in joints and depth < len(joints):  # type: ignore[attr-defined]
            m = j.mimic  # type: ignore[attr-defined]
            mult = float(m.multiplier if m.multiplier is not None else 1.0)
            v = mult * value(m.joint, depth + 1) + float(m.offset or 0.0)
        else:
            lim = j.limit  # type: ignore[attr-defined]
            lo = getattr(lim, "lower", None) if j.type != "continuous" else None  # type: ignore[attr-defined]
            hi = getattr(lim, "upper", None) if j.type != "continuous" else None  # type: ignore[attr-defined]
            v = 0.0
            if lo is not None and hi is not None and float(lo) < float(hi):
                v = min(max(0.0, float(lo)), float(hi))
        out[name] = v
        return v

    for name, j in joints.items():
        if j.type in _MOVING and name not in chain_joints:  # type: ignore[attr-defined]
            value(name)
    return {k: v for k, v in out.items() if k not in chain_joints}


@lru_cache(maxsize=256)
def _fit_cached(kind: str, key: tuple, tol: float, max_spheres: int) -> SphereFit:
    if kind == "box":
        fit = fit_box(np.array(key), tol)
    elif kind == "cylinder":
        fit = fit_cylinder(key[0], key[1], tol, max_spheres)
    elif kind == "capsule":
        fit = fit_capsule(key[0], key[1], tol)
    elif kind == "sphere":
        fit = fit_sphere(key[0])
    else:
        raise CollisionError(f"no sphere fit for shape kind {kind!r}")
    if fit.overshoot > tol:
        logger.warning("%s %s: %d spheres reach an overshoot of %.4f m > max_overshoot %.4f m (raise max_spheres "
                       "or max_overshoot)", kind, key, len(fit), fit.overshoot, tol)
    return fit


def fit_shape(shape: CollisionShape, tol: float, max_spheres: int = 64) -> SphereFit:
    """Spheres of one collision element, in its LINK frame (see :mod:`.spheres`)."""
    if shape.kind == "mesh":
        assert shape.vertices is not None
        key = (str(shape.path), tuple(shape.scale.tolist()), float(tol), int(max_spheres))
        fit = _mesh_fit(key, shape.vertices, shape)
    elif shape.kind == "box":
        assert shape.half is not None
        fit = _fit_cached("box", tuple(float(v) for v in shape.half), float(tol), int(max_spheres))
    else:
        fit = _fit_cached(shape.kind, (float(shape.radius), float(shape.length)), float(tol), int(max_spheres))
    R, t = shape.origin[:3, :3], shape.origin[:3, 3]
    return SphereFit(fit.centres @ R.T + t, fit.radii.copy(), fit.overshoot)


_MESH_FITS: dict[tuple, SphereFit] = {}


def _mesh_fit(key: tuple, vertices: np.ndarray, shape: CollisionShape | None = None) -> SphereFit:
    """A mesh element's cover: from this process's memory, else the disk cache (:mod:`.cache`: keyed by the
    file's content, the vertices, scale, tolerance, ``max_spheres``), else fitted (and written there)."""
    if key not in _MESH_FITS:
        disk = None
        if shape is not None and shape.path is not None and Path(shape.path).is_file():
            disk = cover_key(Path(shape.path), shape.scale, vertices, key[2], key[3])
        fit = load_cover(disk) if disk is not None else None
        if fit is not None:
            logger.debug("mesh %s: sphere cover read from the cache (%s)", key[0], disk)
        else:
            fit = fit_convex(vertices, key[2], key[3])
            if disk is not None:
                store_cover(disk, fit)
        if fit.overshoot > key[2]:
            logger.warning("mesh %s: %d spheres reach an overshoot of %.4f m > max_overshoot %.4f m",
                           key[0], len(fit), fit.overshoot, key[2])
        _MESH_FITS[key] = fit
    return _MESH_FITS[key]


def kinematic_text(text: str) -> str:
    """URDF ``text`` without ``<visual>``/``<collision>`` elements (yourdfpy rejects tags such as ``<capsule>``)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    for link in root.findall("link"):
        for el in link.findall("visual") + link.findall("collision"):
            link.remove(el)
    return ET.tostring(root, encoding="unicode")


def build_robot_spheres(text: str, urdf_dir: Path | None, chain, max_overshoot: float,
                        joint_values: Mapping[str, float] | None = None, links: Sequence[str] | None = None,
                        package_dirs: PackageDirs = None, max_spheres: int = 64) -> RobotSpheres:
    """Spheres of the links carried with ``chain`` (a ``CompiledChain``) out of URDF ``text`` (module docstring)."""
    from ..kinematics.urdf_source import load_urdf

    robot = load_urdf(kinematic_text(text)).robot
    joints = {j.name: j for j in robot.joints}
    children: dict[str, list] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j)
    chain_joints = list(chain.joint_names)
    chain_set = set(chain_joints)
    spec = chain.spec
    theta0 = {name: float(spec.offset[i]) for i, name in enumerate(chain_joints)}  # joint values at q = 0
    held = _held_values(joints, chain_set, dict(joint_values or {}))
    notes: list[str] = []
    for name in held:
        mimic = joints[name].mimic
        if mimic is not None and mimic.joint in chain_set:
            notes.append(f"joint {name!r} mimics chain joint {mimic.joint!r} but is not on the chain: "
                         f"held at {held[name]}")

    poses: dict[str, np.ndarray] = {chain.base_link: np.eye(4)}
    anchor: dict[str, int] = {chain.base_link: 0}
    unsupported: list[str] = []
    stack = [chain.base_link]
    while stack:  # walk the subtree below the base at q = 0
        parent = stack.pop()
        for j in children.get(parent, []):
            if j.type not in _MOVING + ("fixed",):
                unsupported.append(f"{j.child} (below {j.type} joint {j.name!r})")
                continue
            value = theta0.get(j.name, held.get(j.name, 0.0))
            poses[j.child] = poses[parent] @ _motion(j, value)
            anchor[j.child] = 1 + chain_joints.index(j.name) if j.name in chain_set else anchor[parent]
            stack.append(j.child)

    known = [lk.name for lk in robot.links]
    if links is not None:
        bad = [lk for lk in links if lk not in poses]
        if bad:
            raise CollisionError(
                f"links {bad} are not below base_link {chain.base_link!r}; links there: {sorted(poses)}")
    wanted = [lk for lk in known if lk in poses and (links is None or lk in links)]
    shapes = collision_shapes(text, urdf_dir, package_dirs, wanted)
    exact = chain if chain.lower.dtype == torch.float64 else copy.deepcopy(chain).to(torch.float64)
    with torch.no_grad():  # the link offsets C_link from the chain's frames at q = 0, in float64 whatever its dtype
        F0 = exact.joint_frames(torch.zeros(1, chain.n, dtype=torch.float64, device=chain.lower.device))[0]
    F0 = F0.detach().cpu().to(torch.float64).numpy()

    names, anchors, offsets, centres, radii, owner = [], [], [], [], [], []
    overshoot: dict[str, float] = {}
    skipped = [lk for lk in wanted if not shapes.get(lk)] + unsupported
    for lk in wanted:
        if not shapes.get(lk):
            logger.debug("link %r has no collision geometry: skipped", lk)
            continue
        fits = [fit_shape(s, max_overshoot, max_spheres) for s in shapes[lk]]
        names.append(lk)
        anchors.append(anchor[lk])
        offsets.append(np.linalg.solve(F0[anchor[lk]], poses[lk]))
        for f in fits:
            centres.append(f.centres)
            radii.append(f.radii)
            owner.append(np.full(len(f), len(names) - 1))
        overshoot[lk] = max(f.overshoot for f in fits)
    if not names:
        raise CollisionError(f"no link below {chain.base_link!r} has collision geometry; links: {wanted}")
    return RobotSpheres(names, np.array(anchors), np.array(offsets), np.concatenate(centres), np.concatenate(radii),
                        np.concatenate(owner), overshoot, {lk: shapes[lk] for lk in names}, skipped, held, notes)


def checkable_pairs(spheres: RobotSpheres,
                    disabled: Iterable[tuple[str, ...]] = ()) -> tuple[list[tuple[int, int]], dict]:
    """Link index pairs ``(i, j), i < j`` to check for self-collision and why the others are not.

    ``disabled``: ``(a, b)`` pairs in either order (reason ``"disabled"``) or ``(a, b, reason)``. Returns the
    pairs and ``{(name_i, name_j): reason}`` for the excluded ones (``"same body"``, ``"adjacent"``, the
    disabled pairs' reason). Names in ``disabled`` that the model does not carry are ignored.
    """
    index = {n: i for i, n in enumerate(spheres.link_names)}
    off: dict[frozenset, str] = {}
    for a, b, *reason in disabled:
        if a in index and b in index:
            off.setdefault(frozenset((index[a], index[b])), reason[0] if reason else "disabled")
    pairs, why = [], {}
    A = spheres.anchors
    for i in range(len(A)):
        for j in range(i + 1, len(A)):
            key = (spheres.link_names[i], spheres.link_names[j])
            if A[i] == A[j]:
                why[key] = "same body"
            elif abs(int(A[i]) - int(A[j])) == 1:
                why[key] = "adjacent"
            elif frozenset((i, j)) in off:
                why[key] = off[frozenset((i, j))]
            else:
                pairs.append((i, j))
    return pairs, why


__all__ = ["RobotSpheres", "build_robot_spheres", "checkable_pairs", "fit_shape"]
