"""CollisionModel: the robot as spheres, the world as shapes, signed clearance as one batched torch op.

``forward(q) -> (B,)`` is the smallest signed distance in metres (negative = penetration) over every
robot-sphere / world-object pair and every checkable self-collision sphere pair. Conservative: the
spheres contain the URDF's collision geometry (see :mod:`.spheres`), so ``forward(q) > 0`` implies the
true geometry is free; the value is at most ``overshoot`` (per link, ``model.overshoot``) below the
true robot-world distance and ``2 * max overshoot`` below a true link-link distance.

Hot path, per chunk of configurations: one :meth:`CompiledChain.joint_frames`, one small GEMM per
joint frame that carries spheres for every sphere centre (component-major ``(3, S, B)``), then for the
hard min a pass over every (sphere, object) and self pair without autograd, in place; when a gradient
is wanted, the closest pair of each configuration is evaluated again with autograd (its gradient is
the hard min's gradient). ``smooth=t`` evaluates every pair with autograd and returns ``-t logsumexp(-d / t)``,
never above the hard min. Torch throughout: autograd, CUDA and ``.to(dtype)`` work (float16 and bfloat16 are
refused with a ``CollisionError``, as half-precision tasks are); no host sync except
the input check. The one exception is a contained fast path: a plain CPU float64 chunk of at most
:data:`NUMPY_MAX_ROWS` rows (no gradient wanted; hard or smooth min) runs the same formulas on numpy arrays
(:mod:`._kernels_numpy`), where a clearance query of a few dozen rows costs about half as much; with numba
installed its smooth queries, and :meth:`CollisionModel.smooth_distance_and_gradient` (the smooth clearance
with its gradient, what trajectory optimisers need) for any plain CPU float64 batch, run as one compiled loop
per configuration (:mod:`.compiled_clearance`: about 6 us per Panda configuration with its gradient, against
about 65 us by autograd).
"""
from __future__ import annotations

import copy
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.autograd.forward_ad as _forward_ad
from torch import nn

from ..arrays import plain_float64
from ..kinematics.numpy_chain import CheckedNumpyChain
from ..validation import as_batch
from . import _kernels_numpy
from ._kernels import closest_world, self_min, self_pair, self_rows, world_pair, world_rows
from .acm import AcmSettings, AllowedCollisionMatrix, automatic_matrix
from .compiled_clearance import smooth_clearance
from .errors import CollisionError
from .health import check_model
from .motion import lever_arms, variable_rates
from .narrow import NarrowPhase
from .robot import RobotSpheres, build_robot_spheres, checkable_pairs
from .shapes import Obstacle, check_obstacles, finite, pack_obstacles, positive
from .srdf import SrdfChoice, disabled_pairs, find_srdf
from .urdf_geometry import PackageDirs

Tensor = torch.Tensor
logger = logging.getLogger(__name__)

CHUNK_ELEMENTS = 1 << 22
"""Most (configuration, pair) distances one chunk evaluates (world elements x spheres + self pairs, per row): the
configurations of a chunk are ``min(chunk, CHUNK_ELEMENTS // pairs)`` (at least one), so a large point cloud
bounds a query's memory by this, not by the batch (about 32 MB a float64 buffer)."""

NUMPY_MAX_ROWS = 512
"""Largest chunk of plain CPU float64 rows whose hard min runs on arrays (:mod:`._kernels_numpy`); above it
torch's batched kernels cost as much or less (``benchmarks/bench_collision.py``)."""


@dataclass
class CollisionDistances:
    """Clearances of a batch, split by kind (``+inf`` where there is nothing to check).

    ``world (B,)``, ``self_ (B,)`` signed distances; ``world_link (B,)``, ``world_obstacle (B,)``: the link
    index (into ``model.link_names``) and obstacle index (into ``model.obstacles``) of the closest
    robot-world pair; ``self_links (B, 2)``: link indices of the closest self pair (``-1`` when none).
    """

    world: Tensor
    self_: Tensor
    world_link: Tensor
    world_obstacle: Tensor
    self_links: Tensor

    @property
    def total(self) -> Tensor:
        """``min(world, self_)`` ``(B,)``."""
        return torch.minimum(self.world, self.self_)


def refuse_half(dtype: torch.dtype, what: str) -> torch.dtype:
    """``dtype``, or :class:`CollisionError` for float16 / bfloat16 (millimetre radii and clearances round off there,
    and the kernels would mix dtypes): as half-precision tasks are refused (:mod:`torch_manifold.tasks.base`)."""
    if dtype in (torch.float16, torch.bfloat16):
        raise CollisionError(f"a CollisionModel in {dtype} is refused (half-precision clearances are not accurate "
                             f"answers): build or move {what} in float32 or float64 (.float() or .double())")
    return dtype


def _softmin(d: Tensor, temperature: float, dim: int = 0) -> Tensor:
    """``-t logsumexp(-d / t)`` over ``dim`` (a lower bound of the min, within ``t log(count)``)."""
    return -temperature * torch.logsumexp(-d / temperature, dim=dim)


def _srdf_source(srdf: Any, urdf: Path | None, links: Sequence[str]) -> tuple[Any, SrdfChoice | None]:
    """``(the SRDF to read or None, the discovery's choice or None)`` for the model's ``srdf=`` argument;
    ``urdf``: the URDF file (None for XML text, where there is nothing to look beside)."""
    if isinstance(srdf, str) and srdf in ("auto", "acm"):
        if srdf == "acm" or urdf is None:
            return None, None
        choice = find_srdf(urdf, links)
        logger.info("collision model of %s: %s", urdf.name, choice.reason)
        return choice.path, choice
    return srdf, None


def _wants_matrix(srdf: Any, used: Any) -> bool:
    """Whether ``srdf=`` asks for the automatic allowed-collision matrix: ``"acm"``, or ``"auto"`` with no SRDF."""
    return isinstance(srdf, str) and (srdf == "acm" or (srdf == "auto" and used is None))


class CollisionModel(nn.Module):
    """Signed clearance of a robot chain against a world of obstacles and against itself.

    Build it with :meth:`from_task` or :meth:`from_urdf`. Args (keywords of both):
        obstacles: a list of :class:`Sphere`, :class:`Box`, :class:`Capsule`, :class:`PointCloud`
            (replace later with :meth:`set_obstacles`).
        self_collision: check link pairs (default True; see :mod:`.robot` for the excluded pairs).
        srdf: where the self pairs that are never checked come from:
            ``"auto"`` (default): the SRDF the URDF file's package ships (:func:`~.srdf.find_srdf`: beside the
            URDF, in ``srdf/`` or ``config/`` beside its folder, whatever its name; the shipped Panda has
            ``robots/panda.srdf``), else (none found, or the URDF given as text) the automatic allowed-collision
            matrix (:mod:`.acm`: adjacent links, pairs in collision in the default state and on nearly all
            random configurations by exact geometry; computed once per robot and cached on disk);
            an SRDF path or XML text: its ``<disable_collisions>`` pairs (either order);
            ``"acm"``: the automatic matrix even where an SRDF exists;
            ``None``: nothing disabled, every pair but adjacent links is checked.
        acm: :class:`~.acm.AcmSettings` of the automatic matrix (samples, thresholds, ``never``, cache).
        allowed_collisions: more ``(link_a, link_b)`` pairs never checked.
        max_overshoot: how far (m) the spheres may reach past the true geometry (default 0.03).
        joint_values: values of joints outside the chain (the fingers), see :mod:`.robot`.
        links: only these links (default: all with geometry below the base).
        package_dirs: where ``package://`` meshes live (``{"pkg": path}`` or a list of folders).
        smooth: default temperature (m) of the smooth min, ``None`` for the hard min.
        chunk: configurations per chunk of the batch (bounds memory; fewer where the pairs of one configuration
            are many, see :data:`CHUNK_ELEMENTS`).
        narrow_phase: decide the configurations the spheres call colliding within their overshoot band by exact
            distances (:mod:`.narrow`; coal through pinocchio): ``None`` (default) where pinocchio and coal are
            installed, ``True`` always (raises without them), ``False`` the spheres alone.

    Attributes: ``chain`` (a private copy of the compiled chain), ``link_names``, ``skipped_links``,
    ``overshoot`` (per link), ``max_overshoot`` (the bound met), ``self_pairs`` (link-name pairs checked),
    ``excluded_pairs`` (``{pair: reason}``; ``"acm Always"`` etc. for the automatic matrix's), ``srdf`` (the
    SRDF read, None for none), ``srdf_choice`` (:class:`~.srdf.SrdfChoice` of ``"auto"``: which file and why,
    also logged), ``acm`` (the :class:`~.acm.AllowedCollisionMatrix` used, None for none; ``acm.report()``),
    ``held_joints``, ``obstacles``, ``narrow_phase`` (the
    :class:`~torch_manifold.collision.narrow.NarrowPhase` of the hard decision, ``None`` for the spheres alone;
    :attr:`hard_test` says which), buffers ``radii (S,)``, ``sphere_link (S,)``.
    """

    radii: Tensor
    sphere_link: Tensor
    _W: Tensor
    _frames_used: Tensor
    _link_anchor: Tensor
    _link_offset: Tensor
    _self_i: Tensor
    _self_j: Tensor
    _self_rsum: Tensor
    _ob_owner: Tensor
    _levers: Tensor
    _sphere_anchor: Tensor
    _sphere_local: Tensor
    _rates: Tensor

    def __init__(self, chain, urdf: str | os.PathLike, obstacles: Sequence[Obstacle] | None = None,
                 self_collision: bool = True, srdf: str | os.PathLike | None = "auto",
                 allowed_collisions: Sequence[tuple[str, str]] = (), max_overshoot: float = 0.03,
                 joint_values: Mapping[str, float] | None = None, links: Sequence[str] | None = None,
                 package_dirs: PackageDirs = None, smooth: float | None = None, chunk: int = 1024,
                 max_spheres: int = 64, narrow_phase: bool | None = None, acm: AcmSettings | None = None) -> None:
        super().__init__()
        from ..kinematics.urdf_source import read_urdf_text

        if not hasattr(chain, "joint_frames"):
            raise CollisionError(f"chain must be a CompiledChain, got {type(chain).__name__}")
        refuse_half(chain.dtype, "the chain")
        tol = positive(max_overshoot, "max_overshoot")
        self.chunk = int(positive(chunk, "chunk"))
        self.smooth = None if smooth is None else positive(smooth, "smooth")
        text = read_urdf_text(urdf)
        urdf_dir = None if text is urdf else Path(urdf).resolve().parent
        self.chain = copy.deepcopy(chain)
        self._frames_twin: CheckedNumpyChain | None = CheckedNumpyChain(self.chain)
        self.urdf_source = urdf  # path or XML text, and where its meshes live (for references and pictures)
        self.package_dirs = package_dirs
        geo = build_robot_spheres(text, urdf_dir, self.chain, tol, joint_values, links, package_dirs, max_spheres)
        self.geometry: RobotSpheres = geo
        self.link_names = list(geo.link_names)
        self.skipped_links = list(geo.skipped)
        self.overshoot = dict(geo.overshoot)
        self.max_overshoot = max(self.overshoot.values())
        self.held_joints = dict(geo.held)
        self.notes = list(geo.notes)
        self.srdf, self.srdf_choice = _srdf_source(srdf, None if urdf_dir is None else Path(urdf), self.link_names)
        disabled: list[tuple[str, ...]] = []
        if self.srdf is not None:
            disabled += [(a, b) for a, b, _ in disabled_pairs(self.srdf)]
        for pair in allowed_collisions:
            if len(pair) != 2 or any(name not in self.link_names for name in pair):
                raise CollisionError(
                    f"allowed_collisions pair {pair!r} must name two of the model's links {self.link_names}")
            disabled.append((pair[0], pair[1]))
        self._set_self_pairs(geo, disabled if self_collision else None)
        self.acm: AllowedCollisionMatrix | None = None
        if self.self_pairs and _wants_matrix(srdf, self.srdf):
            self.acm = automatic_matrix(self, acm)
            self._set_self_pairs(geo, disabled + [(a, b, f"acm {why}") for a, b, why in self.acm.disabled()])
        self.obstacles: list[Obstacle] = []
        self.set_obstacles(obstacles)
        self.narrow_phase: NarrowPhase | None = NarrowPhase.configured(narrow_phase)
        check_model(self, tol, max_spheres)  # warns: covers past their bound, every configuration in collision

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        twin = getattr(self, "_frames_twin", None)
        if twin is not None:  # the chain may have moved or been rounded: check again on first use
            twin.reset()
        return out

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_task(cls, task, obstacles: Sequence[Obstacle] | None = None, urdf: str | os.PathLike | None = None,
                  **kwargs: Any) -> CollisionModel:
        """Model of a :class:`~torch_manifold.ChainTask`'s chain (its URDF file, or ``urdf=`` for text/pk chains)."""
        chain = getattr(task, "chain", task)
        urdf = urdf if urdf is not None else getattr(chain, "urdf_path", None)
        if urdf is None:
            raise CollisionError(
                "this task's chain was not compiled from a URDF file: pass urdf= (a path or the XML text)")
        return cls(chain, urdf, obstacles=obstacles, **kwargs)

    @classmethod
    def from_urdf(cls, path_or_string: str | os.PathLike, end_link: str, base_link: str | None = None,
                  obstacles: Sequence[Obstacle] | None = None, dtype: torch.dtype = torch.float64,
                  **kwargs: Any) -> CollisionModel:
        """Model of the chain ``base_link -> end_link`` of a URDF path or XML string."""
        from ..kinematics import CompiledChain
        from ..kinematics.urdf_source import read_urdf_text
        from .robot import kinematic_text

        text = read_urdf_text(path_or_string)  # geometry stripped: the kinematics never need it
        chain = CompiledChain.from_urdf(kinematic_text(text), end_link, base_link, dtype=dtype)
        if text is not path_or_string:
            chain.urdf_path = Path(path_or_string)
        return cls(chain, path_or_string, obstacles=obstacles, **kwargs)

    def _set_self_pairs(self, geo: RobotSpheres, disabled: list[tuple[str, ...]] | None) -> None:
        """Check every pair :func:`checkable_pairs` allows but ``disabled`` (``None``: no self-collision at all)
        and register the spheres for them."""
        pairs, self.excluded_pairs = checkable_pairs(geo, disabled or [])
        pairs = pairs if disabled is not None else []
        self.self_pairs = [(self.link_names[i], self.link_names[j]) for i, j in pairs]
        self._register_spheres(geo, pairs)

    def _register_spheres(self, geo: RobotSpheres, pairs: list[tuple[int, int]]) -> None:
        dtype, device = self.chain.dtype, self.chain.lower.device
        S = len(geo.radii)
        used = sorted({int(a) for a in geo.anchors})  # joint frames that carry spheres
        slot = {a: k for k, a in enumerate(used)}
        # X[i, s] = sum_c F_anchor(s)[i, c] p_s[c]: X (3 S, B) = W (3 S, 16 K) @ [F_k^T for the K used frames]
        W = np.zeros((len(used), 3, S, 4, 4))
        for s in range(S):
            link = int(geo.sphere_link[s])
            p = geo.offsets[link] @ np.append(geo.centres[s], 1.0)  # centre in the anchor frame
            for i in range(3):
                W[slot[int(geo.anchors[link])], i, s, i] = p
        W = W.reshape(len(used), 3 * S, 16).transpose(1, 0, 2).reshape(3 * S, 16 * len(used))
        self.register_buffer("_W", torch.as_tensor(np.ascontiguousarray(W), dtype=dtype, device=device))
        self.register_buffer("_frames_used", torch.as_tensor(used, dtype=torch.long, device=device))
        self.register_buffer("radii", torch.as_tensor(geo.radii, dtype=dtype, device=device))
        self.register_buffer("_link_anchor", torch.as_tensor(geo.anchors, dtype=torch.long, device=device))
        self.register_buffer("_link_offset", torch.as_tensor(geo.offsets, dtype=dtype, device=device))
        self.register_buffer("sphere_link", torch.as_tensor(geo.sphere_link, dtype=torch.long, device=device))
        si, sj = [], []
        for a, b in pairs:
            ia = torch.nonzero(self.sphere_link == a).flatten()
            ib = torch.nonzero(self.sphere_link == b).flatten()
            si.append(ia.repeat_interleave(len(ib)))
            sj.append(ib.repeat(len(ia)))
        empty = torch.zeros(0, dtype=torch.long, device=device)
        self.register_buffer("_self_i", torch.cat(si) if si else empty)
        self.register_buffer("_self_j", torch.cat(sj) if sj else empty)
        self.register_buffer("_self_rsum", self.radii[self._self_i] + self.radii[self._self_j])
        anchored = np.stack([geo.offsets[int(link)] @ np.append(c, 1.0)
                             for link, c in zip(geo.sphere_link, geo.centres)])  # centres in their anchor frames
        self.register_buffer("_sphere_anchor", torch.as_tensor(geo.anchors[geo.sphere_link], dtype=torch.long,
                                                               device=device))  # (S,) joint frame of each sphere
        self.register_buffer("_sphere_local", torch.as_tensor(np.ascontiguousarray(anchored[:, :3]), dtype=dtype,
                                                              device=device))  # (S, 3) centre in that frame
        levers = lever_arms(self.chain.spec, geo.anchors[geo.sphere_link], anchored[:, :3])
        self._bounded = levers is not None  # revolute chains: segments can be certified free (motion.py)
        self.register_buffer("_levers", torch.as_tensor(np.zeros((S, 0)) if levers is None else levers.T.copy(),
                                                        dtype=dtype, device=device))  # (k, S)
        self.register_buffer("_rates", torch.as_tensor(variable_rates(self.chain.spec).T.copy(), dtype=dtype,
                                                       device=device))  # (n, k)

    def set_obstacles(self, obstacles: Sequence[Obstacle] | Obstacle | None) -> CollisionModel:
        """Replace the world (a list of shapes, or ``None`` for none); the robot spheres are kept. Returns self."""
        obstacles = check_obstacles(obstacles)
        packed = pack_obstacles(obstacles, self.radii.dtype, self.radii.device)
        packed["sphere_rsum"] = packed["sphere_r"].unsqueeze(-1) + self.radii  # (Ns, S): r_o + rho_s
        packed["capsule_rsum"] = packed["capsule_r"].unsqueeze(-1) + self.radii
        for name, value in packed.items():
            self.register_buffer(f"_ob_{name}", value)
        self.obstacles = obstacles
        return self

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Columns of ``q`` (the chain's variables)."""
        return self.chain.n

    @property
    def num_spheres(self) -> int:
        return int(self.radii.shape[0])

    @property
    def num_self_pairs(self) -> int:
        """Sphere pairs checked for self-collision."""
        return int(self._self_i.shape[0])

    @property
    def dtype(self) -> torch.dtype:
        """The model's dtype; refuses a model moved to half precision (millimetre radii and clearances round off
        there, and the kernels mix dtypes): use ``.float()`` or ``.double()``."""
        return refuse_half(self.radii.dtype, "the model")

    def _rows_per_chunk(self) -> int:
        """Configurations per chunk: :attr:`chunk`, fewer where one configuration has many pairs (CHUNK_ELEMENTS)."""
        pairs = int(self._ob_owner.shape[0]) * self.num_spheres + int(self._self_i.shape[0])
        return max(1, min(self.chunk, CHUNK_ELEMENTS // max(1, pairs)))

    # ------------------------------------------------------------------ hot path
    def _tensors(self) -> dict[str, Tensor]:
        """The buffers by name (a plain dict lookup: cheaper than module attribute access in the hot path)."""
        return self._buffers  # type: ignore[return-value]

    def _joint_frames(self, q: Tensor) -> Tensor:
        """``chain.joint_frames(q)`` ``(B, K, 4, 4)``; from the chain's numpy twin
        (:class:`~torch_manifold.kinematics.NumpyChain`, checked against it once) for a plain CPU float64 ``q``
        outside forward-mode AD, where numpy's stacked matmuls cost about half of torch's (and its compiled twin,
        with numba, a fraction of either)."""
        twin = self._frames_twin
        if twin is not None and plain_float64(q) and _forward_ad._current_level < 0 and twin.ready():
            return torch.from_numpy(twin.joint_frames(q.numpy()))
        return self.chain.joint_frames(q)

    def _centres(self, q: Tensor) -> Tensor:
        """Sphere centres ``(3, S, B)`` (component-major) at ``q: (B, n)`` in the model's dtype (unchecked)."""
        F = self._joint_frames(q).transpose(0, 1).reshape(-1, q.shape[0], 16)  # (frames, B, 16), no copy
        used = F.index_select(0, self._frames_used).permute(0, 2, 1).reshape(-1, q.shape[0])  # (16 K, B)
        return torch.mm(self._W, used).view(3, -1, q.shape[0])

    def link_poses(self, q: Tensor) -> Tensor:
        """Base-frame poses ``(B, L, 4, 4)`` of the model's links (``link_names``) at ``q: (B, n)`` or ``(n,)``."""
        q, single = as_batch(q, self.n)
        F = self.chain.joint_frames(q.to(device=self.radii.device, dtype=self.dtype))
        T = F.index_select(1, self._link_anchor) @ self._link_offset
        return T[0] if single else T

    def sphere_centres(self, q: Tensor) -> Tensor:
        """Base-frame centres ``(B, S, 3)`` of every sphere at ``q: (B, n)`` or ``(n,)`` (-> ``(S, 3)``)."""
        q, single = as_batch(q, self.n)
        X = self._centres(q.to(device=self.radii.device, dtype=self.dtype)).permute(2, 1, 0)
        return X[0] if single else X

    def _on_arrays(self, q: Tensor) -> bool:
        """Whether chunk ``q`` runs on arrays: a plain CPU float64 ``q`` (no gradient wanted) of at most
        :data:`NUMPY_MAX_ROWS` rows outside forward-mode AD, and the chain's numpy twin checked."""
        twin = self._frames_twin
        return (twin is not None and q.shape[0] <= NUMPY_MAX_ROWS and plain_float64(q)
                and _forward_ad._current_level < 0 and twin.ready())

    def _array_buffers(self) -> dict[str, np.ndarray]:
        """The buffers as numpy views by name, kept while the buffer tensors are the same objects (the views
        keep them alive, so their ids stay theirs); rebuilt after ``.to()``, ``set_obstacles`` or any
        re-registration."""
        key = tuple(map(id, self._buffers.values()))
        cached = self.__dict__.get("_arrays_cache")
        if cached is None or cached[0] != key:
            cached = (key, {name: t.numpy() for name, t in self._buffers.items() if t is not None})
            self.__dict__["_arrays_cache"] = cached
        return cached[1]

    def _chunk_on_arrays(self, q: np.ndarray, smooth: float | None, detail: bool) -> tuple[Tensor, ...]:
        """:meth:`_chunk` on arrays: the same values and closest pairs, hard or smooth min (the smooth minima from
        the compiled loop when numba is there and no closest pair is asked for)."""
        assert self._frames_twin is not None
        buf = self._array_buffers()
        compiled = self._frames_twin.compiled
        if compiled is not None and smooth is not None and not detail:
            world, self_d, _, _ = smooth_clearance(compiled, buf, q, smooth, False)
            return torch.from_numpy(world), torch.from_numpy(self_d)
        X = _kernels_numpy.centres(buf["_W"], self._frames_twin.joint_frames(q), buf["_frames_used"])
        B = q.shape[0]
        world, wi = np.full(B, np.inf), np.full(B, -1)
        self_d, si = world.copy(), wi.copy()
        if buf["_ob_owner"].shape[0]:
            Dw = _kernels_numpy.world_rows(buf, X)
            world, wi = _kernels_numpy.min_rows(Dw)
            world = world if smooth is None else _kernels_numpy.softmin(Dw, smooth)
        if buf["_self_i"].shape[0]:
            Ds = _kernels_numpy.self_rows(X, buf["_self_i"], buf["_self_j"], buf["_self_rsum"])
            self_d, si = _kernels_numpy.min_rows(Ds)
            self_d = self_d if smooth is None else _kernels_numpy.softmin(Ds, smooth)
        out = (world, self_d, wi, si) if detail else (world, self_d)
        return tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in out)

    def _chunk(self, q: Tensor, smooth: float | None, detail: bool) -> tuple[Tensor, ...]:
        """``(world, self)`` minima ``(B,)`` of one chunk, plus the argmin indices when ``detail``.

        Hard min: an argmin pass without autograd, then the closest pair's exact distance (its gradient is
        the hard min's gradient). Smooth min: every pair with autograd. Either on arrays for small plain
        float64 chunks that want no gradient (:meth:`_on_arrays`).
        """
        if self._on_arrays(q):
            return self._chunk_on_arrays(q.numpy(), smooth, detail)
        X = self._centres(q)
        B = X.shape[-1]
        inf = X.new_full((B,), float("inf"))
        none = torch.full((B,), -1, dtype=torch.long, device=X.device)
        world, self_d, wi, si = inf, inf, none, none
        grad = X.requires_grad
        if self._ob_owner.shape[0]:
            if smooth is None:
                world, wi = closest_world(self._tensors(), X)
                world = world_pair(self._tensors(), X, wi) if grad else world
            else:
                Dw = world_rows(self._tensors(), X).reshape(-1, B)  # row = element * S + sphere
                world = _softmin(Dw, smooth)
                wi = Dw.detach().argmin(0) if detail else wi
        if self._self_i.shape[0]:
            if smooth is None:
                self_d, si = self_min(X.detach(), self._self_i, self._self_j, self._self_rsum)
                self_d = self_pair(X, self._self_i, self._self_j, self._self_rsum, si) if grad else self_d
            else:
                Ds = self_rows(X, self._self_i, self._self_j, self._self_rsum)
                self_d = _softmin(Ds, smooth)
                si = Ds.detach().argmin(0) if detail else si
        return (world, self_d, wi, si) if detail else (world, self_d)

    def _batched(self, q: Tensor, smooth: float | None, detail: bool) -> tuple[tuple[Tensor, ...], bool]:
        q, single = as_batch(q, self.n)
        q = q.to(device=self.radii.device, dtype=self.dtype)
        if q.shape[0] == 0:  # an empty batch: empty clearances (and closest-pair indices)
            empty = q.new_zeros(0)
            idx = torch.zeros(0, dtype=torch.long, device=q.device)
            return ((empty, empty, idx, idx) if detail else (empty, empty)), single
        rows = self._rows_per_chunk()
        outs = [self._chunk(q[i:i + rows], smooth, detail) for i in range(0, q.shape[0], rows)]
        return tuple(torch.cat(parts) if len(outs) > 1 else parts[0] for parts in zip(*outs)), single

    # ------------------------------------------------------------------ public API
    def forward(self, q: Tensor, smooth: Any = ...) -> Tensor:
        """Signed clearance ``(B,)`` (``()`` for a single ``(n,)``) in metres: min over world and self pairs.

        ``smooth``: temperature of the smooth min (default: the model's ``smooth``; ``None`` = hard min).
        ``+inf`` when there is nothing to check (no obstacles and no self pairs).
        """
        t = self.smooth if smooth is ... else (None if smooth is None else positive(smooth, "smooth"))
        (world, self_d), single = self._batched(q, t, False)
        out = torch.minimum(world, self_d) if t is None else _softmin(torch.stack((world, self_d)), t)
        return out[0] if single else out

    def smooth_distance_and_gradient(self, q: Tensor, smooth: float | None = None) -> tuple[Tensor, Tensor]:
        """The smooth clearance ``(B,)`` (``forward(q, smooth)``) and its gradient ``(B, n)`` at ``q: (B, n)``, no
        graph kept. ``smooth``: the temperature (default: the model's; one is needed). Plain CPU float64
        configurations take the compiled loop when numba is installed (:mod:`.compiled_clearance`), others one
        autograd pass; the gradient is zero where there is nothing to check (``+inf`` clearance)."""
        t = self.smooth if smooth is None else positive(smooth, "smooth")
        if t is None:
            raise CollisionError("smooth_distance_and_gradient needs a temperature: pass smooth= (m) or build the "
                                 "model with smooth=")
        q, _ = as_batch(q, self.n)
        q = q.to(device=self.radii.device, dtype=self.dtype)
        twin = self._frames_twin
        if (twin is not None and plain_float64(q) and _forward_ad._current_level < 0 and twin.ready()
                and twin.compiled is not None):
            _, _, c_np, grad_np = smooth_clearance(twin.compiled, self._array_buffers(), q.numpy(), t, True)
            return torch.from_numpy(c_np), torch.from_numpy(grad_np)
        rows = self._rows_per_chunk()  # one autograd pass per chunk: the graph of one chunk is held at a time
        parts = [self._smooth_value_and_gradient(q[i:i + rows], t) for i in range(0, q.shape[0], rows)]
        if len(parts) == 1:
            return parts[0]
        return torch.cat([c for c, _ in parts]), torch.cat([g for _, g in parts])

    def _smooth_value_and_gradient(self, q: Tensor, t: float) -> tuple[Tensor, Tensor]:
        """The smooth clearance ``(b,)`` and its gradient ``(b, n)`` of one chunk ``q: (b, n)`` by autograd."""
        x = q.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            c = self(x, smooth=t)
            (grad,) = torch.autograd.grad(c.sum(), x) if x.shape[0] else (torch.zeros_like(x),)
        return c.detach(), torch.where(torch.isinf(c.detach()).unsqueeze(-1), 0.0, grad)

    def distances(self, q: Tensor, smooth: float | None = None) -> CollisionDistances:
        """World and self clearances separately, with which pair is closest (see :class:`CollisionDistances`)."""
        t = None if smooth is None else positive(smooth, "smooth")
        (world, self_d, wi, si), _ = self._batched(q, t, True)
        S = self.num_spheres
        has_world = wi >= 0
        element = torch.div(wi.clamp_min(0), S, rounding_mode="floor")
        sphere = wi.clamp_min(0) % S
        world_link = torch.where(has_world, self.sphere_link[sphere], -1)
        world_ob = torch.where(has_world, self._ob_owner[element] if self._ob_owner.shape[0] else element, -1)
        if self._self_i.shape[0]:
            pair = si.clamp_min(0)
            links = torch.stack((self.sphere_link[self._self_i[pair]], self.sphere_link[self._self_j[pair]]), -1)
            links = torch.where((si >= 0).unsqueeze(-1), links, -1)
        else:
            links = torch.full((world.shape[0], 2), -1, dtype=torch.long, device=world.device)
        return CollisionDistances(world, self_d, world_link, world_ob, links)

    @torch.no_grad()
    def motion_bound(self, dq: Tensor) -> Tensor | None:
        """``(B,)``: the most the clearance can change along the straight joint-space segments ``q -> q + dq``
        (``dq: (B, n)``, metres; see :mod:`.motion`), or None when the chain has a prismatic joint.

        Every point of such a segment has clearance at least ``(d(q) + d(q + dq) - bound) / 2``.
        """
        if not self._bounded:
            return None
        travel = (dq.abs().to(self.dtype) @ self._rates) @ self._levers  # (B, S): the most each centre moves
        bound = travel.new_zeros(dq.shape[0])
        if self._ob_owner.shape[0]:
            bound = travel.max(-1).values
        if self._self_i.shape[0]:
            bound = torch.maximum(bound, (travel[:, self._self_i] + travel[:, self._self_j]).max(-1).values)
        return bound

    @torch.no_grad()
    def is_free(self, q: Tensor, margin: float = 0.0) -> Tensor:
        """``(B,)`` bool (``()`` for a single ``(n,)``): free at ``margin``, by :meth:`decide_free` of the hard min
        (conservative: the spheres' answer, with the narrow phase deciding their overshoot band)."""
        q, single = as_batch(q, self.n)
        free = self.decide_free(q, self.forward(q, smooth=None), margin)
        return free[0] if single else free

    @torch.no_grad()
    def decide_free(self, q: Tensor, clearance: Tensor, margin: float = 0.0) -> Tensor:
        """``(B,)`` bool: ``q: (B, n)`` free at ``margin`` given its hard-min clearance ``(B,)`` (``forward(q)``):
        ``clearance > margin``, and where that is False within the spheres' overshoot band, the exact distances of
        the :attr:`narrow_phase` (:mod:`.narrow`) decide."""
        margin = finite(margin, "margin")
        if self.narrow_phase is None or q.shape[0] == 0:
            return clearance > margin
        return self.narrow_phase.decide(self, q, clearance, margin)

    @property
    def hard_test(self) -> str:
        """Which test :meth:`is_free` makes: ``"spheres"`` or ``"spheres + exact narrow phase"`` (``"spheres (the
        narrow phase failed: ...)"`` where its exact geometry could not be built)."""
        if self.narrow_phase is None:
            return "spheres"
        failed = self.narrow_phase.failed
        return "spheres + exact narrow phase" if failed is None else f"spheres (the narrow phase failed: {failed})"

    def free_fn(self, margin: float = 0.0) -> Callable[[Tensor], Tensor]:
        """A plain callable ``q (B, n) -> (B,) bool`` (:meth:`is_free` at ``margin``) for samplers and planners."""
        margin = finite(margin, "margin")
        return lambda q: self.is_free(q, margin)

    def explain(self, q: Tensor) -> list[str]:
        """One line per configuration naming the closest world pair and self pair (for diagnostics)."""
        d = self.distances(q)
        lines = []
        for b in range(d.world.shape[0]):
            parts = []
            if int(d.world_link[b]) >= 0:
                ob = self.obstacles[int(d.world_obstacle[b])]
                parts.append(f"world {float(d.world[b]):+.4f} m ({self.link_names[int(d.world_link[b])]} - {ob!r})")
            if int(d.self_links[b, 0]) >= 0:
                a, c = (self.link_names[int(i)] for i in d.self_links[b])
                parts.append(f"self {float(d.self_[b]):+.4f} m ({a} - {c})")
            lines.append("; ".join(parts) or "nothing to check")
        return lines

    def extra_repr(self) -> str:
        return (f"links={len(self.link_names)}, spheres={self.num_spheres}, self_pairs={self.num_self_pairs}, "
                f"obstacles={len(self.obstacles)}, max_overshoot={self.max_overshoot:.4f} m")


__all__ = ["CollisionModel", "CollisionDistances"]
